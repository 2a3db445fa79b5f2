//! The bridge's core: what goes to the robot for each state and each servo command, with the
//! safety layer (watchdog, limits, e-stop). It knows nothing of IPC or UDP: `main.rs` feeds it
//! states read from a [`crate::HardwareInterface`] and commands from shared memory, and sends
//! what it returns. Times are ns on `CLOCK_MONOTONIC`, passed in (so tests drive the clock).
//!
//! Rules, in order, for every command that goes out:
//! 1. e-stop engaged (latched until released) → damping, flag `ESTOP`;
//! 2. the servo's command is non-finite → damping, flag `REJECTED`;
//! 3. otherwise the servo's torques, clamped to the URDF efforts and cut at the joint limits
//!    (flag `CLAMPED` when that changed anything).
//!
//! The watchdog is armed by the first servo command. When no fresh command (one for a newer tick
//! than the last forwarded) came for `watchdog_ns`, every state from then on is answered at
//! once with damping, flagged `WATCHDOG`, until a fresh command arrives again. Damping is
//! τ = −kd·θ̇, clamped to the efforts: the robot sinks slowly instead of holding a stale torque.

use crate::limits::Limits;
use crate::protocol::{command_flags, WireCommand};
use cb_shm_types::{command_mode, sensor_flags, JointCommand, SensorState, N_JOINTS};

/// Settings of the safety layer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BridgeConfig {
    /// Longest time without a fresh servo command before damping takes over, ns.
    pub watchdog_ns: u64,
    /// Damping gain of safe commands, N·m·s/rad.
    pub damping: f64,
}

impl Default for BridgeConfig {
    /// 5 ms watchdog (five controller ticks, chosen here: the servo's own safe mode enters at
    /// the 6th stale tick) and the servo's safe-mode damping, 20 N·m·s/rad
    /// (`assets/params/*.toml`, `kd_safe`).
    fn default() -> Self {
        Self {
            watchdog_ns: 5_000_000,
            damping: 20.0,
        }
    }
}

/// What the bridge did, for its report.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BridgeCounters {
    /// States received from the robot.
    pub states: u64,
    /// Servo commands forwarded (clamped or not).
    pub forwarded: u64,
    /// Servo commands dropped as stale (not newer than the last forwarded) or for a tick the
    /// robot has not reached.
    pub stale_commands: u64,
    /// Servo commands with a non-finite torque (replaced by damping).
    pub rejected_commands: u64,
    /// Commands in which a torque was clamped or cut.
    pub clamped_commands: u64,
    /// Damping commands sent by the watchdog.
    pub watchdog_commands: u64,
    /// Times the watchdog fired (entries into watchdog damping).
    pub watchdog_trips: u64,
    /// Damping commands sent because of the e-stop.
    pub estop_commands: u64,
}

impl BridgeCounters {
    /// Every counter with its name (for reports).
    pub fn named(&self) -> [(&'static str, u64); 8] {
        [
            ("states", self.states),
            ("forwarded", self.forwarded),
            ("stale_commands", self.stale_commands),
            ("rejected_commands", self.rejected_commands),
            ("clamped_commands", self.clamped_commands),
            ("watchdog_commands", self.watchdog_commands),
            ("watchdog_trips", self.watchdog_trips),
            ("estop_commands", self.estop_commands),
        ]
    }
}

/// The core. See the module documentation for the rules.
#[derive(Debug, Clone)]
pub struct Bridge {
    cfg: BridgeConfig,
    limits: Limits,
    /// The newest state from the robot (its header: the robot's tick, seq and stamp).
    state: Option<SensorState>,
    /// Robot sequence number of the newest state answered.
    answered_seq: u64,
    /// Tick of the last servo command forwarded.
    forwarded_tick: Option<u64>,
    /// When the last fresh command came; `None` until the first (watchdog disarmed).
    fresh_ns: Option<u64>,
    watchdog: bool,
    estop: bool,
    /// A reset was refused and no reset has come since (states carry `RESET_REFUSED`).
    reset_refused: bool,
    counters: BridgeCounters,
}

impl Bridge {
    /// A bridge clamping to `limits`.
    pub fn new(cfg: BridgeConfig, limits: Limits) -> Self {
        Self {
            cfg,
            limits,
            state: None,
            answered_seq: 0,
            forwarded_tick: None,
            fresh_ns: None,
            watchdog: false,
            estop: false,
            reset_refused: false,
            counters: BridgeCounters::default(),
        }
    }

