//! ROS 2 CDR encoding of payloads from their field tables, and the `ros2msg` definitions of
//! package `cb_msgs` that describe it.
//!
//! A payload `cb.X.vN` is the ROS 2 message `cb_msgs/msg/X`: a `cb_msgs/Header header` (tick,
//! stamp_ns, seq), then every field of its table in order: `f64` as `float64`, `u64` as
//! `uint64`, `u32` as `uint32`, a name as `string`, arrays as fixed-size arrays (a 2-D array
//! flattened row-major, which the field's comment says). The bytes are plain CDR, little-endian
//! (encapsulation `CDR_LE`, as ROS 2's default middleware writes), so `ros2 bag`, Foxglove and
//! the `mcap-ros2-support` reader decode them from the schema alone. `cb log msgs --out DIR`
//! writes the package ([`write_package`]) for a ROS 2 workspace.
//!
//! Encoding writes into a reused buffer and allocates nothing per sample.

use cb_shm_types::describe::{Field, Scalar, HEADER_FIELDS};
use cb_shm_types::{decode_name, encode_name, NAME_LEN};
use std::path::Path;

/// Message encoding of the channels this module encodes (MCAP well-known name).
pub const MESSAGE_ENCODING: &str = "cdr";
/// Schema encoding (MCAP well-known name).
pub const SCHEMA_ENCODING: &str = "ros2msg";
/// The ROS 2 package of the payload messages.
pub const PACKAGE: &str = "cb_msgs";
/// The encapsulation header of little-endian plain CDR (RTPS `CDR_LE`).
const CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];
/// Separates a message definition from those it depends on, in an MCAP `ros2msg` schema.
const SEPARATOR: &str =
    "================================================================================\n";

/// The `cb_msgs/Header` definition ([`cb_shm_types::Header`]).
pub const HEADER_MSG: &str = "\
# The header of every cb payload.
uint64 tick      # control tick (1 tick = 1 ms of robot time)
uint64 stamp_ns  # ns, CLOCK_MONOTONIC of the publishing machine, when written
uint64 seq       # per-publisher sequence number, from 1
";

/// The ROS 2 message name of the payload `cb.X.vN`: `X`; `None` for another name.
pub fn msg_name(type_name: &str) -> Option<&str> {
    let rest = type_name.strip_prefix("cb.")?;
    let (name, version) = rest.rsplit_once('.')?;
    (version.starts_with('v') && !name.is_empty() && name.chars().all(|c| c.is_alphanumeric()))
        .then_some(name)
}

/// The ROS 2 type of the payload `cb.X.vN`: `cb_msgs/msg/X` (the MCAP schema name).
pub fn ros_type(type_name: &str) -> Option<String> {
    msg_name(type_name).map(|n| format!("{PACKAGE}/msg/{n}"))
}

fn ros_scalar(s: Scalar) -> &'static str {
    match s {
        Scalar::F64 => "float64",
        Scalar::U64 => "uint64",
        Scalar::U32 => "uint32",
        Scalar::Name => "string",
    }
}

/// The `.msg` text of a payload laid out as `fields` (its own fields; [`HEADER_MSG`] apart).
pub fn msg_definition(type_name: &str, fields: &[Field]) -> String {
    let mut s =
        format!("# {type_name}: generated from its field table (cb_shm_types::describe).\n");
    s.push_str(&format!("{PACKAGE}/Header header\n"));
    for f in fields {
        let ty = ros_scalar(f.scalar);
        let array = if f.shape.is_empty() {
            String::new()
        } else {
            format!("[{}]", f.len())
        };
        let mut note = if f.unit.is_empty() {
            String::new()
        } else {
            f.unit.to_string()
        };
        if f.scalar == Scalar::Name {
            note = format!("at most {} bytes", NAME_LEN);
        }
        if f.shape.len() > 1 {
            let dims: Vec<String> = f.shape.iter().map(|d| format!("[{d}]")).collect();
            note = format!("{note}; {} row-major", dims.join(""));
        }
        if note.is_empty() {
            s.push_str(&format!("{ty}{array} {}\n", f.name));
        } else {
            s.push_str(&format!("{ty}{array} {}  # {note}\n", f.name));
        }
    }
    s
}

/// The MCAP `ros2msg` schema of a payload: its definition, then `cb_msgs/Header`'s.
pub fn schema(type_name: &str, fields: &[Field]) -> String {
    format!(
        "{}{SEPARATOR}MSG: {PACKAGE}/Header\n{HEADER_MSG}",
        msg_definition(type_name, fields)
    )
}

