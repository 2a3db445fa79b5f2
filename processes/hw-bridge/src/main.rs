//! `cb-hw-bridge`: stands in for `cb-sim` in a group, with a robot controller behind it. Its
//! behaviour is [`cb_hw_bridge::BridgeNode`]; the runner steps it back to back (the robot link
//! paces it) and writes `latency-<member>.json` at exit.

use anyhow::{Context, Result};
use cb_runtime::{runner, signals, MemberEnv};
use clap::Parser;

#[derive(Parser)]
#[command(
    about = "Hardware bridge: the group's sensor/command topics ⇄ the CB wire protocol over UDP"
)]
struct Args {
    #[command(flatten)]
    bridge: cb_hw_bridge::BridgeArgs,
}

fn main() -> Result<()> {
    // The error it exits with also reaches `cb launch`'s message (CB_ERROR_FILE).
    cb_runtime::member::reporting_errors(run)
}

fn run() -> Result<()> {
    let args = Args::parse();
    signals::install();
    let env = MemberEnv::from_env("hw-bridge").map_err(anyhow::Error::msg)?;
    // Paths in the arguments resolve against the launch file's folder.
    let mut a = args.bridge;
    a.urdf = a.urdf.map(|p| env.resolve(&p));
    a.key_file = a.key_file.map(|p| env.resolve(&p));
    let mut node = cb_hw_bridge::BridgeNode::new(a, env.mode)?;
    runner::run_member(&env, &mut node).with_context(|| format!("member `{}`", env.member))
}
