//! [`BridgeNode`]: the hardware bridge as a node of the group, in the sim's place.
//!
//! The robot is the clock master, so the node paces itself by the robot link
//! ([`Timing::SelfPaced`]): each step reads the robot's next state (sleeping until shortly
//! before it is due, then polling; polling while the newest state waits for its command),
//! publishes it on `sensor`, forwards each fresh servo command through the safety core
//! ([`Bridge`]), passes `estop` and `sim_control` requests on, and lets the watchdog answer an
//! unanswered state with damping. Nothing in a step allocates or prints.

use crate::bridge::{Bridge, BridgeConfig};
use crate::hardware::{HardwareInterface, UdpRobot};
use crate::limits::Limits;
use cb_runtime::clock::monotonic_ns;
use cb_runtime::node::{Activity, Bus, Node, NodeError, Ports, StepContext, Timing};
use cb_runtime::{Histogram, Mode};
use cb_shm_types::{estop_command, member_state, sim_command, EStop, JointCommand, SimControl};
use std::net::SocketAddr;
use std::path::PathBuf;

/// Longest blocking read of the robot while no state is pending, ns (chosen here: one
/// controller period, so e-stop and control requests wait at most this long).
pub const IDLE_READ_NS: u64 = 1_000_000;
/// Default watchdog in realtime mode, ms (see `BridgeConfig::default`).
pub const WATCHDOG_MS_REALTIME: f64 = 5.0;
/// Default watchdog in lockstep mode, ms of wall time (chosen here: robot time is virtual
/// there, and the servo holds a tick for up to 10 s while the learner answers a section, e.g.
/// during its KDR fit).
pub const WATCHDOG_MS_LOCKSTEP: f64 = 15_000.0;
/// While a state waits for its command: busy-spin this long, ns (chosen here, as
/// `cb_runtime::lockstep::REALTIME_SPIN_NS`)...
const AWAIT_SPIN_NS: u64 = 2_000;
/// ...then `sched_yield` until this long, ns (chosen here: the servo answers in ~10–100 µs)...
const AWAIT_YIELD_NS: u64 = 300_000;
/// ...then sleep this long per turn, ns (chosen here: a late or dead servo must not keep a
/// SCHED_FIFO core busy until the watchdog, or the kernel's RT throttling stalls every member).
const AWAIT_NAP_NS: u64 = 20_000;
/// Open the polling window this long before the next state is due, ns; until then the bridge
/// sleeps in `ppoll`. Chosen here by `cb bench hw`: with 50 µs the state usually came before the
/// window opened (the arrivals the bridge measures include its own wake-up, ~40 µs, so the
/// prediction runs late) and one hop cost 54–65 µs at p50; with 150 µs, 21 µs.
const ARRIVAL_LEAD_NS: u64 = 150_000;
/// Close it this long after the state was due, ns, and sleep again (chosen here).
const ARRIVAL_WINDOW_NS: u64 = 200_000;
/// After this long without a state the robot counts as silent once, ns (chosen here).
const SILENCE_NS: u64 = 100_000_000;
/// At most one reset per this many robot ticks (1 s; docs/HARDWARE.md, "Resets").
pub const RESET_MIN_TICKS: u64 = 1_000;

/// When the robot's next state is due: the last arrival plus a running mean of the intervals.
/// Polling (instead of sleeping) from shortly before it saves a wake-up per tick; in lockstep
/// the intervals are short and the bridge polls throughout.
#[derive(Debug, Default)]
struct Arrival {
    last_ns: u64,
    period_ns: u64,
}

impl Arrival {
    fn note(&mut self, now: u64) {
        if self.last_ns != 0 {
            let dt = now.saturating_sub(self.last_ns).min(2 * IDLE_READ_NS);
            if self.period_ns == 0 {
                self.period_ns = dt;
            } else {
                // Running mean over ~8 intervals.
                self.period_ns = (7 * self.period_ns + dt) / 8;
            }
        }
        self.last_ns = now;
    }

    /// How long a read may block now: up to the window's opening, 0 inside the window.
    fn read_timeout(&self, now: u64) -> u64 {
        if self.period_ns == 0 {
            return IDLE_READ_NS;
        }
        let due = self.last_ns + self.period_ns;
        let open = due.saturating_sub(ARRIVAL_LEAD_NS);
        if now < open {
            (open - now).min(IDLE_READ_NS)
        } else if now < due + ARRIVAL_WINDOW_NS {
            0
        } else {
            IDLE_READ_NS
        }
    }
}

