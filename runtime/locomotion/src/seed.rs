//! The seed streams of a locomotion group, over [`cb_runtime::seed`]: every member derives
//! its seeds from the one group seed, one independent stream per use.

use cb_runtime::seed as group_seed;

/// What a derived seed is for: one independent stream of seeds each.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u64)]
pub enum Stream {
    /// The learner's exploration and policy noise.
    Learner = 1,
    /// The perturbation of the sim's n-th reset (n from 1; 0 is the start).
    SimReset = 2,
    /// The before/after evaluations of `cb experiment`.
    Evaluation = 3,
}

/// The `index`-th seed of `stream` in the group seeded `group`.
#[inline]
pub const fn derive(group: u64, stream: Stream, index: u64) -> u64 {
    group_seed::derive(group, stream as u64, index)
}

/// [`derive`] folded to the 32 bits that a [`cb_shm_types::SimControl`] carries.
#[inline]
pub const fn derive_u32(group: u64, stream: Stream, index: u64) -> u32 {
    group_seed::derive_u32(group, stream as u64, index)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_and_indices_give_distinct_seeds() {
        let mut seen = std::collections::HashSet::new();
        for g in 0..20 {
            for s in [Stream::Learner, Stream::SimReset, Stream::Evaluation] {
                for i in 0..50 {
                    assert!(seen.insert(derive(g, s, i)), "{g} {s:?} {i}");
                }
            }
        }
    }
}
