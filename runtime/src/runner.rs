//! Runs one [`Node`] as a member process of a group, over iceoryx2: what every member's
//! `main.rs` hands its node to.
//!
//! * **Lockstep**: the node steps whenever it has input; between steps the runner waits
//!   (spin, yield, nap: [`WaitPolicy`]) and steps it at least every
//!   [`LOCKSTEP_IDLE_STEP_NS`] so it can act on time without input (a re-send, a handshake
//!   given up). A paced clock master waits for the group's recorders after each active
//!   step ([`PacingGate`]).
//! * **Realtime**: a [`Timing::Periodic`] node runs an absolute-deadline loop
//!   ([`PeriodicLoop`]), optionally following a publisher's phase and waiting for an answer
//!   (see [`Follow`], [`Answer`]); at exit it writes `latency-<member>.json` into the run
//!   folder. A [`Timing::Event`] node steps on input, napping between polls.
//!
//! Either way the runner sends the heartbeat, publishes loop statistics about once a second,
//! stops at SIGINT/SIGTERM or when the node is [`Activity::Done`], closes the ports, and
//! calls [`Node::finish`]. The hard path neither allocates nor prints.

use crate::clock::monotonic_ns;
use crate::histogram::Histogram;
use crate::ipc::{IpcError, Publisher};
use crate::launch::Mode;
use crate::lockstep::{wait_for, WaitPolicy};
use crate::member::{Heartbeater, MemberEnv};
use crate::node::{
    Activity, Answer, Bus, BusError, Follow, IoxBus, Node, NodeError, StepContext, Timing,
};
use crate::pacing::{stall_ns_from_env, BadStallLimit, PacingGate};
use crate::periodic::{CycleMeter, PeriodicLoop};
use crate::{report, rt, signals};
use cb_shm_types::{decode_name, member_state, LoopStats};

/// The member's heartbeat and loop statistics. A failed publication is counted, never the
/// end of the loop: a controller does not stop because its telemetry could not go out.
struct Telemetry {
    stats: Publisher<LoopStats>,
    hb: Heartbeater,
    /// Publications that failed.
    errors: u64,
    /// The node's main input, whose losses the statistics report.
    main_input: Option<std::any::TypeId>,
}

impl Telemetry {
    /// A heartbeat if its interval has passed.
    #[inline]
    fn beat(&mut self, state: u32, progress: u64, force: bool) {
        if self.hb.beat(state, progress, force).is_err() {
            self.errors += 1;
        }
    }

    /// A heartbeat now.
    fn beat_now(&mut self, state: u32, progress: u64) {
        self.beat(state, progress, true);
    }

    /// Samples lost on the node's main input.
    fn missed(&self, bus: &IoxBus) -> u64 {
        self.main_input.map_or(0, |t| bus.missed_erased(t))
    }

    /// Loop statistics for `tick`, with the node's refusals so far ([`Node::alarms`]).
    #[inline]
    fn stats(&mut self, mut s: LoopStats, node: &dyn Node, tick: u64) {
        node.alarms(&mut |_, n| s.refused += n);
        if self.stats.publish(s, tick).is_err() {
            self.errors += 1;
        }
    }
}

/// Lockstep: the longest a node goes without a step while it has no input, ns (chosen here:
/// short against the 10 ms–10 s timeouts nodes keep, long against a wait's spin and yield).
pub const LOCKSTEP_IDLE_STEP_NS: u64 = 1_000_000;

/// Realtime, soft node: nap between polls of its inputs, ns (chosen here: a soft member
/// answers within 0.1 ms and leaves the cores to the hard loops).
pub const EVENT_NAP_NS: u64 = 100_000;

/// Cycles between two loop-statistics samples (about 1 s at 1 kHz; chosen here).
const STATS_EVERY: u64 = 1000;

