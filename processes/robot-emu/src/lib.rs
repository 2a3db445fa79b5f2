//! `cb-robot-emu`'s core: an emulated CB robot controller. The sim's physics (`cb_physics::Sim`,
//! same model, same settings) behind the CB wire protocol on UDP, so the hardware bridge and
//! everything above it run here as they would on the robot. It joins the group only for its
//! heartbeat and loop statistics ([`EmuNode`] has no bus ports); its data path is the UDP link
//! alone.
//!
//! * realtime: the controller's 1 kHz loop. Each period applies the newest command received,
//!   steps, sends the state; the runner then waits up to 0.5 ms for that tick's command (its
//!   arrival is the hardware-loop round trip). Its own watchdog: with no valid command for
//!   `--watchdog-ms` (20) the robot is held passively ([`cb_physics::Sim::hold_torque`]),
//!   counted, until a fresh command comes.
//! * lockstep: sends the state of tick k and steps once the command of tick k arrives
//!   (re-sending the state every 100 ms while none comes: time stands still), like `cb-sim`.
//!
//! What the emulator does on its own is the contract for a real robot's controller
//! (docs/HARDWARE.md, "What the robot does on its own"): every command's torques are clamped
//! to the URDF's efforts and cut at its joint limits (`cb-limits`, the one parser the sim and the bridge use too);
//! a command flagged `ESTOP` latches the robot's own e-stop (damping, whatever comes next) until
//! an authenticated `ESTOP_RELEASE` control packet; a reset request (control packet) replaces
//! the next step, as in `cb-sim`. With `--key-file` the link is authenticated (v2, the robot
//! answers the bridge's handshake). At exit the latency report holds the round-trip histogram
//! and what it received, by kind of command.

#![deny(missing_docs)]

use cb_physics::{Actuation, Sim, CMD_WAIT_NS, RESEND_NS};
use cb_runtime::clock::monotonic_ns;
use cb_runtime::node::{
    Activity, Answer, Answered, Bus, Node, NodeError, Ports, StepContext, Timing,
};
use cb_runtime::{Histogram, Mode};
use cb_shm_types::{sim_command, SensorState, SimControl, N_JOINTS};
use cb_wire::link::{LinkAuth, LinkConfig, UdpLink};
use cb_wire::protocol::{command_flags, Packet, PacketKind, WireCommand};
use std::net::SocketAddr;

/// The emulator's command line (`cb-robot-emu`).
#[derive(Debug, Clone, clap::Parser)]
#[command(about = "Emulated CB robot controller: rapier physics behind the CB UDP protocol")]
pub struct EmuArgs {
    /// UDP address the controller binds.
    #[arg(long, default_value = cb_wire::DEFAULT_ROBOT_ADDR)]
    pub listen: SocketAddr,
    /// UDP address of the bridge (states go there; only its packets are accepted).
    #[arg(long, default_value = cb_wire::DEFAULT_BRIDGE_ADDR)]
    pub bridge: SocketAddr,
    /// Robot id on the link.
    #[arg(long, default_value_t = cb_wire::DEFAULT_ROBOT_ID)]
    pub robot_id: u32,
    /// The link key (32 bytes, mode 0600; `cb key new PATH`): authenticated v2. Without it the
    /// link is unkeyed and loopback only.
    #[arg(long)]
    pub key_file: Option<std::path::PathBuf>,
    /// The robot's own command watchdog, ms: realtime, no valid command for this long → the
    /// passive hold.
    #[arg(long, default_value_t = cb_physics::HOLD_AFTER_TICKS as f64)]
    pub watchdog_ms: f64,
    #[command(flatten)]
    #[allow(missing_docs)]
    pub sim: cb_physics::SimArgs,
}

