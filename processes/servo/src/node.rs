//! [`ServoNode`]: the servo as a node of the group.
//!
//! * lockstep: steps on each sensor state and answers it with a joint command. At a Poincaré
//!   section it publishes the section sample and holds the command until the learner (when
//!   one publishes policy commands) has answered that section, at most [`LEARNER_WAIT_NS`]:
//!   the amplitude and any reset land on the same tick in every run. A learner that did not
//!   answer is not waited for again until it speaks.
//! * realtime: follows the sim's phase (the runner wakes it `lead_us` before the sim's
//!   expected publication and waits up to [`SENSOR_WAIT_NS`] for that state), steps at once
//!   and never waits for the learner: it applies the newest policy command it holds.
//!
//! Every tick it also publishes the oscillator state.

use crate::{Servo, ServoOutput, ServoParams};
use cb_runtime::node::{Activity, Bus, Follow, Node, NodeError, Ports, StepContext, Timing};
use cb_runtime::Mode;
use cb_shm_types::{
    member_state, JointCommand, OscillatorState, PolicyCommand, SectionSample, SensorState,
};
use std::path::PathBuf;

/// Realtime: longest wait for the sensor state of a period, ns (chosen here: past it the servo
/// steps on stale data and counts a timeout; five in a row enter safe mode).
pub const SENSOR_WAIT_NS: u64 = 400_000;

/// Lockstep: longest wait for the learner's answer to a section, ns of wall time (chosen here:
/// well above its KDR fit, ~1–2 s, the slowest answer it gives).
pub const LEARNER_WAIT_NS: u64 = 10_000_000_000;

/// Realtime: largest phase correction per cycle, ns (chosen here: follows the sim's phase
/// within a few ms after a start or a hiccup, and ignores a single late publication).
pub const PHASE_STEP_NS: u64 = 20_000;

/// Queue length of the sensor input, samples (chosen here).
pub const SENSOR_DEPTH: usize = 64;
/// Queue length of the policy input, samples (chosen here).
pub const POLICY_DEPTH: usize = 16;

/// The servo's command line (`cb-servo`, and a launch file's `args` for it in one process).
#[derive(Debug, Clone, clap::Args)]
pub struct ServoArgs {
    /// Parameter file (TOML, see assets/params/).
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Built-in defaults when no file is given: `stepping` or `walking`.
    #[arg(long, default_value = "stepping")]
    pub task: String,
    /// Realtime: wake this long before the sim's expected publication and wait for it, µs.
    #[arg(long, default_value_t = 30)]
    pub lead_us: u64,
}

/// Errors of the servo's arguments.
#[derive(Debug, thiserror::Error)]
pub enum ServoArgsError {
    /// The parameter file is bad.
    #[error(transparent)]
    Params(#[from] crate::params::ParamsError),
    /// `--task` names no task.
    #[error("--task {0}: expected `stepping` or `walking`")]
    Task(String),
}

impl ServoArgs {
    /// The parameters these arguments name.
    pub fn params(&self) -> Result<ServoParams, ServoArgsError> {
        match &self.params {
            Some(p) => Ok(ServoParams::load(p)?),
            None => match self.task.as_str() {
                "stepping" => Ok(ServoParams::stepping()),
                "walking" => Ok(ServoParams::walking()),
                t => Err(ServoArgsError::Task(t.into())),
            },
        }
    }
}

/// The servo as a node (see the module docs).
#[derive(Debug, Clone)]
pub struct ServoNode {
    servo: Servo,
    lead_ns: u64,
    /// Steps taken.
    ticks: u64,
    // Lockstep.
    /// The last answer: (tick, output), re-sent when the sim says its tick again.
    last: Option<(u64, ServoOutput)>,
    /// A command held for the learner's answer to the section of its tick.
    held: Option<(u64, JointCommand)>,
    /// The learner did not answer a section: sections no longer wait.
    learner_silent: bool,
    /// A section went on unanswered because no learner was there (a killed one, cleaned
    /// up): until a learner answers, each step hands a (re)started one the newest section
    /// (the topic's history), so it answers now rather than at the next section.
    learner_away: bool,
    notice: Option<String>,
    // Realtime.
    /// The state the runner's wait took, for the next step.
    fresh: Option<SensorState>,
    last_tick: u64,
    timeouts: u64,
    out_of_order: u64,
    /// Oscillator states and section samples that could not be sent.
    telemetry_errors: u64,
}

impl ServoNode {
    /// A node around a servo with `params`, waking `lead_us` before the sim's publication
    /// in realtime. Built by [`crate::member::node`].
    pub(crate) fn new(params: ServoParams, lead_us: u64) -> Self {
        Self {
            servo: Servo::new(params),
            lead_ns: lead_us * 1000,
            ticks: 0,
            last: None,
            held: None,
            learner_silent: false,
            learner_away: false,
            notice: None,
            fresh: None,
            last_tick: 0,
            timeouts: 0,
            out_of_order: 0,
            telemetry_errors: 0,
        }
    }

