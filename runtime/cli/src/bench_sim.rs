//! `cb bench sim`: the cost of one 1 ms physics step of the biped standing in contact, the
//! real-time factor on one core, the lockstep throughput of sim + servo as separate processes,
//! and, where the Python package `mujoco` is installed, the same robot in MuJoCo in the same
//! run (`runtime/cli/bench/mujoco_biped.py`, same dt, same gains).

use crate::stats;
use anyhow::{Context, Result};
use cb_runtime::clock::monotonic_ns;
use cb_runtime::launch::{LaunchFile, MemberSpec, Priority};
use cb_runtime::supervisor::{RunOptions, Supervisor};
use cb_runtime::Histogram;
use cb_runtime::Mode;
use cb_servo::{Servo, ServoParams};
use cb_shm_types::N_JOINTS;
use cb_sim::{Model, Sim, SimConfig, DEFAULT_URDF, REST_POSTURE};
use serde_json::{json, Value};
use std::path::Path;

/// Times `steps` steps of the standing biped (PD hold of the rest posture, kp 2000, kd 50).
fn step_cost(steps: usize, iterations: Option<usize>) -> Result<(Histogram, usize)> {
    let mut cfg = SimConfig::default();
    if let Some(n) = iterations {
        cfg = cfg.with_solver_iterations(n);
    }
    let iters = cfg.solver_iterations;
    let mut sim = Sim::new(Model::parse(DEFAULT_URDF, "cb_biped.urdf")?, cfg)?;
    let mut s = sim.state();
    let mut h = Histogram::new();
    for k in 0..steps + 500 {
        let mut tau = [0.0; N_JOINTS];
        for i in 0..N_JOINTS {
            tau[i] = 2000.0 * (REST_POSTURE[i] - s.joint_pos[i]) - 50.0 * s.joint_vel[i];
        }
        let t0 = monotonic_ns();
        s = sim.step(&tau);
        let dt = monotonic_ns() - t0;
        if k >= 500 {
            h.record(dt);
        }
    }
    anyhow::ensure!(
        s.foot_force[0] + s.foot_force[1] > 0.9 * sim.total_mass() * 9.81,
        "the robot is not standing in contact"
    );
    Ok((h, iters))
}

/// The servo core's cost per tick while stepping, ns.
fn servo_cost(steps: usize) -> Result<Histogram> {
    let mut sim = Sim::default_robot()?;
    let mut servo = Servo::new(ServoParams::stepping());
    let mut s = sim.state();
    let mut h = Histogram::new();
    for _ in 0..steps {
        let t0 = monotonic_ns();
        let out = servo.step(Some(&s));
        h.record(monotonic_ns() - t0);
        s = sim.step(&out.command.torque);
    }
    Ok(h)
}

/// A supervisor for a benchmark's launch-file text, run for `seconds` of robot time.
fn bench_group(lf: LaunchFile, seconds: f64) -> Result<Supervisor> {
    Ok(Supervisor::new(
        lf,
        RunOptions {
            duration_s: Some(seconds),
            monitor: Some(cb_locomotion::monitor::factory()),
            ..Default::default()
        },
    )?)
}

/// The servo process of a lockstep throughput run.
#[derive(Debug, Clone, Copy)]
enum BenchServo {
    /// `cb-servo` with `assets/params/stand.toml`: every amplitude zero, a PD hold of the rest
    /// posture: the trivial servo, and the sim does what the single-core step benchmark times.
    Stand,
    /// `cb-servo` stepping in place (`assets/params/stepping.toml`).
    Stepping,
    /// `cb-echo`: zero torque; the robot falls at once and lies on the ground (more contacts).
    ZeroTorque,
}

impl BenchServo {
    /// Makes `servo` this servo: its binary and arguments.
    fn apply(self, servo: &mut MemberSpec) {
        let params = |f: &str| crate::assets::params_dir().join(f).display().to_string();
        match self {
            Self::Stand => servo.set_arg("--params", params("stand.toml")),
            Self::Stepping => servo.set_arg("--params", params("stepping.toml")),
            Self::ZeroTorque => {
                servo.binary = "cb-echo".into();
                servo.args.clear();
            }
        }
    }
}

