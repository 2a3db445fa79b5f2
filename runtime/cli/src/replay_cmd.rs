//! `cb replay`: a node fed its logged inputs, its outputs compared with the logged ones.

use anyhow::{Context, Result};
use std::path::PathBuf;

/// `cb replay`'s arguments.
#[derive(clap::Args)]
pub struct ReplayArgs {
    /// The log (written by a group's logger without --decimate).
    pub log: PathBuf,
    /// `servo` or `learner`.
    #[arg(long)]
    pub node: String,
    /// The group seed, over the one the log records.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Servo parameters (TOML) instead of the launch file's: where would other gains
    /// have answered otherwise.
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// One JSON object: ticks, mismatches, first_mismatch_tick, first_mismatch.
    #[arg(long)]
    pub json: bool,
}

/// `cb replay`.
pub fn main(a: &ReplayArgs) -> Result<()> {
    run(&a.log, &a.node, a.seed, a.params.as_deref(), a.json)
}

/// `cb replay`.
pub fn run(
    log: &std::path::Path,
    node: &str,
    seed: Option<u64>,
    params: Option<&std::path::Path>,
    json: bool,
) -> Result<()> {
    use cb_group::replay::{replay, ReplayNode};
    let which = match node {
        "servo" => ReplayNode::Servo,
        "learner" => ReplayNode::Learner,
        n => anyhow::bail!("--node {n}: `servo` or `learner`"),
    };
    let r =
        replay(log, which, seed, params).with_context(|| format!("replaying {}", log.display()))?;
    if json {
        println!("{}", serde_json::to_string_pretty(&r.to_json())?);
    } else if let Some(m) = &r.first_mismatch {
        println!(
            "differs: {} of {} outputs over {} ticks; first at tick {}, topic {}, field {}: logged {}, replayed {}",
            r.mismatches, r.compared, r.ticks, m.tick, m.topic, m.field, m.logged, m.replayed
        );
    } else {
        println!(
            "identical: {} ticks ({} outputs compared, {} log)",
            r.ticks, r.compared, r.mode
        );
    }
    if r.mismatches > 0 {
        anyhow::bail!("the replayed {node} differs from the log");
    }
    Ok(())
}
