//! The periodic real-time loop: absolute deadlines on `CLOCK_MONOTONIC`, wake-up latency and
//! compute-time histograms, and overruns that skip missed cycles.
//!
//! Missed cycles are skipped, not caught up (as ros2_control does): after a stall the next
//! deadline is the first one still in the future, and every period jumped over counts as one
//! overrun. A burst of back-to-back cycles after a stall would hit the robot with stale
//! commands at 10x rate; skipping keeps the period.

use crate::clock::{monotonic_ns, sleep_until_ns};
use crate::histogram::Histogram;
use cb_shm_types::{encode_name, LoopStats};

/// What one [`PeriodicLoop::wait`] found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Wake {
    /// Cycle index, from 0, counting skipped cycles too (so it tracks wall time / period).
    pub cycle: u64,
    /// The deadline this wake-up was for, ns `CLOCK_MONOTONIC`.
    pub deadline_ns: u64,
    /// Actual wake-up minus deadline, ns.
    pub latency_ns: u64,
    /// Periods skipped because the previous cycle ran past them.
    pub skipped: u64,
}

/// A fixed-period loop. Construct it before the hot loop (it allocates its histograms once);
/// [`wait`](Self::wait) and [`end_cycle`](Self::end_cycle) never allocate.
#[derive(Debug)]
pub struct PeriodicLoop {
    period_ns: u64,
    next_deadline_ns: u64,
    cycle: u64,
    cycles_run: u64,
    overruns: u64,
    woke_at_ns: u64,
    last_wake_ns: u64,
    wakeup: Histogram,
    compute: Histogram,
    jitter: Histogram,
}

impl PeriodicLoop {
    /// A loop with period `period_ns` whose first deadline is one period from now.
    pub fn new(period_ns: u64) -> Self {
        Self::starting_at(period_ns, monotonic_ns() + period_ns)
    }

    /// A loop whose first deadline is `first_deadline_ns` (to run in phase with another loop).
    pub fn starting_at(period_ns: u64, first_deadline_ns: u64) -> Self {
        assert!(period_ns > 0, "period must be positive");
        Self {
            period_ns,
            next_deadline_ns: first_deadline_ns,
            cycle: 0,
            cycles_run: 0,
            overruns: 0,
            woke_at_ns: 0,
            last_wake_ns: 0,
            wakeup: Histogram::new(),
            compute: Histogram::new(),
            jitter: Histogram::new(),
        }
    }

    /// Sleeps to the next deadline and returns what the wake-up looked like.
    #[inline]
    pub fn wait(&mut self) -> Wake {
        let deadline = self.next_deadline_ns;
        sleep_until_ns(deadline);
        let now = monotonic_ns();
        let latency = now.saturating_sub(deadline);
        self.wakeup.record(latency);
        self.woke_at_ns = now;
        // Next deadline: the first one strictly after now; count the ones jumped over.
        let mut skipped = 0;
        let mut next = deadline + self.period_ns;
        if next <= now {
            skipped = (now - next) / self.period_ns + 1;
            next += skipped * self.period_ns;
        }
        self.overruns += skipped;
        // Period jitter: how far this wake-up's distance from the last one is from the
        // period(s) it should span.
        if self.last_wake_ns != 0 {
            let want = (1 + skipped) * self.period_ns;
            self.jitter
                .record(now.saturating_sub(self.last_wake_ns).abs_diff(want));
        }
        self.last_wake_ns = now;
        let wake = Wake {
            cycle: self.cycle,
            deadline_ns: deadline,
            latency_ns: latency,
            skipped,
        };
        self.cycle += 1 + skipped;
        self.cycles_run += 1;
        self.next_deadline_ns = next;
        wake
    }

    /// Moves the next deadline toward `target_ns` by at most `max_step_ns`: a loop that follows
    /// another process's clock (a controller following its robot source's publications) stays in phase
    /// with it through drift and a slow first cycle, without ever jumping.
    #[inline]
    pub fn retarget(&mut self, target_ns: u64, max_step_ns: u64) {
        let d = target_ns as i128 - self.next_deadline_ns as i128;
        let step = d.clamp(-(max_step_ns as i128), max_step_ns as i128);
        self.next_deadline_ns = (self.next_deadline_ns as i128 + step).max(0) as u64;
    }

    /// Restarts the cycle's compute timer: a loop that first waits for its input (a controller
    /// waiting for the state of this period) calls this when the input arrives, so
    /// compute time is the work, not the wait.
    #[inline]
    pub fn begin_compute(&mut self) {
        self.woke_at_ns = monotonic_ns();
    }