/// The bridge's command line (`cb-hw-bridge`).
#[derive(Debug, Clone, clap::Args)]
pub struct BridgeArgs {
    /// UDP address the bridge binds.
    #[arg(long, default_value = cb_wire::DEFAULT_BRIDGE_ADDR)]
    pub listen: SocketAddr,
    /// UDP address of the robot controller (only its packets are accepted).
    #[arg(long, default_value = cb_wire::DEFAULT_ROBOT_ADDR)]
    pub robot: SocketAddr,
    /// Robot id on the link.
    #[arg(long, default_value_t = cb_wire::DEFAULT_ROBOT_ID)]
    pub robot_id: u32,
    /// URDF whose joint and effort limits clamp the commands (default: the embedded CB).
    #[arg(long)]
    pub urdf: Option<PathBuf>,
    /// Command watchdog, ms (default 5 in realtime mode, 15 000 of wall time in lockstep).
    #[arg(long)]
    pub watchdog_ms: Option<f64>,
    /// Damping gain of safe commands, N·m·s/rad.
    #[arg(long, default_value_t = BridgeConfig::default().damping)]
    pub damping: f64,
    /// The link key (32 bytes, mode 0600; `cb key new PATH`): the link speaks the
    /// authenticated v2 protocol. Without it the link is unkeyed and loopback only.
    #[arg(long)]
    pub key_file: Option<PathBuf>,
    /// The robot accepts resets between trials (the emulator does; a real robot's launch file
    /// says so only where someone stands by it). Without it `sim_control` resets are refused
    /// and counted.
    #[arg(long)]
    pub allow_reset: bool,
}

