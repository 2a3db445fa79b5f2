//! `cb`: launch and inspect process groups, and run the benchmarks and experiments.

mod bench_hw;
mod bench_ipc;
mod bench_sim;
mod estop;
mod group;
mod kdr_cmd;
mod latency;
mod log_cmd;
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
        /// The group seed every member derives its seeds from [default: 1].
        #[arg(long)]
        seed: Option<u64>,
        /// Learning trials, over the learner's own `--trials`.
        #[arg(long)]
        trials: Option<u64>,
        /// Run every member in this process, in lockstep, in start order (the same numerics
        /// as the multi-process lockstep group).
        #[arg(long)]
        in_process: bool,
    },
    /// Feed a node its logged inputs from a full-rate MCAP log and compare its outputs with the
    /// logged ones: `identical: N ticks`, or the first tick, topic and field that differ.
    Replay {
        /// The log (written by a group's logger without --decimate).
        log: PathBuf,
        /// `servo` or `learner`.
        #[arg(long)]
        node: String,
        /// The group seed, over the one the log records.
        #[arg(long)]
        seed: Option<u64>,
        /// Servo parameters (TOML) instead of the launch file's: where would other gains
        /// have answered otherwise.
        #[arg(long)]
        params: Option<PathBuf>,
        /// One JSON object: ticks, mismatches, first_mismatch_tick, first_mismatch.
        #[arg(long)]
        json: bool,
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
    /// Engage (or release) the e-stop of a running group; waits for the robot's confirmation.
    Estop {
        /// The group.
        #[arg(long, default_value = "default")]
        group: String,
        /// Release instead of engage.
        #[arg(long)]
        release: bool,
        /// Why (recorded in the request).
        #[arg(long, default_value = "operator")]
        reason: String,
        /// Fail when not confirmed within this many seconds.
        #[arg(long, default_value_t = 2.0)]
        timeout: f64,
    },
    /// Benchmarks: print p50/p99/p99.9/max and ratios against a baseline run alongside.
    Bench {
        #[command(subcommand)]
        which: BenchCmd,
    },
    /// Kernel dimension reduction of CSV data: writes the M×d projection B.
    Kdr {
        /// Inputs, one row per sample (CSV, optional header).
        #[arg(long)]
        x: PathBuf,
        /// Responses, one row per sample; several columns allowed.
        #[arg(long)]
        y: PathBuf,
        /// Feature dimension, or `auto` (cross-validated).
        #[arg(long, default_value = "1")]
        dim: String,
        /// `kdr` (iterative, eq. 6) or `gkdr` (gradient-based, closed form).
        #[arg(long, default_value = "kdr")]
        method: String,
        /// Kernel width on Z: s in exp(−‖a−b‖²/(2s²)) (eq. 8). Default: median heuristic.
        #[arg(long)]
        sigma_x: Option<f64>,
        /// Kernel width on Y, same convention.
        #[arg(long)]
        sigma_y: Option<f64>,
        /// Regularisation ε of eq. 6 (default 1e-3).
        #[arg(long)]
        eps: Option<f64>,
        /// Random restarts besides the gKDR start.
        #[arg(long, default_value_t = 2)]
        restarts: usize,
        /// Seed of the random starts.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Take the inputs as given instead of standardising each column.
        #[arg(long)]
        no_standardize: bool,
        /// Write the seeded random-projection baseline instead of fitting.
        #[arg(long)]
        random: bool,
        /// Output CSV: M rows, d columns.
        #[arg(long)]
        out: PathBuf,
    },
    /// The paper's learning experiment, in lockstep with the group's cores: CSVs, PNG plots
    /// and summary.json in DIR.
    Experiment {
        /// `stepping` or `walking`.
        task: String,
        /// `kdr`, `random` or `both`.
        #[arg(long, default_value = "both")]
        features: String,
        /// Runs per feature kind.
        #[arg(long, default_value_t = 10)]
        runs: usize,
        /// Learning trials per run [default: the task's, 40 stepping, 120 walking: where the
        /// KDR learner plateaus, docs/LEARNING.md].
        #[arg(long)]
        trials: Option<usize>,
        /// Parallel runs.
        #[arg(long, default_value_t = 2)]
        jobs: usize,
        /// Seed.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Servo parameter file (TOML, as `cb-servo --params`) instead of the task's built-in
        /// parameters (e.g. to study another gain or amplitude).
        #[arg(long)]
        params: Option<PathBuf>,
        /// Learner settings to put over the task's defaults (TOML, any subset of
        /// `cb_learner::LearnerConfig`, e.g. `reward_scale = 500` or `[ac]` `alpha_actor = 0.3`).
        #[arg(long)]
        learner: Option<PathBuf>,
        /// The group's launch file, instead of the task's built-in one
        /// (assets/launch/stepping.toml, walking-learning.toml); its servo parameters apply
        /// unless `--params` is given.
        #[arg(long)]
        launch: Option<PathBuf>,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
    },
    /// Record a running group into an MCAP file (attach and detach at will), or inspect or
    /// repair a log.
    #[command(args_conflicts_with_subcommands = true)]
    Log {
        #[command(subcommand)]
        cmd: Option<LogCmd>,
        /// The group to record.
        #[arg(long)]
        group: Option<String>,
        /// Output file (default `<group>-<unix time>.mcap`).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Stop after this many seconds (default: at Ctrl-C).
        #[arg(long)]
        duration: Option<f64>,
        /// Leave out the Foxglove base-pose and joint-state channels.
        #[arg(long)]
        no_foxglove: bool,
    },
    /// Real-time latency test of a group against the machine's own baseline in the same run:
    /// tick-to-command, wake-up, jitter, compute, one-way IPC; CSV, PNG and a pass/fail line.
    Latency {
        /// Launch file (default: the built-in sim + servo at SCHED_FIFO 80).
        #[arg(long)]
        launch: Option<PathBuf>,
        /// Run length, s.
        #[arg(long, default_value_t = 10.0)]
        duration: f64,
        /// Background load while measuring.
        #[arg(long, value_enum, default_value = "none")]
        load: latency::Load,
        /// Attach the MCAP logger to the group while measuring.
        #[arg(long)]
        logger: bool,
        /// Run folder (reports, latency.csv, latency.png, latency.json).
        #[arg(long, default_value = "runs/latency")]
        out: PathBuf,
        /// SCHED_FIFO priority of the baseline loop (the members' own come from the file).
        #[arg(long, default_value_t = 80)]
        priority: u8,
        /// Fail when the servo misses more deadlines than this.
        #[arg(long)]
        max_miss: Option<u64>,
        /// Fail when tick-to-command p99.9 exceeds this, µs.
        #[arg(long)]
        p999_us: Option<f64>,
        /// Fail when tick-to-command p99 exceeds this, µs.
        #[arg(long)]
        p99_us: Option<f64>,
        /// One JSON object on stdout.
        #[arg(long)]
        json: bool,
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
enum LogCmd {
    /// Topics, message counts, time range and losses of a log.
    Info {
        /// The MCAP file.
        file: PathBuf,
        /// One JSON object instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Rewrite an unfinished log (a killed logger, a full disk) into a valid indexed file.
    Recover {
        /// The unfinished file.
        input: PathBuf,
        /// The new file.
        output: PathBuf,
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
        /// Robot time of each lockstep group run, s (the group's start and stop are inside the
        /// timed span, so short runs understate the steady rate).
        #[arg(long, default_value_t = 30.0)]
        lockstep_seconds: f64,
        /// One JSON object on stdout.
        #[arg(long)]
        json: bool,
    },
    /// The servo step's cost, and its realtime wake-up latency against a plain
    /// clock_nanosleep loop at the same priority in the same run.
    Servo {
        /// Realtime run length, s.
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        /// One JSON object on stdout.
        #[arg(long)]
        json: bool,
    },
    /// The hardware-loop latency (robot-emu → UDP → bridge → servo → back) against the sim
    /// path, both realtime, in one invocation.
    Hw {
        /// Realtime run length of each path, s.
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        /// Folder for bench-hw.{csv,png,json} and the runs' reports (default: a temp folder).
        #[arg(long)]
        out: Option<PathBuf>,
        /// One JSON object on stdout.
        #[arg(long)]
        json: bool,
    },
    /// Logger throughput, and the servo's tick-to-command latency with and without the logger
    /// attached, in one run.
    Log {
        /// Realtime run length of each of the two group runs, s.
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        /// One JSON object on stdout.
        #[arg(long)]
        json: bool,
    },
    /// KDR fit time at the paper's sizes and larger, against a numpy reference.
    Kdr {
        /// One JSON object on stdout.
        #[arg(long)]
        json: bool,
    },
}

/// `cb replay`.
fn replay(
    log: &std::path::Path,
    node: &str,
    seed: Option<u64>,
    params: Option<&std::path::Path>,
    json: bool,
) -> Result<()> {
    use anyhow::Context;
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
    let cli = Cli::parse();
    match cli.cmd {
        Cmd::Launch {
            file,
            duration,
            mode,
            group,
            out,
            quiet,
            seed,
            trials,
            in_process,
        } => group::launch(group::LaunchArgs {
            file,
            duration,
            mode,
            group,
            out,
            quiet,
            seed,
            trials,
            in_process,
        }),
        Cmd::Status { group, json } => group::status(group, json),
        Cmd::Replay {
            log,
            node,
            seed,
            params,
            json,
        } => replay(&log, &node, seed, params.as_deref(), json),
        Cmd::Stop { group } => group::stop(&group),
        Cmd::Estop {
            group,
            release,
            reason,
            timeout,
        } => estop::run(&group, release, &reason, timeout),
        Cmd::Bench { which } => match which {
            BenchCmd::Ipc { samples, json } => bench_ipc::run(samples, json),
            BenchCmd::Sim {
                steps,
                iterations,
                lockstep_seconds,
                json,
            } => bench_sim::run(steps, iterations, lockstep_seconds, json),
            BenchCmd::Kdr { json } => kdr_cmd::bench(json),
            BenchCmd::Log { seconds, json } => log_cmd::bench(seconds, json),
            BenchCmd::Servo { seconds, json } => bench_sim::servo(seconds, json),
            BenchCmd::Hw { seconds, out, json } => bench_hw::run(seconds, out, json),
        },
        Cmd::Log {
            cmd,
            group,
            out,
            duration,
            no_foxglove,
        } => match cmd {
            Some(LogCmd::Info { file, json }) => log_cmd::info(&file, json),
            Some(LogCmd::Recover { input, output }) => log_cmd::recover(&input, &output),
            None => {
                let Some(group) = group else {
                    anyhow::bail!("cb log: give --group G (or a subcommand: info, recover)");
                };
                let out = out.unwrap_or_else(|| log_cmd::default_out(&group));
                log_cmd::attach(&group, &out, duration, !no_foxglove)
            }
        },
        Cmd::Latency {
            launch,
            duration,
            load,
            logger,
            out,
            priority,
            max_miss,
            p999_us,
            p99_us,
            json,
        } => latency::run(
            latency::LatencyOptions {
                launch,
                duration_s: duration,
                load,
                logger,
                out,
                priority,
                udp_samples: 20_000,
            },
            latency::Thresholds {
                max_miss,
                p999_us,
                p99_us,
            },
            json,
        ),
        Cmd::BenchPeer { kind, tag } => bench_ipc::peer(&kind, &tag),
        Cmd::Experiment {
            task,
            features,
            runs,
            trials,
            jobs,
            seed,
            params,
            learner,
            launch,
            out,
        } => cb_group::experiment::run(
            &task, &features, runs, trials, jobs, seed, params, learner, launch, out,
        ),
        Cmd::Kdr {
            x,
            y,
            dim,
            method,
            sigma_x,
            sigma_y,
            eps,
            restarts,
            seed,
            no_standardize,
            random,
            out,
        } => kdr_cmd::run(
            x,
            y,
            dim,
            method,
            sigma_x,
            sigma_y,
            eps,
            restarts,
            seed,
            no_standardize,
            random,
            out,
        ),
    }
}
