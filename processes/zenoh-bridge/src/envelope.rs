//! The bytes of one sample on the wire: the fixed-layout payload, behind a header that names
//! its type, version and layout, so the far end refuses a sample its build would misread.
//!
//! | bytes | what |
//! |---|---|
//! | 4 | magic `CBZ1` |
//! | 8 | layout fingerprint, little-endian ([`cb_shm_types::describe::layout_fingerprint`]) |
//! | 1 | length n of the type name |
//! | n | versioned type name, UTF-8 (`cb.SectionSample.v2`) |
//! | size_of::<T>() | the payload's bytes, as in shared memory (little-endian host) |

use cb_shm_types::describe::{as_bytes, from_bytes, layout_fingerprint};
use cb_shm_types::Describe;

/// The first bytes of every sample (format 1 of this envelope).
pub const MAGIC: &[u8; 4] = b"CBZ1";

/// Why a received sample was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EnvelopeError {
    /// Too short to hold a header, or not a `CBZ1` envelope.
    #[error("not a cb-zenoh sample ({len} bytes, no CBZ1 header)")]
    Foreign {
        /// Bytes received.
        len: usize,
    },
    /// Another payload type than the topic carries here.
    #[error("carries `{got}`, but this topic carries `{want}` here")]
    Type {
        /// The type name in the sample.
        got: String,
        /// The local type name.
        want: &'static str,
    },
    /// The same type in another version.
    #[error("carries `{got}`, version {got_version}, but this build has version {want_version} (`{want}`)")]
    Version {
        /// The type name in the sample.
        got: String,
        /// Its version.
        got_version: String,
        /// The local type name.
        want: &'static str,
        /// The local version.
        want_version: String,
    },
    /// Same name, different layout: the builds disagree on a field.
    #[error("`{name}` has layout {got:016x} there and {want:016x} here: the two builds differ in a field of it")]
    Layout {
        /// The type name.
        name: &'static str,
        /// The sender's fingerprint.
        got: u64,
        /// The local fingerprint.
        want: u64,
    },
    /// The payload is not `size_of::<T>()` bytes.
    #[error("`{name}` payload of {got} bytes, {want} expected")]
    Size {
        /// The type name.
        name: &'static str,
        /// Payload bytes received.
        got: usize,
        /// The local size.
        want: usize,
    },
}

/// Writes `value` as an envelope into `out` (cleared first).
pub fn encode<T: Describe>(value: &T, out: &mut Vec<u8>) {
    out.clear();
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&layout_fingerprint::<T>().to_le_bytes());
    let name = T::TYPE_NAME.as_bytes();
    out.push(name.len() as u8);
    out.extend_from_slice(name);
    out.extend_from_slice(as_bytes(value));
}

/// The payload of an envelope, checked against this build's `T`.
pub fn decode<T: Describe>(bytes: &[u8]) -> Result<T, EnvelopeError> {
    let foreign = || EnvelopeError::Foreign { len: bytes.len() };
    if bytes.len() < 13 || &bytes[..4] != MAGIC {
        return Err(foreign());
    }
    let fingerprint = u64::from_le_bytes(bytes[4..12].try_into().map_err(|_| foreign())?);
    let n = bytes[12] as usize;
    let name = bytes.get(13..13 + n).ok_or_else(foreign)?;
    let name = std::str::from_utf8(name).map_err(|_| foreign())?;
    if name != T::TYPE_NAME {
        let (base, version) = split_version(name);
        let (want_base, want_version) = split_version(T::TYPE_NAME);
        if base == want_base {
            return Err(EnvelopeError::Version {
                got: name.to_string(),
                got_version: version.to_string(),
                want: T::TYPE_NAME,
                want_version: want_version.to_string(),
            });
        }
        return Err(EnvelopeError::Type {
            got: name.to_string(),
            want: T::TYPE_NAME,
        });
    }
    let want = layout_fingerprint::<T>();
    if fingerprint != want {
        return Err(EnvelopeError::Layout {
            name: T::TYPE_NAME,
            got: fingerprint,
            want,
        });
    }
    let payload = &bytes[13 + n..];
    from_bytes::<T>(payload).ok_or(EnvelopeError::Size {
        name: T::TYPE_NAME,
        got: payload.len(),
        want: core::mem::size_of::<T>(),
    })
}

