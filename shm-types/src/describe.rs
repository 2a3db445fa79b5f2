//! Field tables: what each payload holds, where, and in which unit.
//!
//! A payload's [`Describe::FIELDS`] lists every field after the [`Header`] with
//! its byte offset (from `offset_of!`, so it cannot drift from the struct), scalar type, array
//! shape and unit. The logger turns these tables into self-describing schemas (JSON Schema) and
//! encodes samples from them with no per-type code; the layout test checks that the fields tile
//! the struct with no gap, so a field added without a table entry fails the build's tests.

use crate::*;

/// The scalar type of a field's elements.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scalar {
    /// `f64`, little-endian IEEE 754.
    F64,
    /// `u64`.
    U64,
    /// `u32`.
    U32,
    /// A `[u8; NAME_LEN]` UTF-8 name, zero padded (see [`decode_name`]).
    Name,
}

impl Scalar {
    /// Size of one element, bytes.
    pub const fn size(self) -> usize {
        match self {
            Scalar::F64 | Scalar::U64 => 8,
            Scalar::U32 => 4,
            Scalar::Name => NAME_LEN,
        }
    }
}

/// One field of a payload.
#[derive(Debug, Clone, Copy)]
pub struct Field {
    /// Field name, as in the Rust struct.
    pub name: &'static str,
    /// Element type.
    pub scalar: Scalar,
    /// Array shape, outermost first; empty for a single value (`[[f64; 2]; 2]` is `[2, 2]`).
    pub shape: &'static [usize],
    /// Byte offset from the start of the payload.
    pub offset: usize,
    /// SI unit of the elements (`""` when dimensionless or a count).
    pub unit: &'static str,
}

impl Field {
    /// Number of elements (product of the shape).
    pub const fn len(&self) -> usize {
        let mut n = 1;
        let mut i = 0;
        while i < self.shape.len() {
            n *= self.shape[i];
            i += 1;
        }
        n
    }

    /// Whether the field has no elements (never, for a real payload).
    pub const fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Size of the field, bytes.
    pub const fn size(&self) -> usize {
        self.len() * self.scalar.size()
    }
}

/// Fields of the common [`Header`], at the start of every payload.
pub const HEADER_FIELDS: &[Field] = &[
    Field {
        name: "tick",
        scalar: Scalar::U64,
        shape: &[],
        offset: core::mem::offset_of!(Header, tick),
        unit: "",
    },
    Field {
        name: "stamp_ns",
        scalar: Scalar::U64,
        shape: &[],
        offset: core::mem::offset_of!(Header, stamp_ns),
        unit: "ns",
    },
    Field {
        name: "seq",
        scalar: Scalar::U64,
        shape: &[],
        offset: core::mem::offset_of!(Header, seq),
        unit: "",
    },
];

/// A payload whose layout is described field by field.
pub trait Describe: Payload {
    /// Every field after the header, in memory order.
    const FIELDS: &'static [Field];
}

macro_rules! describe {
    ($t:ty { $($f:ident : $k:ident [$($d:expr),*] $unit:literal),* $(,)? }) => {
        impl Describe for $t {
            const FIELDS: &'static [Field] = &[
                $(Field {
                    name: stringify!($f),
                    scalar: Scalar::$k,
                    shape: &[$($d),*],
                    offset: core::mem::offset_of!($t, $f),
                    unit: $unit,
                }),*
            ];
        }
    };
}

describe!(SensorState {
    time_s: F64 [] "s",
    joint_pos: F64 [N_JOINTS] "rad",
    joint_vel: F64 [N_JOINTS] "rad/s",
    joint_torque: F64 [N_JOINTS] "N m",
    base_rpy: F64 [3] "rad",
    base_rpy_rate: F64 [3] "rad/s",
    base_ang_vel: F64 [3] "rad/s",
    foot_force: F64 [2] "N",
    foot_cop: F64 [2, 2] "m",
    cop: F64 [2] "m",
    com: F64 [3] "m",
    com_vel: F64 [3] "m/s",
    base_pos: F64 [3] "m",
    base_lin_vel: F64 [3] "m/s",
    flags: U32 [] "",
    reset_count: U32 [] "",
    rejected_commands: U64 [] "",
});

