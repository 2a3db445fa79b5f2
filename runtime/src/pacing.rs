//! Lockstep pacing by the recorders: a logger starved of CPU slows a lockstep run instead of
//! losing samples.
//!
//! Every topic's subscription of a logger holds a fixed buffer (4096 samples of a 1 kHz
//! topic) and publishers never wait for it (safe overflow). In realtime that is the right
//! trade: the loop's timing comes first. In lockstep, time is the simulation's to choose, and
//! a run at 5–10x real time on a small, busy machine can outrun the logger and lose samples
//! from a log the user asked to be complete.
//!
//! So:
//! * each recorder reports with a [`ProgressReporter`] (topic `recorder`,
//!   [`RecorderProgress`]), about every [`REPORT_INTERVAL_NS`], the clock master's tick up to
//!   which it has emptied every subscription (always: it costs little, and the log then shows
//!   the recorder's lag);
//! * in lockstep only, the clock master asks its [`PacingGate`] before it publishes a tick, and
//!   waits (yielding the core to the recorder) while that tick is more than
//!   [`RECORDER_MAX_LAG_TICKS`] ahead of a live recorder.
//!
//! A recorder that sends [`recorder_state::FINISHED`] is no longer waited for; one that has
//! not reported for the stall limit ([`STALL_NS`] unless set) while the clock master waits on
//! it (killed, stopped) is given up, and named by [`PacingGate::take_given_up`]. Nothing here
//! allocates after construction.

use crate::clock::monotonic_ns;
use crate::ipc::{GroupContext, IpcError, Publisher, Subscriber};
use cb_shm_types::{
    encode_name, recorder_state, Payload, RecorderProgress, NAME_LEN, RECORDER_MAX_LAG_TICKS,
};

/// `CB_PACING_STALL_MS` is not a positive whole number of ms.
#[derive(Debug, thiserror::Error)]
#[error("CB_PACING_STALL_MS: `{0}` is not a positive number of ms")]
pub struct BadStallLimit(pub String);

/// The stall limit for this process, ns: `CB_PACING_STALL_MS` (ms; the supervisor sets it
/// from the member's launch key `pacing_stall_ms`) when set, else [`STALL_NS`]. Read it before joining the group, so a bad value fails before any resource
/// is made.
pub fn stall_ns_from_env() -> Result<u64, BadStallLimit> {
    match std::env::var("CB_PACING_STALL_MS") {
        Err(_) => Ok(STALL_NS),
        Ok(v) => match v.trim().parse::<u64>() {
            Ok(ms) if ms > 0 => ms.checked_mul(1_000_000).ok_or(BadStallLimit(v)),
            _ => Err(BadStallLimit(v)),
        },
    }
}

/// How often a recorder reports, ns (chosen here: 100 Hz puts at most ~100 ticks of a 10x
/// lockstep run between the recorder's state and its report, far inside the lag allowed).
pub const REPORT_INTERVAL_NS: u64 = 10_000_000;

/// A recorder silent this long while the clock master waits on it is given up, ns (chosen
/// here: 500 missed reports is a dead process, not a slow or briefly stopped one; a lockstep
/// group is a simulation, so waiting costs only wall time, and a logger paused for 2 s loses
/// nothing). The environment variable `CB_PACING_STALL_MS` overrides it per member
/// ([`stall_ns_from_env`]).
pub const STALL_NS: u64 = 5_000_000_000;

/// Most recorders a [`PacingGate`] tracks at once (chosen here; more are not waited for).
pub const MAX_RECORDERS: usize = 8;

/// The recorder side: publishes how far this recorder has drained the group.
pub struct ProgressReporter {
    publisher: Publisher<RecorderProgress>,
    report: RecorderProgress,
    next_ns: u64,
}

impl ProgressReporter {
    /// A reporter for the member behind `ctx`.
    pub fn new(ctx: &GroupContext) -> Result<Self, IpcError> {
        let mut report = RecorderProgress::default();
        report.member = encode_name(ctx.member());
        report.pid = std::process::id();
        report.state = recorder_state::RECORDING;
        Ok(Self {
            publisher: ctx.publisher()?,
            report,
            next_ns: 0,
        })
    }

    /// Reports `drained_tick` if [`REPORT_INTERVAL_NS`] has passed since the last report.
    /// `drained_tick`: every sample published before the clock master's state of that tick is
    /// out of this recorder's subscriptions. Cheap to call every poll.
    pub fn report(&mut self, drained_tick: u64) -> Result<(), IpcError> {
        let now = monotonic_ns();
        if now >= self.next_ns {
            self.next_ns = now + REPORT_INTERVAL_NS;
            self.report.drained_tick = drained_tick;
            self.publisher.publish(self.report, drained_tick)?;
        }
        Ok(())
    }

