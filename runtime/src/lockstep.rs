//! How a lockstep member waits for its next input: spin, then yield, then sleep.
//!
//! On a 2-core machine two busy-spinning processes plus a logger would starve each other, so
//! the wait spins only briefly (the answer usually comes within microseconds), then yields the
//! core, then sleeps in short naps. Measured in `cb bench ipc` / `cb bench sim`.

use crate::clock::{monotonic_ns, sleep_ns};

/// The phases of a [`wait_for`], in ns since the wait began.
#[derive(Debug, Clone, Copy)]
pub struct WaitPolicy {
    /// Busy-spin this long (ns).
    pub spin_ns: u64,
    /// Then `sched_yield` until this long (ns).
    pub yield_ns: u64,
    /// Then sleep this long per nap (ns).
    pub nap_ns: u64,
}

impl Default for WaitPolicy {
    /// 20 µs spin, yield up to 200 µs, then 50 µs naps (chosen here, see `docs/PERFORMANCE.md`).
    fn default() -> Self {
        Self {
            spin_ns: 20_000,
            yield_ns: 200_000,
            nap_ns: 50_000,
        }
    }
}

/// Busy-spin part of a [`WaitPolicy::realtime`] wait, ns (chosen here: the answer of a peer
/// on the other core usually comes within this).
pub const REALTIME_SPIN_NS: u64 = 2_000;

impl WaitPolicy {
    /// A hard loop's bounded wait for its peer (a clock master for the answer to its tick, a
    /// follower for its input): spin [`REALTIME_SPIN_NS`], then yield until `timeout_ns`, then give up (with a
    /// `give_up` that returns true). Yield, not spin: two SCHED_FIFO processes of one priority
    /// that share a core hand it over only by yielding; a spin would block the peer until the
    /// timeout.
    pub const fn realtime(timeout_ns: u64) -> Self {
        Self {
            spin_ns: REALTIME_SPIN_NS,
            yield_ns: timeout_ns,
            nap_ns: 1000,
        }
    }

    /// One poll and no wait (with a `give_up` that returns true).
    pub const fn poll_once() -> Self {
        Self {
            spin_ns: 0,
            yield_ns: 0,
            nap_ns: 1000,
        }
    }

    /// The default policy, with any of `CB_WAIT_SPIN_US`, `CB_WAIT_YIELD_US`, `CB_WAIT_NAP_US`
    /// (µs) from the environment overriding its phases: the supervisor sets them from the
    /// member's launch key `wait` ([`crate::launch::WaitSpec`]).
    pub fn from_env() -> Self {
        let mut p = Self::default();
        let get = |k: &str| {
            std::env::var(k)
                .ok()
                .and_then(|v| v.parse::<u64>().ok())
                .map(|us| us.saturating_mul(1000))
        };
        if let Some(v) = get("CB_WAIT_SPIN_US") {
            p.spin_ns = v;
        }
        if let Some(v) = get("CB_WAIT_YIELD_US") {
            p.yield_ns = v.max(p.spin_ns);
        }
        if let Some(v) = get("CB_WAIT_NAP_US") {
            p.nap_ns = v.max(1000);
        }
        p
    }
}

/// Calls `poll` until it returns `Some`, or `give_up` returns true (checked between phases and
/// at each nap); then `None`.
#[inline]
pub fn wait_for<T>(
    policy: &WaitPolicy,
    mut poll: impl FnMut() -> Option<T>,
    mut give_up: impl FnMut(u64) -> bool,
) -> Option<T> {
    let t0 = monotonic_ns();
    let mut iter: u32 = 0;
    loop {
        if let Some(v) = poll() {
            return Some(v);
        }
        iter = iter.wrapping_add(1);
        // Reading the clock costs ~20 ns; do it every 16 polls.
        if !iter.is_multiple_of(16) {
            core::hint::spin_loop();
            continue;
        }
        let dt = monotonic_ns() - t0;
        if dt < policy.spin_ns {
            core::hint::spin_loop();
        } else if dt < policy.yield_ns {
            std::thread::yield_now();
        } else {
            if give_up(dt) {
                return None;
            }
            sleep_ns(policy.nap_ns);
        }
    }
}
