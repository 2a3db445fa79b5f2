//! The group's shared-memory contract as one text and one number, for members not written in
//! Rust.
//!
//! The contract is what two members must agree on to share a service: every payload's type
//! name, topic, size, subscriber buffer and history, every field's name, scalar, shape and
//! offset (the field tables of `cb-shm-types`), and the service settings every member opens
//! them with ([`crate::ipc`]). [`text`] writes it one line per payload; [`fingerprint`] is
//! its FNV-1a 64 hash.
//!
//! The supervisor hands the fingerprint to every member as `CB_CONTRACT` (16 hex digits).
//! [`python_module`] generates `python/cb/contract.py`, the tables the Python package builds
//! its payload classes from; at import the package recomputes the fingerprint from its
//! tables and refuses to run when it differs from its recorded one or from `CB_CONTRACT`.

pub use crate::ipc::MAX_BORROWED_SAMPLES;
use crate::ipc::{MAX_NODES, MAX_PUBLISHERS, MAX_SUBSCRIBERS, SAFE_OVERFLOW};
use cb_shm_types::describe::{Describe, Field, Scalar, HEADER_FIELDS};
use cb_shm_types::Payload;
use std::fmt::Write;

/// The environment variable that carries [`fingerprint`] to a member.
pub const CONTRACT_ENV: &str = "CB_CONTRACT";

/// One payload as the contract sees it.
#[derive(Debug, Clone, Copy)]
pub struct PayloadContract {
    /// Class name (`SensorState`).
    pub name: &'static str,
    /// Versioned type name (`cb.SensorState.v1`).
    pub type_name: &'static str,
    /// Topic suffix.
    pub topic: &'static str,
    /// Size, bytes.
    pub size: usize,
    /// Subscriber buffer of the service, samples.
    pub buffer: usize,
    /// History of the service, samples.
    pub history: usize,
    /// Fields after the header.
    pub fields: &'static [Field],
}

fn contract_of<T: Describe>(name: &'static str) -> PayloadContract {
    PayloadContract {
        name,
        type_name: <T as Payload>::TYPE_NAME,
        topic: <T as Payload>::TOPIC,
        size: core::mem::size_of::<T>(),
        buffer: <T as Payload>::BUFFER,
        history: <T as Payload>::HISTORY,
        fields: <T as Describe>::FIELDS,
    }
}

/// Every payload, in `cb_shm_types::for_each_payload!` order.
pub fn payloads() -> Vec<PayloadContract> {
    use cb_shm_types::*;
    macro_rules! all {
        ($($t:ident),*) => { vec![$(contract_of::<$t>(stringify!($t))),*] };
    }
    cb_shm_types::for_each_payload!(all)
}

fn scalar_name(s: Scalar) -> &'static str {
    match s {
        Scalar::F64 => "f64",
        Scalar::U64 => "u64",
        Scalar::U32 => "u32",
        Scalar::Name => "name",
    }
}

fn field_line(out: &mut String, f: &Field) {
    let shape: Vec<String> = f.shape.iter().map(|d| d.to_string()).collect();
    let _ = write!(
        out,
        " {}:{}:{}@{}",
        f.name,
        scalar_name(f.scalar),
        shape.join("x"),
        f.offset
    );
}

/// The contract, one line for the service settings, then one per payload (see the module docs).
/// The Python package builds the same text from its tables, byte for byte.
pub fn text() -> String {
    let mut out = format!(
        "services safe_overflow={} max_publishers={MAX_PUBLISHERS} max_subscribers={MAX_SUBSCRIBERS} max_nodes={MAX_NODES} max_borrowed={MAX_BORROWED_SAMPLES}\n",
        u8::from(SAFE_OVERFLOW)
    );
    for p in payloads() {
        let _ = write!(
            out,
            "{} {} size={} buffer={} history={}",
            p.type_name, p.topic, p.size, p.buffer, p.history
        );
        for f in HEADER_FIELDS.iter().chain(p.fields) {
            field_line(&mut out, f);
        }
        out.push('\n');
    }
    out
}