    /// The servo core.
    pub fn servo(&self) -> &Servo {
        &self.servo
    }

    /// The servo core, mutable.
    pub fn servo_mut(&mut self) -> &mut Servo {
        &mut self.servo
    }

    fn publish(
        &mut self,
        bus: &mut dyn Bus,
        out: &ServoOutput,
        tick: u64,
    ) -> Result<(), NodeError> {
        bus.publish(out.command, tick)?;
        self.telemetry(bus, out, tick);
        Ok(())
    }

    /// The oscillator state and a section sample: a failure to send them is counted, never
    /// the end of the controller (only the command is).
    fn telemetry(&mut self, bus: &mut dyn Bus, out: &ServoOutput, tick: u64) {
        let mut failed = bus.publish(out.oscillator, tick).is_err();
        if let Some(sec) = out.section {
            failed |= bus.publish(sec, tick).is_err();
        }
        self.telemetry_errors += u64::from(failed);
    }

    fn lockstep(&mut self, cx: &StepContext, bus: &mut dyn Bus) -> Result<Activity, NodeError> {
        if let Some((tick, cmd)) = self.held {
            while let Some(p) = bus.receive::<PolicyCommand>()? {
                // The answer to the held section, or a reset asked for from any section: the
                // trial is over and the held section's answer will not come (a restarted
                // learner resumes that way, and skips the sections of the trial it ends).
                let answers = p.header.tick == tick || p.request_reset != 0;
                self.servo.set_policy(p);
                self.learner_silent = false;
                if answers {
                    self.held = None;
                    bus.publish(cmd, tick)?;
                    return Ok(Activity::Active);
                }
            }
            // The learner is gone (its ports were cleaned up), or silent too long.
            let gone = bus.publishers::<PolicyCommand>() == 0;
            if gone || cx.idle_ns > LEARNER_WAIT_NS {
                self.learner_silent = true;
                self.learner_away |= gone;
                self.held = None;
                self.notice = Some(format!(
                    "no answer from the learner to the section at tick {tick} within {:.1} s: not waiting for it again until it speaks",
                    cx.idle_ns as f64 / 1e9
                ));
                bus.publish(cmd, tick)?;
                return Ok(Activity::Active);
            }
            return Ok(Activity::Idle);
        }
        if self.learner_away && bus.publishers::<PolicyCommand>() > 0 {
            bus.refresh()?;
        }
        let Some(s) = bus.receive::<SensorState>()? else {
            return Ok(Activity::Idle);
        };
        let tick = s.header.tick;
        // The sim re-sends a tick it got no answer for: answer it again, unchanged.
        if let Some((t, out)) = &self.last {
            if *t == tick {
                bus.publish(out.command, *t)?;
                return Ok(Activity::Active);
            }
        }
        if let Some(p) = bus.latest::<PolicyCommand>()? {
            self.servo.set_policy(p);
            self.learner_silent = false;
            self.learner_away = false;
        }
        let out = self.servo.step(Some(&s));
        let learners = if out.section.is_some() {
            bus.publishers::<PolicyCommand>()
        } else {
            0
        };
        match out.section {
            // A section holds the tick until the learner has answered, so its amplitude (and
            // a reset it asks for) lands on the same tick in every run: group runs are
            // reproducible.
            Some(_) if !self.learner_silent && learners > 0 => {
                self.telemetry(bus, &out, tick);
                self.held = Some((tick, out.command));
            }
            Some(_) => {
                self.learner_away |= learners == 0;
                self.publish(bus, &out, tick)?;
            }
            None => self.publish(bus, &out, tick)?,
        }
        self.last = Some((tick, out));
        self.ticks += 1;
        Ok(Activity::Active)
    }

