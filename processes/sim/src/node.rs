//! [`SimNode`]: the simulated robot as a node of the group, and its clock master.
//!
//! * lockstep: publishes the state of tick k, waits for the joint command of tick k, steps,
//!   publishes tick k+1. Without a command it re-publishes the current state every
//!   [`RESEND_NS`] (time stands still) and, past [`CONNECT_AFTER_NS`], hands late subscribers
//!   the topic's history.
//! * realtime: each 1 ms period applies the newest command and steps, one tick per step: a
//!   period the loop overran is skipped and counted (`skipped_periods`), so robot time
//!   (`tick × dt`) is the physics' time in both modes. When no command came
//!   for `HOLD_AFTER_TICKS`, the robot is held passively ([`Actuation`]). After each step
//!   the runner waits up to [`CMD_WAIT_NS`] for that tick's command: its arrival is the
//!   tick-to-command latency.
//!
//! Both modes honour the `estop` topic as the hardware bridge does (latched until released:
//! damping only, the state flagged `ESTOP`), and `sim_control` resets replace the next step.

use cb_physics::{Actuation, Sim, CMD_WAIT_NS, ESTOP_KD, RESEND_NS};
use cb_runtime::node::{
    Activity, Answer, Answered, Bus, Node, NodeError, Ports, StepContext, Timing,
};
use cb_runtime::Mode;
use cb_shm_types::{EStop, JointCommand, SensorState, SimControl};
use std::sync::mpsc::{sync_channel, Receiver, RecvTimeoutError, SyncSender};

/// Lockstep: after this long without the command, hand the state to newly connected
/// subscribers (topic history), ns (chosen here: beyond the ~2 µs hand-over and the servo's
/// compute, so the fast path never pays for it).
pub const CONNECT_AFTER_NS: u64 = 1_000_000;

/// Builds reset worlds on a helper thread, off the realtime tick: the loop hands it a request
/// and, ticks later, takes the built world; the world it replaces goes back to the helper to
/// be dropped there. Sending and taking move values through bounded channels whose buffers
/// exist from the start: the loop neither allocates nor frees for a reset.
struct Rebuilder {
    requests: SyncSender<(f64, u64)>,
    built: Receiver<Result<Sim, cb_physics::SimError>>,
    trash: SyncSender<Sim>,
    pending: bool,
}

impl Rebuilder {
    fn start(model: cb_physics::Model, cfg: cb_physics::SimConfig) -> Self {
        let (requests, jobs) = sync_channel::<(f64, u64)>(1);
        let (done, built) = sync_channel(1);
        let (trash, old) = sync_channel::<Sim>(2);
        std::thread::Builder::new()
            .name("sim-rebuild".into())
            .spawn(move || loop {
                // The old worlds are dropped here, between builds.
                while old.try_recv().is_ok() {}
                match jobs.recv_timeout(std::time::Duration::from_millis(50)) {
                    Ok((p, seed)) => {
                        if done.send(Sim::reset_world(&model, &cfg, p, seed)).is_err() {
                            return;
                        }
                    }
                    Err(RecvTimeoutError::Timeout) => {}
                    Err(RecvTimeoutError::Disconnected) => return,
                }
            })
            .map_or_else(
                |_| Self::unavailable(),
                |_| Self {
                    requests,
                    built,
                    trash,
                    pending: false,
                },
            )
    }

    /// A rebuilder whose thread could not start: requests fail, and the node resets in line.
    fn unavailable() -> Self {
        let (requests, _) = sync_channel(1);
        let (_, built) = sync_channel(1);
        let (trash, _) = sync_channel(1);
        Self {
            requests,
            built,
            trash,
            pending: false,
        }
    }
}

/// The simulated robot as a node (see the module docs).
pub struct SimNode {
    sim: Sim,
    /// Realtime: resets built off the tick ([`SimNode::with_background_resets`]).
    rebuilder: Option<Rebuilder>,
    /// Resets asked for while one was being built (dropped: a trial's end asks once).
    resets_dropped: u64,
    state: SensorState,
    /// Ticks of this run, across resets (every stream stays monotonic): one per physics step
    /// (a reset takes the place of one), so robot time is `ticks × dt` in both modes.
    ticks: u64,
    total_ticks: u64,
    act: Actuation,
    started: bool,
    // Realtime: the answer the runner waits for.
    awaiting: bool,
    sent_ns: u64,
    last_seen_cmd_tick: u64,
    late: u64,
    waits: u64,
    /// Realtime periods stepped.
    steps: u64,
    /// Realtime periods overrun and skipped: robot time stood still for them (the tick counts
    /// steps, not wall-clock periods).
    skipped_periods: u64,
    out_of_order: u64,
}

