//! `cb`: launch and inspect process groups, and run the benchmarks and experiments.

mod assets;
mod bench_hw;
mod bench_ipc;
mod bench_sim;
mod build_hint;
mod certs;
mod estop;
mod faults;
mod group;
mod kdr_cmd;
mod latency;
mod log_cmd;
mod stats;
mod topic_cmd;
mod view_cmd;

use anyhow::{Context, Result};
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
        /// No progress bar or progress lines.
        #[arg(long)]
        quiet: bool,
        /// Also print a line per Poincaré section.
        #[arg(long)]
        verbose: bool,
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
        /// `stepping` or `walking`; `all` (stepping, walking with its constant sweep, and
        /// walking disturbed by pushes, with an index.md of every figure); or `merge` followed
        /// by the shards' folders.
        task: String,
        /// With `merge`: the shards' output folders.
        shards: Vec<PathBuf>,
        /// `kdr`, `random` or `both`.
        #[arg(long, default_value = "both")]
        features: String,
        /// Runs per feature kind.
        #[arg(long, default_value_t = 10)]
        runs: usize,
        /// A shard: run indices from this one (with the seeds they get in a whole run)...
        #[arg(long, requires = "runs_to")]
        runs_from: Option<usize>,
        /// ...up to, not including, this one (`cb experiment merge` joins the shards).
        #[arg(long, requires = "runs_from")]
        runs_to: Option<usize>,
        /// Learning trials per run [default: the task's, 40 stepping, 120 walking: where the
        /// KDR learner plateaus, docs/EXPERIMENTS.md].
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
        /// Walking: instead of learning, walk every constant A_walk from 0 to 20° in 1° steps
        /// (`--sweep-min-deg`, `--sweep-step-deg`, `--sweep-max-deg`) from the learners'
        /// evaluation resets (`--runs` of them, 30 s each): the baseline a learned walk must
        /// beat.
        #[arg(long)]
        sweep_constant: bool,
        /// Walking: `pushes` pushes the torso at random times after every reset, in the
        /// learning runs and the evaluations (`cb_physics::Pushes::walking`), and runs the
        /// constant baseline beside the learners; `none` leaves the robot undisturbed.
        #[arg(long, default_value = "none", value_parser = ["none", "pushes"])]
        disturbance: String,
        /// With `--disturbance pushes`: each push's impulse drawn from LO..HI N·s
        /// [default: 3,8].
        #[arg(long, value_name = "LO,HI", value_delimiter = ',')]
        push_impulse: Option<Vec<f64>>,
        /// With `--disturbance pushes`: the constant baseline's A_walk, degrees [default: 16,
        /// the best never-falling constant of the undisturbed sweep].
        #[arg(long)]
        constant_deg: Option<f64>,
        /// Walking: the constant sweep's top amplitude, degrees (0° to it in 1° steps).
        #[arg(long, default_value_t = cb_group::experiment::SWEEP_MAX_DEG)]
        sweep_max_deg: u32,
        /// With `--sweep-constant`: the sweep's lowest amplitude, degrees.
        #[arg(long, default_value_t = 0.0, requires = "sweep_constant")]
        sweep_min_deg: f64,
        /// With `--sweep-constant`: the sweep's spacing, degrees (e.g. 0.25 about the best
        /// constant).
        #[arg(long, default_value_t = 1.0, requires = "sweep_constant")]
        sweep_step_deg: f64,
        /// Run the experiment as a Slurm job array, one shard per array task, and a merge job
        /// after them (`sbatch`; prints the job ids; docs/SCALING.md). The `cb` binary and
        /// `--out` must be on a file system every node sees.
        #[arg(long)]
        slurm: bool,
        /// With `--slurm`: the partition of both jobs.
        #[arg(long, requires = "slurm")]
        partition: Option<String>,
        /// With `--slurm`: at most this many array tasks at once.
        #[arg(long, requires = "slurm")]
        array_parallelism: Option<usize>,
        /// With `--slurm`: runs each array task holds.
        #[arg(long, default_value_t = 1, requires = "slurm")]
        runs_per_shard: usize,
        /// `--slurm`, but only write OUT/slurm/shards.sbatch and merge.sbatch: submit nothing.
        #[arg(long)]
        slurm_script_only: bool,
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
        /// Leave out the robot description, transform and joint-state channels.
        #[arg(long)]
        no_foxglove: bool,
        /// Message encoding: `cdr` (ROS 2, with `ros2msg` schemas) or `json`.
        #[arg(long, default_value = "cdr")]
        encoding: cb_logger::Encoding,
    },
    /// Serve a running group live over the Foxglove WebSocket protocol (robot model, /tf,
    /// joint states and every topic, CDR): Foxglove → Open connection → ws://localhost:8765.
    View {
        /// The group.
        #[arg(long)]
        group: String,
        /// Address to listen on.
        #[arg(long, default_value = "127.0.0.1:8765")]
        bind: String,
        /// Stop after this many seconds (default: at Ctrl-C).
        #[arg(long)]
        duration: Option<f64>,
        /// Send the 1 kHz topics and the robot model channels at every Nth tick.
        #[arg(long, default_value_t = 20)]
        decimate: u64,
        /// A browser origin to serve besides the local ones, exactly as the browser sends it
        /// (e.g. `https://app.foxglove.dev`); repeatable.
        #[arg(long = "allow-origin")]
        allow_origins: Vec<String>,
    },
    /// A running group's topics from shared memory, as `ros2 topic`: list, echo, hz.
    Topic {
        #[command(subcommand)]
        cmd: TopicCmd,
    },
    /// Robot link keys (docs/SECURITY.md).
    Key {
        #[command(subcommand)]
        cmd: KeyCmd,
    },
    /// Certificates of a Zenoh link: a lab CA and one per side (docs/SECURITY.md).
    Certs {
        #[command(subcommand)]
        cmd: CertsCmd,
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
    /// Measure the fault table (docs/RELIABILITY.md): SIGKILL, a 2 s SIGSTOP and SIGTERM of
    /// each member and of the supervisor, in real groups; writes faults.json/.csv/.md.
    Faults {
        /// Run folders of the cases and the tables.
        #[arg(long, default_value = "runs/faults")]
        out: PathBuf,
        /// Modes: `realtime`, `lockstep` or `both`.
        #[arg(long, default_value = "both")]
        mode: String,
        /// Only these targets (members or `supervisor`), comma-separated.
        #[arg(long, value_delimiter = ',')]
        only: Option<Vec<String>>,
        /// The rows as one JSON array on stdout.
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
    /// Write the ROS 2 interface package `cb_msgs` (a `.msg` per payload, package.xml,
    /// CMakeLists.txt) so that a ROS 2 workspace can build the types of a CDR log.
    Msgs {
        /// The package folder to create (`…/src/cb_msgs` in a colcon workspace).
        #[arg(long)]
        out: PathBuf,
    },
}

#[derive(Subcommand)]
enum TopicCmd {
    /// Every topic of the group with its payload type.
    List {
        /// The group.
        #[arg(long)]
        group: String,
        /// JSON on stdout.
        #[arg(long)]
        json: bool,
    },
    /// Each sample's decoded fields, one JSON object a line.
    Echo {
        /// The group.
        #[arg(long)]
        group: String,
        /// Topic: `sensor` or `cb/<group>/sensor`.
        topic: String,
        /// Stop after this many samples.
        #[arg(long)]
        count: Option<u64>,
        /// Print every Nth sample.
        #[arg(long, default_value_t = 1)]
        every: u64,
        /// Write to this file instead of stdout.
        #[arg(long)]
        output: Option<PathBuf>,
    },
    /// The topic's rate from the publishers' stamps, its period spread and lost samples: a
    /// line a second, and the whole run at the end.
    Hz {
        /// The group.
        #[arg(long)]
        group: String,
        /// Topic: `sensor` or `cb/<group>/sensor`.
        topic: String,
        /// Stop after this many seconds (default: at Ctrl-C).
        #[arg(long)]
        duration: Option<f64>,
        /// Only the final figures, as one JSON object.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Subcommand)]
enum CertsCmd {
    /// Writes ca.crt/ca.key and NAME.crt/NAME.key for each name into a new directory (0700;
    /// keys 0600), with openssl.
    New {
        /// The directory.
        #[arg(long)]
        out: PathBuf,
        /// The sides, comma separated: each certificate's common name.
        #[arg(long, value_delimiter = ',', default_value = "robot,workstation")]
        names: Vec<String>,
    },
}

#[derive(Subcommand)]
enum KeyCmd {
    /// Writes a fresh link key: 32 random bytes, mode 0600, never over an existing file. Give
    /// the same file (copied by a private channel) to the bridge's and the robot's
    /// `--key-file`.
    New {
        /// Where to write it.
        path: PathBuf,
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
    /// Tick-to-command latency without and with `cb topic echo` of the sensor topic attached.
    Topic {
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
    let cli = Cli::parse();
    match cli.cmd {
        Cmd::Launch {
            file,
            duration,
            mode,
            group,
            out,
            quiet,
            verbose,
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
            verbose,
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
        Cmd::View {
            group,
            bind,
            duration,
            decimate,
            allow_origins,
        } => view_cmd::view(&view_cmd::ViewOptions {
            group,
            bind,
            duration,
            decimate,
            allow_origins,
        }),
        Cmd::Certs {
            cmd: CertsCmd::New { out, names },
        } => certs::new(&out, &names),
        Cmd::Key {
            cmd: KeyCmd::New { path },
        } => {
            cb_wire::LinkKey::create(&path).with_context(|| "cb key new".to_string())?;
            println!(
                "wrote {} (32 random bytes, mode 0600): give it to both ends as --key-file",
                path.display()
            );
            Ok(())
        }
        Cmd::Topic { cmd } => match cmd {
            TopicCmd::List { group, json } => topic_cmd::list(&group, json),
            TopicCmd::Echo {
                group,
                topic,
                count,
                every,
                output,
            } => topic_cmd::echo(&topic_cmd::EchoOptions {
                group,
                topic,
                count,
                every,
                output,
            }),
            TopicCmd::Hz {
                group,
                topic,
                duration,
                json,
            } => topic_cmd::hz(&group, &topic, duration, json),
        },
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
            BenchCmd::Topic { seconds, json } => topic_cmd::bench(seconds, json),
            BenchCmd::Servo { seconds, json } => bench_sim::servo(seconds, json),
            BenchCmd::Hw { seconds, out, json } => bench_hw::run(seconds, out, json),
        },
        Cmd::Log {
            cmd,
            group,
            out,
            duration,
            no_foxglove,
            encoding,
        } => match cmd {
            Some(LogCmd::Info { file, json }) => log_cmd::info(&file, json),
            Some(LogCmd::Recover { input, output }) => log_cmd::recover(&input, &output),
            Some(LogCmd::Msgs { out }) => log_cmd::msgs(&out),
            None => {
                let Some(group) = group else {
                    anyhow::bail!("cb log: give --group G (or a subcommand: info, recover)");
                };
                let out = out.unwrap_or_else(|| log_cmd::default_out(&group));
                log_cmd::attach(&group, &out, duration, !no_foxglove, encoding)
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
                echo: false,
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
        Cmd::Faults {
            out,
            mode,
            only,
            json,
        } => faults::run(faults::FaultArgs {
            out,
            modes: match mode.as_str() {
                "both" => vec![cb_runtime::Mode::Realtime, cb_runtime::Mode::Lockstep],
                m => vec![m.parse().map_err(anyhow::Error::msg)?],
            },
            only,
            json,
        }),
        Cmd::Experiment {
            task, shards, out, ..
        } if task == "merge" => cb_group::experiment::merge(&shards, &out),
        Cmd::Experiment {
            task,
            shards,
            features,
            runs,
            runs_from,
            runs_to,
            trials,
            jobs,
            seed,
            params,
            learner,
            launch,
            sweep_constant,
            disturbance,
            push_impulse,
            constant_deg,
            sweep_max_deg,
            sweep_min_deg,
            sweep_step_deg,
            slurm,
            partition,
            array_parallelism,
            runs_per_shard,
            slurm_script_only,
            out,
        } => {
            use cb_group::experiment as ex;
            let pushes = match (disturbance.as_str(), push_impulse.as_deref()) {
                ("pushes", Some(&[lo, hi])) => Some(cb_sim::Pushes::walking().with_impulse(lo, hi)),
                ("pushes", Some(_)) => anyhow::bail!("--push-impulse takes two numbers, LO,HI"),
                ("pushes", None) => Some(cb_sim::Pushes::walking()),
                (_, Some(_)) => anyhow::bail!("--push-impulse goes with --disturbance pushes"),
                _ => None,
            };
            if constant_deg.is_some() && pushes.is_none() {
                anyhow::bail!("--constant-deg goes with --disturbance pushes");
            }
            if let Some(p) = pushes {
                p.validate()?;
            }
            if !shards.is_empty() {
                anyhow::bail!(
                    "cb experiment {task}: unexpected folders {shards:?} (only `merge` takes them)"
                );
            }
            if sweep_constant {
                if task != "walking" {
                    anyhow::bail!("--sweep-constant: a walking experiment only (`cb experiment walking --sweep-constant`)");
                }
                let params = ex::task_params(
                    cb_learner::LearnTask::Walking,
                    params.as_deref(),
                    launch.as_deref(),
                )?;
                let grid = ex::SweepGrid {
                    min_deg: sweep_min_deg,
                    step_deg: sweep_step_deg,
                    max_deg: f64::from(sweep_max_deg),
                };
                return ex::sweep_constant(&params, pushes, seed, runs, jobs, grid, &out)
                    .map(|_| ());
            }
            let args = ex::ExperimentArgs {
                task: task.clone(),
                features,
                runs,
                slice: runs_from.zip(runs_to),
                trials,
                jobs,
                seed,
                params,
                learner,
                launch,
                pushes,
                constant_deg: constant_deg.unwrap_or(ex::DISTURBED_CONSTANT_DEG),
                sweep_max_deg,
                out,
            };
            if slurm || slurm_script_only {
                let s = cb_group::slurm::SlurmArgs {
                    partition,
                    array_parallelism,
                    runs_per_shard,
                    script_only: slurm_script_only,
                };
                let exe = std::env::current_exe()
                    .map_err(|e| anyhow::anyhow!("finding the cb binary: {e}"))?;
                let jobs = cb_group::slurm::submit(&args, &s, &exe)?;
                println!(
                    "wrote {} and {} ({} array tasks)",
                    jobs.shards_script.display(),
                    jobs.merge_script.display(),
                    jobs.tasks
                );
                if let Some((array, merge)) = jobs.ids {
                    println!("submitted: shards as job {array}, the merge as job {merge} (after every shard succeeds)");
                    // For scripts: the two ids alone on the last line.
                    println!("{array} {merge}");
                }
                return Ok(());
            }
            if task == "all" {
                return ex::all(args);
            }
            ex::run(args)
        }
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