    fn realtime(&mut self, cx: &StepContext, bus: &mut dyn Bus) -> Result<Activity, NodeError> {
        let got = self.fresh.take();
        if got.is_none() {
            self.timeouts += 1;
        }
        if let Some(p) = bus.latest::<PolicyCommand>()? {
            self.servo.set_policy(p);
        }
        let out = self.servo.step(got.as_ref());
        // A command answers the newest state the servo has seen (on a timeout: the last one).
        let tick = got.map_or(self.last_tick, |s| s.header.tick);
        self.publish(bus, &out, tick)?;
        self.ticks += 1 + cx.skipped;
        Ok(Activity::Active)
    }
}

impl Node for ServoNode {
    /// The hold: a damping command for the last state (`Servo::stop_command`), so the robot
    /// is damped from the servo's last word on, not left on a gait torque; the sim, the
    /// emulator and a robot then hold on their own when commands stop.
    fn stop(&mut self, bus: &mut dyn Bus) -> Result<(), NodeError> {
        if let Some(c) = self.servo.stop_command() {
            bus.publish(c, c.header.tick)?;
        }
        Ok(())
    }

    fn ports(&self) -> Ports {
        Ports::new()
            .input::<SensorState>(SENSOR_DEPTH)
            .input::<PolicyCommand>(POLICY_DEPTH)
            .output::<JointCommand>()
            .output::<OscillatorState>()
            .output::<SectionSample>()
    }

    fn step(&mut self, cx: &StepContext, bus: &mut dyn Bus) -> Result<Activity, NodeError> {
        match cx.mode {
            Mode::Lockstep => self.lockstep(cx, bus),
            Mode::Realtime => self.realtime(cx, bus),
        }
    }

    fn timing(&self, _mode: Mode) -> Timing {
        Timing::Periodic {
            period_ns: (self.servo.params().dt * 1e9).round() as u64,
            follow: Some(Follow {
                lead_ns: self.lead_ns,
                wait_ns: SENSOR_WAIT_NS,
                phase_step_ns: PHASE_STEP_NS,
                histogram: "sensor_ipc",
            }),
            answer: None,
        }
    }

    fn poll_trigger(&mut self, bus: &mut dyn Bus) -> Option<u64> {
        let mut newest: Option<SensorState> = None;
        while let Ok(Some(s)) = bus.receive::<SensorState>() {
            if self.last_tick != 0 && s.header.tick <= self.last_tick {
                self.out_of_order += u64::from(s.header.tick < self.last_tick);
                continue;
            }
            newest = Some(s);
        }
        let s = newest?;
        self.last_tick = s.header.tick;
        self.fresh = Some(s);
        Some(s.header.stamp_ns)
    }

    fn health(&self) -> u32 {
        if self.servo.safe_mode() {
            member_state::SAFE
        } else {
            member_state::RUNNING
        }
    }

    fn progress(&self) -> u64 {
        self.ticks
    }

    fn take_notice(&mut self) -> Option<String> {
        self.notice.take()
    }

    fn counters(&self, bus: &dyn Bus) -> Vec<(&'static str, u64)> {
        vec![
            ("sensor_timeouts", self.timeouts),
            ("out_of_order_sensor", self.out_of_order),
            ("missed_sensor", bus.missed::<SensorState>()),
            ("telemetry_errors", self.telemetry_errors),
        ]
    }

    fn fork(&self) -> Option<Box<dyn Node>> {
        Some(Box::new(self.clone()))
    }

    cb_runtime::node_downcast!();
}

#[cfg(test)]
mod tests {
    use super::*;
    use cb_runtime::inprocess::ReplayBus;
    use std::any::{Any, TypeId};

    const LOCKSTEP: StepContext = StepContext {
        mode: Mode::Lockstep,
        idle_ns: 0,
        skipped: 0,
    };

    fn commands(out: &[(TypeId, Box<dyn Any + Send>)]) -> Vec<JointCommand> {
        out.iter()
            .filter_map(|(_, v)| v.downcast_ref::<JointCommand>().copied())
            .collect()
    }

    fn sections(out: &[(TypeId, Box<dyn Any + Send>)]) -> Vec<SectionSample> {
        out.iter()
            .filter_map(|(_, v)| v.downcast_ref::<SectionSample>().copied())
            .collect()
    }

