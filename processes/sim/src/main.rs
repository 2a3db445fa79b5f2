//! `cb-sim`: the physics process and clock master of the group. Its behaviour is
//! [`cb_sim::SimNode`]; the runner schedules it in realtime or lockstep.

use anyhow::{Context, Result};
use cb_runtime::{runner, signals, MemberEnv};
use clap::Parser;

#[derive(Parser)]
#[command(about = "The simulated CB biped (rapier3d), 1 kHz clock master")]
struct Args {
    #[command(flatten)]
    sim: cb_sim::SimArgs,
}

fn main() -> Result<()> {
    // The error it exits with also reaches `cb launch`'s message (CB_ERROR_FILE).
    cb_runtime::member::reporting_errors(run)
}

fn run() -> Result<()> {
    let args = Args::parse();
    signals::install();
    let env = MemberEnv::from_env("sim").map_err(anyhow::Error::msg)?;
    let mut node =
        cb_sim::member::node_from_args(&args.sim, &env).context("building the simulation")?;
    runner::run_member(&env, &mut node).with_context(|| format!("member `{}`", env.member))
}
