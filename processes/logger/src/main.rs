//! `cb-logger`: the logger as a member of a launch file.
//!
//! Records every topic of its group into `--out` (default `$CB_OUT/log.mcap`, else
//! `<group>.mcap`), finishes the file on SIGINT/SIGTERM, and prints per-topic counts and losses
//! at the end. It sends heartbeats like every member; mark it `optional = true` in the launch
//! file so that a failure (a full disk) does not stop the robot.

use anyhow::{Context, Result};
use cb_logger::{record, RecordOptions, RunInfo, SinkOptions};
use cb_runtime::member::Heartbeater;
use cb_runtime::{signals, MemberEnv};
use cb_shm_types::member_state;
use clap::Parser;
use std::path::PathBuf;

#[derive(Parser)]
#[command(about = "Record every topic of a group into an MCAP file")]
struct Args {
    /// Output file (default: `$CB_OUT/log.mcap`, else `<group>.mcap`).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Stop after this many seconds of wall time.
    #[arg(long)]
    duration: Option<f64>,
    /// URDF to attach (default: the embedded assets/cb_biped.urdf).
    #[arg(long)]
    urdf: Option<PathBuf>,
    /// Close a chunk at least this often, ms.
    #[arg(long, default_value_t = 500)]
    flush_ms: u64,
    /// Leave out the Foxglove base-pose and joint-state channels.
    #[arg(long)]
    no_foxglove: bool,
    /// Write only every Nth tick of the 1 kHz topics (sensor, command, oscillator); the
    /// others are written whole. Loss is still counted on every sample.
    #[arg(long, default_value_t = 1)]
    decimate: u64,
}

fn main() -> Result<()> {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .init();
    let args = Args::parse();
    signals::install();
    let env = MemberEnv::from_env("logger").map_err(anyhow::Error::msg)?;
    let out = args.out.clone().unwrap_or_else(|| match &env.out {
        Some(dir) => dir.join("log.mcap"),
        None => PathBuf::from(format!("{}.mcap", env.group)),
    });
    let mut run = RunInfo {
        group: env.group.clone(),
        ..Default::default()
    };
    run.extra
        .insert("git_revision".into(), cb_logger::GIT_REVISION.into());
    run.extra.insert("mode".into(), env.mode.to_string());
    run.extra.insert("member".into(), env.member.clone());
    run.extra.insert("seed".into(), env.seed.to_string());
    run.extra
        .insert("decimate".into(), args.decimate.max(1).to_string());
    if let Ok(p) = std::env::var("CB_LAUNCH") {
        if let Ok(text) = std::fs::read_to_string(&p) {
            run.launch = Some((p, text));
        }
    }
    run.urdf = Some(match &args.urdf {
        Some(p) => (
            p.display().to_string(),
            std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?,
        ),
        None => ("cb_biped.urdf".into(), cb_logger::DEFAULT_URDF.into()),
    });
    let opts = RecordOptions {
        group: env.group.clone(),
        prefix: env.prefix.clone(),
        member: env.member.clone(),
        out,
        subscribe_known: true,
        duration_s: args.duration,
        sink: SinkOptions {
            flush_ns: args.flush_ms.clamp(10, 1000) * 1_000_000,
            foxglove: !args.no_foxglove,
            decimate: args.decimate.max(1),
            ..Default::default()
        },
        run,
    };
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
    eprintln!(
        "[{}] {}: {} messages in {:.1} s, {} lost",
        env.member, report.path, report.messages, report.seconds, report.missed
    );
    for (topic, c) in &report.topics {
        eprintln!(
            "[{}]   {topic:<28} {:>9} messages {:>6} lost",
            env.member, c.messages, c.missed
        );
    }
    for f in &report.foreign {
        eprintln!("[{}]   not logged (unknown type): {f}", env.member);
    }
    if let Some(e) = report.error {
        anyhow::bail!("recording stopped early: {e} (chunks flushed before it are in the file)");
    }
    Ok(())
}
