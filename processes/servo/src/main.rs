//! `cb-servo`: the 1 kHz servo process. Its behaviour is [`cb_servo::ServoNode`]; the runner
//! schedules it in realtime or lockstep and writes `latency-<member>.json` at exit.

use anyhow::{Context, Result};
use cb_runtime::{runner, signals, MemberEnv};
use clap::Parser;

#[derive(Parser)]
#[command(about = "The hard-real-time servo: oscillators, patterns, PD, Poincaré sections")]
struct Args {
    #[command(flatten)]
    servo: cb_servo::ServoArgs,
}

fn main() -> Result<()> {
    // The error it exits with also reaches `cb launch`'s message (CB_ERROR_FILE).
    cb_runtime::member::reporting_errors(run)
}

fn run() -> Result<()> {
    let args = Args::parse();
    signals::install();
    let env = MemberEnv::from_env("servo").map_err(anyhow::Error::msg)?;
    let mut node = cb_servo::member::node_from_args(&args.servo, &env)?;
    runner::run_member(&env, &mut node).with_context(|| format!("member `{}`", env.member))
}