/// A CDR writer over a reused buffer: alignment counts from the end of the encapsulation
/// header, as CDR does.
pub struct Writer<'a> {
    out: &'a mut Vec<u8>,
    origin: usize,
}

impl<'a> Writer<'a> {
    /// Starts a message in `out` (cleared), with the encapsulation header.
    pub fn new(out: &'a mut Vec<u8>) -> Self {
        out.clear();
        out.extend_from_slice(&CDR_LE);
        Self { out, origin: 4 }
    }

    fn align(&mut self, n: usize) {
        while !(self.out.len() - self.origin).is_multiple_of(n) {
            self.out.push(0);
        }
    }

    /// A `float64`.
    pub fn f64(&mut self, x: f64) {
        self.align(8);
        self.out.extend_from_slice(&x.to_le_bytes());
    }

    /// A `uint64`.
    pub fn u64(&mut self, x: u64) {
        self.align(8);
        self.out.extend_from_slice(&x.to_le_bytes());
    }

    /// A `uint32`.
    pub fn u32(&mut self, x: u32) {
        self.align(4);
        self.out.extend_from_slice(&x.to_le_bytes());
    }

    /// An `int32`.
    pub fn i32(&mut self, x: i32) {
        self.align(4);
        self.out.extend_from_slice(&x.to_le_bytes());
    }

    /// A `string`: its length with the terminating NUL, the bytes, the NUL.
    pub fn string(&mut self, s: &str) {
        self.u32(s.len() as u32 + 1);
        self.out.extend_from_slice(s.as_bytes());
        self.out.push(0);
    }

    /// The element count of a sequence (`T[]`), before its elements.
    pub fn sequence(&mut self, n: usize) {
        self.u32(n as u32);
    }

    /// A `builtin_interfaces/Time` of `ns` nanoseconds.
    pub fn time(&mut self, ns: u64) {
        self.i32((ns / 1_000_000_000).min(i32::MAX as u64) as i32);
        self.u32((ns % 1_000_000_000) as u32);
    }
}

#[inline]
fn word<const N: usize>(b: &[u8], at: usize) -> [u8; N] {
    let mut a = [0u8; N];
    a.copy_from_slice(&b[at..at + N]);
    a
}

fn write_fields(w: &mut Writer<'_>, fields: &[Field], b: &[u8]) {
    for f in fields {
        let mut at = f.offset;
        for _ in 0..f.len() {
            match f.scalar {
                Scalar::F64 => w.f64(f64::from_ne_bytes(word(b, at))),
                Scalar::U64 => w.u64(u64::from_ne_bytes(word(b, at))),
                Scalar::U32 => w.u32(u32::from_ne_bytes(word(b, at))),
                Scalar::Name => w.string(&decode_name(&word::<NAME_LEN>(b, at))),
            }
            at += f.scalar.size();
        }
    }
}

/// Writes the CDR of the payload `bytes` (laid out as `fields`) into `out`, replacing what it
/// held. `bytes` must be the whole payload (header included).
pub fn encode(bytes: &[u8], fields: &[Field], out: &mut Vec<u8>) {
    let mut w = Writer::new(out);
    write_fields(&mut w, HEADER_FIELDS, bytes);
    write_fields(&mut w, fields, bytes);
}

/// Why a CDR message does not decode into a payload.
#[derive(Debug, thiserror::Error)]
pub enum DecodeError {
    /// Not little-endian plain CDR.
    #[error("not CDR_LE (encapsulation {0:02x?})")]
    Encapsulation([u8; 4]),
    /// The message ends before the field.
    #[error("field `{0}`: the message ends before it")]
    Short(&'static str),
    /// A string that is not a NUL-terminated name of at most the payload's length.
    #[error("field `{0}`: not a name string")]
    Name(&'static str),
}

struct Reader<'a> {
    data: &'a [u8],
    at: usize,
}

impl Reader<'_> {
    fn take(&mut self, n: usize, align: usize, field: &'static str) -> Result<&[u8], DecodeError> {
        while !(self.at - 4).is_multiple_of(align) {
            self.at += 1;
        }
        let s = self
            .data
            .get(self.at..self.at + n)
            .ok_or(DecodeError::Short(field))?;
        self.at += n;
        Ok(s)
    }
}