    /// The counters so far.
    pub fn counters(&self) -> &BridgeCounters {
        &self.counters
    }

    /// Whether watchdog damping is on.
    pub fn watchdog_active(&self) -> bool {
        self.watchdog
    }

    /// Whether the e-stop is engaged.
    pub fn estop_engaged(&self) -> bool {
        self.estop
    }

    /// A reset request was refused: states say so (`RESET_REFUSED`) until the robot's reset
    /// count moves.
    pub fn note_refused_reset(&mut self) {
        self.reset_refused = true;
    }

    /// Engages or releases the (latched) e-stop.
    pub fn set_estop(&mut self, engaged: bool) {
        self.estop = engaged;
    }

    /// Whether the newest state still waits for its command (the loop then polls instead of
    /// blocking on the robot).
    pub fn awaiting_command(&self) -> bool {
        self.state.is_some_and(|s| s.header.seq > self.answered_seq)
    }

    /// A state arrived from the robot; returns the state to publish: the robot's, with
    /// `HARDWARE`, and `WATCHDOG` / `ESTOP` while those are on, and the bridge's rejections
    /// added to the robot's.
    pub fn on_state(&mut self, s: &SensorState) -> SensorState {
        self.counters.states += 1;
        if self.state.is_some_and(|p| p.reset_count != s.reset_count) {
            self.reset_refused = false;
        }
        self.state = Some(*s);
        let mut out = *s;
        out.flags |= sensor_flags::HARDWARE;
        if self.watchdog {
            out.flags |= sensor_flags::WATCHDOG;
        }
        if self.estop {
            out.flags |= sensor_flags::ESTOP;
        }
        if self.reset_refused {
            out.flags |= sensor_flags::RESET_REFUSED;
        }
        out.rejected_commands += self.counters.rejected_commands;
        out
    }

    /// A command arrived from the servo at `now_ns`; returns what to send the robot, if
    /// anything: a command is forwarded when it is for a newer tick than the last one
    /// forwarded (or for the same tick, when the robot re-sent that tick's state) and not for a
    /// tick the robot has not reached.
    pub fn on_command(&mut self, c: &JointCommand, now_ns: u64) -> Option<WireCommand> {
        let Some(s) = self.state else {
            self.counters.stale_commands += 1;
            return None;
        };
        let tick = c.header.tick;
        let newer = self.forwarded_tick.is_none_or(|t| tick > t);
        let resend = self.forwarded_tick == Some(tick)
            && tick == s.header.tick
            && s.header.seq > self.answered_seq;
        if tick > s.header.tick || !(newer || resend) {
            self.counters.stale_commands += 1;
            return None;
        }
        if newer {
            self.fresh_ns = Some(now_ns);
            self.watchdog = false;
        }
        self.forwarded_tick = Some(tick);
        if tick == s.header.tick {
            self.answered_seq = s.header.seq;
        }
        let mut w = WireCommand::from_joint_command(c);
        // The robot's stamp of the state answered (it measures its round trip with it).
        w.sensor_stamp_ns = if tick == s.header.tick {
            s.header.stamp_ns
        } else {
            0
        };
        if self.estop {
            self.counters.estop_commands += 1;
            return Some(self.damping(&s, tick, w.sensor_stamp_ns, command_flags::ESTOP));
        }
        if !w.torque.iter().all(|t| t.is_finite()) {
            self.counters.rejected_commands += 1;
            return Some(self.damping(&s, tick, w.sensor_stamp_ns, command_flags::REJECTED));
        }
        if self.limits.clamp(&mut w.torque, &s.joint_pos) {
            w.flags |= command_flags::CLAMPED;
            self.counters.clamped_commands += 1;
        }
        self.counters.forwarded += 1;
        Some(w)
    }

