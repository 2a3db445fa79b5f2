//! The robot's joint limits, read from its URDF (urdf-rs): the one parser of them. The sim's
//! model (`cb_physics::Model`), the hardware bridge's clamp and the robot controller's own cut
//! (`cb-robot-emu`) all take their limits from here, so the three can never disagree.
//!
//! Depends on `cb-shm-types` (the joint names and their order) and `urdf-rs`.

#![deny(missing_docs)]

use cb_shm_types::{JOINT_NAMES, N_JOINTS};
use std::path::Path;

/// Why a URDF gives no limits.
#[derive(Debug, thiserror::Error)]
pub enum LimitsError {
    /// The file cannot be read.
    #[error("{file}: {source}")]
    Io {
        /// The file.
        file: String,
        /// Why.
        source: std::io::Error,
    },
    /// Not a URDF urdf-rs can parse.
    #[error("{file}: malformed URDF: {detail}")]
    Malformed {
        /// The file.
        file: String,
        /// The parser's message.
        detail: String,
    },
    /// A joint the servo drives is not in the file.
    #[error("{file}: joint `{joint}` missing (the bridge needs {expected})")]
    MissingJoint {
        /// The file.
        file: String,
        /// The joint.
        joint: String,
        /// Every joint needed.
        expected: String,
    },
    /// A joint the servo drives is not revolute.
    #[error("{file}: joint `{joint}`: must be revolute, is {kind}")]
    NotRevolute {
        /// The file.
        file: String,
        /// The joint.
        joint: String,
        /// Its type.
        kind: String,
    },
    /// A joint's limits are unusable.
    #[error("{file}: joint `{joint}`: needs lower < upper and positive, finite effort and velocity limits (got lower {lower}, upper {upper}, effort {effort}, velocity {velocity})")]
    BadLimit {
        /// The file.
        file: String,
        /// The joint.
        joint: String,
        /// Lower limit, rad.
        lower: f64,
        /// Upper limit, rad.
        upper: f64,
        /// Effort limit, N·m.
        effort: f64,
        /// Velocity limit, rad/s.
        velocity: f64,
    },
}

/// Limits of one joint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointLimit {
    /// Lower position limit, rad.
    pub lower: f64,
    /// Upper position limit, rad.
    pub upper: f64,
    /// Effort limit, N·m (|τ| ≤ effort).
    pub effort: f64,
    /// Velocity limit, rad/s.
    pub velocity: f64,
}

/// The limits of the ten joints, in `JOINT_NAMES` order.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits(pub [JointLimit; N_JOINTS]);

impl Limits {
    /// Reads them from a URDF file.
    pub fn load(path: &Path) -> Result<Self, LimitsError> {
        let text = std::fs::read_to_string(path).map_err(|source| LimitsError::Io {
            file: path.display().to_string(),
            source,
        })?;
        Self::parse(&text, &path.display().to_string())
    }

    /// Reads them from URDF text; `source` names it in errors.
    pub fn parse(urdf: &str, source: &str) -> Result<Self, LimitsError> {
        let robot = urdf_rs::read_from_string(urdf).map_err(|e| LimitsError::Malformed {
            file: source.into(),
            detail: e.to_string(),
        })?;
        Self::from_robot(&robot, source)
    }

