//! [`SimNode`]: the simulated robot as a node of the group, and its clock master.
//!
//! * lockstep: publishes the state of tick k, waits for the joint command of tick k, steps,
//!   publishes tick k+1. Without a command it re-publishes the current state every
//!   [`RESEND_NS`] (time stands still) and, past [`CONNECT_AFTER_NS`], hands late subscribers
//!   the topic's history.
//! * realtime: each 1 ms period applies the newest command and steps. When no command came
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

/// Lockstep: after this long without the command, hand the state to newly connected
/// subscribers (topic history), ns (chosen here: beyond the ~2 µs hand-over and the servo's
/// compute, so the fast path never pays for it).
pub const CONNECT_AFTER_NS: u64 = 1_000_000;

/// Queue length of the sim's inputs, samples (chosen here: a few ms of commands).
pub const INPUT_DEPTH: usize = 64;

/// The simulated robot as a node (see the module docs).
pub struct SimNode {
    sim: Sim,
    state: SensorState,
    /// Ticks stepped in this run, across resets (every stream stays monotonic).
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
    out_of_order: u64,
}

impl SimNode {
    /// A node around `sim`, stopping after `duration_s` of robot time (`None`: when stopped).
    pub fn new(sim: Sim, duration_s: Option<f64>) -> Self {
        let total_ticks = duration_s.map_or(u64::MAX, |d| (d / sim.config().dt).round() as u64);
        Self {
            state: sim.state(),
            sim,
            ticks: 0,
            total_ticks,
            act: Actuation::default(),
            started: false,
            awaiting: false,
            sent_ns: 0,
            last_seen_cmd_tick: 0,
            late: 0,
            waits: 0,
            out_of_order: 0,
        }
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
        let mut reset = false;
        while let Some(c) = bus.receive::<SimControl>()? {
            if let Some(s) = self.sim.apply_control(&c).map_err(NodeError::other)? {
                self.state = s;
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
                // No servo: time stands still; keep the state visible.
                self.take_requests(bus)?;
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
        self.ticks += 1 + cx.skipped;
        self.sent_ns = bus.publish(self.act.flagged(self.state), self.ticks)?;
        self.waits += u64::from(self.act.have_cmd);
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
        Ports::new()
            .input::<JointCommand>(INPUT_DEPTH)
            .input::<SimControl>(INPUT_DEPTH)
            .input::<EStop>(INPUT_DEPTH)
            .output::<SensorState>()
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
            ("late_commands", self.late),
            ("command_waits", self.waits),
            ("out_of_order_commands", self.out_of_order),
            ("missed_commands", bus.missed::<JointCommand>()),
        ]
    }

    fn paced(&self) -> bool {
        true
    }

    fn finish(&mut self) -> Result<Option<String>, NodeError> {
        Ok(Some(format!(
            "{} ticks, robot time {:.3} s, {} commands rejected",
            self.ticks,
            self.state.time_s,
            self.sim.rejected_commands()
        )))
    }

    fn fork(&self) -> Option<Box<dyn Node>> {
        let sim = self.sim.fork_for_reset().ok()?;
        Some(Box::new(SimNode {
            sim,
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