    /// The bridge is stopping: engages the e-stop and returns the damping command for the
    /// newest state, answered or not (the robot's last command from the bridge is a damped
    /// hold). `None` before any state.
    pub fn stop_command(&mut self) -> Option<WireCommand> {
        self.estop = true;
        let s = self.state?;
        self.counters.estop_commands += 1;
        self.answered_seq = s.header.seq;
        Some(self.damping(&s, s.header.tick, s.header.stamp_ns, command_flags::ESTOP))
    }

    /// Called on every turn of the loop: the damping command for the newest state when the
    /// e-stop is engaged or the watchdog has fired and that state is not answered yet.
    pub fn poll(&mut self, now_ns: u64) -> Option<WireCommand> {
        let s = self.state?;
        if s.header.seq <= self.answered_seq {
            return None;
        }
        let flag = if self.estop {
            self.counters.estop_commands += 1;
            command_flags::ESTOP
        } else {
            let fresh = self.fresh_ns?;
            if now_ns.saturating_sub(fresh) <= self.cfg.watchdog_ns {
                return None;
            }
            if !self.watchdog {
                self.watchdog = true;
                self.counters.watchdog_trips += 1;
            }
            self.counters.watchdog_commands += 1;
            command_flags::WATCHDOG
        };
        self.answered_seq = s.header.seq;
        Some(self.damping(&s, s.header.tick, s.header.stamp_ns, flag))
    }

