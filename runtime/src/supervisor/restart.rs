//! What follows a member's exit or stall: its restart policy, the back-off before a restart,
//! and the end of the group when a member it needs is gone.
//!
//! **Restarts** back off exponentially: [`RESTART_BACKOFF_NS`] doubled per restart, at most
//! [`RESTART_BACKOFF_MAX_NS`].

use super::member::describe_exit;
use super::{Supervisor, SupervisorError};
use crate::clock::monotonic_ns;
use crate::launch::{OnStall, RestartPolicy};

/// Wait before a member's first restart, ns; doubled at each further restart (chosen here: a
/// crash loop costs the machine little, a single crash little time).
pub const RESTART_BACKOFF_NS: u64 = 100_000_000;
/// Longest wait before a restart, ns (chosen here).
pub const RESTART_BACKOFF_MAX_NS: u64 = 5_000_000_000;

/// The wait before restart number `n` (1-based), ns.
pub fn restart_backoff_ns(n: u32) -> u64 {
    RESTART_BACKOFF_NS
        .saturating_mul(1u64 << n.saturating_sub(1).min(32))
        .min(RESTART_BACKOFF_MAX_NS)
}

/// What follows a member's failure (a non-zero exit or a signal).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum AfterFailure {
    /// Restart it: restart number `n`, after `wait_ns`.
    Restart {
        /// Its restart number, from 1.
        n: u32,
        /// The back-off, ns.
        wait_ns: u64,
    },
    /// Go on without it (an optional member).
    GoOn,
    /// The group fails and stops.
    Stop,
}

/// The policy for a member that failed after `restarts` restarts.
pub(super) fn after_failure(
    policy: RestartPolicy,
    restarts: u32,
    limit: u32,
    optional: bool,
) -> AfterFailure {
    if policy == RestartPolicy::OnFailure && restarts < limit {
        let n = restarts + 1;
        AfterFailure::Restart {
            n,
            wait_ns: restart_backoff_ns(n),
        }
    } else if optional {
        AfterFailure::GoOn
    } else {
        AfterFailure::Stop
    }
}

/// What follows a member's stall.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum StallAction {
    /// Kill it; its death restarts it.
    Kill,
    /// Stop the group (`on_stall = "stop"`).
    StopGroup,
    /// Only record it.
    Record,
}

/// The policy for a member that stalled after `restarts` restarts.
pub(super) fn on_stall(
    policy: RestartPolicy,
    restarts: u32,
    limit: u32,
    group: OnStall,
) -> StallAction {
    if policy == RestartPolicy::OnFailure && restarts < limit {
        StallAction::Kill
    } else if group == OnStall::Stop {
        StallAction::StopGroup
    } else {
        StallAction::Record
    }
}

