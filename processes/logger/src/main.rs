//! `cb-logger`: the logger as a member of a launch file.
//!
//! Records every topic of its group into `--out` (default `$CB_OUT/log.mcap`, else
//! `<group>.mcap`), finishes the file on SIGINT/SIGTERM, and prints per-topic counts and losses
//! at the end. It sends heartbeats like every member; mark it `optional = true` in the launch
//! file so that a failure (a full disk) does not stop the robot.

use anyhow::{Context, Result};
use cb_logger::{record, LoggerArgs};
use cb_runtime::member::Heartbeater;
use cb_runtime::{signals, MemberEnv};
use cb_shm_types::member_state;
use clap::Parser;

fn main() -> Result<()> {
    // The error it exits with also reaches `cb launch`'s message (CB_ERROR_FILE).
    cb_runtime::member::reporting_errors(run)
}

fn run() -> Result<()> {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .init();
    let args = LoggerArgs::parse();
    signals::install();
    // A logger whose supervisor dies finishes its file and stops, as the other members do.
    cb_runtime::runner::stop_with_parent();
    let env = MemberEnv::from_env("logger").map_err(anyhow::Error::msg)?;
    let opts = args.options(&env)?;
    let ctx = env.connect().context("joining the group")?;
    let mut hb = Heartbeater::new(&ctx)?;
    // The first heartbeat goes out from the first `stop` check, once every subscription
    // exists: members started `after` the logger lose nothing.
    let mut stop = || {
        let _ = hb.beat(member_state::RUNNING, 0, false);
        signals::terminate_requested()
    };
    let report = record(&opts, &mut stop, &mut |_, _| {})
        .with_context(|| format!("recording group `{}`", env.group))?;
    let m = &env.member;
    eprintln!(
        "[{m}] {}: {} messages in {:.1} s, {} lost",
        report.path, report.messages, report.seconds, report.missed
    );
    // Every topic with `cb launch --verbose` (CB_VERBOSE=1); else only those that lost
    // samples (`cb log info` lists them all).
    let verbose = std::env::var("CB_VERBOSE").is_ok_and(|v| v == "1");
    for (topic, c) in &report.topics {
        if verbose || c.missed > 0 {
            eprintln!(
                "[{m}]   {topic:<28} {:>9} messages {:>6} lost",
                c.messages, c.missed
            );
        }
    }
    for f in &report.foreign {
        eprintln!("[{m}]   not logged (unknown type): {f}");
    }
    if let Some(e) = report.error {
        let sealed = match report.sealed {
            Some(Ok(s)) => format!(
                "the file is sealed up to the failure ({} bytes kept, {} cut)",
                s.kept_bytes, s.dropped_bytes
            ),
            Some(Err(se)) => format!("sealing it failed too: {se}; `cb log recover` reads it"),
            None => String::new(),
        };
        anyhow::bail!("recording stopped early: {e}; {sealed}");
    }
    Ok(())
}
