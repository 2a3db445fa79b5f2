//! What a process that runs the simulation takes on its command line (`cb-sim`,
//! `cb-robot-emu`), and the loop timing both use in realtime mode.

use crate::disturbance::{Pushes, PushesError};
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
    /// Push the torso after every reset, each push an impulse drawn from LO..HI N·s over
    /// 0.1 s in a random horizontal direction, from 10 s after the reset
    /// (`cb_physics::Pushes::walking`; drawn from the reset's seed).
    #[arg(long, value_name = "LO,HI", value_delimiter = ',')]
    pub push_impulse: Option<Vec<f64>>,
    /// With `--push-impulse`: the time between pushes, drawn from LO..HI s.
    #[arg(
        long,
        value_name = "LO,HI",
        value_delimiter = ',',
        requires = "push_impulse"
    )]
    pub push_interval: Option<Vec<f64>>,
}

impl SimArgs {
    /// The pushes these options ask for, checked (`None`: no `--push-impulse`).
    pub fn pushes(&self) -> Result<Option<Pushes>, PushesError> {
        let Some(j) = &self.push_impulse else {
            return Ok(None);
        };
        let &[lo, hi] = j.as_slice() else {
            return Err(PushesError::Invalid(
                "--push-impulse takes two numbers, LO,HI",
            ));
        };
        let mut p = Pushes::walking().with_impulse(lo, hi);
        if let Some(i) = &self.push_interval {
            let &[lo, hi] = i.as_slice() else {
                return Err(PushesError::Invalid(
                    "--push-interval takes two numbers, LO,HI",
                ));
            };
            p = p.with_interval(lo, hi);
        }
        p.validate()?;
        Ok(Some(p))
    }

    /// The simulation these options describe ([`Sim::load`]).
    pub fn build(&self) -> Result<Sim, SimError> {
        Sim::load(
            self.model.as_deref(),
            self.iterations,
            self.pushes()?,
            self.perturbation,
            self.seed,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        a: SimArgs,
    }

    fn pushes(args: &[&str]) -> Result<Option<Pushes>, PushesError> {
        Cli::try_parse_from(std::iter::once("cb-sim").chain(args.iter().copied()))
            .map_err(|_| PushesError::Invalid("clap"))?
            .a
            .pushes()
    }

    #[test]
    fn push_options_set_the_pushes_and_bad_ones_are_refused() {
        assert_eq!(pushes(&[]), Ok(None));
        assert_eq!(
            pushes(&["--push-impulse", "2,5"]),
            Ok(Some(Pushes::walking().with_impulse(2.0, 5.0)))
        );
        assert_eq!(
            pushes(&["--push-impulse", "2,5", "--push-interval", "3,6"]),
            Ok(Some(
                Pushes::walking()
                    .with_impulse(2.0, 5.0)
                    .with_interval(3.0, 6.0)
            ))
        );
        assert!(pushes(&["--push-impulse", "5,2"]).is_err());
        assert!(pushes(&["--push-impulse", "5"]).is_err());
        assert!(pushes(&["--push-impulse", "1,2,3"]).is_err());
        assert!(
            pushes(&["--push-interval", "3,6"]).is_err(),
            "an interval without impulses"
        );
    }
}