    /// Says this recorder is done: clock masters stop waiting for it.
    pub fn finish(&mut self) -> Result<(), IpcError> {
        self.report.state = recorder_state::FINISHED;
        self.publisher
            .publish(self.report, self.report.drained_tick)?;
        Ok(())
    }
}

/// One tracked recorder.
#[derive(Debug, Clone, Copy)]
struct Slot {
    origin: u128,
    drained_tick: u64,
    /// When its last report came, ns (`CLOCK_MONOTONIC`).
    heard_ns: u64,
    member: [u8; NAME_LEN],
    pid: u32,
}

/// A recorder the gate stopped waiting for: it was silent for the gate's stall limit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GivenUp {
    /// Its node name, UTF-8, zero padded.
    pub member: [u8; NAME_LEN],
    /// Its process id.
    pub pid: u32,
    /// The last tick it said it had drained.
    pub drained_tick: u64,
}

/// The clock master's side: tells whether a tick may be published.
pub struct PacingGate {
    sub: Subscriber<RecorderProgress>,
    slots: [Option<Slot>; MAX_RECORDERS],
    stall_ns: u64,
    given_up: Option<GivenUp>,
    given_up_count: u64,
    waits: u64,
    waited_ns: u64,
}

impl PacingGate {
    /// A gate subscribed to the recorders of the group behind `ctx`.
    pub fn new(ctx: &GroupContext) -> Result<Self, IpcError> {
        Ok(Self {
            sub: ctx.subscriber(RecorderProgress::BUFFER)?,
            slots: [None; MAX_RECORDERS],
            stall_ns: STALL_NS,
            given_up: None,
            given_up_count: 0,
            waits: 0,
            waited_ns: 0,
        })
    }

    /// The same gate giving a silent recorder up after `stall_ns` instead of [`STALL_NS`].
    pub fn with_stall_ns(mut self, stall_ns: u64) -> Self {
        self.stall_ns = stall_ns;
        self
    }

    /// The stall limit, ns.
    pub fn stall_ns(&self) -> u64 {
        self.stall_ns
    }

    /// Takes in the reports that came, then says whether `tick` may be published now: true
    /// unless it is more than [`RECORDER_MAX_LAG_TICKS`] ahead of a live recorder. A recorder
    /// silent for the stall limit ([`STALL_NS`] by default) at that point is given up (see [`take_given_up`](Self::take_given_up)).
    pub fn may_publish(&mut self, tick: u64) -> Result<bool, IpcError> {
        let now = monotonic_ns();
        self.take_reports(now)?;
        let mut ok = true;
        for slot in self.slots.iter_mut() {
            let Some(s) = slot else { continue };
            if tick <= s.drained_tick + RECORDER_MAX_LAG_TICKS {
                continue;
            }
            if now.saturating_sub(s.heard_ns) > self.stall_ns {
                self.given_up = Some(GivenUp {
                    member: s.member,
                    pid: s.pid,
                    drained_tick: s.drained_tick,
                });
                self.given_up_count += 1;
                *slot = None;
            } else {
                ok = false;
            }
        }
        Ok(ok)
    }

    /// Waits (spin, yield, nap by `policy`) until [`may_publish`](Self::may_publish) says
    /// yes or `give_up` does; counts the waits. Returns false only for `give_up`.
    pub fn wait(
        &mut self,
        tick: u64,
        policy: &crate::lockstep::WaitPolicy,
        mut give_up: impl FnMut() -> bool,
    ) -> Result<bool, IpcError> {
        if self.may_publish(tick)? {
            return Ok(true);
        }
        self.waits += 1;
        let t0 = monotonic_ns();
        let mut error = None;
        let done = crate::lockstep::wait_for(
            policy,
            || match self.may_publish(tick) {
                Ok(true) => Some(()),
                Ok(false) => None,
                Err(e) => {
                    error = Some(e);
                    Some(())
                }
            },
            |_| give_up(),
        );
        self.waited_ns += monotonic_ns() - t0;
        match error {
            Some(e) => Err(e),
            None => Ok(done.is_some()),
        }
    }

    /// The last recorder given up since the previous call, if any.
    pub fn take_given_up(&mut self) -> Option<GivenUp> {
        self.given_up.take()
    }

    /// Recorders given up so far.
    pub fn given_up_count(&self) -> u64 {
        self.given_up_count
    }

