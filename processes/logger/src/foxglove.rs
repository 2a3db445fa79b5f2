//! Messages in shapes Foxglove's built-in panels and ROS 2 tools understand, derived from the
//! sensor state and the URDF.
//!
//! * `/robot_description` (`std_msgs/msg/String`): the URDF as launched, once at the start; the
//!   3D panel's URDF layer builds the model from it.
//! * `/tf` (`tf2_msgs/msg/TFMessage`): the pose of every link, by forward kinematics
//!   ([`crate::kinematics`]): `world` → the URDF's root link from the base pose, then parent →
//!   child for every joint.
//! * `cb/<group>/joint_states` (`sensor_msgs/msg/JointState`): joint names, angles, velocities
//!   and torques.

use crate::kinematics::LinkTransform;
use cb_shm_types::{SensorState, JOINT_NAMES};
use serde_json::{json, Value};

/// Schema name of the transforms channel (ROS 2's, which Foxglove's 3D panel reads).
pub const TF_MESSAGE: &str = "tf2_msgs/msg/TFMessage";
/// Topic of the transforms (ROS 2's convention).
pub const TF_TOPIC: &str = "/tf";
/// Schema name of the robot description channel.
pub const STRING: &str = "std_msgs/msg/String";
/// Topic of the robot description (ROS 2's convention; the URDF layer's default).
pub const ROBOT_DESCRIPTION_TOPIC: &str = "/robot_description";
/// Schema name of the joint state channel (the ROS 2 message Foxglove's URDF layer reads).
pub const JOINT_STATE: &str = "sensor_msgs/msg/JointState";

fn stamp(ns: u64) -> Value {
    json!({"sec": ns / 1_000_000_000, "nanosec": ns % 1_000_000_000})
}

fn finite(x: f64) -> Value {
    if x.is_finite() {
        Value::from(x)
    } else {
        Value::Null
    }
}

/// The link transforms `ts` at `time_ns` (ns of robot time) as a `tf2_msgs/msg/TFMessage`.
pub fn tf_message(ts: &[LinkTransform<'_>], time_ns: u64) -> Value {
    let transforms: Vec<Value> = ts
        .iter()
        .map(|t| {
            let (v, q) = (t.translation, t.rotation);
            json!({
                "header": {"stamp": stamp(time_ns), "frame_id": t.parent},
                "child_frame_id": t.child,
                "transform": {
                    "translation": {"x": finite(v[0]), "y": finite(v[1]), "z": finite(v[2])},
                    "rotation": {"x": finite(q[0]), "y": finite(q[1]), "z": finite(q[2]), "w": finite(q[3])},
                },
            })
        })
        .collect();
    json!({ "transforms": transforms })
}

/// The URDF `text` as a `std_msgs/msg/String`.
pub fn robot_description(text: &str) -> Value {
    json!({ "data": text })
}

/// The joints at `time_ns` (ns of robot time), in the root link's `frame`, as a `sensor_msgs/msg/JointState`.
pub fn joint_state(s: &SensorState, time_ns: u64, frame: &str) -> Value {
    json!({
        "header": {"stamp": stamp(time_ns), "frame_id": frame},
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

fn stamp_schema() -> Value {
    json!({"type": "object", "properties": {"sec": {"type": "integer"}, "nanosec": {"type": "integer"}}})
}

/// JSON Schema of [`tf_message`]'s messages.
pub fn tf_message_schema() -> String {
    let transform = json!({
        "type": "object",
        "properties": {
            "header": {"type": "object", "properties": {"stamp": stamp_schema(), "frame_id": {"type": "string"}}},
            "child_frame_id": {"type": "string"},
            "transform": {"type": "object", "properties": {
                "translation": vec3(&["x", "y", "z"]),
                "rotation": vec3(&["x", "y", "z", "w"]),
            }},
        }
    });
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": TF_MESSAGE,
        "type": "object",
        "properties": {"transforms": {"type": "array", "items": transform}},
        "required": ["transforms"],
    })
    .to_string()
}

/// JSON Schema of [`robot_description`]'s messages.
pub fn string_schema() -> String {
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": STRING,
        "type": "object",
        "properties": {"data": {"type": "string"}},
        "required": ["data"],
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
                "stamp": stamp_schema(),
                "frame_id": {"type": "string"}}},
            "name": {"type": "array", "items": {"type": "string"}},
            "position": arr, "velocity": arr, "effort": arr,
        }
    })
    .to_string()
}

// The same messages in ROS 2 CDR, with their `ros2msg` definitions (ROS 2's own, dependencies
// appended as MCAP's `ros2msg` schema encoding wants them).

const SEP: &str =
    "================================================================================\n";

/// `ros2msg` schema of `std_msgs/msg/String`.
pub fn string_msg() -> String {
    "string data\n".to_string()
}

const HEADER_DEPS: &str = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n";
const TIME_DEPS: &str = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n";

/// `ros2msg` schema of `sensor_msgs/msg/JointState`.
pub fn joint_state_msg() -> String {
    format!(
        "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n\
         {SEP}{HEADER_DEPS}{SEP}{TIME_DEPS}"
    )
}

/// `ros2msg` schema of `tf2_msgs/msg/TFMessage`.
pub fn tf_message_msg() -> String {
    format!(
        "geometry_msgs/TransformStamped[] transforms\n\
         {SEP}MSG: geometry_msgs/TransformStamped\nstd_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform\n\
         {SEP}{HEADER_DEPS}{SEP}{TIME_DEPS}\
         {SEP}MSG: geometry_msgs/Transform\ngeometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n\
         {SEP}MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n\
         {SEP}MSG: geometry_msgs/Quaternion\nfloat64 x\nfloat64 y\nfloat64 z\nfloat64 w\n"
    )
}

/// [`robot_description`] in CDR, into `out`.
pub fn robot_description_cdr(text: &str, out: &mut Vec<u8>) {
    crate::cdr::Writer::new(out).string(text);
}

/// [`joint_state`] in CDR, into `out`.
pub fn joint_state_cdr(s: &SensorState, time_ns: u64, frame: &str, out: &mut Vec<u8>) {
    let mut w = crate::cdr::Writer::new(out);
    w.time(time_ns);
    w.string(frame);
    w.sequence(JOINT_NAMES.len());
    for n in JOINT_NAMES {
        w.string(n);
    }
    for a in [&s.joint_pos, &s.joint_vel, &s.joint_torque] {
        w.sequence(a.len());
        for &x in a.iter() {
            w.f64(x);
        }
    }
}

/// [`tf_message`] in CDR, into `out`.
pub fn tf_message_cdr(ts: &[LinkTransform<'_>], time_ns: u64, out: &mut Vec<u8>) {
    let mut w = crate::cdr::Writer::new(out);
    w.sequence(ts.len());
    for t in ts {
        w.time(time_ns);
        w.string(t.parent);
        w.string(t.child);
        for x in t.translation.iter().chain(t.rotation.iter()) {
            w.f64(*x);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use cb_shm_types::Payload;

    #[test]
    fn joint_state_names_every_joint() {
        let mut s = SensorState::zeroed();
        s.joint_pos[9] = 0.25;
        let v = joint_state(&s, 1_500_000_000, "torso");
        assert_eq!(v["name"].as_array().unwrap().len(), 10);
        assert_eq!(v["position"][9], 0.25);
        assert_eq!(v["header"]["stamp"]["nanosec"], 500_000_000);
        assert_eq!(v["header"]["frame_id"], "torso");
    }
}