/// What the controller received, by kind, and when.
#[derive(Debug, Default)]
struct Received {
    commands: u64,
    normal: u64,
    watchdog: u64,
    estop: u64,
    clamped: u64,
    rejected: u64,
    resets: u64,
    /// Lockstep: states said again because their command had not come within `RESEND_NS`.
    resent_states: u64,
    /// Arrival of the last command without a safety flag, ns.
    last_normal_ns: u64,
    /// From the last normal command to the first watchdog command after it, ns (largest).
    watchdog_gap_ns: u64,
    /// Largest interval between two commands, ns.
    longest_gap_ns: u64,
    last_ns: u64,
    in_watchdog: bool,
    /// Commands whose torques the robot clamped or cut itself.
    robot_clamped: u64,
    /// Entries into the robot's own watchdog hold.
    robot_watchdog_trips: u64,
    /// Ticks held by it.
    robot_watchdog_ticks: u64,
    /// Times the robot latched its own e-stop.
    robot_estop_latches: u64,
    /// Ticks under it.
    robot_estop_ticks: u64,
    /// Authenticated e-stop releases taken.
    estop_releases: u64,
    /// Realtime: commands refused because their tick is older than the watchdog's reach
    /// behind the robot's own tick (a bridge stuck re-sending one command does not keep the
    /// watchdog fed).
    stale_commands: u64,
}

/// Most packets the realtime robot takes from its link in one tick before it steps (chosen
/// here: the bridge sends one command a tick, and a control request now and then).
const MAX_PACKETS_PER_TICK: usize = 8;

impl Received {
    fn note(&mut self, w: &WireCommand, now: u64) {
        self.commands += 1;
        if self.last_ns != 0 {
            self.longest_gap_ns = self.longest_gap_ns.max(now - self.last_ns);
        }
        self.last_ns = now;
        self.clamped += u64::from(w.flags & command_flags::CLAMPED != 0);
        self.rejected += u64::from(w.flags & command_flags::REJECTED != 0);
        self.estop += u64::from(w.flags & command_flags::ESTOP != 0);
        if w.flags & command_flags::WATCHDOG != 0 {
            self.watchdog += 1;
            if !self.in_watchdog && self.last_normal_ns != 0 {
                self.watchdog_gap_ns = self.watchdog_gap_ns.max(now - self.last_normal_ns);
            }
            self.in_watchdog = true;
        } else if w.flags & (command_flags::ESTOP | command_flags::REJECTED) == 0 {
            self.normal += 1;
            self.last_normal_ns = now;
            self.in_watchdog = false;
        }
    }
}

/// The emulated controller as a node (see the module docs).
pub struct EmuNode {
    sim: Sim,
    link: UdpLink,
    state: SensorState,
    ticks: u64,
    total_ticks: u64,
    got: Received,
    act: Actuation,
    pending_reset: Option<SimControl>,
    /// Lockstep: the round trip of each state; realtime: the runner's.
    round_trip: Histogram,
    started: bool,
    lockstep: bool,
    sent_ns: u64,
    watchdog_ticks: u64,
    held: bool,
    /// The URDF's limits (the sim's model's, parsed by `cb-limits`).
    limits: cb_limits::Limits,
}

impl EmuNode {
    /// The controller of `sim` on the UDP link `args` describe, stopping after `duration_s`
    /// of robot time (`None`: when stopped).
    pub fn new(sim: Sim, args: &EmuArgs, duration_s: Option<f64>) -> Result<Self, NodeError> {
        let key = match &args.key_file {
            Some(p) => Some(cb_wire::LinkKey::load(p).map_err(|e| NodeError::Node(e.to_string()))?),
            None => None,
        };
        if !(args.watchdog_ms.is_finite() && args.watchdog_ms >= 1.0) {
            return Err(NodeError::Node(format!(
                "--watchdog-ms {}: must be at least 1 ms",
                args.watchdog_ms
            )));
        }
        let limits = cb_limits::Limits(sim.model().limits);
        let watchdog_ticks = (args.watchdog_ms * 1e-3 / sim.config().dt).round() as u64;
        let link = UdpLink::bind(LinkConfig {
            local: args.listen,
            peer: args.bridge,
            robot_id: args.robot_id,
            accept: &[PacketKind::Command, PacketKind::Control],
            auth: key.map(|key| LinkAuth {
                key,
                role: cb_wire::Role::Responder,
            }),
        })
        .map_err(|e| NodeError::Node(format!("opening the controller's UDP port: {e}")))?;
        let total_ticks = duration_s.map_or(u64::MAX, |d| (d / sim.config().dt).round() as u64);
        Ok(Self {
            state: sim.state(),
            sim,
            link,
            ticks: 0,
            total_ticks,
            got: Received::default(),
            act: Actuation::default(),
            pending_reset: None,
            round_trip: Histogram::new(),
            started: false,
            lockstep: false,
            sent_ns: 0,
            watchdog_ticks,
            held: false,
            limits,
        })
    }

