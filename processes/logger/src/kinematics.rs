//! Forward kinematics of the robot's URDF: the pose of every link from the base pose and the
//! joint angles of a sensor state, for the `/tf` channel (one transform per joint, parent link
//! to child link, and one from `world` to the URDF's root link).
//!
//! The sim's floating base is the URDF's root link (its rigid body sits at the link frame), so
//! the sensor's `base_pos` and `base_rpy` are the pose of that frame in `world`.

use cb_shm_types::{SensorState, JOINT_NAMES};
use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};
use std::collections::{HashMap, HashSet};

/// The fixed frame the base pose is given in.
pub const WORLD_FRAME: &str = "world";

/// Errors building the kinematic tree of a URDF.
#[derive(Debug, thiserror::Error)]
pub enum KinematicsError {
    /// Not a URDF the parser reads.
    #[error("malformed URDF: {0}")]
    Malformed(String),
    /// The links do not form one tree (no root, several roots, a link with two parents, a
    /// joint naming a link that does not exist).
    #[error("the URDF's links are not one tree: {0}")]
    NotATree(String),
    /// A joint type with more than one degree of freedom, which a sensor state cannot pose.
    #[error("joint `{joint}`: type {kind} is not supported (revolute, continuous, prismatic and fixed are)")]
    Unsupported {
        /// Joint name.
        joint: String,
        /// Its type, as the URDF spells it.
        kind: String,
    },
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Motion {
    Rotate,
    Slide,
    Fixed,
}

#[derive(Debug, Clone)]
struct Joint {
    parent: String,
    child: String,
    origin: Isometry3<f64>,
    axis: Unit<Vector3<f64>>,
    motion: Motion,
    /// Index into the sensor state's joint arrays; `None` for a joint the robot does not
    /// actuate (held at 0).
    index: Option<usize>,
}

/// One transform of `/tf`: the pose of `child` in `parent`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkTransform<'a> {
    /// Parent frame.
    pub parent: &'a str,
    /// Child frame.
    pub child: &'a str,
    /// Position of the child's origin in the parent frame, m.
    pub translation: [f64; 3],
    /// Orientation of the child in the parent frame, quaternion (x, y, z, w).
    pub rotation: [f64; 4],
}

/// The kinematic tree of a URDF, joints ordered parents first.
#[derive(Debug, Clone)]
pub struct Kinematics {
    root: String,
    links: Vec<String>,
    joints: Vec<Joint>,
}

fn iso(xyz: [f64; 3], rpy: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(xyz[0], xyz[1], xyz[2]),
        // URDF: fixed-axis roll, pitch, yaw, i.e. R = Rz(yaw) Ry(pitch) Rx(roll).
        UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
    )
}

fn parts(t: &Isometry3<f64>) -> ([f64; 3], [f64; 4]) {
    let v = t.translation.vector;
    let q = t.rotation.coords; // (i, j, k, w)
    ([v.x, v.y, v.z], [q.x, q.y, q.z, q.w])
}