/// Errors of the bridge's arguments.
#[derive(Debug, thiserror::Error)]
pub enum BridgeArgsError {
    /// The URDF is bad.
    #[error(transparent)]
    Limits(#[from] crate::limits::LimitsError),
    /// The key file is refused.
    #[error(transparent)]
    Key(#[from] cb_wire::KeyError),
    /// A value is out of range.
    #[error("{0}")]
    Value(String),
}

/// The hardware bridge as a node (see the module docs).
pub struct BridgeNode {
    core: Bridge,
    args: BridgeArgs,
    key: Option<cb_wire::LinkKey>,
    /// Robot tick of the last reset forwarded (`None`: none yet).
    last_reset_tick: Option<u64>,
    /// A reset that came within [`RESET_MIN_TICKS`] of the last, forwarded once that passed.
    deferred_reset: Option<SimControl>,
    refused_resets: u64,
    deferred_resets: u64,
    forwarded_resets: u64,
    /// Bound at the first step, right before the loop: states the robot sends earlier are
    /// refused by the kernel (counted as its send errors) instead of queuing up as stale data.
    hw: Option<UdpRobot>,
    robot_to_publish: Histogram,
    turnaround: Histogram,
    published_ns: u64,
    last_state_ns: u64,
    silences: u64,
    silent: bool,
    last_tick: u64,
    awaiting_since: u64,
    arrival: Arrival,
}

impl BridgeNode {
    /// The node `args` describe in `mode` (the watchdog's default depends on it).
    pub fn new(args: BridgeArgs, mode: Mode) -> Result<Self, BridgeArgsError> {
        let limits = match &args.urdf {
            Some(p) => Limits::load(p)?,
            None => Limits::parse(crate::DEFAULT_URDF, "assets/cb_biped.urdf (embedded)")?,
        };
        let watchdog_ms = args.watchdog_ms.unwrap_or(match mode {
            Mode::Realtime => WATCHDOG_MS_REALTIME,
            Mode::Lockstep => WATCHDOG_MS_LOCKSTEP,
        });
        if !(watchdog_ms.is_finite() && watchdog_ms > 0.0) {
            return Err(BridgeArgsError::Value(format!(
                "--watchdog-ms {watchdog_ms}: must be a positive number of ms"
            )));
        }
        if !(args.damping.is_finite() && args.damping >= 0.0) {
            return Err(BridgeArgsError::Value(format!(
                "--damping {}: must be ≥ 0",
                args.damping
            )));
        }
        let key = match &args.key_file {
            Some(p) => Some(cb_wire::LinkKey::load(p)?),
            None => None,
        };
        cb_wire::link::check_addresses(args.listen, args.robot, key.is_some())
            .map_err(|e| BridgeArgsError::Value(e.to_string()))?;
        let core = Bridge::new(
            BridgeConfig {
                watchdog_ns: (watchdog_ms * 1e6) as u64,
                damping: args.damping,
            },
            limits,
        );
        Ok(Self {
            core,
            args,
            key,
            last_reset_tick: None,
            deferred_reset: None,
            refused_resets: 0,
            deferred_resets: 0,
            forwarded_resets: 0,
            hw: None,
            robot_to_publish: Histogram::new(),
            turnaround: Histogram::new(),
            published_ns: 0,
            last_state_ns: monotonic_ns(),
            silences: 0,
            silent: false,
            last_tick: 0,
            awaiting_since: 0,
            arrival: Arrival::default(),
        })
    }

    fn reset_due(&self) -> bool {
        self.last_reset_tick
            .is_none_or(|t| self.last_tick.saturating_sub(t) >= RESET_MIN_TICKS)
    }

    fn forward_reset(&mut self, hw: &mut UdpRobot, r: &SimControl) -> Result<(), NodeError> {
        self.last_reset_tick = Some(self.last_tick);
        self.forwarded_resets += 1;
        hw.request(self.last_tick, r).map_err(NodeError::other)
    }

    /// A `sim_control` request: a reset goes to the robot only with `--allow-reset`, at most
    /// one per [`RESET_MIN_TICKS`] (a later one waits); anything else is refused.
    fn request(&mut self, hw: &mut UdpRobot, r: &SimControl) -> Result<(), NodeError> {
        if r.command != sim_command::RESET || !self.args.allow_reset {
            self.refused_resets += 1;
            self.core.note_refused_reset();
            return Ok(());
        }
        if self.reset_due() && self.deferred_reset.is_none() {
            self.forward_reset(hw, r)
        } else {
            self.deferred_resets += 1;
            self.deferred_reset = Some(*r);
            Ok(())
        }
    }

    fn turn(&mut self, bus: &mut dyn Bus, hw: &mut UdpRobot) -> Result<Activity, NodeError> {
        let err = NodeError::other;
        let awaiting = self.core.awaiting_command();
        let mut busy = false;
        let timeout = if awaiting {
            0
        } else {
            self.arrival.read_timeout(monotonic_ns())
        };
        let mut stepped = false;
        if let Some(s) = hw.read(timeout).map_err(err)? {
            self.arrival.note(monotonic_ns());
            busy = true;
            stepped = true;
            let out = self.core.on_state(&s);
            self.published_ns = bus.publish(out, s.header.tick)?;
            self.robot_to_publish
                .record(self.published_ns.saturating_sub(s.header.stamp_ns));
            self.last_state_ns = self.published_ns;
            self.awaiting_since = self.published_ns;
            self.silent = false;
            self.last_tick = s.header.tick;
        } else if !self.silent && monotonic_ns().saturating_sub(self.last_state_ns) > SILENCE_NS {
            self.silent = true;
            self.silences += 1;
        }
        while let Some(c) = bus.receive::<JointCommand>()? {
            busy = true;
            // Requests go out before the command that follows them: a reset the learner asked
            // for before the servo's command of that tick was published reaches the robot
            // first, as it reaches the sim (so lockstep runs are the same on both). Drained
            // here, after the command was seen, the request is certain to be queued already.
            while let Some(r) = bus.receive::<SimControl>()? {
                self.request(hw, &r)?;
            }
            if let Some(w) = self.core.on_command(&c, monotonic_ns()) {
                hw.write(&w).map_err(err)?;
                if w.sensor_stamp_ns != 0 {
                    self.turnaround
                        .record(monotonic_ns().saturating_sub(self.published_ns));
                }
            }
        }
        while let Some(r) = bus.receive::<SimControl>()? {
            self.request(hw, &r)?;
        }
        if let Some(r) = self.deferred_reset {
            if self.reset_due() {
                self.deferred_reset = None;
                self.forward_reset(hw, &r)?;
            }
        }
        while let Some(e) = bus.receive::<EStop>()? {
            let engage = e.engage == estop_command::ENGAGE;
            if self.core.estop_engaged() && !engage {
                // The robot latches its own e-stop on an ESTOP command; only this releases it.
                let mut c = SimControl::default();
                c.command = sim_command::ESTOP_RELEASE;
                hw.request(self.last_tick, &c).map_err(err)?;
            }
            self.core.set_estop(engage);
        }
        if cb_runtime::signals::take_estop_request() {
            // The e-stop's second path (`cb estop` without shared memory): latch, as an
            // `estop` request would; only a release on the topic lifts it.
            self.core.set_estop(true);
        }
        if let Some(w) = self.core.poll(monotonic_ns()) {
            hw.write(&w).map_err(err)?;
        }
        if !busy && !awaiting && timeout == 0 {
            // Inside the arrival window.
            std::thread::yield_now();
        } else if awaiting && !busy {
            let waited = monotonic_ns().saturating_sub(self.awaiting_since);
            if waited < AWAIT_SPIN_NS {
                core::hint::spin_loop();
            } else if waited < AWAIT_YIELD_NS {
                std::thread::yield_now();
            } else {
                cb_runtime::clock::sleep_ns(AWAIT_NAP_NS);
            }
        }
        Ok(if stepped {
            Activity::Active
        } else {
            Activity::Idle
        })
    }
}

impl Node for BridgeNode {
    /// The e-stop path: the robot's last command is the damped hold, flagged `ESTOP`.
    fn stop(&mut self, _bus: &mut dyn Bus) -> Result<(), NodeError> {
        if let (Some(hw), Some(w)) = (self.hw.as_mut(), self.core.stop_command()) {
            hw.write(&w)
                .map_err(|e| NodeError::Node(format!("the e-stop command: {e}")))?;
        }
        Ok(())
    }

    fn ports(&self) -> Ports {
        cb_locomotion::robot::robot_source_ports()
    }

    fn step(&mut self, _cx: &StepContext, bus: &mut dyn Bus) -> Result<Activity, NodeError> {
        let mut hw = match self.hw.take() {
            Some(hw) => hw,
            None => UdpRobot::bind(
                self.args.listen,
                self.args.robot,
                self.args.robot_id,
                self.key.clone(),
            )
            .map_err(|e| NodeError::Node(format!("opening the robot link: {e}")))?,
        };
        let r = self.turn(bus, &mut hw);
        self.hw = Some(hw);
        r
    }

    fn timing(&self, _mode: Mode) -> Timing {
        Timing::SelfPaced
    }

    fn health(&self) -> u32 {
        if self.core.watchdog_active() || self.core.estop_engaged() {
            member_state::SAFE
        } else {
            member_state::RUNNING
        }
    }

    fn progress(&self) -> u64 {
        self.core.counters().states
    }

    fn histograms(&self) -> Vec<(&'static str, &Histogram)> {
        vec![
            ("robot_to_publish", &self.robot_to_publish),
            ("turnaround", &self.turnaround),
        ]
    }

    fn counters(&self, bus: &dyn Bus) -> Vec<(&'static str, u64)> {
        let mut c: Vec<(&'static str, u64)> = self.core.counters().named().to_vec();
        if let Some(hw) = &self.hw {
            c.extend(hw.counters().named().iter().map(|&(k, v)| (k, v)));
        }
        c.push(("robot_silences", self.silences));
        c.push(("forwarded_resets", self.forwarded_resets));
        c.push(("deferred_resets", self.deferred_resets));
        c.push(("refused_resets", self.refused_resets));
        c.push(("authenticated", u64::from(self.key.is_some())));
        c.push(("missed_commands", bus.missed::<JointCommand>()));
        c
    }

    fn alarms(&self, each: &mut dyn FnMut(&'static str, u64)) {
        if let Some(h) = &self.hw {
            for (name, n) in h.counters().alarms() {
                each(name, n);
            }
        }
    }

    fn finish(&mut self) -> Result<Option<String>, NodeError> {
        let bridge = *self.core.counters();
        let link = self.hw.as_ref().map(|h| h.counters()).unwrap_or_default();
        Ok(Some(format!(
            "{} states, {} commands forwarded, {} watchdog ({} trips), {} e-stop, {} clamped, \
             {} rejected; link: {} packets dropped ({} out of window, {} bad CRC or tag, {} foreign)",
            bridge.states,
            bridge.forwarded,
            bridge.watchdog_commands,
            bridge.watchdog_trips,
            bridge.estop_commands,
            bridge.clamped_commands,
            bridge.rejected_commands,
            link.dropped(),
            link.out_of_window,
            link.bad_crc + link.bad_mac,
            link.foreign_source + link.wrong_robot,
        )))
    }

    cb_runtime::node_downcast!();
}
