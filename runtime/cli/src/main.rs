//! `cb`: launch and inspect process groups, and run the benchmarks and experiments.

mod bench_ipc;
mod bench_sim;
mod group;
mod stats;

use anyhow::Result;
use clap::{Parser, Subcommand};
use std::path::PathBuf;

#[derive(Parser)]
#[command(name = "cb", version, about = "The CB humanoid locomotion runtime")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Start a process group from a launch file and supervise it until it ends.
    Launch {
        /// The launch file (TOML).
        file: PathBuf,
        /// Run length, s of robot time (lockstep: simulated seconds).
        #[arg(long)]
        duration: Option<f64>,
        /// `realtime` or `lockstep`, instead of the file's.
        #[arg(long)]
        mode: Option<cb_runtime::Mode>,
        /// Group name, instead of the file's.
        #[arg(long)]
        group: Option<String>,
        /// Run folder: gets summary.json (and whatever the members write).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Do not print a line per Poincaré section.
        #[arg(long)]
        quiet: bool,
    },
    /// Members of running groups: pid, alive, restarts, loop statistics.
    Status {
        /// Only this group.
        #[arg(long)]
        group: Option<String>,
        /// One JSON object instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Stop a running group (SIGTERM to its supervisor, which stops the members).
    Stop {
        /// The group.
        #[arg(long, default_value = "default")]
        group: String,
    },
    /// Benchmarks: print p50/p99/p99.9/max and ratios against a baseline run alongside.
    Bench {
        #[command(subcommand)]
        which: BenchCmd,
    },
    /// Internal: the far end of `cb bench ipc`.
    #[command(hide = true)]
    BenchPeer {
        /// Which transport.
        kind: String,
        /// iceoryx2 prefix / group / UDP port.
        tag: String,
    },
}

#[derive(Subcommand)]
enum BenchCmd {
    /// IPC round trip of a sensor-state-sized payload: the runtime's helpers (busy-polled and
    /// event-woken), bare iceoryx2, and UDP loopback, in one run.
    Ipc {
        /// Round trips per transport.
        #[arg(long, default_value_t = 20_000)]
        samples: usize,
        /// One JSON object on stdout.
        #[arg(long)]
        json: bool,
    },
    /// Physics step cost of the biped standing, and lockstep throughput of sim + servo.
    Sim {
        /// Steps to time.
        #[arg(long, default_value_t = 5000)]
        steps: usize,
        /// Solver iterations (rapier substeps); default: the sim's own.
        #[arg(long)]
        iterations: Option<usize>,
        /// One JSON object on stdout.
        #[arg(long)]
        json: bool,
    },
}

fn main() -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    match cli.cmd {
        Cmd::Launch {
            file,
            duration,
            mode,
            group,
            out,
            quiet,
        } => group::launch(file, duration, mode, group, out, quiet),
        Cmd::Status { group, json } => group::status(group, json),
        Cmd::Stop { group } => group::stop(&group),
        Cmd::Bench { which } => match which {
            BenchCmd::Ipc { samples, json } => bench_ipc::run(samples, json),
            BenchCmd::Sim {
                steps,
                iterations,
                json,
            } => bench_sim::run(steps, iterations, json),
        },
        Cmd::BenchPeer { kind, tag } => bench_ipc::peer(&kind, &tag),
    }
}