/// The shipped nominal group (`stepping-nominal.toml`: the sim and the servo) as group
/// `group` in `mode`, every member at SCHED_FIFO `rt_priority` or at the default scheduling.
fn nominal_group(group: String, mode: Mode, rt_priority: Option<u8>) -> Result<LaunchFile> {
    let mut lf = crate::assets::shipped_launch("stepping-nominal.toml")?;
    lf.group = group;
    lf.mode = mode;
    for m in &mut lf.members {
        m.rt_priority = rt_priority.map(Priority);
    }
    Ok(lf)
}

/// Lockstep throughput of `cb-sim` and a servo as separate processes, ticks/s, over `seconds`
/// of robot time (from the group being up to the sim's exit).
fn lockstep_throughput(servo: BenchServo, seconds: f64) -> Result<f64> {
    let group = format!("bsim{}{}", std::process::id(), servo as u8);
    let mut lf = nominal_group(group, Mode::Lockstep, None)?;
    servo.apply(
        lf.member_mut("servo")
            .context("the nominal group has no servo")?,
    );
    let sup = bench_group(lf, seconds)?;
    // Measure from the group being up to the clock master's exit: the summary's robot ticks
    // over the wall time of the run minus start-up.
    let t0 = monotonic_ns();
    let summary = sup.run().context("lockstep run")?;
    let wall = (monotonic_ns() - t0) as f64 * 1e-9;
    let up = summary["events"]
        .as_array()
        .and_then(|ev| ev.iter().find(|e| e["what"] == "up"))
        .and_then(|e| e["stamp_ns"].as_u64())
        .map_or(0.0, |s| (s.saturating_sub(t0)) as f64 * 1e-9);
    let exit = summary["events"]
        .as_array()
        .and_then(|ev| {
            ev.iter()
                .find(|e| e["member"] == "sim" && e["what"] == "exited")
        })
        .and_then(|e| e["stamp_ns"].as_u64())
        .map_or(wall, |s| (s.saturating_sub(t0)) as f64 * 1e-9);
    let ticks = summary["ticks"].as_f64().unwrap_or(seconds * 1000.0);
    Ok(ticks / (exit - up).max(1e-6))
}

/// Runs the MuJoCo twin if Python and the `mujoco` package are there: its p50/p99 step µs.
fn mujoco(steps: usize) -> Option<(f64, f64)> {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("bench/mujoco_biped.py");
    if !script.is_file() {
        return None;
    }
    let o = std::process::Command::new("python3")
        .arg(&script)
        .arg(steps.to_string())
        .output()
        .ok()?;
    if !o.status.success() {
        return None;
    }
    let v: Value = serde_json::from_slice(&o.stdout).ok()?;
    // A twin that fell is not a comparison.
    if v["standing"] != true {
        return None;
    }
    Some((v["step_us_p50"].as_f64()?, v["step_us_p99"].as_f64()?))
}

pub fn run(
    steps: usize,
    iterations: Option<usize>,
    lockstep_seconds: f64,
    as_json: bool,
) -> Result<()> {
    let (h, iters) = step_cost(steps.max(100), iterations)?;
    let servo = servo_cost(steps.max(100))?;
    let rtf = 1e6 / (h.mean() / 1e3) / 1e3; // 1 ms of robot time per mean step
    let secs = lockstep_seconds.max(1.0);
    let trivial = lockstep_throughput(BenchServo::Stand, secs)?;
    let full = lockstep_throughput(BenchServo::Stepping, secs)?;
    let fallen = lockstep_throughput(BenchServo::ZeroTorque, secs)?;
    let mj = mujoco(steps.max(100));
    let p50 = h.percentile(50.0) as f64 / 1e3;
    let v = stats::merge(&[
        stats::keys("step", &h),
        json!({
            "solver_iterations": iters,
            "steps": steps,
            "realtime_factor": rtf,
            "servo_step_ns_p50": servo.percentile(50.0),
            "servo_step_ns_p99": servo.percentile(99.0),
            "lockstep_ticks_per_s": trivial,
            "lockstep_ticks_per_s_with_servo": full,
            "lockstep_ticks_per_s_zero_torque": fallen,
            "lockstep_seconds": secs,
            "lockstep_realtime_factor": trivial / 1000.0,
            "mujoco_step_us_p50": mj.map(|m| m.0),
            "mujoco_ratio": mj.map(|m| p50 / m.0),
        }),
    ]);
    if as_json {
        println!("{}", serde_json::to_string(&v)?);
    } else {
        println!("rapier step of the standing biped, {iters} solver iteration(s), {steps} steps");
        println!("{}", stats::header());
        println!("{}", stats::row("physics step (1 ms)", &h));
        println!("{}", stats::row("servo core step", &servo));
        println!("real-time factor (one core): {rtf:.1}x");
        println!("lockstep, sim + servo as 2 processes, {secs} s of robot time each:");
        for (what, r) in [
            ("trivial servo (PD hold, standing)", trivial),
            ("cb-servo stepping in place", full),
            ("zero torque (fallen, lying)", fallen),
        ] {
            println!(
                "  {what:<36} {r:>6.0} ticks/s ({:.1}x real time)",
                r / 1000.0
            );
        }
        match mj {
            Some((m50, _)) => println!("MuJoCo twin: {m50:.2} µs p50; rapier/MuJoCo = {:.2}x", p50 / m50),
            None => println!("MuJoCo twin: not run (needs python3 with `pip install mujoco numpy`); mujoco_ratio = null"),
        }
    }
    Ok(())
}