describe!(JointCommand {
    sensor_stamp_ns: U64 [] "ns",
    torque: F64 [N_JOINTS] "N m",
    mode: U32 [] "",
    reserved: U32 [] "",
});

describe!(OscillatorState {
    phase: F64 [4] "rad",
    robot_phase: F64 [] "rad",
    cop_y: F64 [] "",
    cop_y_rate: F64 [] "1/s",
    psi_roll: F64 [] "rad",
    psi_pitch: F64 [] "rad",
    psi_roll_rate: F64 [] "rad/s",
    psi_pitch_rate: F64 [] "rad/s",
    desired_pos: F64 [N_JOINTS] "rad",
    a_step: F64 [] "rad",
    a_walk: F64 [] "rad",
    safe_mode: U32 [] "",
    policy_active: U32 [] "",
});

describe!(SectionSample {
    section_index: U64 [] "",
    time_s: F64 [] "s",
    xf: F64 [STATE_DIM] "rad, rad/s",
    u: F64 [] "rad",
    psi_roll: F64 [] "rad",
    psi_pitch: F64 [] "rad",
    psi_roll_rate: F64 [] "rad/s",
    psi_pitch_rate: F64 [] "rad/s",
    base_pos: F64 [3] "m",
    base_lin_vel: F64 [3] "m/s",
    fallen: U32 [] "",
    reset_count: U32 [] "",
    flags: U32 [] "",
    reserved: U32 [] "",
});

describe!(PolicyCommand {
    section_index: U64 [] "",
    a_step: F64 [] "rad",
    a_walk: F64 [] "rad",
    request_reset: U32 [] "",
    reset_seed: U32 [] "",
    torso_gain_log2: F64 [] "",
});

describe!(LearnerStats {
    trial: U64 [] "",
    section_in_trial: U64 [] "",
    reward: F64 [] "rad",
    trial_return: F64 [] "rad",
    td_error: F64 [] "",
    value: F64 [] "",
    feature: F64 [MAX_FEATURE_DIM] "",
    sigma: F64 [] "rad",
    projection: F64 [STATE_DIM * MAX_FEATURE_DIM] "",
    feature_dim: U32 [] "",
    phase: U32 [] "",
});

describe!(LoopStats {
    member: Name [] "",
    cycles: U64 [] "",
    overruns: U64 [] "",
    period_ns: U64 [] "ns",
    wakeup_ns: U64 [4] "ns",
    compute_ns: U64 [4] "ns",
    missed_samples: U64 [] "",
    realtime: U32 [] "",
    memory_locked: U32 [] "",
    refused: U64 [] "",
});

describe!(Heartbeat {
    member: Name [] "",
    pid: U32 [] "",
    state: U32 [] "",
    progress: U64 [] "",
});

describe!(SimControl {
    command: U32 [] "",
    seed: U32 [] "",
    perturbation: F64 [] "rad",
});

describe!(EStop {
    engage: U32 [] "",
    reserved: U32 [] "",
    source: Name [] "",
    reason: Name [] "",
});

describe!(RecorderProgress {
    member: Name [] "",
    pid: U32 [] "",
    state: U32 [] "",
    drained_tick: U64 [] "",
});

/// Calls macro `$m` with every payload type, comma separated: the one list code that must
/// handle each payload (by type name, say) expands from, so a new payload is added once.
#[macro_export]
macro_rules! for_each_payload {
    ($m:ident) => {
        $m!(
            SensorState,
            JointCommand,
            OscillatorState,
            SectionSample,
            PolicyCommand,
            LearnerStats,
            LoopStats,
            Heartbeat,
            SimControl,
            EStop,
            RecorderProgress
        )
    };
}