/// FNV-1a, 64 bits, of `bytes`.
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        h ^= u64::from(*b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// The contract's fingerprint: [`fnv1a64`] of [`text`].
pub fn fingerprint() -> u64 {
    fnv1a64(text().as_bytes())
}

/// [`fingerprint`] as `CB_CONTRACT` carries it: 16 lower-case hex digits.
pub fn fingerprint_hex() -> String {
    format!("{:016x}", fingerprint())
}

/// The text of `python/cb/contract.py`: the service settings, every payload's table and the
/// recorded fingerprint, as plain Python data.
pub fn python_module() -> String {
    let mut out = String::from(
        "# Generated from the field tables of cb-shm-types by cb_runtime::contract::python_module.\n\
         # Do not edit: `CB_BLESS=1 cargo test -p cb-runtime --lib contract` rewrites it, and that\n\
         # test fails while this file differs from what the Rust side generates.\n\
         \"\"\"The group's shared-memory contract: service settings and every payload's fields.\"\"\"\n\n",
    );
    let _ = writeln!(
        out,
        "SAFE_OVERFLOW = {}",
        if SAFE_OVERFLOW { "True" } else { "False" }
    );
    let _ = writeln!(out, "MAX_PUBLISHERS = {MAX_PUBLISHERS}");
    let _ = writeln!(out, "MAX_SUBSCRIBERS = {MAX_SUBSCRIBERS}");
    let _ = writeln!(out, "MAX_NODES = {MAX_NODES}");
    let _ = writeln!(out, "MAX_BORROWED = {MAX_BORROWED_SAMPLES}");
    let _ = writeln!(out, "NAME_LEN = {}", cb_shm_types::NAME_LEN);
    let _ = writeln!(
        out,
        "\n# The fingerprint of the contract this file was generated from (CB_CONTRACT)."
    );
    let _ = writeln!(out, "FINGERPRINT = \"{}\"", fingerprint_hex());
    let field = |out: &mut String, f: &Field| {
        let shape: Vec<String> = f.shape.iter().map(|d| d.to_string()).collect();
        let shape = if shape.len() == 1 {
            format!("({},)", shape[0])
        } else {
            format!("({})", shape.join(", "))
        };
        let _ = writeln!(
            out,
            "    (\"{}\", \"{}\", {}, {}, \"{}\"),",
            f.name,
            scalar_name(f.scalar),
            shape,
            f.offset,
            f.unit
        );
    };
    out.push_str("\n# (name, scalar, shape, offset in bytes, unit) of the common header.\n");
    out.push_str("HEADER = [\n");
    for f in HEADER_FIELDS {
        field(&mut out, f);
    }
    out.push_str("]\n\n");
    out.push_str(
        "# name: (type name, topic, size in bytes, subscriber buffer, history, fields after the header).\n",
    );
    out.push_str("PAYLOADS = {\n");
    for p in payloads() {
        let _ = writeln!(
            out,
            "  \"{}\": (\"{}\", \"{}\", {}, {}, {}, [",
            p.name, p.type_name, p.topic, p.size, p.buffer, p.history
        );
        for f in p.fields {
            out.push_str("  ");
            field(&mut out, f);
        }
        out.push_str("  ]),\n");
    }
    out.push_str("}\n");
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_python_contract_is_the_one_generated_from_the_tables() {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../python/cb/contract.py");
        let want = python_module();
        if std::env::var_os("CB_BLESS").is_some() {
            std::fs::write(&path, &want).expect("writing python/cb/contract.py");
        }
        let have = std::fs::read_to_string(&path).unwrap_or_default();
        assert!(
            have == want,
            "python/cb/contract.py differs from the field tables: run `CB_BLESS=1 cargo test -p cb-runtime --lib contract`"
        );
    }

    #[test]
    fn the_fingerprint_moves_with_any_field() {
        let base = text();
        assert!(base.contains("cb.SectionSample.v2 section size=352 buffer=256 history=1"));
        assert!(base.contains(" xf:f64:26@40"));
        // One offset changed is another fingerprint.
        let moved = base.replacen(" xf:f64:26@40", " xf:f64:26@48", 1);
        assert_ne!(fnv1a64(moved.as_bytes()), fingerprint());
        assert_eq!(fingerprint_hex().len(), 16);
    }

    #[test]
    fn fnv1a64_is_the_published_function() {
        // Test vectors of the FNV reference (draft-eastlake-fnv).
        assert_eq!(fnv1a64(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a64(b"a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(fnv1a64(b"foobar"), 0x8594_4171_f739_67e8);
    }
}