    fn damping(&self, s: &SensorState, tick: u64, stamp: u64, flag: u32) -> WireCommand {
        let mut torque = [0.0; N_JOINTS];
        for i in 0..N_JOINTS {
            let v = s.joint_vel[i];
            let e = self.limits.0[i].effort;
            torque[i] = if v.is_finite() {
                (-self.cfg.damping * v).clamp(-e, e)
            } else {
                0.0
            };
        }
        WireCommand {
            tick,
            sensor_stamp_ns: stamp,
            torque,
            mode: command_mode::SAFE_DAMPING,
            flags: flag,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use cb_shm_types::Header;

    const MS: u64 = 1_000_000;

    fn bridge() -> Bridge {
        let limits = Limits::parse(include_str!("../../../assets/cb_biped.urdf"), "cb").unwrap();
        Bridge::new(BridgeConfig::default(), limits)
    }

    fn state(tick: u64, seq: u64) -> SensorState {
        let mut s = SensorState::default();
        s.header = Header {
            tick,
            stamp_ns: tick * MS,
            seq,
        };
        s.joint_vel = [1.0; N_JOINTS];
        s
    }

    fn command(tick: u64, torque: f64) -> JointCommand {
        let mut c = JointCommand::default();
        c.header.tick = tick;
        c.torque = [torque; N_JOINTS];
        c
    }

    #[test]
    fn commands_pass_in_order_and_stale_ones_are_dropped() {
        let mut b = bridge();
        assert_eq!(b.on_command(&command(0, 1.0), 0), None, "no state yet");
        let out = b.on_state(&state(5, 1));
        assert!(out.flags & sensor_flags::HARDWARE != 0);
        assert!(b.awaiting_command());
        let w = b.on_command(&command(5, 1.0), MS).unwrap();
        assert_eq!((w.tick, w.sensor_stamp_ns, w.flags), (5, 5 * MS, 0));
        assert!(!b.awaiting_command());
        assert_eq!(b.on_command(&command(5, 2.0), MS), None, "duplicate");
        assert_eq!(b.on_command(&command(4, 2.0), MS), None, "older");
        assert_eq!(b.on_command(&command(9, 2.0), MS), None, "from the future");
        assert_eq!(b.counters().stale_commands, 4);
        // The robot re-sends tick 5 (its command was lost): the servo's repeat goes out again.
        b.on_state(&state(5, 2));
        assert!(b.on_command(&command(5, 1.0), 2 * MS).is_some());
        assert_eq!(b.counters().forwarded, 2);
    }

    #[test]
    fn the_watchdog_fires_after_its_time_and_releases_on_a_fresh_command() {
        let mut b = bridge();
        b.on_state(&state(1, 1));
        assert_eq!(b.poll(100 * MS), None, "disarmed before the first command");
        b.on_command(&command(1, 1.0), 100 * MS).unwrap();
        b.on_state(&state(2, 2));
        assert_eq!(b.poll(104 * MS), None, "4 ms: not yet");
        let w = b.poll(105 * MS + 1).unwrap();
        assert_eq!(w.flags, command_flags::WATCHDOG);
        assert_eq!(w.mode, command_mode::SAFE_DAMPING);
        assert_eq!(w.torque, [-20.0; N_JOINTS], "damping −kd·θ̇");
        assert_eq!(b.poll(106 * MS), None, "that state is answered");
        let out = b.on_state(&state(3, 3));
        assert!(out.flags & sensor_flags::WATCHDOG != 0);
        assert!(b.poll(106 * MS).is_some(), "answered at once while tripped");
        assert_eq!(b.counters().watchdog_trips, 1);
        assert_eq!(b.counters().watchdog_commands, 2);
        // The servo is back.
        b.on_state(&state(4, 4));
        let w = b.on_command(&command(4, 1.0), 107 * MS).unwrap();
        assert_eq!(w.flags, 0);
        assert!(!b.watchdog_active());
    }

    #[test]
    fn a_stopping_bridge_damps_the_newest_state_and_latches_the_estop() {
        let mut b = bridge();
        assert!(b.stop_command().is_none(), "no state, nothing to answer");
        b.on_state(&state(7, 7));
        // Answered already: the stop still sends its damped hold for that state.
        b.on_command(&command(7, 5.0), 0).unwrap();
        let w = b.stop_command().unwrap();
        assert_eq!(
            (w.tick, w.flags, w.mode),
            (7, command_flags::ESTOP, command_mode::SAFE_DAMPING)
        );
        assert!(
            w.torque.iter().all(|t| *t < 0.0),
            "damping opposes +1 rad/s"
        );
        assert!(b.estop_engaged());
        b.on_state(&state(8, 8));
        assert_eq!(
            b.on_command(&command(8, 5.0), 0).unwrap().flags,
            command_flags::ESTOP
        );
    }

    #[test]
    fn estop_latches_damping_and_limits_clamp() {
        let mut b = bridge();
        b.on_state(&state(1, 1));
        let w = b.on_command(&command(1, 1e9), 0).unwrap();
        assert_eq!(w.flags, command_flags::CLAMPED);
        assert!(w.torque.iter().all(|t| *t > 0.0 && *t < 1e9));
        b.set_estop(true);
        let out = b.on_state(&state(2, 2));
        assert!(out.flags & sensor_flags::ESTOP != 0);
        let w = b.poll(0).unwrap();
        assert_eq!(
            w.flags,
            command_flags::ESTOP,
            "e-stop answers without the servo"
        );
        b.on_state(&state(3, 3));
        let w = b.on_command(&command(3, 5.0), 0).unwrap();
        assert_eq!(
            (w.flags, w.mode),
            (command_flags::ESTOP, command_mode::SAFE_DAMPING)
        );
        b.set_estop(false);
        b.on_state(&state(4, 4));
        assert_eq!(b.on_command(&command(4, 5.0), 0).unwrap().flags, 0);
    }

    #[test]
    fn a_non_finite_command_is_replaced_by_damping_and_counted() {
        let mut b = bridge();
        b.on_state(&state(1, 1));
        let mut c = command(1, 1.0);
        c.torque[3] = f64::NAN;
        let w = b.on_command(&c, 0).unwrap();
        assert_eq!(w.flags, command_flags::REJECTED);
        assert!(w.torque.iter().all(|t| t.is_finite()));
        assert_eq!(b.on_state(&state(2, 2)).rejected_commands, 1);
    }
}