/// The field table of the payload named `type_name` (`cb.X.vN`), with the payload's size in
/// bytes; `None` for a name this build does not know.
pub fn fields_of(type_name: &str) -> Option<(&'static [Field], usize)> {
    macro_rules! one {
        ($($t:ty),*) => {
            $(if type_name == <$t as Payload>::TYPE_NAME {
                return Some((<$t as Describe>::FIELDS, core::mem::size_of::<$t>()));
            })*
        };
    }
    crate::for_each_payload!(one);
    None
}

/// The topic suffix of the payload named `type_name`.
pub fn topic_of(type_name: &str) -> Option<&'static str> {
    macro_rules! one {
        ($($t:ty),*) => {
            $(if type_name == <$t as Payload>::TYPE_NAME {
                return Some(<$t as Payload>::TOPIC);
            })*
        };
    }
    crate::for_each_payload!(one);
    None
}

/// The bytes of a payload value (for encoders that work from [`Describe::FIELDS`]).
pub fn as_bytes<T: Payload>(value: &T) -> &[u8] {
    // SAFETY: every payload is `#[repr(C)]` plain data with no padding (checked by the layout
    // test: its fields tile the struct), so all `size_of::<T>()` bytes are initialised.
    unsafe {
        core::slice::from_raw_parts((value as *const T).cast::<u8>(), core::mem::size_of::<T>())
    }
}

/// A payload value from its bytes (the inverse of [`as_bytes`]); `None` when `bytes` is not
/// exactly `size_of::<T>()` long.
pub fn from_bytes<T: Payload>(bytes: &[u8]) -> Option<T> {
    if bytes.len() != core::mem::size_of::<T>() {
        return None;
    }
    // SAFETY: the length matches and every payload is `#[repr(C)]` plain numbers, for which
    // any bit pattern is a valid value; the read is unaligned-safe.
    Some(unsafe { core::ptr::read_unaligned(bytes.as_ptr().cast::<T>()) })
}

/// A 64-bit fingerprint of `T`'s layout: FNV-1a over its type name, its size and, for every
/// field of the header and of [`Describe::FIELDS`], the name, scalar type, shape and offset.
/// Two builds that agree on it agree on every byte of the payload, so a bridge between hosts
/// (`cb-zenoh`) checks it at the far end as well as the versioned type name.
pub fn layout_fingerprint<T: Describe>() -> u64 {
    const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
    const FNV_PRIME: u64 = 0x0100_0000_01b3;
    fn eat(h: &mut u64, bytes: &[u8]) {
        for b in bytes {
            *h ^= u64::from(*b);
            *h = h.wrapping_mul(FNV_PRIME);
        }
        // A separator, so ("ab","c") and ("a","bc") differ.
        *h ^= 0xff;
        *h = h.wrapping_mul(FNV_PRIME);
    }
    let mut h = FNV_OFFSET;
    eat(&mut h, T::TYPE_NAME.as_bytes());
    eat(&mut h, &(core::mem::size_of::<T>() as u64).to_le_bytes());
    for f in HEADER_FIELDS.iter().chain(T::FIELDS) {
        eat(&mut h, f.name.as_bytes());
        let tag: u8 = match f.scalar {
            Scalar::F64 => 1,
            Scalar::U64 => 2,
            Scalar::U32 => 3,
            Scalar::Name => 4,
        };
        eat(&mut h, &[tag]);
        for d in f.shape {
            eat(&mut h, &(*d as u64).to_le_bytes());
        }
        eat(&mut h, &(f.offset as u64).to_le_bytes());
    }
    h
}

#[cfg(test)]
mod fingerprint_tests {
    use super::*;

    #[test]
    fn every_payload_has_its_own_fingerprint_and_it_is_stable_within_a_build() {
        let mut seen = std::collections::HashSet::new();
        macro_rules! each {
            ($($t:ty),*) => {
                $(
                    let f = layout_fingerprint::<$t>();
                    assert_eq!(f, layout_fingerprint::<$t>());
                    assert!(seen.insert(f), "{} shares a fingerprint", <$t as Payload>::TYPE_NAME);
                )*
            };
        }
        crate::for_each_payload!(each);
        assert_eq!(seen.len(), 11);
    }
}