/// Errors of a member run.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The shared-memory transport failed (joining the group, a heartbeat, statistics).
    #[error("shared memory: {0}")]
    Ipc(#[from] IpcError),
    /// Opening the node's ports failed.
    #[error("opening the ports: {0}")]
    Ports(#[from] BusError),
    /// `CB_PACING_STALL_MS` is malformed.
    #[error(transparent)]
    Stall(#[from] BadStallLimit),
    /// The node failed.
    #[error(transparent)]
    Node(#[from] NodeError),
    /// The latency report could not be written.
    #[error("writing the latency report: {0}")]
    Report(std::io::Error),
}

/// Runs `node` as the member described by `env` until it is done or asked to stop.
pub fn run_member(env: &MemberEnv, node: &mut dyn Node) -> Result<(), RunError> {
    stop_with_parent();
    let stall_ns = if env.mode == Mode::Lockstep && node.paced() {
        Some(stall_ns_from_env()?)
    } else {
        None
    };
    let rt = rt::configure(env.rt);
    if let Some(w) = rt.warning_line() {
        eprintln!("[{}] {w}", env.member);
    }
    let ctx = env.connect()?;
    let ports = node.ports();
    let mut bus = IoxBus::open(&ctx, &ports)?;
    let mut tm = Telemetry {
        stats: ctx.publisher::<LoopStats>()?,
        hb: Heartbeater::new(&ctx)?,
        errors: 0,
        // The node's first input is its main one (the command of a robot source, the state
        // of a controller): its losses go into the loop statistics.
        main_input: ports
            .decls()
            .iter()
            .find(|d| d.direction == crate::node::Direction::Input)
            .map(|d| d.type_id),
    };
    tm.beat_now(member_state::RUNNING, node.progress());
    let mut pacing = match stall_ns {
        Some(ns) => Some(PacingGate::new(&ctx)?.with_stall_ns(ns)),
        None => None,
    };
    let report = match (env.mode, node.timing(env.mode)) {
        (_, Timing::SelfPaced) => {
            self_paced_loop(env, node, &mut bus, &mut tm)?;
            None
        }
        (
            Mode::Realtime,
            Timing::Periodic {
                period_ns,
                follow,
                answer,
            },
        ) => Some(realtime_loop(
            env, node, &mut bus, &mut tm, &rt, period_ns, follow, answer,
        )?),
        (Mode::Realtime, Timing::Event) => {
            let nap = WaitPolicy {
                spin_ns: 0,
                yield_ns: 0,
                nap_ns: EVENT_NAP_NS,
            };
            event_loop(env, node, &mut bus, &mut tm, nap, None)?;
            None
        }
        (Mode::Lockstep, _) => {
            event_loop(
                env,
                node,
                &mut bus,
                &mut tm,
                WaitPolicy::from_env(),
                pacing.as_mut(),
            )?;
            None
        }
    };
    // Its last outputs, before its ports go: the robot's safe state, where the node has one.
    if let Err(e) = node.stop(&mut bus) {
        eprintln!("[{}] its safe stop failed: {e}", env.member);
    }
    if let Some(p) = &pacing {
        if p.waits() > 0 || p.given_up_count() > 0 {
            eprintln!(
                "[{}] paced by the recorders: waited at {} ticks, {:.3} s in all; gave up on {}",
                env.member,
                p.waits(),
                p.waited_ns() as f64 * 1e-9,
                p.given_up_count()
            );
        }
    }
    if let Some(dir) = &env.out {
        let mut counters = node.counters(&bus);
        let own = node.histograms();
        let has_counters = !counters.is_empty();
        if report.is_some() || !own.is_empty() || has_counters {
            counters.push(("realtime", u64::from(rt.fifo)));
        }
        match &report {
            Some(r) => {
                let mut hs: Vec<(&str, &Histogram)> =
                    r.histograms.iter().map(|(n, h)| (*n, h)).collect();
                hs.extend(own);
                report::write_loop(dir, &env.member, &r.lp, &hs, &counters)
                    .map_err(RunError::Report)?;
            }
            None if !own.is_empty() || has_counters => {
                report::write(dir, &env.member, &own, &counters).map_err(RunError::Report)?;
            }
            None => {}
        }
        let mut alarms = Vec::new();
        node.alarms(&mut |name, n| alarms.push((name, n)));
        if !alarms.is_empty() {
            report::write_alarms(dir, &env.member, &alarms).map_err(RunError::Report)?;
        }
    }
    // The ports go before the node's closing work: peers see it gone (a controller stops waiting
    // for a node that computes its last statistics).
    if tm.errors > 0 {
        eprintln!(
            "[{}] {} heartbeats or loop statistics could not be published (the loop went on)",
            env.member, tm.errors
        );
    }
    drop((bus, tm, pacing));
    if let Some(line) = node.finish()? {
        eprintln!("[{}] {line}", env.member);
    }
    Ok(())
}

/// A member started by a supervisor is asked to stop (SIGTERM) when the supervisor dies, so no
/// hard loop runs on unsupervised (Linux `PR_SET_PDEATHSIG`). A member run by hand (its
/// parent a shell) is asked to stop when that shell goes.
pub fn stop_with_parent() {
    if std::env::var_os("CB_GROUP").is_none() {
        return;
    }
    // SAFETY: prctl with PR_SET_PDEATHSIG takes a signal number and touches no memory.
    unsafe {
        libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
    }
    // The parent may have died before the call: then nobody will send the signal.
    // SAFETY: getppid has no preconditions.
    if unsafe { libc::getppid() } == 1 {
        signals::request_terminate();
    }
}

fn print_notice(env: &MemberEnv, node: &mut dyn Node) {
    if let Some(n) = node.take_notice() {
        eprintln!("[{}] {n}", env.member);
    }
}

/// Steps on input; waits by `policy` in between (see the module docs).
fn event_loop(
    env: &MemberEnv,
    node: &mut dyn Node,
    bus: &mut IoxBus,
    tm: &mut Telemetry,
    policy: WaitPolicy,
    mut pacing: Option<&mut PacingGate>,
) -> Result<(), RunError> {
    let mut meter = CycleMeter::new();
    let mut last_active = monotonic_ns();
    let mut cycles = 0u64;
    while !signals::terminate_requested() {
        let cx = StepContext {
            mode: env.mode,
            idle_ns: monotonic_ns().saturating_sub(last_active),
            skipped: 0,
        };
        meter.start();
        match node.step(&cx, bus)? {
            Activity::Done => break,
            Activity::Active => {
                meter.end();
                last_active = monotonic_ns();
                cycles += 1;
                if let Some(p) = pacing.as_deref_mut() {
                    // Outside the meter: the cycle's cost is the node's, not the logger's.
                    // Beating while it waits: a clock master held back by a slow recorder
                    // is alive, not stalled.
                    let (health, progress) = (node.health(), node.progress());
                    let give_up = || {
                        tm.beat(health, progress, false);
                        signals::terminate_requested()
                    };
                    if !p.wait(progress, &policy, give_up)? {
                        break;
                    }
                    if let Some(g) = p.take_given_up() {
                        eprintln!(
                            "[{}] recorder `{}` (pid {}) silent for {:.1} s at tick {}: no longer waited for",
                            env.member,
                            decode_name(&g.member),
                            g.pid,
                            p.stall_ns() as f64 * 1e-9,
                            g.drained_tick
                        );
                    }
                }
                if cycles.is_multiple_of(STATS_EVERY) {
                    let missed = tm.missed(bus);
                    tm.stats(meter.stats(&env.member, missed), node, node.progress());
                }
            }
            Activity::Idle => {
                let b: &IoxBus = bus;
                wait_for(
                    &policy,
                    || b.any_pending().then_some(()),
                    |waited| waited > LOCKSTEP_IDLE_STEP_NS || signals::terminate_requested(),
                );
            }
        }
        print_notice(env, node);
        tm.beat(node.health(), node.progress(), false);
    }
    let missed = tm.missed(bus);
    tm.stats(meter.stats(&env.member, missed), node, node.progress());
    Ok(())
}

/// Steps a self-paced node back to back (see [`Timing::SelfPaced`]).
fn self_paced_loop(
    env: &MemberEnv,
    node: &mut dyn Node,
    bus: &mut IoxBus,
    tm: &mut Telemetry,
) -> Result<(), RunError> {
    let mut meter = CycleMeter::new();
    let mut cycles = 0u64;
    let cx = StepContext {
        mode: env.mode,
        idle_ns: 0,
        skipped: 0,
    };
    while !signals::terminate_requested() {
        meter.start();
        match node.step(&cx, bus)? {
            Activity::Done => break,
            Activity::Active => {
                meter.end();
                cycles += 1;
                if cycles.is_multiple_of(STATS_EVERY) {
                    let missed = tm.missed(bus);
                    tm.stats(meter.stats(&env.member, missed), node, node.progress());
                }
            }
            Activity::Idle => {}
        }
        print_notice(env, node);
        tm.beat(node.health(), node.progress(), false);
    }
    let missed = tm.missed(bus);
    tm.stats(meter.stats(&env.member, missed), node, node.progress());
    Ok(())
}

/// What a realtime loop leaves for the latency report.
struct LoopReport {
    lp: PeriodicLoop,
    histograms: Vec<(&'static str, Histogram)>,
}

#[allow(clippy::too_many_arguments)]
fn realtime_loop(
    env: &MemberEnv,
    node: &mut dyn Node,
    bus: &mut IoxBus,
    tm: &mut Telemetry,
    rt: &rt::RtStatus,
    period_ns: u64,
    follow: Option<Follow>,
    answer: Option<Answer>,
) -> Result<LoopReport, RunError> {
    // Preallocated before the loop: recording never allocates.
    let mut follow_h = Histogram::new();
    let mut answer_h = [Histogram::new(), Histogram::new()];
    let mut lp = match follow {
        Some(f) => {
            // Phase: the first sample of the followed publisher sets the first deadline.
            let first = loop {
                if signals::terminate_requested() {
                    return Ok(LoopReport {
                        lp: PeriodicLoop::new(period_ns),
                        histograms: Vec::new(),
                    });
                }
                if let Some(stamp) = node.poll_trigger(bus) {
                    break stamp;
                }
                tm.beat(member_state::STARTING, 0, false);
                crate::clock::sleep_ns(200_000);
            };
            PeriodicLoop::starting_at(period_ns, first + period_ns - f.lead_ns.min(period_ns))
        }
        None => PeriodicLoop::new(period_ns),
    };
    let mut cycles = 0u64;
    while !signals::terminate_requested() {
        let w = lp.wait();
        if let Some(f) = follow {
            let got = wait_for(
                &WaitPolicy::realtime(f.wait_ns),
                || node.poll_trigger(bus),
                |_| true,
            );
            lp.begin_compute();
            if let Some(stamp) = got {
                follow_h.record(monotonic_ns().saturating_sub(stamp));
                // Phase lock: the next wake-up `lead` before the next expected publication.
                lp.retarget(
                    stamp + period_ns - f.lead_ns.min(period_ns),
                    f.phase_step_ns,
                );
            }
        }
        let cx = StepContext {
            mode: Mode::Realtime,
            idle_ns: 0,
            skipped: w.skipped,
        };
        let act = node.step(&cx, bus)?;
        lp.end_cycle();
        if let Some(a) = answer {
            // Like a robot controller, wait (briefly) for the answer to this step; its arrival
            // time is the tick-to-command latency.
            let policy = if node.expects_answer() {
                WaitPolicy::realtime(a.wait_ns)
            } else {
                WaitPolicy::poll_once()
            };
            if let Some(got) = wait_for(&policy, || node.poll_answer(bus), |_| true) {
                let now = monotonic_ns();
                answer_h[0].record(now.saturating_sub(got.sent_ns));
                answer_h[1].record(now.saturating_sub(got.answer_ns));
            }
        }
        tm.beat(node.health(), node.progress(), false);
        cycles += 1;
        if cycles.is_multiple_of(STATS_EVERY) {
            tm.stats(
                lp.stats(&env.member, tm.missed(bus), rt.fifo, rt.memory_locked),
                node,
                node.progress(),
            );
        }
        if act == Activity::Done {
            break;
        }
    }
    tm.stats(
        lp.stats(&env.member, tm.missed(bus), rt.fifo, rt.memory_locked),
        node,
        node.progress(),
    );
    let mut histograms = Vec::new();
    if let Some(f) = follow {
        histograms.push((f.histogram, follow_h));
    }
    if let Some(a) = answer {
        for (name, h) in a.histograms.into_iter().zip(answer_h) {
            if !name.is_empty() {
                histograms.push((name, h));
            }
        }
    }
    Ok(LoopReport { lp, histograms })
}
