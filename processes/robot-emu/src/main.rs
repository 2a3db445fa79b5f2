//! `cb-robot-emu`: an emulated CB robot controller, [`cb_robot_emu::EmuNode`], scheduled by
//! the runner (its 1 kHz loop in realtime; paced by its UDP link in lockstep).

use anyhow::{Context, Result};
use cb_robot_emu::{EmuArgs, EmuNode};
use cb_runtime::{runner, signals, MemberEnv};
use clap::Parser;

fn main() -> Result<()> {
    // The error it exits with also reaches `cb launch`'s message (CB_ERROR_FILE).
    cb_runtime::member::reporting_errors(run)
}

fn run() -> Result<()> {
    let mut args = EmuArgs::parse();
    signals::install();
    let env = MemberEnv::from_env("robot-emu").map_err(anyhow::Error::msg)?;
    // Paths in the arguments resolve against the launch file's folder.
    args.key_file = args.key_file.map(|p| env.resolve(&p));
    args.sim.model = args.sim.model.map(|p| env.resolve(&p));
    let sim = args.sim.build().context("building the simulation")?;
    let mut node = EmuNode::new(sim, &args, env.duration_s)?;
    runner::run_member(&env, &mut node).with_context(|| format!("member `{}`", env.member))
}