/// `cb.X.v1` → (`cb.X`, `v1`); a name without a version has an empty one.
fn split_version(name: &str) -> (&str, &str) {
    match name.rsplit_once('.') {
        Some((base, v)) if v.starts_with('v') => (base, v),
        _ => (name, ""),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use cb_shm_types::{PolicyCommand, SectionSample};

    fn section() -> SectionSample {
        let mut s = SectionSample::default();
        s.header.tick = 4711;
        s.header.seq = 3;
        s.time_s = 12.5;
        s.xf[0] = -0.25;
        s
    }

    #[test]
    fn a_sample_comes_back_bit_for_bit() {
        let mut buf = Vec::new();
        encode(&section(), &mut buf);
        let back: SectionSample = decode(&buf).unwrap();
        assert_eq!(as_bytes(&back), as_bytes(&section()));
    }

    #[test]
    fn another_type_version_layout_or_size_is_refused_by_name() {
        let mut buf = Vec::new();
        encode(&section(), &mut buf);
        assert!(matches!(
            decode::<PolicyCommand>(&buf),
            Err(EnvelopeError::Type { .. })
        ));
        // The same type from a build with version 9.
        let mut v9 = buf.clone();
        let at = 13 + "cb.SectionSample.v".len();
        v9[at] = b'9';
        let e = decode::<SectionSample>(&v9).unwrap_err();
        assert!(matches!(e, EnvelopeError::Version { .. }), "{e}");
        assert!(e.to_string().contains("version v9"), "{e}");
        // A build that moved a field: same name, other fingerprint.
        let mut moved = buf.clone();
        moved[4] ^= 1;
        assert!(matches!(
            decode::<SectionSample>(&moved),
            Err(EnvelopeError::Layout { .. })
        ));
        // Cut short by a byte.
        assert!(matches!(
            decode::<SectionSample>(&buf[..buf.len() - 1]),
            Err(EnvelopeError::Size { .. })
        ));
        // Not an envelope at all.
        for junk in [&b""[..], b"CBZ", b"hello world, a foreign packet"] {
            assert!(matches!(
                decode::<SectionSample>(junk),
                Err(EnvelopeError::Foreign { .. })
            ));
        }
        let mut long_name = buf.clone();
        long_name[12] = 255;
        assert!(decode::<SectionSample>(&long_name).is_err());
    }
}

#[cfg(test)]
mod fuzz {
    use super::*;
    use cb_shm_types::{Payload, PolicyCommand, SectionSample, SimControl};
    use proptest::prelude::*;

    fn samples() -> Vec<Vec<u8>> {
        let mut out = Vec::new();
        let mut b = Vec::new();
        encode(&SectionSample::default(), &mut b);
        out.push(b.clone());
        encode(&PolicyCommand::default(), &mut b);
        out.push(b.clone());
        encode(&SimControl::default(), &mut b);
        out.push(b);
        out
    }

    proptest! {
        #![proptest_config(ProptestConfig {
            rng_seed: proptest::test_runner::RngSeed::Fixed(cb_runtime::fuzz::seed()),
            cases: cb_runtime::fuzz::cases(10_000),
            failure_persistence: None,
            ..ProptestConfig::default()
        })]

        #[test]
        fn any_bytes_decode_or_are_refused_never_a_panic(
            bytes in prop::collection::vec(any::<u8>(), 0..400)
        ) {
            let _ = decode::<PolicyCommand>(&bytes);
            let _ = decode::<SimControl>(&bytes);
            let _ = decode::<SectionSample>(&bytes);
        }

        #[test]
        fn a_mangled_envelope_is_refused_unless_it_keeps_its_type_and_layout(
            which in 0usize..3,
            edits in prop::collection::vec((any::<usize>(), 0u8..6, any::<u8>()), 1..8),
        ) {
            let good = &samples()[which];
            let p = cb_runtime::fuzz::mutate(good, &edits);
            // Whatever decodes as a policy answer has a policy answer's header, name and
            // fingerprint: a mangled reset or section never passes for one.
            if decode::<PolicyCommand>(&p).is_ok() {
                let n = usize::from(p[12]);
                prop_assert_eq!(&p[..4], &MAGIC[..]);
                prop_assert_eq!(&p[4..12], &layout_fingerprint::<PolicyCommand>().to_le_bytes()[..]);
                prop_assert_eq!(&p[13..13 + n], PolicyCommand::TYPE_NAME.as_bytes());
            }
        }
    }
}
