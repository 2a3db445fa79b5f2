//! JSON encoding of payloads from their field tables, and the JSON Schema that describes it.
//!
//! A sample becomes `{"header":{"tick":…,"stamp_ns":…,"seq":…},"<field>":…}` with arrays
//! nested by shape, `u64`/`u32` as integers, names as strings and non-finite floats as `null`
//! (JSON has no NaN). The schema is JSON Schema (draft 2020-12), with each field's unit in its
//! `description`, so Foxglove and any JSON tool decode and plot it with no code of ours.
//! Encoding writes into a reused buffer and allocates nothing per sample.

use cb_shm_types::describe::{Field, Scalar, HEADER_FIELDS};
use cb_shm_types::{decode_name, NAME_LEN};
use serde_json::ser::{CompactFormatter, Formatter};
use serde_json::{json, Map, Value};

/// Message encoding of the channels this module encodes (MCAP well-known name).
pub const MESSAGE_ENCODING: &str = "json";
/// Schema encoding (MCAP well-known name).
pub const SCHEMA_ENCODING: &str = "jsonschema";

#[inline]
fn read_u64(b: &[u8], at: usize) -> u64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[at..at + 8]);
    u64::from_ne_bytes(a)
}

#[inline]
fn read_u32(b: &[u8], at: usize) -> u32 {
    let mut a = [0u8; 4];
    a.copy_from_slice(&b[at..at + 4]);
    u32::from_ne_bytes(a)
}

#[inline]
fn write_elem(out: &mut Vec<u8>, scalar: Scalar, b: &[u8], at: usize) {
    let mut f = CompactFormatter;
    // Writing into a Vec cannot fail.
    let _ = match scalar {
        Scalar::F64 => {
            let x = f64::from_bits(read_u64(b, at));
            if x.is_finite() {
                f.write_f64(out, x)
            } else {
                f.write_null(out)
            }
        }
        Scalar::U64 => f.write_u64(out, read_u64(b, at)),
        Scalar::U32 => f.write_u32(out, read_u32(b, at)),
        Scalar::Name => {
            let mut field = [0u8; NAME_LEN];
            field.copy_from_slice(&b[at..at + NAME_LEN]);
            serde_json::to_writer(&mut *out, &decode_name(&field)).map_err(std::io::Error::other)
        }
    };
}

fn write_array(out: &mut Vec<u8>, f: &Field, b: &[u8], shape: &[usize], at: &mut usize) {
    match shape.split_first() {
        None => {
            write_elem(out, f.scalar, b, *at);
            *at += f.scalar.size();
        }
        Some((&n, rest)) => {
            out.push(b'[');
            for i in 0..n {
                if i > 0 {
                    out.push(b',');
                }
                write_array(out, f, b, rest, at);
            }
            out.push(b']');
        }
    }
}

fn write_fields(out: &mut Vec<u8>, fields: &[Field], b: &[u8]) {
    for (i, f) in fields.iter().enumerate() {
        if i > 0 {
            out.push(b',');
        }
        out.push(b'"');
        out.extend_from_slice(f.name.as_bytes());
        out.extend_from_slice(b"\":");
        let mut at = f.offset;
        write_array(out, f, b, f.shape, &mut at);
    }
}

/// Appends the JSON of the payload `bytes` (laid out as `fields` describe) to `out`.
///
/// `bytes` must be the whole payload (header included); a shorter slice panics, which the
/// callers rule out by taking the bytes of a typed value.
pub fn encode(bytes: &[u8], fields: &[Field], out: &mut Vec<u8>) {
    out.extend_from_slice(b"{\"header\":{");
    write_fields(out, HEADER_FIELDS, bytes);
    out.push(b'}');
    if !fields.is_empty() {
        out.push(b',');
        write_fields(out, fields, bytes);
    }
    out.push(b'}');
}

fn field_schema(f: &Field) -> Value {
    let mut v = match f.scalar {
        Scalar::F64 => json!({"type": ["number", "null"]}),
        Scalar::U64 | Scalar::U32 => json!({"type": "integer", "minimum": 0}),
        Scalar::Name => json!({"type": "string", "maxLength": NAME_LEN}),
    };
    for &n in f.shape.iter().rev() {
        v = json!({"type": "array", "items": v, "minItems": n, "maxItems": n});
    }
    let unit = if f.unit.is_empty() { "-" } else { f.unit };
    v["description"] = Value::from(format!("unit: {unit}"));
    v
}

/// The JSON Schema of a payload named `type_name` laid out as `fields`.
pub fn schema(type_name: &str, fields: &[Field]) -> String {
    let mut header = Map::new();
    for f in HEADER_FIELDS {
        header.insert(f.name.into(), field_schema(f));
    }
    let mut props = Map::new();
    props.insert(
        "header".into(),
        json!({"type": "object", "properties": header, "required": ["tick", "stamp_ns", "seq"]}),
    );
    for f in fields {
        props.insert(f.name.into(), field_schema(f));
    }
    let required: Vec<&str> = std::iter::once("header")
        .chain(fields.iter().map(|f| f.name))
        .collect();
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": type_name,
        "type": "object",
        "properties": props,
        "required": required,
    })
    .to_string()
}