impl Kinematics {
    /// The tree of the URDF `text`. Joints the robot actuates are matched to the sensor state's
    /// arrays by name ([`JOINT_NAMES`]).
    pub fn from_urdf(text: &str) -> Result<Self, KinematicsError> {
        let robot = urdf_rs::read_from_string(text)
            .map_err(|e| KinematicsError::Malformed(e.to_string()))?;
        let links: Vec<String> = robot.links.iter().map(|l| l.name.clone()).collect();
        let known: HashSet<&str> = links.iter().map(String::as_str).collect();
        let mut by_parent: HashMap<&str, Vec<&urdf_rs::Joint>> = HashMap::new();
        let mut children = HashSet::new();
        for j in &robot.joints {
            for l in [&j.parent.link, &j.child.link] {
                if !known.contains(l.as_str()) {
                    return Err(KinematicsError::NotATree(format!(
                        "joint `{}` names link `{l}`, which is not in the file",
                        j.name
                    )));
                }
            }
            if !children.insert(j.child.link.as_str()) {
                return Err(KinematicsError::NotATree(format!(
                    "link `{}` is the child of two joints",
                    j.child.link
                )));
            }
            by_parent.entry(j.parent.link.as_str()).or_default().push(j);
        }
        let roots: Vec<&String> = links
            .iter()
            .filter(|l| !children.contains(l.as_str()))
            .collect();
        let root = match roots.as_slice() {
            [r] => (*r).clone(),
            [] => return Err(KinematicsError::NotATree("no root link".into())),
            many => {
                return Err(KinematicsError::NotATree(format!(
                    "several root links: {many:?}"
                )))
            }
        };
        // Breadth first from the root: parents before children, and every link reached once
        // (a cycle would leave links unreached, caught below).
        let mut joints = Vec::with_capacity(robot.joints.len());
        let mut frontier = vec![root.as_str()];
        while let Some(link) = frontier.pop() {
            for j in by_parent.get(link).into_iter().flatten() {
                let motion = match j.joint_type {
                    urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous => Motion::Rotate,
                    urdf_rs::JointType::Prismatic => Motion::Slide,
                    urdf_rs::JointType::Fixed => Motion::Fixed,
                    ref other => {
                        return Err(KinematicsError::Unsupported {
                            joint: j.name.clone(),
                            kind: format!("{other:?}").to_lowercase(),
                        })
                    }
                };
                let a = Vector3::new(j.axis.xyz[0], j.axis.xyz[1], j.axis.xyz[2]);
                let axis = Unit::try_new(a, 1e-12).ok_or_else(|| KinematicsError::Unsupported {
                    joint: j.name.clone(),
                    kind: "with a zero axis".into(),
                })?;
                joints.push(Joint {
                    parent: j.parent.link.clone(),
                    child: j.child.link.clone(),
                    origin: iso(j.origin.xyz.0, j.origin.rpy.0),
                    axis,
                    motion,
                    index: JOINT_NAMES.iter().position(|n| *n == j.name),
                });
                frontier.push(j.child.link.as_str());
            }
        }
        if joints.len() != robot.joints.len() {
            return Err(KinematicsError::NotATree(
                "some links are not reached from the root (a cycle)".into(),
            ));
        }
        Ok(Self {
            root,
            links,
            joints,
        })
    }

    /// The URDF's root link: the child frame of the base pose.
    pub fn root(&self) -> &str {
        &self.root
    }

    /// Every link of the URDF, in file order.
    pub fn links(&self) -> &[String] {
        &self.links
    }

    /// Number of transforms [`Kinematics::transforms`] writes: one per joint and the base.
    pub fn transform_count(&self) -> usize {
        self.joints.len() + 1
    }