    /// The robot's own rules on a received command: it latches its e-stop on `ESTOP`, and
    /// clamps the torques to the URDF's efforts, cutting those that push a joint further past
    /// a limit. Returns the torques it will apply.
    fn guard(&mut self, w: &WireCommand) -> [f64; N_JOINTS] {
        if w.flags & command_flags::ESTOP != 0 && !self.act.estop {
            self.act.estop = true;
            self.got.robot_estop_latches += 1;
        }
        let mut t = w.torque;
        let changed = self.limits.clamp(&mut t, &self.state.joint_pos);
        self.got.robot_clamped += u64::from(changed);
        if self.act.estop {
            Sim::damping_torque(&self.state, cb_physics::ESTOP_KD)
        } else {
            t
        }
    }

    /// A control packet: an e-stop release now, a reset at the next step.
    fn control(&mut self, c: SimControl) {
        if c.command == sim_command::ESTOP_RELEASE {
            if self.act.estop {
                self.got.estop_releases += 1;
            }
            self.act.estop = false;
        } else {
            self.pending_reset = Some(c);
        }
    }

    /// A pending reset replaces the step: true when it did.
    fn reset_if_asked(&mut self) -> Result<bool, NodeError> {
        if let Some(c) = self.pending_reset.take() {
            if let Some(s) = self.sim.apply_control(&c).map_err(NodeError::other)? {
                self.got.resets += 1;
                self.state = s;
                return Ok(true);
            }
        }
        Ok(false)
    }

    fn send(&mut self) -> Result<(), NodeError> {
        self.sent_ns = self
            .link
            .send_sensor(self.ticks, &self.state)
            .map_err(NodeError::other)?;
        Ok(())
    }

    fn lockstep_step(&mut self) -> Result<Activity, NodeError> {
        if !self.started {
            self.started = true;
            self.send()?;
        }
        if self.ticks >= self.total_ticks {
            return Ok(Activity::Done);
        }
        let cmd = match self.link.recv(RESEND_NS).map_err(NodeError::other)? {
            Some(Packet::Command(_, w)) if w.tick == self.ticks => w,
            Some(Packet::Control(_, c)) => {
                self.control(c);
                return Ok(Activity::Idle);
            }
            Some(_) => return Ok(Activity::Idle),
            None => {
                // No answer: time stands still; say the state again.
                self.send()?;
                self.got.resent_states += 1;
                return Ok(Activity::Idle);
            }
        };
        let now = monotonic_ns();
        self.round_trip.record(now.saturating_sub(self.sent_ns));
        self.got.note(&cmd, now);
        let torque = self.guard(&cmd);
        self.got.robot_estop_ticks += u64::from(self.act.estop);
        if !self.reset_if_asked()? {
            self.state = self.sim.step(&torque);
        }
        self.ticks += 1;
        self.send()?;
        Ok(Activity::Active)
    }

    fn take_command(&mut self, c: &WireCommand, now: u64) {
        if !self.lockstep && c.tick.saturating_add(self.watchdog_ticks) < self.ticks {
            self.got.stale_commands += 1;
            return;
        }
        self.got.note(c, now);
        let t = self.guard(c);
        self.act.command(t, self.ticks);
    }

    /// Realtime: the torque of this tick under the robot's own watchdog and e-stop, counted.
    fn actuate(&mut self) -> [f64; N_JOINTS] {
        let fresh = self.act.fresh(self.ticks, self.watchdog_ticks);
        if self.act.estop {
            self.got.robot_estop_ticks += 1;
        } else {
            if !fresh && self.act.have_cmd {
                self.got.robot_watchdog_trips += u64::from(!self.held);
                self.got.robot_watchdog_ticks += 1;
            }
            self.held = !fresh;
        }
        self.act
            .torque_holding_after(&self.sim, &self.state, self.ticks, self.watchdog_ticks)
    }