impl SimNode {
    /// A node around `sim`, stopping after `duration_s` of robot time (`None`: when stopped).
    /// Built by [`crate::member::node`], which makes the mode's choices.
    pub(crate) fn new(sim: Sim, duration_s: Option<f64>) -> Self {
        let total_ticks = duration_s.map_or(u64::MAX, |d| (d / sim.config().dt).round() as u64);
        Self {
            state: sim.state(),
            sim,
            rebuilder: None,
            resets_dropped: 0,
            ticks: 0,
            total_ticks,
            act: Actuation::default(),
            started: false,
            awaiting: false,
            sent_ns: 0,
            last_seen_cmd_tick: 0,
            late: 0,
            waits: 0,
            steps: 0,
            skipped_periods: 0,
            out_of_order: 0,
        }
    }

    /// Builds reset worlds on a helper thread instead of inside the tick that carries the
    /// request (for realtime: a rebuild takes a few ms, several periods). The reset then lands
    /// at the first tick after the world is built, the old world stepping on meanwhile; the
    /// reset state is the same. Lockstep keeps resets in line (the tick is the request's in
    /// every run, which reproducibility needs).
    pub(crate) fn with_background_resets(mut self) -> Self {
        self.rebuilder = Some(Rebuilder::start(
            self.sim.model().clone(),
            self.sim.config().clone(),
        ));
        self
    }

    /// The simulation.
    pub fn sim(&self) -> &Sim {
        &self.sim
    }

    /// The latest state.
    pub fn state(&self) -> &SensorState {
        &self.state
    }

    /// Ticks stepped in this run.
    pub fn ticks(&self) -> u64 {
        self.ticks
    }

    /// Drains the e-stop and control topics; a reset's state replaces `state`. True when a
    /// reset happened.
    fn take_requests(&mut self, bus: &mut dyn Bus) -> Result<bool, NodeError> {
        while let Some(e) = bus.receive::<EStop>()? {
            self.act.estop_request(&e);
        }
        if cb_runtime::signals::take_estop_request() {
            // The e-stop's second path (`cb estop` without shared memory), as a request.
            let mut e = EStop::default();
            e.engage = cb_shm_types::estop_command::ENGAGE;
            self.act.estop_request(&e);
        }
        let mut reset = false;
        while let Some(c) = bus.receive::<SimControl>()? {
            match (self.rebuilder.as_mut(), Sim::reset_request(&c)) {
                (Some(rb), Some(_)) if rb.pending => self.resets_dropped += 1,
                (Some(rb), Some(req)) if rb.requests.try_send(req).is_ok() => rb.pending = true,
                // No helper (lockstep, in-process, or its thread is gone): in line.
                _ => {
                    if let Some(s) = self.sim.apply_control(&c).map_err(NodeError::other)? {
                        self.state = s;
                        reset = true;
                    }
                }
            }
        }
        // A world built off the tick takes over at this tick.
        if let Some(rb) = self.rebuilder.as_mut().filter(|rb| rb.pending) {
            if let Ok(built) = rb.built.try_recv() {
                rb.pending = false;
                let mut fresh = built.map_err(NodeError::other)?;
                fresh.adopt_counters(&self.sim);
                let old = std::mem::replace(&mut self.sim, fresh);
                // Dropped on the helper thread; if its queue is full, here.
                let _ = rb.trash.try_send(old);
                self.state = self.sim.state();
                reset = true;
            }
        }
        Ok(reset)
    }

    fn lockstep(&mut self, cx: &StepContext, bus: &mut dyn Bus) -> Result<Activity, NodeError> {
        if !self.started {
            self.started = true;
            bus.publish(self.act.flagged(self.state), self.ticks)?;
            return Ok(Activity::Active);
        }
        if self.ticks >= self.total_ticks {
            return Ok(Activity::Done);
        }
        let mut cmd = None;
        while let Some(c) = bus.receive::<JointCommand>()? {
            if c.header.tick == self.ticks {
                cmd = Some(c);
                break;
            }
        }
        match cmd {
            Some(c) => {
                // The e-stop first, then a reset (it replaces the step), else the command.
                if !self.take_requests(bus)? {
                    let t = if self.act.estop {
                        Sim::damping_torque(&self.state, ESTOP_KD)
                    } else {
                        c.torque
                    };
                    self.state = self.sim.step(&t);
                }
                self.ticks += 1;
                bus.publish(self.act.flagged(self.state), self.ticks)?;
                Ok(Activity::Active)
            }
            None if cx.idle_ns > RESEND_NS => {
                // No servo: time stands still; keep the state visible. A reset meanwhile is a
                // new tick, as on the fast path: the servo takes a re-sent tick for one it has
                // answered and re-sends that answer, which would drive the fresh world for a
                // tick with a command computed before the reset.
                if self.take_requests(bus)? {
                    self.ticks += 1;
                }
                bus.publish(self.act.flagged(self.state), self.ticks)?;
                Ok(Activity::Active)
            }
            None => {
                if cx.idle_ns > CONNECT_AFTER_NS {
                    // Past the fast hand-over: a servo that subscribed after this state was
                    // sent gets it from the topic's history now.
                    bus.refresh()?;
                }
                Ok(Activity::Idle)
            }
        }
    }

