//! `cb bench`: each benchmark prints p50/p99/p99.9/max and its ratio against a baseline run
//! in the same invocation.

use crate::{bench_hw, bench_ipc, bench_learner, bench_sim, kdr_cmd, log_cmd, topic_cmd};
use anyhow::Result;
use std::path::PathBuf;

#[derive(clap::Subcommand)]
pub enum BenchCmd {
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
    /// Section → policy latency of the Python rule learner against its Rust twin, each alone
    /// in a realtime group, this process in the servo's place.
    Learner(bench_learner::LearnerBenchArgs),
    /// KDR fit time at the paper's sizes and larger, against a numpy reference.
    Kdr {
        /// One JSON object on stdout.
        #[arg(long)]
        json: bool,
    },
}

/// `cb bench`.
pub fn main(cmd: BenchCmd) -> Result<()> {
    match cmd {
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
        BenchCmd::Learner(a) => bench_learner::run(a),
    }
}