    /// Steps the sim and a lockstep servo node (with a learner present) until the servo
    /// publishes a section; returns the sim, the node, its bus and the section.
    fn to_first_section() -> (cb_physics::Sim, ServoNode, ReplayBus, SectionSample) {
        let mut sim = cb_physics::Sim::default_robot().unwrap();
        let mut node = ServoNode::new(ServoParams::stepping(), 30);
        let mut bus = ReplayBus::for_node(&node, 1);
        bus.collect::<JointCommand>();
        bus.collect::<SectionSample>();
        let mut s = sim.state();
        for k in 0..20_000u64 {
            s.header.tick = k;
            bus.feed(s);
            assert_eq!(node.step(&LOCKSTEP, &mut bus).unwrap(), Activity::Active);
            let out = bus.take();
            if let Some(sec) = sections(&out).first() {
                assert!(
                    commands(&out).is_empty(),
                    "a section's command went out unanswered"
                );
                return (sim, node, bus, *sec);
            }
            let c = commands(&out);
            assert_eq!(c.len(), 1, "one command per state");
            s = sim.step(&c[0].torque);
        }
        panic!("no section in 20 s");
    }

    #[test]
    fn a_section_holds_its_command_until_the_learner_answers_that_section() {
        let (_, mut node, mut bus, sec) = to_first_section();
        let tick = sec.header.tick;
        // No answer yet: nothing goes out.
        assert_eq!(node.step(&LOCKSTEP, &mut bus).unwrap(), Activity::Idle);
        assert!(bus.take().is_empty());
        // An answer to another section is applied but does not release the tick.
        let mut other = PolicyCommand::default();
        other.header.tick = tick - 1;
        bus.feed(other);
        assert_eq!(node.step(&LOCKSTEP, &mut bus).unwrap(), Activity::Idle);
        assert!(commands(&bus.take()).is_empty());
        // The answer releases the command computed at the section, for its tick.
        let mut answer = PolicyCommand::default();
        answer.header.tick = tick;
        answer.a_step = 1.5f64.to_radians();
        bus.feed(answer);
        assert_eq!(node.step(&LOCKSTEP, &mut bus).unwrap(), Activity::Active);
        let c = commands(&bus.take());
        assert_eq!(c.len(), 1);
        assert_eq!(c[0].header.tick, tick);
        assert!(node.take_notice().is_none());
    }

    #[test]
    fn a_learner_that_leaves_releases_the_section_and_is_not_waited_for_again() {
        let (mut sim, mut node, mut bus, sec) = to_first_section();
        bus.set_publishers(0);
        assert_eq!(node.step(&LOCKSTEP, &mut bus).unwrap(), Activity::Active);
        let c = commands(&bus.take());
        assert_eq!(c.len(), 1, "the held command goes out");
        assert_eq!(c[0].header.tick, sec.header.tick);
        assert!(node.take_notice().is_some_and(|n| n.contains("no answer")));
        // With a learner back but silent, later sections no longer hold their tick.
        bus.set_publishers(1);
        let mut s = sim.step(&c[0].torque);
        for k in sec.header.tick + 1..sec.header.tick + 5000 {
            s.header.tick = k;
            bus.feed(s);
            node.step(&LOCKSTEP, &mut bus).unwrap();
            let out = bus.take();
            let c = commands(&out);
            assert_eq!(c.len(), 1, "tick {k} was held");
            s = sim.step(&c[0].torque);
        }
    }

    #[test]
    fn a_gait_that_stops_crossing_the_section_reports_a_stalled_trial() {
        // Standing still (no stepping pattern at all): no crossing ever comes.
        let mut p = ServoParams::stepping();
        (p.a_hip_roll_deg, p.a_ankle_roll_deg, p.a_pitch_deg) = (0.0, 0.0, 0.0);
        p.no_section_timeout_s = 3.0;
        let mut sim = cb_physics::Sim::default_robot().unwrap();
        let mut node = ServoNode::new(p, 30);
        let mut bus = ReplayBus::for_node(&node, 0);
        bus.collect::<JointCommand>();
        bus.collect::<SectionSample>();
        let mut s = sim.state();
        let mut found = Vec::new();
        for k in 0..4_000u64 {
            s.header.tick = k;
            bus.feed(s);
            node.step(&LOCKSTEP, &mut bus).unwrap();
            let out = bus.take();
            found.extend(sections(&out));
            s = sim.step(&commands(&out)[0].torque);
        }
        assert_eq!(found.len(), 1, "{found:?}");
        assert_eq!(found[0].fallen, cb_shm_types::section_end::STALLED);
        assert!((found[0].time_s - 3.0).abs() < 0.01, "{}", found[0].time_s);
    }
}
