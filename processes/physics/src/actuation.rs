//! The one e-stop and hold policy of a robot source (`cb-sim`, `cb-robot-emu`).

use crate::args::HOLD_AFTER_TICKS;
use crate::world::Sim;
use cb_shm_types::{estop_command, sensor_flags, EStop, SensorState, N_JOINTS};

/// Damping while the e-stop is engaged, N·m·s/rad (the bridge's default, the servo's
/// safe-mode `kd_safe`).
pub const ESTOP_KD: f64 = 20.0;

/// Realtime: the torque the robot gets from the commands it has (or has not) received — the
/// one e-stop and hold policy of a robot source (`cb-sim`, `cb-robot-emu`).
#[derive(Debug, Clone, Copy, Default)]
pub struct Actuation {
    /// E-stop engaged (latched until released).
    pub estop: bool,
    /// The newest command's torques, N·m.
    pub torque: [f64; N_JOINTS],
    /// A command has come since the start.
    pub have_cmd: bool,
    /// The tick at which the newest command came.
    pub last_cmd_tick: u64,
}

impl Actuation {
    /// Takes a command's torques at `tick`.
    pub fn command(&mut self, torque: [f64; N_JOINTS], tick: u64) {
        self.torque = torque;
        self.last_cmd_tick = tick;
        self.have_cmd = true;
    }

    /// Applies an e-stop request.
    pub fn estop_request(&mut self, e: &EStop) {
        self.estop = e.engage == estop_command::ENGAGE;
    }

    /// Whether the newest command is at most `hold_after` ticks old at `tick`.
    pub fn fresh(&self, tick: u64, hold_after: u64) -> bool {
        self.have_cmd && tick.saturating_sub(self.last_cmd_tick) <= hold_after
    }

    /// The torque for the step at `tick` from `state`: damping under the e-stop; the newest
    /// command while it is [`Actuation::fresh`] within `hold_after` ticks; else the passive
    /// hold.
    pub fn torque_holding_after(
        &self,
        sim: &Sim,
        state: &SensorState,
        tick: u64,
        hold_after: u64,
    ) -> [f64; N_JOINTS] {
        if self.estop {
            Sim::damping_torque(state, ESTOP_KD)
        } else if self.fresh(tick, hold_after) {
            self.torque
        } else {
            sim.hold_torque(state)
        }
    }

    /// [`Actuation::torque_holding_after`] with the sim's [`HOLD_AFTER_TICKS`].
    pub fn torque(&self, sim: &Sim, state: &SensorState, tick: u64) -> [f64; N_JOINTS] {
        self.torque_holding_after(sim, state, tick, HOLD_AFTER_TICKS)
    }

    /// The state as published: flagged while the e-stop is engaged.
    pub fn flagged(&self, s: SensorState) -> SensorState {
        let mut out = s;
        if self.estop {
            out.flags |= sensor_flags::ESTOP;
        }
        out
    }
}
