//! What a process that runs the simulation takes on its command line (`cb-sim`,
//! `cb-robot-emu`), and the loop timing both use in realtime mode.

use crate::world::{Sim, SimError};
use std::path::PathBuf;

/// Realtime: ticks without a command before the passive hold takes over (20 ms, chosen here).
pub const HOLD_AFTER_TICKS: u64 = 20;
/// Realtime: how long after sending a tick's state the loop waits for its command, ns (chosen
/// here: half the 1 ms period, leaving the rest for the next step).
pub const CMD_WAIT_NS: u64 = 500_000;
/// Lockstep: re-send the state after this long without its command, ns (chosen here: the
/// servo's liveness is the supervisor's business; this only keeps the state visible).
pub const RESEND_NS: u64 = 100_000_000;

/// The simulation's options; `#[command(flatten)]` them into a process's arguments.
#[derive(Debug, Clone, clap::Args)]
pub struct SimArgs {
    /// URDF of the robot (default: the embedded assets/cb_biped.urdf).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// rapier solver iterations.
    #[arg(long)]
    pub iterations: Option<usize>,
    /// Initial joint perturbation, rad (standard deviation).
    #[arg(long, default_value_t = 0.0)]
    pub perturbation: f64,
    /// Seed of the initial perturbation.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

impl SimArgs {
    /// The simulation these options describe ([`Sim::load`]).
    pub fn build(&self) -> Result<Sim, SimError> {
        Sim::load(
            self.model.as_deref(),
            self.iterations,
            self.perturbation,
            self.seed,
        )
    }
}
