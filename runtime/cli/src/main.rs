//! `cb`: launch and inspect process groups, and run the benchmarks and experiments.

mod assets;
mod attach;
mod bench;
mod bench_hw;
mod bench_ipc;
mod bench_learner;
mod bench_sim;
mod build_hint;
mod certs;
mod estop;
mod experiment_cmd;
mod faults;
mod group;
mod kdr_cmd;
mod key_cmd;
mod latency;
mod log_cmd;
mod replay_cmd;
mod stats;
mod topic_cmd;
mod view_cmd;

use anyhow::Result;
use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "cb", version, about = "The CB humanoid locomotion runtime")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

/// The commands; each one's arguments belong to the module that runs it.
#[derive(Subcommand)]
enum Cmd {
    /// Start a process group from a launch file and supervise it until it ends.
    Launch(group::LaunchArgs),
    /// Feed a node its logged inputs from a full-rate MCAP log and compare its outputs with the
    /// logged ones: `identical: N ticks`, or the first tick, topic and field that differ.
    Replay(replay_cmd::ReplayArgs),
    /// Members of running groups: pid, alive, restarts, loop statistics.
    Status(group::StatusArgs),
    /// Stop a running group (SIGTERM to its supervisor, which stops the members).
    Stop(group::StopArgs),
    /// Engage (or release) the e-stop of a running group; waits for the robot's confirmation.
    Estop(estop::EstopArgs),
    /// Benchmarks: print p50/p99/p99.9/max and ratios against a baseline run alongside.
    Bench {
        #[command(subcommand)]
        which: bench::BenchCmd,
    },
    /// Kernel dimension reduction of CSV data: writes the M×d projection B.
    Kdr(kdr_cmd::KdrArgs),
    /// The paper's learning experiment, in lockstep with the group's cores: CSVs, PNG plots
    /// and summary.json in DIR.
    Experiment(Box<experiment_cmd::ExperimentArgs>),
    /// Record a running group into an MCAP file (attach and detach at will), or inspect or
    /// repair a log.
    #[command(args_conflicts_with_subcommands = true)]
    Log(log_cmd::LogArgs),
    /// Serve a running group live over the Foxglove WebSocket protocol (robot model, /tf,
    /// joint states and every topic, CDR): Foxglove → Open connection → ws://localhost:8765.
    View(view_cmd::ViewArgs),
    /// A running group's topics from shared memory, as `ros2 topic`: list, echo, hz.
    Topic {
        #[command(subcommand)]
        cmd: topic_cmd::TopicCmd,
    },
    /// Robot link keys (docs/SECURITY.md).
    Key {
        #[command(subcommand)]
        cmd: key_cmd::KeyCmd,
    },
    /// Certificates of a Zenoh link: a lab CA and one per side (docs/SECURITY.md).
    Certs {
        #[command(subcommand)]
        cmd: certs::CertsCmd,
    },
    /// Real-time latency test of a group against the machine's own baseline in the same run:
    /// tick-to-command, wake-up, jitter, compute, one-way IPC; CSV, PNG and a pass/fail line.
    Latency(latency::LatencyArgs),
    /// Measure the fault table (docs/RELIABILITY.md): SIGKILL, a 2 s SIGSTOP and SIGTERM of
    /// each member and of the supervisor, in real groups; writes faults.json/.csv/.md.
    Faults(faults::FaultsArgs),
    /// Internal: the far end of `cb bench ipc`.
    #[command(hide = true)]
    BenchPeer(bench_ipc::PeerArgs),
}

/// One clean message with its chain of causes; the backtrace only with `CB_BACKTRACE=1`
/// (never because `RUST_BACKTRACE` happens to be set). A closed stdout (`cb log info F |
/// head`) ends the program quietly, as for any Unix filter.
fn main() -> std::process::ExitCode {
    // SAFETY: restoring the default disposition of SIGPIPE before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    match run_cli() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            for cause in e.chain().skip(1) {
                eprintln!("  caused by: {cause}");
            }
            if let Some(h) = build_hint::hint(&e) {
                eprintln!("  hint: {h}");
            }
            if std::env::var("CB_BACKTRACE").is_ok_and(|v| v == "1") {
                eprintln!("{}", e.backtrace());
            }
            std::process::ExitCode::FAILURE
        }
    }
}

fn run_cli() -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    match Cli::parse().cmd {
        Cmd::Launch(a) => group::launch(a),
        Cmd::Replay(a) => replay_cmd::main(&a),
        Cmd::Status(a) => group::status(a),
        Cmd::Stop(a) => group::stop(&a),
        Cmd::Estop(a) => estop::main(&a),
        Cmd::Bench { which } => bench::main(which),
        Cmd::Kdr(a) => kdr_cmd::main(a),
        Cmd::Experiment(a) => experiment_cmd::main(*a),
        Cmd::Log(a) => log_cmd::main(a),
        Cmd::View(a) => view_cmd::main(a),
        Cmd::Topic { cmd } => topic_cmd::main(cmd),
        Cmd::Key { cmd } => key_cmd::main(cmd),
        Cmd::Certs { cmd } => certs::main(cmd),
        Cmd::Latency(a) => latency::main(a),
        Cmd::Faults(a) => faults::main(a),
        Cmd::BenchPeer(a) => bench_ipc::peer(&a.kind, &a.tag),
    }
}