/// `cb bench servo`: the servo core's step cost, and in realtime mode the servo process's
/// wake-up latency against a plain `clock_nanosleep` loop at the same priority run alongside in
/// the same invocation (the cyclictest method).
pub fn servo(seconds: f64, as_json: bool) -> Result<()> {
    let cost = servo_cost(5000)?;
    let group = format!("bsrv{}", std::process::id());
    // The servo on its built-in parameters.
    let mut lf = nominal_group(group, Mode::Realtime, Some(80))?;
    lf.member_mut("servo")
        .context("the nominal group has no servo")?
        .remove_arg("--params");
    let sup = bench_group(lf, seconds)?;
    // Baseline: a plain 1 kHz absolute-deadline loop at the same priority, for the same time
    // (one extra second covers the group's start-up).
    let baseline = std::thread::spawn(move || crate::latency::baseline_loop(80, seconds + 1.0));
    let summary = sup.run().context("realtime run")?;
    let crate::latency::Baseline {
        wakeup: base,
        overruns: base_over,
        fifo,
        ..
    } = baseline
        .join()
        .map_err(|_| anyhow::anyhow!("baseline thread panicked"))?;
    let ls = &summary["members"]["servo"]["loop_stats"];
    let w = |k: &str| ls[k].as_f64().map(|v| v / 1e3);
    let b = stats::us(&base);
    let v = json!({
        "servo_step_ns_p50": cost.percentile(50.0),
        "servo_step_ns_p99": cost.percentile(99.0),
        "servo_wakeup_us_p50": w("wakeup_ns_p50"),
        "servo_wakeup_us_p99": w("wakeup_ns_p99"),
        "servo_wakeup_us_p999": w("wakeup_ns_p999"),
        "servo_wakeup_us_max": w("wakeup_ns_max"),
        "servo_overruns": ls["overruns"],
        "servo_realtime": ls["realtime"],
        "baseline_wakeup_us_p50": b[0],
        "baseline_wakeup_us_p99": b[1],
        "baseline_wakeup_us_p999": b[2],
        "baseline_wakeup_us_max": b[3],
        "baseline_overruns": base_over,
        "baseline_fifo": fifo,
        "wakeup_ratio_p99": w("wakeup_ns_p99").map(|s| s / b[1].max(1e-9)),
        "seconds": seconds,
    });
    if as_json {
        println!("{}", serde_json::to_string(&v)?);
    } else {
        println!(
            "servo core step: {} ns p50, {} ns p99",
            cost.percentile(50.0),
            cost.percentile(99.0)
        );
        println!(
            "realtime, {seconds} s, SCHED_FIFO 80 where permitted (servo: {}, baseline: {fifo})",
            ls["realtime"]
        );
        println!(
            "{:<34} {:>9} {:>9} {:>9} {:>10}",
            "wake-up latency µs", "p50", "p99", "p99.9", "max"
        );
        println!(
            "{:<34} {:>9.1} {:>9.1} {:>9.1} {:>10.1}",
            "servo process",
            w("wakeup_ns_p50").unwrap_or(f64::NAN),
            w("wakeup_ns_p99").unwrap_or(f64::NAN),
            w("wakeup_ns_p999").unwrap_or(f64::NAN),
            w("wakeup_ns_max").unwrap_or(f64::NAN)
        );
        println!("{}", stats::row("plain clock_nanosleep loop", &base));
        println!(
            "servo/baseline at p99: {:.2}x; overruns: servo {}, baseline {base_over}",
            v["wakeup_ratio_p99"].as_f64().unwrap_or(f64::NAN),
            ls["overruns"]
        );
    }
    Ok(())
}