impl Supervisor {
    /// Takes in the members that exited since the last round and applies their policies.
    /// Returns whether the group ends (its clock master finished, or a member it needs is
    /// gone).
    pub(super) fn reap(&mut self) -> bool {
        let mut end = false;
        for i in 0..self.members.len() {
            let Some(child) = self.members[i].child.as_mut() else {
                continue;
            };
            let Ok(Some(st)) = child.try_wait() else {
                continue;
            };
            self.members[i].child = None;
            self.members[i].exit = Some(st);
            let spec = self.launch.members[self.members[i].idx].clone();
            let name = spec.name.0.clone();
            if st.success() {
                self.event(&name, "exited", describe_exit(&st));
                if spec.clock_master {
                    end = true;
                } else if !spec.optional {
                    // A member the group needs left on its own (a SIGTERM from outside): the
                    // robot cannot go on without it, so the group goes to its safe state
                    // rather than run on short of a member.
                    self.event(
                        "group",
                        "stopping",
                        format!("member `{name}` exited; the group cannot go on without it"),
                    );
                    end = true;
                }
                continue;
            }
            let detail = self.exit_detail(i, &st);
            self.event(&name, "died", detail);
            self.members[i].health.died(monotonic_ns());
            let after = after_failure(
                spec.restart,
                self.members[i].restarts,
                spec.restart_limit,
                spec.optional,
            );
            match after {
                AfterFailure::Restart { n, wait_ns } => {
                    // The dead node's shared-memory resources go now, so peers that watch for
                    // a publisher see it is gone while the restart waits out its back-off.
                    self.remove_stale();
                    self.members[i].restarts = n;
                    self.members[i].restart_at = Some(monotonic_ns() + wait_ns);
                    self.event(
                        &name,
                        "restarting",
                        format!(
                            "{n}/{} in {:.0} ms",
                            spec.restart_limit,
                            wait_ns as f64 * 1e-6
                        ),
                    );
                }
                AfterFailure::GoOn => {
                    // Its ports go, so peers that watch for a publisher (a lockstep member
                    // waiting for an answer) see it is gone.
                    self.remove_stale();
                    self.event(
                        "group",
                        "continuing",
                        format!("optional member `{name}` failed; the group goes on"),
                    );
                }
                AfterFailure::Stop => {
                    self.event("group", "stopping", format!("member `{name}` failed"));
                    self.failure.get_or_insert(format!(
                        "member `{name}` failed ({}) and is not restarted by its policy",
                        describe_exit(&st)
                    ));
                    end = true;
                }
            }
            self.write_state();
        }
        end
    }

    /// Starts the members whose restart back-off has passed.
    pub(super) fn restart_due(&mut self) -> Result<(), SupervisorError> {
        let now = monotonic_ns();
        for i in 0..self.members.len() {
            if self.members[i].restart_at.is_some_and(|t| now >= t) {
                self.remove_stale();
                self.spawn(i)?;
                let spec = &self.launch.members[self.members[i].idx];
                let (name, limit) = (spec.name.0.clone(), spec.restart_limit);
                let n = self.members[i].restarts;
                self.event(&name, "restarted", format!("{n}/{limit}"));
                self.write_state();
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_back_off_doubles_from_100_ms_and_stops_at_5_s() {
        assert_eq!(restart_backoff_ns(1), 100_000_000);
        assert_eq!(restart_backoff_ns(2), 200_000_000);
        assert_eq!(restart_backoff_ns(6), 3_200_000_000);
        assert_eq!(restart_backoff_ns(7), RESTART_BACKOFF_MAX_NS);
        assert_eq!(restart_backoff_ns(u32::MAX), RESTART_BACKOFF_MAX_NS);
    }

    #[test]
    fn a_failure_restarts_up_to_the_limit_then_stops_the_group_or_goes_on_without_it() {
        use AfterFailure::*;
        let on = RestartPolicy::OnFailure;
        assert_eq!(
            after_failure(on, 0, 3, false),
            Restart {
                n: 1,
                wait_ns: 100_000_000
            }
        );
        assert_eq!(
            after_failure(on, 2, 3, false),
            Restart {
                n: 3,
                wait_ns: 400_000_000
            }
        );
        assert_eq!(after_failure(on, 3, 3, false), Stop);
        assert_eq!(after_failure(on, 3, 3, true), GoOn);
        assert_eq!(after_failure(RestartPolicy::Never, 0, 3, false), Stop);
        assert_eq!(after_failure(RestartPolicy::Never, 0, 3, true), GoOn);
    }

    #[test]
    fn a_stall_kills_a_restartable_member_else_follows_the_groups_on_stall() {
        let on = RestartPolicy::OnFailure;
        let never = RestartPolicy::Never;
        assert_eq!(on_stall(on, 0, 1, OnStall::Stop), StallAction::Kill);
        assert_eq!(on_stall(on, 1, 1, OnStall::Stop), StallAction::StopGroup);
        assert_eq!(on_stall(never, 0, 5, OnStall::Stop), StallAction::StopGroup);
        assert_eq!(on_stall(never, 0, 5, OnStall::Report), StallAction::Record);
    }
}