    fn realtime_step(&mut self, cx: &StepContext) -> Result<Activity, NodeError> {
        // Commands that came after last period's wait window: the newest applies. The link reads
        // a bounded number of datagrams a call, and this takes a bounded number of packets, so
        // the watchdog, the limits and the e-stop below run every tick whatever arrives.
        for _ in 0..MAX_PACKETS_PER_TICK {
            let Some(p) = self.link.recv(0).map_err(NodeError::other)? else {
                break;
            };
            match p {
                Packet::Command(_, c) => self.take_command(&c, monotonic_ns()),
                Packet::Control(_, c) => self.control(c),
                Packet::Sensor(..) | Packet::Hello(..) => {}
            }
        }
        if !self.reset_if_asked()? {
            let t = self.actuate();
            self.state = self.sim.step(&t);
        }
        self.ticks += 1 + cx.skipped;
        self.send()?;
        Ok(if self.ticks >= self.total_ticks {
            Activity::Done
        } else {
            Activity::Active
        })
    }
}

impl Node for EmuNode {
    fn ports(&self) -> Ports {
        Ports::new()
    }

    fn step(&mut self, cx: &StepContext, _bus: &mut dyn Bus) -> Result<Activity, NodeError> {
        match cx.mode {
            Mode::Lockstep => {
                self.lockstep = true;
                self.lockstep_step()
            }
            Mode::Realtime => self.realtime_step(cx),
        }
    }

    fn timing(&self, mode: Mode) -> Timing {
        match mode {
            Mode::Lockstep => Timing::SelfPaced,
            Mode::Realtime => Timing::Periodic {
                period_ns: (self.sim.config().dt * 1e9).round() as u64,
                follow: None,
                answer: Some(Answer {
                    wait_ns: CMD_WAIT_NS,
                    histograms: ["tick_to_cmd", ""],
                }),
            },
        }
    }

    fn expects_answer(&self) -> bool {
        true
    }

    fn poll_answer(&mut self, _bus: &mut dyn Bus) -> Option<Answered> {
        // Like the real controller: wait briefly for this tick's command, polling (spin, then
        // yield) as `cb-sim` does, not sleeping: a sleeping wait adds a wake-up (~25 µs here)
        // to every round trip.
        match self.link.recv(0) {
            Ok(Some(Packet::Command(_, c))) => {
                let now = monotonic_ns();
                self.take_command(&c, now);
                (c.tick == self.ticks).then_some(Answered {
                    sent_ns: self.sent_ns,
                    answer_ns: now,
                })
            }
            Ok(Some(Packet::Control(_, c))) => {
                self.control(c);
                None
            }
            _ => None,
        }
    }

    fn progress(&self) -> u64 {
        self.ticks
    }

    fn histograms(&self) -> Vec<(&'static str, &Histogram)> {
        if self.lockstep {
            vec![("tick_to_cmd", &self.round_trip)]
        } else {
            Vec::new()
        }
    }

    fn counters(&self, _bus: &dyn Bus) -> Vec<(&'static str, u64)> {
        let g = &self.got;
        let mut c = vec![
            ("ticks", self.ticks),
            ("commands", g.commands),
            ("normal_commands", g.normal),
            ("watchdog_commands", g.watchdog),
            ("estop_commands", g.estop),
            ("clamped_commands", g.clamped),
            ("rejected_commands", g.rejected),
            ("resets", g.resets),
            ("resent_states", g.resent_states),
            ("watchdog_gap_ns", g.watchdog_gap_ns),
            ("longest_command_gap_ns", g.longest_gap_ns),
            ("robot_clamped_commands", g.robot_clamped),
            ("robot_watchdog_trips", g.robot_watchdog_trips),
            ("robot_watchdog_ticks", g.robot_watchdog_ticks),
            ("robot_estop_latches", g.robot_estop_latches),
            ("robot_estop_ticks", g.robot_estop_ticks),
            ("estop_releases", g.estop_releases),
            ("stale_commands", g.stale_commands),
            ("authenticated", u64::from(self.link.authenticated())),
        ];
        c.extend(self.link.counters().named().iter().map(|&(k, v)| (k, v)));
        c
    }

    fn alarms(&self, each: &mut dyn FnMut(&'static str, u64)) {
        for (name, n) in self.link.counters().alarms() {
            each(name, n);
        }
    }

    fn finish(&mut self) -> Result<Option<String>, NodeError> {
        let g = &self.got;
        Ok(Some(format!(
            "{} ticks, robot time {:.3} s; {} commands ({} watchdog, {} e-stop, {} clamped); \
             {} packets dropped",
            self.ticks,
            self.state.time_s,
            g.commands,
            g.watchdog,
            g.estop,
            g.clamped,
            self.link.counters().dropped()
        )))
    }

    cb_runtime::node_downcast!();
}