    /// Reads them from a parsed URDF; `source` names it in errors. Every joint of
    /// `JOINT_NAMES` must be there, revolute, with lower < upper and positive, finite effort
    /// and velocity limits.
    pub fn from_robot(robot: &urdf_rs::Robot, source: &str) -> Result<Self, LimitsError> {
        let mut out = [JointLimit {
            lower: 0.0,
            upper: 0.0,
            effort: 0.0,
            velocity: 0.0,
        }; N_JOINTS];
        for (i, name) in JOINT_NAMES.iter().enumerate() {
            let j = robot
                .joints
                .iter()
                .find(|j| j.name == *name)
                .ok_or_else(|| LimitsError::MissingJoint {
                    file: source.into(),
                    joint: (*name).into(),
                    expected: JOINT_NAMES.join(", "),
                })?;
            if !matches!(j.joint_type, urdf_rs::JointType::Revolute) {
                return Err(LimitsError::NotRevolute {
                    file: source.into(),
                    joint: (*name).into(),
                    kind: format!("{:?}", j.joint_type),
                });
            }
            let l = &j.limit;
            if !(l.lower < l.upper
                && l.effort > 0.0
                && l.effort.is_finite()
                && l.velocity > 0.0
                && l.velocity.is_finite())
            {
                return Err(LimitsError::BadLimit {
                    file: source.into(),
                    joint: (*name).into(),
                    lower: l.lower,
                    upper: l.upper,
                    effort: l.effort,
                    velocity: l.velocity,
                });
            }
            out[i] = JointLimit {
                lower: l.lower,
                upper: l.upper,
                effort: l.effort,
                velocity: l.velocity,
            };
        }
        Ok(Self(out))
    }

    /// Clamps `torque` in place: each to ±effort (a non-finite one to zero), and a torque
    /// pushing a joint that is at or beyond a position limit further out is cut to zero.
    /// Returns whether anything changed.
    pub fn clamp(&self, torque: &mut [f64; N_JOINTS], joint_pos: &[f64; N_JOINTS]) -> bool {
        let mut changed = false;
        for i in 0..N_JOINTS {
            let l = &self.0[i];
            let mut t = if torque[i].is_finite() {
                torque[i].clamp(-l.effort, l.effort)
            } else {
                0.0
            };
            if (joint_pos[i] >= l.upper && t > 0.0) || (joint_pos[i] <= l.lower && t < 0.0) {
                t = 0.0;
            }
            changed |= t != torque[i];
            torque[i] = t;
        }
        changed
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const URDF: &str = include_str!("../../../assets/cb_biped.urdf");

    #[test]
    fn a_prismatic_joint_and_a_zero_velocity_limit_are_refused() {
        let e = Limits::parse(
            &URDF.replacen("type=\"revolute\"", "type=\"prismatic\"", 1),
            "cb.urdf",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("revolute"), "{e}");
        let v = URDF.find("velocity=\"").unwrap();
        let end = v + 10 + URDF[v + 10..].find('"').unwrap();
        let bad = format!("{}velocity=\"0{}", &URDF[..v], &URDF[end..]);
        let e = Limits::parse(&bad, "cb.urdf").unwrap_err().to_string();
        assert!(e.contains("velocity 0"), "{e}");
    }

    #[test]
    fn the_cb_urdf_gives_ten_limits_and_they_clamp() {
        let l = Limits::parse(URDF, "cb_biped.urdf").unwrap();
        let knee = l.0[2];
        assert!(knee.lower < knee.upper && knee.effort > 0.0);
        let mut t = [1e6; N_JOINTS];
        let q = [0.0; N_JOINTS];
        assert!(l.clamp(&mut t, &q));
        for i in 0..N_JOINTS {
            assert_eq!(t[i], l.0[i].effort);
        }
        // At the upper limit, pushing further out is cut, pulling back passes.
        let mut q = [0.0; N_JOINTS];
        q[2] = knee.upper;
        let mut t = [0.0; N_JOINTS];
        t[2] = 10.0;
        assert!(l.clamp(&mut t, &q));
        assert_eq!(t[2], 0.0);
        t[2] = -10.0;
        assert!(!l.clamp(&mut t, &q));
        assert_eq!(t[2], -10.0);
    }

    #[test]
    fn a_malformed_urdf_and_a_missing_joint_are_named() {
        let e = Limits::parse("<robot name='x'><link", "bad.urdf")
            .unwrap_err()
            .to_string();
        assert!(e.contains("bad.urdf") && e.contains("malformed"), "{e}");
        let e = Limits::parse(&URDF.replace("r_knee_pitch", "r_knee"), "cb.urdf")
            .unwrap_err()
            .to_string();
        assert!(e.contains("r_knee_pitch") && e.contains("missing"), "{e}");
    }
}
