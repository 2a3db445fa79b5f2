//! The watchdog: a member whose heartbeat stays away longer than its `stall_ms` is stalled.
//!
//! [`Health`] is one member's heartbeat record and the rule that judges it; the supervisor
//! feeds it the beats it drains and the round's time, and applies the policy of
//! [`super::restart::on_stall`] to a member that stalls.

use super::restart::{on_stall, StallAction};
use super::Supervisor;
use crate::clock::monotonic_ns;
use crate::ipc::Subscriber;
use cb_shm_types::{decode_name, Heartbeat, LoopStats};

/// A member's heartbeats, as the watchdog judges them. Times are `CLOCK_MONOTONIC`, ns.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(super) struct Health {
    /// It has beaten since its (re)start; a member that has not is never stalled (the
    /// startup timeout covers it).
    pub first_beat: bool,
    /// When its last heartbeat arrived.
    pub last_beat_ns: u64,
    /// Since when it is stalled (its last heartbeat), if it is.
    pub stalled_since: Option<u64>,
    /// Stalls so far.
    pub stalls: u32,
    /// Longest stall that has ended, ns.
    pub longest_stall_ns: u64,
}

impl Health {
    /// A (re)start: no beat yet, no stall going on.
    pub fn started(&mut self) {
        self.first_beat = false;
        self.stalled_since = None;
    }

    /// A beat drained at `now`. Returns how long the stall it ends lasted, ns, if it ends one.
    pub fn beat(&mut self, now: u64) -> Option<u64> {
        self.first_beat = true;
        self.last_beat_ns = now;
        let since = self.stalled_since.take()?;
        let ns = now.saturating_sub(since);
        self.longest_stall_ns = self.longest_stall_ns.max(ns);
        Some(ns)
    }

    /// The watchdog's judgement at `now` (the round's time, taken before the round's beats
    /// were drained) with a limit of `limit_ns`: a member that has beaten, is not stalled
    /// already, and has been silent longer than the limit becomes stalled. Returns its
    /// silence, ns, when it does.
    pub fn check(&mut self, now: u64, limit_ns: u64) -> Option<u64> {
        if !self.first_beat || self.stalled_since.is_some() {
            return None;
        }
        let silent_ns = now.saturating_sub(self.last_beat_ns);
        if silent_ns <= limit_ns {
            return None;
        }
        self.stalled_since = Some(self.last_beat_ns);
        self.stalls += 1;
        Some(silent_ns)
    }

    /// It died at `now`: a stall going on ends there.
    pub fn died(&mut self, now: u64) {
        if let Some(since) = self.stalled_since.take() {
            self.longest_stall_ns = self.longest_stall_ns.max(now.saturating_sub(since));
        }
    }

    /// The longest stall at `now`, counting one going on, ns.
    pub fn longest_ns(&self, now: u64) -> u64 {
        self.stalled_since
            .map_or(0, |s| now.saturating_sub(s))
            .max(self.longest_stall_ns)
    }
}

impl Supervisor {
    /// Takes in the heartbeats and loop statistics published since the last call. A beat
    /// counts for a member only from the pid it runs as now.
    pub(super) fn drain_health(
        &mut self,
        health: &mut Subscriber<Heartbeat>,
        stats: &mut Subscriber<LoopStats>,
    ) {
        let now = monotonic_ns();
        while let Ok(Some(hb)) = health.receive() {
            let name = decode_name(&hb.member);
            for i in 0..self.members.len() {
                if self.name(i) == name && hb.pid as i32 == self.members[i].pid {
                    if let Some(ns) = self.members[i].health.beat(now) {
                        self.event(
                            &name,
                            "recovered",
                            format!("heartbeat back after {:.0} ms", ns as f64 * 1e-6),
                        );
                        self.write_state();
                    }
                }
            }
        }
        while let Ok(Some(s)) = stats.receive() {
            let name = decode_name(&s.member);
            for i in 0..self.members.len() {
                if self.name(i) == name {
                    self.members[i].last_stats = Some(s);
                }
            }
        }
    }