    /// Marks the end of the cycle's work: records its compute time. An end past the next
    /// deadline is caught as an overrun by the following [`wait`](Self::wait).
    #[inline]
    pub fn end_cycle(&mut self) -> u64 {
        let dt = monotonic_ns().saturating_sub(self.woke_at_ns);
        self.compute.record(dt);
        dt
    }

    /// Period, ns.
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// Deadlines missed so far.
    pub fn overruns(&self) -> u64 {
        self.overruns
    }

    /// Cycles actually run.
    pub fn cycles_run(&self) -> u64 {
        self.cycles_run
    }

    /// Wake-up latency histogram, ns.
    pub fn wakeup_histogram(&self) -> &Histogram {
        &self.wakeup
    }

    /// Period jitter histogram: |interval between wake-ups − period|, ns.
    pub fn jitter_histogram(&self) -> &Histogram {
        &self.jitter
    }

    /// Compute-time histogram, ns.
    pub fn compute_histogram(&self) -> &Histogram {
        &self.compute
    }

    /// The loop's statistics as a payload (no allocation).
    pub fn stats(
        &self,
        member: &str,
        missed_samples: u64,
        realtime: bool,
        locked: bool,
    ) -> LoopStats {
        let mut s = LoopStats::default();
        s.member = encode_name(member);
        s.cycles = self.cycles_run;
        s.overruns = self.overruns;
        s.period_ns = self.period_ns;
        s.wakeup_ns = self.wakeup.summary();
        s.compute_ns = self.compute.summary();
        s.missed_samples = missed_samples;
        s.realtime = u32::from(realtime);
        s.memory_locked = u32::from(locked);
        s
    }
}

/// Compute-time statistics for a loop driven by input (lockstep) rather than by a clock.
#[derive(Debug, Default)]
pub struct CycleMeter {
    cycles: u64,
    compute: Histogram,
    start_ns: u64,
}

impl CycleMeter {
    /// A meter with an empty histogram.
    pub fn new() -> Self {
        Self::default()
    }

    /// Marks the start of a cycle.
    #[inline]
    pub fn start(&mut self) {
        self.start_ns = monotonic_ns();
    }

    /// Marks its end and records the compute time, ns.
    #[inline]
    pub fn end(&mut self) -> u64 {
        let dt = monotonic_ns().saturating_sub(self.start_ns);
        self.compute.record(dt);
        self.cycles += 1;
        dt
    }

    /// The statistics as a payload (wake-up fields zero: there is no clock to wake to).
    pub fn stats(&self, member: &str, missed_samples: u64) -> LoopStats {
        let mut s = LoopStats::default();
        s.member = encode_name(member);
        s.cycles = self.cycles;
        s.compute_ns = self.compute.summary();
        s.missed_samples = missed_samples;
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stall_is_skipped_and_counted_not_caught_up() {
        let period = 1_000_000;
        let mut l = PeriodicLoop::new(period);
        let w0 = l.wait();
        assert_eq!(w0.cycle, 0);
        // Stall for ~3.5 periods: the next deadline is served late, the two after it are
        // skipped.
        crate::clock::sleep_ns(3 * period + period / 2);
        let w1 = l.wait();
        assert!(w1.skipped >= 2, "skipped {}", w1.skipped);
        assert!(
            w1.latency_ns >= 2 * period,
            "served {} ns late",
            w1.latency_ns
        );
        assert_eq!(l.overruns(), w0.skipped + w1.skipped);
        // No burst: the next deadline is the first one after the skipped ones, not the
        // next in the old sequence. (Only deterministic properties: the machine may be busy.)
        let w2 = l.wait();
        assert_eq!(w2.deadline_ns, w1.deadline_ns + (1 + w1.skipped) * period);
        assert_eq!(w2.cycle, w1.cycle + 1 + w1.skipped);
        assert_eq!(l.cycles_run(), 3);
    }

    #[test]
    fn deadlines_are_absolute_multiples_of_the_period() {
        let period = 500_000;
        let first = monotonic_ns() + period;
        let mut l = PeriodicLoop::starting_at(period, first);
        for i in 0..20 {
            let w = l.wait();
            assert_eq!((w.deadline_ns - first) % period, 0);
            assert!(w.deadline_ns >= first + i * period);
            l.end_cycle();
        }
        let s = l.stats("t", 0, false, false);
        assert_eq!(s.cycles, 20);
        assert!(s.wakeup_ns[0] <= s.wakeup_ns[3]);
    }
}
