//! Messages in shapes Foxglove's built-in panels understand, derived from the sensor state.
//!
//! * `foxglove.FrameTransform`: the base pose (`world` → `base_link`) from the ground-truth base
//!   position and the base roll/pitch/yaw, for the 3D panel.
//! * `sensor_msgs/msg/JointState`: joint names, angles, velocities and torques, which the 3D
//!   panel's URDF layer uses to pose the robot (the URDF is attached to the file).

use cb_shm_types::{SensorState, JOINT_NAMES};
use serde_json::{json, Value};

/// Schema name of the base pose channel (Foxglove's well-known schema).
pub const FRAME_TRANSFORM: &str = "foxglove.FrameTransform";
/// Schema name of the joint state channel (the ROS 2 message Foxglove's URDF layer reads).
pub const JOINT_STATE: &str = "sensor_msgs/msg/JointState";
/// Parent frame of the base pose.
pub const WORLD_FRAME: &str = "world";
/// Child frame of the base pose: the URDF's root link.
pub const BASE_FRAME: &str = "base_link";

/// The quaternion (x, y, z, w) of intrinsic Z-Y-X Euler angles (roll, pitch, yaw), rad.
pub fn quaternion_from_rpy(roll: f64, pitch: f64, yaw: f64) -> [f64; 4] {
    let (sr, cr) = (roll * 0.5).sin_cos();
    let (sp, cp) = (pitch * 0.5).sin_cos();
    let (sy, cy) = (yaw * 0.5).sin_cos();
    [
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    ]
}

fn stamp(ns: u64) -> Value {
    json!({"sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000})
}

fn finite(x: f64) -> Value {
    if x.is_finite() {
        Value::from(x)
    } else {
        Value::Null
    }
}

/// The base pose at `time_ns` (ns since the Unix epoch) as a `foxglove.FrameTransform`.
pub fn frame_transform(s: &SensorState, time_ns: u64) -> Value {
    let q = quaternion_from_rpy(s.base_rpy[0], s.base_rpy[1], s.base_rpy[2]);
    json!({
        "timestamp": stamp(time_ns),
        "parent_frame_id": WORLD_FRAME,
        "child_frame_id": BASE_FRAME,
        "translation": {"x": finite(s.base_pos[0]), "y": finite(s.base_pos[1]), "z": finite(s.base_pos[2])},
        "rotation": {"x": finite(q[0]), "y": finite(q[1]), "z": finite(q[2]), "w": finite(q[3])},
    })
}

/// The joints at `time_ns` as a `sensor_msgs/msg/JointState`.
pub fn joint_state(s: &SensorState, time_ns: u64) -> Value {
    let ns = time_ns % 1_000_000_000;
    json!({
        "header": {"stamp": {"sec": time_ns / 1_000_000_000, "nanosec": ns}, "frame_id": BASE_FRAME},
        "name": JOINT_NAMES,
        "position": s.joint_pos.map(finite),
        "velocity": s.joint_vel.map(finite),
        "effort": s.joint_torque.map(finite),
    })
}

fn vec3(names: &[&str]) -> Value {
    let props: serde_json::Map<String, Value> = names
        .iter()
        .map(|n| (n.to_string(), json!({"type": "number"})))
        .collect();
    json!({"type": "object", "properties": props})
}

/// JSON Schema of [`frame_transform`]'s messages (Foxglove's `FrameTransform`).
pub fn frame_transform_schema() -> String {
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": FRAME_TRANSFORM,
        "type": "object",
        "properties": {
            "timestamp": {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}},
            "parent_frame_id": {"type": "string"},
            "child_frame_id": {"type": "string"},
            "translation": vec3(&["x", "y", "z"]),
            "rotation": vec3(&["x", "y", "z", "w"]),
        }
    })
    .to_string()
}

/// JSON Schema of [`joint_state`]'s messages.
pub fn joint_state_schema() -> String {
    let arr = json!({"type": "array", "items": {"type": ["number", "null"]}});
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": JOINT_STATE,
        "type": "object",
        "properties": {
            "header": {"type": "object", "properties": {
                "stamp": {"type": "object", "properties": {"sec": {"type": "integer"}, "nanosec": {"type": "integer"}}},
                "frame_id": {"type": "string"}}},
            "name": {"type": "array", "items": {"type": "string"}},
            "position": arr, "velocity": arr, "effort": arr,
        }
    })
    .to_string()
}

#[cfg(test)]
mod tests {
    use super::*;
    use cb_shm_types::Payload;

    #[test]
    fn the_quaternion_is_unit_and_matches_single_axis_rotations() {
        let q = quaternion_from_rpy(0.3, -0.2, 1.1);
        let n: f64 = q.iter().map(|x| x * x).sum();
        assert!((n - 1.0).abs() < 1e-12);
        let y = quaternion_from_rpy(0.0, 0.0, std::f64::consts::FRAC_PI_2);
        assert!((y[2] - (0.5f64).sqrt()).abs() < 1e-12 && (y[3] - (0.5f64).sqrt()).abs() < 1e-12);
        let r = quaternion_from_rpy(0.5, 0.0, 0.0);
        assert!((r[0] - 0.25f64.sin()).abs() < 1e-12);
    }

    #[test]
    fn joint_state_names_every_joint() {
        let mut s = SensorState::zeroed();
        s.joint_pos[9] = 0.25;
        let v = joint_state(&s, 1_500_000_000);
        assert_eq!(v["name"].as_array().unwrap().len(), 10);
        assert_eq!(v["position"][9], 0.25);
        assert_eq!(v["header"]["stamp"]["nanosec"], 500_000_000);
        let t = frame_transform(&s, 3);
        assert_eq!(t["rotation"]["w"], 1.0);
    }
}