fn read_fields(r: &mut Reader<'_>, fields: &[Field], out: &mut [u8]) -> Result<(), DecodeError> {
    for f in fields {
        let mut at = f.offset;
        for _ in 0..f.len() {
            match f.scalar {
                Scalar::F64 | Scalar::U64 => {
                    let v = r.take(8, 8, f.name)?;
                    let x = u64::from_le_bytes(word(v, 0));
                    out[at..at + 8].copy_from_slice(&x.to_ne_bytes());
                }
                Scalar::U32 => {
                    let v = r.take(4, 4, f.name)?;
                    let x = u32::from_le_bytes(word(v, 0));
                    out[at..at + 4].copy_from_slice(&x.to_ne_bytes());
                }
                Scalar::Name => {
                    let n = u32::from_le_bytes(word(r.take(4, 4, f.name)?, 0)) as usize;
                    if n == 0 || n > NAME_LEN + 1 {
                        return Err(DecodeError::Name(f.name));
                    }
                    let s = r.take(n, 1, f.name)?;
                    let text =
                        std::str::from_utf8(&s[..n - 1]).map_err(|_| DecodeError::Name(f.name))?;
                    out[at..at + NAME_LEN].copy_from_slice(&encode_name(text));
                }
            }
            at += f.scalar.size();
        }
    }
    Ok(())
}

/// Decodes a CDR message back into the payload bytes (`size` bytes, laid out as `fields`): the
/// inverse of [`encode`], used by `cb replay` and the tests.
pub fn decode(data: &[u8], fields: &[Field], size: usize) -> Result<Vec<u8>, DecodeError> {
    let head = data.get(..4).ok_or(DecodeError::Short("header"))?;
    if head != CDR_LE {
        return Err(DecodeError::Encapsulation(word(head, 0)));
    }
    let mut out = vec![0u8; size];
    let mut r = Reader { data, at: 4 };
    read_fields(&mut r, HEADER_FIELDS, &mut out)?;
    read_fields(&mut r, fields, &mut out)?;
    Ok(out)
}

/// Writes the ROS 2 interface package `cb_msgs` into `dir`: a `.msg` file per payload and
/// `Header.msg`, `package.xml` and `CMakeLists.txt`, so that `colcon build` in a ROS 2
/// workspace makes the types `ros2 bag play` needs. Returns the message names written.
pub fn write_package(dir: &Path, version: &str) -> std::io::Result<Vec<String>> {
    let msg = dir.join("msg");
    std::fs::create_dir_all(&msg)?;
    std::fs::write(msg.join("Header.msg"), HEADER_MSG)?;
    let mut names = vec!["Header".to_string()];
    for type_name in cb_shm_types::ALL_TYPE_NAMES {
        let (Some(name), Some((fields, _))) = (
            msg_name(type_name),
            cb_shm_types::describe::fields_of(type_name),
        ) else {
            continue;
        };
        std::fs::write(
            msg.join(format!("{name}.msg")),
            msg_definition(type_name, fields),
        )?;
        names.push(name.to_string());
    }
    let files: Vec<String> = names.iter().map(|n| format!("  \"msg/{n}.msg\"")).collect();
    std::fs::write(
        dir.join("CMakeLists.txt"),
        format!(
            "cmake_minimum_required(VERSION 3.8)\nproject({PACKAGE})\n\n\
             find_package(ament_cmake REQUIRED)\nfind_package(rosidl_default_generators REQUIRED)\n\n\
             rosidl_generate_interfaces(${{PROJECT_NAME}}\n{}\n)\n\n\
             ament_export_dependencies(rosidl_default_runtime)\nament_package()\n",
            files.join("\n")
        ),
    )?;
    std::fs::write(
        dir.join("package.xml"),
        format!(
            "<?xml version=\"1.0\"?>\n<?xml-model href=\"http://download.ros.org/schema/package_format3.xsd\" schematypens=\"http://www.w3.org/2001/XMLSchema\"?>\n\
             <package format=\"3\">\n  <name>{PACKAGE}</name>\n  <version>{version}</version>\n\
             \x20 <description>The payloads of the cb runtime's topics (generated by `cb log msgs` from cb_shm_types' field tables).</description>\n\
             \x20 <maintainer email=\"cb@example.invalid\">cb</maintainer>\n  <license>MIT OR Apache-2.0</license>\n\n\
             \x20 <buildtool_depend>ament_cmake</buildtool_depend>\n  <buildtool_depend>rosidl_default_generators</buildtool_depend>\n\
             \x20 <exec_depend>rosidl_default_runtime</exec_depend>\n  <member_of_group>rosidl_interface_packages</member_of_group>\n\n\
             \x20 <export>\n    <build_type>ament_cmake</build_type>\n  </export>\n</package>\n"
        ),
    )?;
    Ok(names)
}

#[cfg(test)]
mod tests {
    use super::*;
    use cb_shm_types::describe::as_bytes;
    use cb_shm_types::{Describe, LoopStats, Payload, SensorState};