    /// The transforms of `s` into `out` (cleared first): `world` → root from the base pose,
    /// then parent → child of every joint at its angle (radians; metres for a prismatic joint).
    pub fn transforms<'a>(&'a self, s: &SensorState, out: &mut Vec<LinkTransform<'a>>) {
        out.clear();
        let (r, p, y) = (s.base_rpy[0], s.base_rpy[1], s.base_rpy[2]);
        let base = Isometry3::from_parts(
            Translation3::new(s.base_pos[0], s.base_pos[1], s.base_pos[2]),
            UnitQuaternion::from_euler_angles(r, p, y),
        );
        let (translation, rotation) = parts(&base);
        out.push(LinkTransform {
            parent: WORLD_FRAME,
            child: &self.root,
            translation,
            rotation,
        });
        for j in &self.joints {
            let q = j.index.map_or(0.0, |i| s.joint_pos[i]);
            let motion = match j.motion {
                Motion::Rotate => Isometry3::from_parts(
                    Translation3::identity(),
                    UnitQuaternion::from_axis_angle(&j.axis, q),
                ),
                Motion::Slide => Isometry3::from_parts(
                    Translation3::from(j.axis.into_inner() * q),
                    UnitQuaternion::identity(),
                ),
                Motion::Fixed => Isometry3::identity(),
            };
            let (translation, rotation) = parts(&(j.origin * motion));
            out.push(LinkTransform {
                parent: &j.parent,
                child: &j.child,
                translation,
                rotation,
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const URDF: &str = include_str!("../../../assets/cb_biped.urdf");

    fn compose(ts: &[LinkTransform<'_>], link: &str) -> Isometry3<f64> {
        let mut pose = Isometry3::identity();
        let mut at = link.to_string();
        while at != WORLD_FRAME {
            let t = ts.iter().find(|t| t.child == at).expect("a parent");
            let [x, y, z, w] = t.rotation;
            let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
            let v = t.translation;
            pose = Isometry3::from_parts(Translation3::new(v[0], v[1], v[2]), q) * pose;
            at = t.parent.to_string();
        }
        pose
    }

    #[test]
    fn every_link_of_the_cb_model_chains_to_the_world_through_the_torso() {
        let k = Kinematics::from_urdf(URDF).unwrap();
        assert_eq!(k.root(), "torso");
        assert_eq!(k.links().len(), 11);
        let mut s = SensorState::default();
        s.base_pos = [0.1, 0.0, 0.9];
        let mut out = Vec::new();
        k.transforms(&s, &mut out);
        assert_eq!(out.len(), k.transform_count());
        // Straight legs: the right foot's frame is 0.8 m below the hip, 0.13 m to the right.
        let foot = compose(&out, "r_foot").translation.vector;
        assert!(
            (foot - Vector3::new(0.1, -0.13, 0.1)).norm() < 1e-12,
            "{foot}"
        );
        // Pitch the right knee by 90°: the shank's end swings back (−x) by its 0.4 m.
        let knee = JOINT_NAMES
            .iter()
            .position(|n| *n == "r_knee_pitch")
            .unwrap();
        s.joint_pos[knee] = std::f64::consts::FRAC_PI_2;
        k.transforms(&s, &mut out);
        let ankle = compose(&out, "r_ankle_link").translation.vector;
        assert!(
            (ankle - Vector3::new(0.1 - 0.4, -0.13, 0.5)).norm() < 1e-12,
            "{ankle}"
        );
        // A yawed base turns the whole tree about world z.
        s.joint_pos = [0.0; cb_shm_types::N_JOINTS];
        s.base_rpy = [0.0, 0.0, std::f64::consts::FRAC_PI_2];
        k.transforms(&s, &mut out);
        let foot = compose(&out, "r_foot").translation.vector;
        assert!(
            (foot - Vector3::new(0.1 + 0.13, 0.0, 0.1)).norm() < 1e-12,
            "{foot}"
        );
    }

    #[test]
    fn a_urdf_that_is_not_one_tree_is_an_error() {
        let two_roots = r#"<robot name="r"><link name="a"/><link name="b"/></robot>"#;
        assert!(matches!(
            Kinematics::from_urdf(two_roots),
            Err(KinematicsError::NotATree(_))
        ));
        let dangling = r#"<robot name="r"><link name="a"/>
            <joint name="j" type="fixed"><parent link="a"/><child link="zz"/></joint></robot>"#;
        assert!(matches!(
            Kinematics::from_urdf(dangling),
            Err(KinematicsError::NotATree(_))
        ));
        let floating = r#"<robot name="r"><link name="a"/><link name="b"/>
            <joint name="j" type="floating"><parent link="a"/><child link="b"/></joint></robot>"#;
        assert!(matches!(
            Kinematics::from_urdf(floating),
            Err(KinematicsError::Unsupported { .. })
        ));
        assert!(matches!(
            Kinematics::from_urdf("<robot"),
            Err(KinematicsError::Malformed(_))
        ));
    }
}