/// Why a JSON message does not decode into a payload.
#[derive(Debug, thiserror::Error)]
pub enum DecodeError {
    /// Not JSON at all.
    #[error("not JSON: {0}")]
    Json(#[from] serde_json::Error),
    /// A field is missing or has the wrong type or shape.
    #[error("field `{field}`: {why}")]
    Field {
        /// Field name.
        field: String,
        /// What is wrong.
        why: &'static str,
    },
}

fn put_elem(
    out: &mut [u8],
    scalar: Scalar,
    at: usize,
    v: &Value,
    name: &str,
) -> Result<(), DecodeError> {
    let bad = |why| DecodeError::Field {
        field: name.to_string(),
        why,
    };
    match scalar {
        Scalar::F64 => {
            let x = if v.is_null() {
                f64::NAN
            } else {
                v.as_f64().ok_or_else(|| bad("expected a number"))?
            };
            out[at..at + 8].copy_from_slice(&x.to_ne_bytes());
        }
        Scalar::U64 => {
            let x = v
                .as_u64()
                .ok_or_else(|| bad("expected an unsigned integer"))?;
            out[at..at + 8].copy_from_slice(&x.to_ne_bytes());
        }
        Scalar::U32 => {
            let x = v
                .as_u64()
                .and_then(|x| u32::try_from(x).ok())
                .ok_or_else(|| bad("expected a u32"))?;
            out[at..at + 4].copy_from_slice(&x.to_ne_bytes());
        }
        Scalar::Name => {
            let s = v.as_str().ok_or_else(|| bad("expected a string"))?;
            out[at..at + NAME_LEN].copy_from_slice(&cb_shm_types::encode_name(s));
        }
    }
    Ok(())
}

fn put_array(
    out: &mut [u8],
    f: &Field,
    v: &Value,
    shape: &[usize],
    at: &mut usize,
) -> Result<(), DecodeError> {
    match shape.split_first() {
        None => {
            put_elem(out, f.scalar, *at, v, f.name)?;
            *at += f.scalar.size();
        }
        Some((&n, rest)) => {
            let a = v
                .as_array()
                .filter(|a| a.len() == n)
                .ok_or(DecodeError::Field {
                    field: f.name.to_string(),
                    why: "array of the wrong length",
                })?;
            for x in a {
                put_array(out, f, x, rest, at)?;
            }
        }
    }
    Ok(())
}

/// Decodes a JSON message back into the payload bytes (`size` bytes, laid out as `fields`):
/// the inverse of [`encode`], used by readers and by the tests that check every logged message
/// against the value published.
pub fn decode(data: &[u8], fields: &[Field], size: usize) -> Result<Vec<u8>, DecodeError> {
    let v: Value = serde_json::from_slice(data)?;
    let mut out = vec![0u8; size];
    let header = &v["header"];
    for f in HEADER_FIELDS {
        let mut at = f.offset;
        put_array(&mut out, f, &header[f.name], f.shape, &mut at)?;
    }
    for f in fields {
        let mut at = f.offset;
        put_array(&mut out, f, &v[f.name], f.shape, &mut at)?;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use cb_shm_types::describe::as_bytes;
    use cb_shm_types::{Describe, LoopStats, Payload, SensorState};

    #[test]
    fn a_sensor_state_round_trips_bit_for_bit() {
        let mut s = SensorState::zeroed();
        s.header.tick = 42;
        s.header.seq = u64::MAX - 1;
        s.time_s = 0.042;
        s.joint_pos[3] = -1.0 / 3.0;
        s.foot_cop = [[1e-300, -2.5], [3.0, f64::MAX]];
        s.flags = 7;
        let mut out = Vec::new();
        encode(as_bytes(&s), SensorState::FIELDS, &mut out);
        let v: Value = serde_json::from_slice(&out).unwrap();
        assert_eq!(v["foot_cop"][1][0], 3.0);
        assert_eq!(v["header"]["seq"], u64::MAX - 1);
        let back = decode(&out, SensorState::FIELDS, size_of::<SensorState>()).unwrap();
        assert_eq!(back, as_bytes(&s));
    }

    #[test]
    fn names_and_non_finite_values() {
        let mut l = LoopStats::zeroed();
        l.member = cb_shm_types::encode_name("servo \"1\"");
        let mut out = Vec::new();
        encode(as_bytes(&l), LoopStats::FIELDS, &mut out);
        let v: Value = serde_json::from_slice(&out).unwrap();
        assert_eq!(v["member"], "servo \"1\"");
        let mut s = SensorState::zeroed();
        s.cop[0] = f64::NAN;
        s.cop[1] = f64::INFINITY;
        out.clear();
        encode(as_bytes(&s), SensorState::FIELDS, &mut out);
        let v: Value = serde_json::from_slice(&out).unwrap();
        assert!(v["cop"][0].is_null() && v["cop"][1].is_null());
    }

    #[test]
    fn the_schema_names_every_field_with_its_unit_and_shape() {
        let s: Value =
            serde_json::from_str(&schema("cb.SensorState.v1", SensorState::FIELDS)).unwrap();
        assert_eq!(s["title"], "cb.SensorState.v1");
        assert_eq!(s["properties"]["foot_cop"]["items"]["maxItems"], 2);
        assert_eq!(s["properties"]["joint_pos"]["maxItems"], 10);
        assert_eq!(s["properties"]["joint_vel"]["description"], "unit: rad/s");
        assert_eq!(
            s["required"].as_array().unwrap().len(),
            SensorState::FIELDS.len() + 1
        );
    }

    #[test]
    fn a_wrong_shape_is_a_named_error() {
        let mut s = SensorState::zeroed();
        s.time_s = 1.0;
        let mut out = Vec::new();
        encode(as_bytes(&s), SensorState::FIELDS, &mut out);
        let text = String::from_utf8(out)
            .unwrap()
            .replacen("[0.0,0.0,0.0]", "[0.0]", 1);
        let e = decode(
            text.as_bytes(),
            SensorState::FIELDS,
            size_of::<SensorState>(),
        )
        .unwrap_err();
        assert!(e.to_string().contains("base_rpy"), "{e}");
        assert!(matches!(
            decode(b"{", SensorState::FIELDS, 8),
            Err(DecodeError::Json(_))
        ));
        let _ = SensorState::TOPIC;
    }
}
