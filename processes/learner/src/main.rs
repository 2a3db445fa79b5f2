//! `cb-learner`: the learner process. Its behaviour is [`cb_learner::LearnerNode`]: it answers
//! each section sample with a policy command (and, at a trial's end, a reset request),
//! publishes learner statistics and checkpoints every trial; restarted, it resumes from the
//! checkpoint.

use anyhow::{Context, Result};
use cb_locomotion::GroupSettings;
use cb_runtime::{runner, signals, MemberEnv};
use clap::Parser;

#[derive(Parser)]
#[command(about = "Actor-critic on KDR features, once per Poincaré section")]
struct Args {
    #[command(flatten)]
    learner: cb_learner::LearnerArgs,
}

fn main() -> Result<()> {
    // The error it exits with also reaches `cb launch`'s message (CB_ERROR_FILE).
    cb_runtime::member::reporting_errors(run)
}

fn run() -> Result<()> {
    let args = Args::parse();
    signals::install();
    let env = MemberEnv::from_env("learner").map_err(anyhow::Error::msg)?;
    let settings = GroupSettings::from_env().map_err(anyhow::Error::msg)?;
    let mut node = cb_learner::member::any_node_from_args(&args.learner, &env, &settings)?;
    runner::run_member(&env, node.as_mut()).with_context(|| format!("member `{}`", env.member))
}