    fn realtime(&mut self, cx: &StepContext, bus: &mut dyn Bus) -> Result<Activity, NodeError> {
        if self.awaiting && self.act.have_cmd {
            self.late += 1;
        }
        self.awaiting = false;
        // A command that came after last period's wait window still applies now.
        if let Some(c) = bus.latest::<JointCommand>()? {
            if c.header.tick >= self.last_seen_cmd_tick {
                self.act.command(c.torque, self.ticks);
            }
        }
        if !self.take_requests(bus)? {
            let t = self.act.torque(&self.sim, &self.state, self.ticks);
            self.state = self.sim.step(&t);
        }
        // One tick per step: a period the loop overran is skipped, not stepped, and counted
        // apart, so `tick × dt` stays the physics' time.
        self.ticks += 1;
        self.skipped_periods += cx.skipped;
        self.sent_ns = bus.publish(self.act.flagged(self.state), self.ticks)?;
        self.waits += u64::from(self.act.have_cmd);
        self.steps += 1;
        self.awaiting = true;
        Ok(if self.ticks >= self.total_ticks {
            Activity::Done
        } else {
            Activity::Active
        })
    }
}

impl Node for SimNode {
    fn ports(&self) -> Ports {
        cb_locomotion::robot::robot_source_ports()
    }

    fn step(&mut self, cx: &StepContext, bus: &mut dyn Bus) -> Result<Activity, NodeError> {
        match cx.mode {
            Mode::Lockstep => self.lockstep(cx, bus),
            Mode::Realtime => self.realtime(cx, bus),
        }
    }

    fn timing(&self, _mode: Mode) -> Timing {
        Timing::Periodic {
            period_ns: (self.sim.config().dt * 1e9).round() as u64,
            follow: None,
            answer: Some(Answer {
                wait_ns: CMD_WAIT_NS,
                histograms: ["tick_to_cmd", "command_ipc"],
            }),
        }
    }

    fn expects_answer(&self) -> bool {
        // Until a servo has answered once, poll once instead of waiting.
        self.awaiting && self.act.have_cmd
    }

    fn poll_answer(&mut self, bus: &mut dyn Bus) -> Option<Answered> {
        match bus.receive::<JointCommand>() {
            Ok(Some(c)) if c.header.tick == self.ticks => {
                self.last_seen_cmd_tick = c.header.tick;
                // Applied at the next step.
                self.act.command(c.torque, self.ticks);
                self.awaiting = false;
                Some(Answered {
                    sent_ns: self.sent_ns,
                    answer_ns: c.header.stamp_ns,
                })
            }
            Ok(Some(c)) => {
                if c.header.tick < self.last_seen_cmd_tick {
                    self.out_of_order += 1;
                }
                self.last_seen_cmd_tick = self.last_seen_cmd_tick.max(c.header.tick);
                None
            }
            _ => None,
        }
    }

    fn progress(&self) -> u64 {
        self.ticks
    }

    fn counters(&self, bus: &dyn Bus) -> Vec<(&'static str, u64)> {
        vec![
            ("ticks", self.ticks),
            // Read at the end of the run: a last wait still open (the run ended before its
            // answer came) is late too, so timed + late covers every wait.
            (
                "late_commands",
                self.late + u64::from(self.awaiting && self.act.have_cmd),
            ),
            ("command_waits", self.waits),
            ("realtime_steps", self.steps),
            ("skipped_periods", self.skipped_periods),
            ("out_of_order_commands", self.out_of_order),
            ("missed_commands", bus.missed::<JointCommand>()),
        ]
    }

    fn paced(&self) -> bool {
        true
    }

    fn finish(&mut self) -> Result<Option<String>, NodeError> {
        Ok(Some(format!(
            "{} ticks, {:.3} s of robot time since the last reset, {} commands rejected{}",
            self.ticks,
            self.state.time_s,
            self.sim.rejected_commands(),
            if self.resets_dropped > 0 {
                format!(
                    ", {} resets dropped (asked while one was being built)",
                    self.resets_dropped
                )
            } else {
                String::new()
            }
        )))
    }