    /// The watchdog's round: marks members whose heartbeat is overdue as stalled and applies
    /// the policies. `now` is the round's time, taken before its heartbeats were drained
    /// (a beat drained after it counts as silence 0). Returns whether the group must stop
    /// (`on_stall = "stop"`).
    pub(super) fn watch_stalls(&mut self, now: u64) -> bool {
        let mut stop = false;
        for i in 0..self.members.len() {
            let spec = &self.launch.members[self.members[i].idx];
            if self.members[i].child.is_none() || !spec.heartbeat {
                continue;
            }
            let stall_ms = spec.stall_ms();
            let Some(silent_ns) = self.members[i].health.check(now, stall_ms * 1_000_000) else {
                continue;
            };
            let name = spec.name.0.clone();
            let action = on_stall(
                spec.restart,
                self.members[i].restarts,
                spec.restart_limit,
                self.launch.on_stall,
            );
            let pid = self.members[i].pid;
            self.event(
                &name,
                "stalled",
                format!(
                    "no heartbeat for {:.0} ms (stall_ms {stall_ms})",
                    silent_ns as f64 * 1e-6
                ),
            );
            match action {
                StallAction::Kill => {
                    // SAFETY: plain kill of our own child; its death is handled (and it is
                    // restarted) by the next round of the supervisor's loop.
                    unsafe { libc::kill(pid, libc::SIGKILL) };
                    self.event(&name, "killed", "stalled; restarted by its policy".into());
                }
                StallAction::StopGroup => {
                    self.event("group", "stopping", format!("member `{name}` stalled"));
                    self.failure = Some(format!(
                        "member `{name}` stalled (no heartbeat for {stall_ms} ms; on_stall = \"stop\")"
                    ));
                    stop = true;
                }
                StallAction::Record => {}
            }
            self.write_state();
        }
        stop
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn a_member_that_never_beat_is_never_stalled() {
        let mut h = Health::default();
        assert_eq!(h.check(10_000 * MS, 300 * MS), None);
        assert_eq!(h.stalls, 0);
    }

    #[test]
    fn silence_past_the_limit_stalls_once_and_the_next_beat_ends_it() {
        let mut h = Health::default();
        assert_eq!(h.beat(1_000 * MS), None);
        // Exactly the limit is not a stall; one ns more is.
        assert_eq!(h.check(1_300 * MS, 300 * MS), None);
        assert_eq!(h.check(1_300 * MS + 1, 300 * MS), Some(300 * MS + 1));
        assert_eq!(h.stalled_since, Some(1_000 * MS));
        // A stall is counted once, however long it lasts.
        assert_eq!(h.check(5_000 * MS, 300 * MS), None);
        assert_eq!(h.stalls, 1);
        assert_eq!(h.longest_ns(2_000 * MS), 1_000 * MS);
        // The beat that ends it says how long it lasted, from the last beat before it.
        assert_eq!(h.beat(2_500 * MS), Some(1_500 * MS));
        assert_eq!(h.longest_ns(9_000 * MS), 1_500 * MS);
        assert_eq!(h.check(2_700 * MS, 300 * MS), None);
        assert_eq!(h.check(3_000 * MS, 300 * MS), Some(500 * MS));
        assert_eq!(h.stalls, 2);
    }

    #[test]
    fn a_death_ends_the_stall_and_a_restart_waits_for_its_first_beat() {
        let mut h = Health::default();
        h.beat(0);
        h.check(400 * MS, 300 * MS);
        h.died(2_000 * MS);
        assert_eq!(h.stalled_since, None);
        assert_eq!(h.longest_stall_ns, 2_000 * MS);
        h.started();
        assert!(!h.first_beat);
        assert_eq!(h.check(60_000 * MS, 300 * MS), None);
        // Counts survive the restart (the summary reports them per member).
        assert_eq!(h.stalls, 1);
    }
}