    #[test]
    fn a_sensor_state_round_trips_bit_for_bit_with_cdr_alignment() {
        let mut s = SensorState::zeroed();
        s.header.tick = 42;
        s.header.seq = u64::MAX - 1;
        s.time_s = 0.042;
        s.joint_pos[3] = -1.0 / 3.0;
        s.foot_cop = [[1e-300, -2.5], [3.0, f64::NAN]];
        s.flags = 7;
        s.reset_count = 3;
        s.rejected_commands = 9;
        let mut out = Vec::new();
        encode(as_bytes(&s), SensorState::FIELDS, &mut out);
        assert_eq!(&out[..4], &CDR_LE);
        assert_eq!(u64::from_le_bytes(word(&out, 4)), 42, "tick first");
        let back = decode(&out, SensorState::FIELDS, size_of::<SensorState>()).unwrap();
        assert_eq!(back, as_bytes(&s));
        // flags and reset_count are two u32s, then rejected_commands is a u64 aligned to 8:
        // no padding is needed here, and the length is the payload's own.
        assert_eq!(out.len(), 4 + size_of::<SensorState>());
    }

    #[test]
    fn a_name_is_a_cdr_string_and_a_u64_after_it_is_aligned() {
        let mut l = LoopStats::zeroed();
        l.member = encode_name("servo");
        l.cycles = 5;
        let mut out = Vec::new();
        encode(as_bytes(&l), LoopStats::FIELDS, &mut out);
        // Header (24 bytes), then the name: length 6 (with NUL), "servo\0".
        assert_eq!(u32::from_le_bytes(word(&out, 4 + 24)), 6);
        assert_eq!(&out[4 + 28..4 + 34], b"servo\0");
        // cycles: the next multiple of 8 after 34 (relative to the data start) is 40.
        assert_eq!(u64::from_le_bytes(word(&out, 4 + 40)), 5);
        let back = decode(&out, LoopStats::FIELDS, size_of::<LoopStats>()).unwrap();
        assert_eq!(back, as_bytes(&l));
        assert!(matches!(
            decode(&out[..30], LoopStats::FIELDS, size_of::<LoopStats>()),
            Err(DecodeError::Short(_))
        ));
    }

    #[test]
    fn the_definition_names_every_field_with_its_type_unit_and_shape() {
        assert_eq!(msg_name(SensorState::TYPE_NAME), Some("SensorState"));
        assert_eq!(
            ros_type(SensorState::TYPE_NAME).as_deref(),
            Some("cb_msgs/msg/SensorState")
        );
        assert_eq!(msg_name("foo"), None);
        let d = msg_definition(SensorState::TYPE_NAME, SensorState::FIELDS);
        assert!(d.contains("cb_msgs/Header header\n"), "{d}");
        assert!(d.contains("float64[10] joint_pos  # rad\n"), "{d}");
        assert!(
            d.contains("float64[4] foot_cop  # m; [2][2] row-major\n"),
            "{d}"
        );
        assert!(d.contains("uint32 flags\n"), "{d}");
        let l = msg_definition(LoopStats::TYPE_NAME, LoopStats::FIELDS);
        assert!(l.contains("string member  # at most"), "{l}");
        let s = schema(SensorState::TYPE_NAME, SensorState::FIELDS);
        let (_, header) = s
            .split_once("MSG: cb_msgs/Header\n")
            .expect("the header's definition");
        assert!(header.contains("\nuint64 tick "), "{s}");
    }

    #[test]
    fn the_package_has_a_msg_per_payload_and_the_build_files_name_them_all() {
        let dir = std::env::temp_dir().join(format!("cb-msgs-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let names = write_package(&dir, "0.1.0").unwrap();
        assert_eq!(names.len(), cb_shm_types::ALL_TYPE_NAMES.len() + 1);
        let cmake = std::fs::read_to_string(dir.join("CMakeLists.txt")).unwrap();
        for n in &names {
            let msg = std::fs::read_to_string(dir.join("msg").join(format!("{n}.msg"))).unwrap();
            assert!(!msg.is_empty());
            assert!(cmake.contains(&format!("\"msg/{n}.msg\"")), "{cmake}");
        }
        let sensor = std::fs::read_to_string(dir.join("msg/SensorState.msg")).unwrap();
        assert_eq!(
            sensor,
            msg_definition(SensorState::TYPE_NAME, SensorState::FIELDS)
        );
        let xml = std::fs::read_to_string(dir.join("package.xml")).unwrap();
        assert!(xml.contains("<name>cb_msgs</name>") && xml.contains("rosidl_interface_packages"));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