    /// Ticks at which the clock master had to wait for a recorder.
    pub fn waits(&self) -> u64 {
        self.waits
    }

    /// Wall time spent waiting for recorders, ns.
    pub fn waited_ns(&self) -> u64 {
        self.waited_ns
    }

    /// Recorders being waited for now.
    pub fn live_recorders(&self) -> usize {
        self.slots.iter().flatten().count()
    }

    fn take_reports(&mut self, now: u64) -> Result<(), IpcError> {
        while let Some((r, origin)) = self.sub.receive_with_origin()? {
            let at = self
                .slots
                .iter()
                .position(|s| s.is_some_and(|s| s.origin == origin));
            if r.state == recorder_state::FINISHED {
                if let Some(i) = at {
                    self.slots[i] = None;
                }
                continue;
            }
            let slot = Slot {
                origin,
                drained_tick: r.drained_tick,
                heard_ns: now,
                member: r.member,
                pid: r.pid,
            };
            // A recorder beyond MAX_RECORDERS is not waited for.
            if let Some(i) = at.or_else(|| self.slots.iter().position(Option::is_none)) {
                self.slots[i] = Some(slot);
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::domain::ScratchDomain;

    /// The nodes of a test group, closed before its domain goes.
    struct Held(
        #[allow(dead_code)] [GroupContext; 2],
        #[allow(dead_code)] ScratchDomain,
    );

    /// A clock master's gate and a recorder's reporter in a group of their own (the contexts
    /// are returned to keep the nodes alive).
    fn gate_and_reporter(tag: &str) -> (Held, PacingGate, ProgressReporter) {
        let g = format!("u{}{tag}", std::process::id());
        let d = ScratchDomain::new(&g).unwrap();
        let master = GroupContext::new(&g, "sim", &d).unwrap();
        let recorder = GroupContext::new(&g, "logger", &d).unwrap();
        let gate = PacingGate::new(&master).unwrap();
        let rep = ProgressReporter::new(&recorder).unwrap();
        (Held([master, recorder], d), gate, rep)
    }

    #[test]
    fn the_gate_holds_a_tick_too_far_ahead_of_a_live_recorder_and_frees_it_when_finished() {
        let (_ctx, mut gate, mut rep) = gate_and_reporter("pace");
        // No report yet: every tick may go.
        assert!(gate.may_publish(1_000_000).unwrap());
        rep.report(100).unwrap();
        assert!(gate.may_publish(100 + RECORDER_MAX_LAG_TICKS).unwrap());
        assert!(!gate.may_publish(101 + RECORDER_MAX_LAG_TICKS).unwrap());
        assert_eq!(gate.live_recorders(), 1);
        // Reports inside the interval are not sent; the next one after it frees the tick.
        rep.report(5_000).unwrap();
        assert!(!gate.may_publish(101 + RECORDER_MAX_LAG_TICKS).unwrap());
        std::thread::sleep(std::time::Duration::from_nanos(REPORT_INTERVAL_NS));
        rep.report(5_000).unwrap();
        assert!(gate.may_publish(5_000 + RECORDER_MAX_LAG_TICKS).unwrap());
        rep.finish().unwrap();
        assert!(gate.may_publish(1_000_000).unwrap());
        assert_eq!(gate.live_recorders(), 0);
        assert_eq!(gate.given_up_count(), 0);
    }

    #[test]
    fn a_silent_recorder_is_given_up_after_the_stall_limit() {
        let (_ctx, gate, mut rep) = gate_and_reporter("stall");
        let stall_ns = STALL_NS / 10;
        let mut gate = gate.with_stall_ns(stall_ns);
        rep.report(7).unwrap();
        let tick = 8 + RECORDER_MAX_LAG_TICKS;
        let policy = crate::lockstep::WaitPolicy::default();
        let t0 = monotonic_ns();
        assert!(gate.wait(tick, &policy, || false).unwrap());
        let waited = monotonic_ns() - t0;
        assert!(waited >= stall_ns, "given up after {waited} ns");
        let g = gate.take_given_up().expect("named");
        assert_eq!(cb_shm_types::decode_name(&g.member), "logger");
        assert_eq!((g.pid, g.drained_tick), (std::process::id(), 7));
        assert_eq!(gate.given_up_count(), 1);
        assert_eq!(gate.waits(), 1);
        // The report was taken in just before the wait began.
        assert!(gate.waited_ns() + 1_000_000 >= stall_ns);
        assert!(gate.take_given_up().is_none());
    }
}