    fn fork(&self) -> Option<Box<dyn Node>> {
        let sim = self.sim.fork_for_reset().ok()?;
        Some(Box::new(SimNode {
            sim,
            // A fork runs in one process, in lockstep: resets in line.
            rebuilder: None,
            resets_dropped: self.resets_dropped,
            state: self.state,
            ticks: self.ticks,
            total_ticks: self.total_ticks,
            act: self.act,
            started: self.started,
            awaiting: self.awaiting,
            sent_ns: self.sent_ns,
            last_seen_cmd_tick: self.last_seen_cmd_tick,
            late: self.late,
            waits: self.waits,
            steps: self.steps,
            skipped_periods: self.skipped_periods,
            out_of_order: self.out_of_order,
        }))
    }

    cb_runtime::node_downcast!();
}

#[cfg(test)]
mod tests {
    use super::*;
    use cb_physics::HOLD_AFTER_TICKS;
    use cb_shm_types::{estop_command, sensor_flags, N_JOINTS};

    #[test]
    fn a_reset_built_off_the_tick_lands_later_with_the_same_state_as_one_in_line() {
        use cb_runtime::inprocess::ReplayBus;
        let mut c = SimControl::default();
        c.command = cb_shm_types::sim_command::RESET;
        c.seed = 77;
        c.perturbation = 0.01;
        // In line (lockstep's way): the reset is the state of the very next take.
        let mut inline = SimNode::new(Sim::default_robot().unwrap(), None);
        let mut bus = ReplayBus::for_node(&inline, 1);
        bus.feed(c);
        assert!(inline.take_requests(&mut bus).unwrap());
        // Off the tick: nothing at first; the built world takes over a few ms later.
        let mut bg = SimNode::new(Sim::default_robot().unwrap(), None).with_background_resets();
        let mut bus = ReplayBus::for_node(&bg, 1);
        bus.feed(c);
        let t0 = std::time::Instant::now();
        let mut polls = 0;
        while !bg.take_requests(&mut bus).unwrap() {
            polls += 1;
            assert!(t0.elapsed().as_secs() < 10, "the reset never landed");
            std::thread::sleep(std::time::Duration::from_micros(200));
        }
        eprintln!(
            "background reset landed after {polls} polls, {:.1} ms",
            t0.elapsed().as_secs_f64() * 1e3
        );
        let (a, b) = (inline.state(), bg.state());
        assert_eq!(a.reset_count, 1);
        assert_eq!(b.reset_count, 1);
        assert_eq!(a.joint_pos, b.joint_pos);
        assert_eq!(a.base_pos, b.base_pos);
        // While one is being built, a second request is dropped and counted.
        bus.feed(c);
        bus.feed(c);
        while !bg.take_requests(&mut bus).unwrap() {
            std::thread::sleep(std::time::Duration::from_micros(200));
        }
        assert_eq!(bg.state().reset_count, 2);
        assert_eq!(bg.resets_dropped, 1);
    }

    #[test]
    fn the_robot_gets_the_command_then_the_hold_when_commands_stop_and_damping_under_the_estop() {
        let sim = Sim::default_robot().unwrap();
        let mut s = sim.state();
        s.joint_vel = [0.5; N_JOINTS];
        s.joint_pos[0] += 0.1;
        let mut a = Actuation::default();
        // No command yet: the passive hold.
        assert_eq!(a.torque(&sim, &s, 0), sim.hold_torque(&s));
        a.command([7.0; N_JOINTS], 100);
        assert_eq!(a.torque(&sim, &s, 100 + HOLD_AFTER_TICKS), [7.0; N_JOINTS]);
        // Commands stopped for longer than the hold delay: the hold again.
        assert_eq!(
            a.torque(&sim, &s, 101 + HOLD_AFTER_TICKS),
            sim.hold_torque(&s)
        );
        let mut e = EStop::default();
        e.engage = estop_command::ENGAGE;
        a.estop_request(&e);
        assert_eq!(a.torque(&sim, &s, 100), Sim::damping_torque(&s, ESTOP_KD));
        assert_ne!(a.flagged(s).flags & sensor_flags::ESTOP, 0);
        e.engage = estop_command::RELEASE;
        a.estop_request(&e);
        assert_eq!(a.torque(&sim, &s, 100), [7.0; N_JOINTS]);
        assert_eq!(a.flagged(s).flags & sensor_flags::ESTOP, 0);
    }
}
