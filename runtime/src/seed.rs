//! The seeds of a group: every member derives its own from one group seed (`cb launch
//! --seed N`, `CB_SEED`), so one number reproduces a run and run r of `cb experiment --seed S`
//! is the group run of seed S + r.

/// The group seed when none is given (chosen here).
pub const DEFAULT_GROUP_SEED: u64 = 1;

/// SplitMix64's finaliser: a bijection of u64 that mixes every input bit into every output
/// bit (Steele, Lea & Flood 2014).
#[inline]
pub const fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The `index`-th seed of stream `stream` in the group seeded `group`. An application names
/// its streams (one number each, never reused for another purpose).
#[inline]
pub const fn derive(group: u64, stream: u64, index: u64) -> u64 {
    mix(mix(group ^ mix(stream)).wrapping_add(index))
}

/// [`derive`] folded to the 32 bits that a [`cb_shm_types::SimControl`] carries.
#[inline]
pub const fn derive_u32(group: u64, stream: u64, index: u64) -> u32 {
    let s = derive(group, stream, index);
    (s ^ (s >> 32)) as u32
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_and_indices_give_distinct_seeds_and_the_same_inputs_the_same_seed() {
        let mut seen = std::collections::HashSet::new();
        for g in 0..20 {
            for s in 1..4 {
                for i in 0..50 {
                    assert!(seen.insert(derive(g, s, i)), "{g} {s:?} {i}");
                }
            }
        }
        assert_eq!(derive(7, 2, 3), derive(7, 2, 3));
    }
}
