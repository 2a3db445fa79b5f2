//! Helpers for the bounded fuzzing in the tests (docs/RELIABILITY.md): byte-level mutations of
//! a valid input, and the number of inputs a run tries.
//!
//! The tests draw the edits with `proptest` and check that a parser or decoder given the
//! mutated bytes returns a value or an error, never panics.

/// Inputs a fuzz test tries: `default`, or `CB_FUZZ_CASES` when set (a longer local run).
pub fn cases(default: u32) -> u32 {
    std::env::var("CB_FUZZ_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(default)
}

/// The seed of a fuzz test's random inputs: `CB_FUZZ_SEED` when set (a number, for a run of
/// other inputs than the test suite's), else [`DEFAULT_SEED`], so that `cargo test` tries the
/// same inputs on every machine and a failure found there is found again.
pub fn seed() -> u64 {
    std::env::var("CB_FUZZ_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(DEFAULT_SEED)
}

/// The test suite's fuzz seed (chosen here; any value works).
pub const DEFAULT_SEED: u64 = 0x00C8_2008;

/// `seed` with `edits` applied in order. Each edit is (position, kind, byte); the position is
/// taken modulo the current length. Kinds: 0 flips the bits of `byte` in place, 1 inserts
/// `byte`, 2 deletes a byte, 3 truncates there, 4 repeats the 1–16 bytes from there (a
/// duplicated field), anything else overwrites with `byte`.
pub fn mutate(seed: &[u8], edits: &[(usize, u8, u8)]) -> Vec<u8> {
    let mut v = seed.to_vec();
    for &(pos, kind, byte) in edits {
        if v.is_empty() {
            v.push(byte);
            continue;
        }
        let at = pos % v.len();
        match kind {
            0 => v[at] ^= byte.max(1),
            1 => v.insert(at, byte),
            2 => {
                v.remove(at);
            }
            3 => v.truncate(at),
            4 => {
                let end = (at + 1 + usize::from(byte % 16)).min(v.len());
                let piece = v[at..end].to_vec();
                v.splice(at..at, piece);
            }
            _ => v[at] = byte,
        }
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_kind_of_edit_does_what_it_says() {
        let s = b"abcdef";
        assert_eq!(mutate(s, &[(0, 0, 1)]), b"`bcdef");
        assert_eq!(mutate(s, &[(7, 1, b'x')]), b"axbcdef");
        assert_eq!(mutate(s, &[(2, 2, 0)]), b"abdef");
        assert_eq!(mutate(s, &[(3, 3, 0)]), b"abc");
        assert_eq!(mutate(s, &[(1, 4, 1)]), b"abcbcdef");
        assert_eq!(mutate(s, &[(5, 9, b'z')]), b"abcdez");
        assert_eq!(mutate(b"", &[(3, 2, b'q')]), b"q");
    }
}
