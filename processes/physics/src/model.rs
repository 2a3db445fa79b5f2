//! The robot model: the URDF, checked against the joints the control core expects.

use cb_shm_types::N_JOINTS;
use std::path::Path;

/// Errors loading the model.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// The file could not be read.
    #[error("{file}: cannot read: {source}")]
    Io {
        /// File.
        file: String,
        /// OS error.
        source: std::io::Error,
    },
    /// The URDF is not well-formed.
    #[error("{file}: malformed URDF: {detail}")]
    Malformed {
        /// File.
        file: String,
        /// The parser's message.
        detail: String,
    },
    /// The joints the controller needs are missing, or their limits unusable (one parser of
    /// them: `cb-limits`).
    #[error(transparent)]
    Limits(#[from] cb_limits::LimitsError),
    /// A link needed for contact or the floating base is missing.
    #[error("{file}: link `{link}` is missing")]
    MissingLink {
        /// File.
        file: String,
        /// Link.
        link: String,
    },
}

/// Limits of one actuated joint, from the URDF ([`cb_limits::JointLimit`]).
pub use cb_limits::JointLimit as JointLimits;

/// Names of the floating-base link and the two feet ([`cb_shm_types::foot`] order).
pub const BASE_LINK: &str = "torso";
/// Foot links, right then left.
pub const FOOT_LINKS: [&str; 2] = ["r_foot", "l_foot"];

/// The parsed, checked model.
#[derive(Debug, Clone)]
pub struct Model {
    /// The URDF source.
    pub urdf: String,
    /// The parsed robot.
    pub robot: rapier3d_urdf::urdf_rs::Robot,
    /// Limits per joint, in `JOINT_NAMES` order.
    pub limits: [JointLimits; N_JOINTS],
    /// Where it came from (for messages).
    pub source: String,
}

impl Model {
    /// Reads and checks `path`.
    pub fn load(path: &Path) -> Result<Self, ModelError> {
        let urdf = std::fs::read_to_string(path).map_err(|source| ModelError::Io {
            file: path.display().to_string(),
            source,
        })?;
        Self::parse(&urdf, &path.display().to_string())
    }

    /// Parses and checks URDF text; `source` names it in errors.
    pub fn parse(urdf: &str, source: &str) -> Result<Self, ModelError> {
        let robot =
            rapier3d_urdf::urdf_rs::read_from_string(urdf).map_err(|e| ModelError::Malformed {
                file: source.into(),
                detail: e.to_string(),
            })?;
        let limits = cb_limits::Limits::from_robot(&robot, source)?.0;
        for link in std::iter::once(BASE_LINK).chain(FOOT_LINKS) {
            if !robot.links.iter().any(|l| l.name == link) {
                return Err(ModelError::MissingLink {
                    file: source.into(),
                    link: link.into(),
                });
            }
        }
        Ok(Self {
            urdf: urdf.into(),
            robot,
            limits,
            source: source.into(),
        })
    }

    /// Total mass of every link, kg.
    pub fn total_mass(&self) -> f64 {
        self.robot.links.iter().map(|l| l.inertial.mass.value).sum()
    }
}

/// The default model shipped in `assets/`, compiled in so every binary runs without files.
pub const DEFAULT_URDF: &str = include_str!("../../../assets/cb_biped.urdf");

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_model_loads_with_the_cb_mass() {
        let m = Model::parse(DEFAULT_URDF, "cb_biped.urdf").unwrap();
        assert!(
            (m.total_mass() - 95.0).abs() < 0.5,
            "mass {}",
            m.total_mass()
        );
        assert!(m.limits.iter().all(|l| l.effort > 0.0));
    }

    #[test]
    fn a_malformed_urdf_and_a_missing_joint_are_named() {
        let e = Model::parse("<robot name='x'><link", "bad.urdf")
            .unwrap_err()
            .to_string();
        assert!(e.contains("bad.urdf") && e.contains("malformed"), "{e}");
        let no_knee = DEFAULT_URDF.replace("name=\"l_knee_pitch\"", "name=\"l_knee\"");
        let e = Model::parse(&no_knee, "cb.urdf").unwrap_err().to_string();
        assert!(e.contains("l_knee_pitch") && e.contains("missing"), "{e}");
        let fixed = DEFAULT_URDF.replacen("type=\"revolute\"", "type=\"fixed\"", 1);
        let e = Model::parse(&fixed, "cb.urdf").unwrap_err().to_string();
        assert!(e.contains("r_hip_roll") && e.contains("revolute"), "{e}");
    }
}
