//! The sim and the servo in one process, for tuning the patterns: one trial from the rest
//! pose, with a line of the base's state every `--every` ticks, then the sections' period,
//! ψ_roll at the last sections, the feet's smallest forces and the distance walked.
//!
//! Regenerates the sweeps of docs/CONTROLLER.md ("Stepping": A_roll, A_pitch and the signs):
//! `cargo run --release --manifest-path research/Cargo.toml --bin tune -- stepping 60 a_roll=5 a_pitch=6`.
use anyhow::{bail, Context};
use cb_physics::Sim;
use cb_servo::{Servo, ServoParams};
use clap::Parser;

#[derive(Parser)]
#[command(about = "One trial of the sim and the servo from the rest pose, for tuning")]
struct Args {
    /// `stepping` or `walking`: the built-in parameters to start from.
    #[arg(default_value = "stepping")]
    task: String,
    /// The trial's length, s.
    #[arg(default_value_t = 20.0)]
    seconds: f64,
    /// Parameter changes, `KEY=VALUE`: roll_sign, lift_sign, a_roll (hip and ankle), a_pitch,
    /// a_walk, delta (walk phase, deg), kp, kd (every joint), ankle (walk ankle offset, deg),
    /// kc, wstart, a_step, wramp.
    sets: Vec<String>,
    /// A robot model other than the built-in one (a URDF file).
    #[arg(long)]
    urdf: Option<std::path::PathBuf>,
    /// Print the state every this many ticks.
    #[arg(long, default_value_t = 1000)]
    every: usize,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let secs = args.seconds;
    let mut p = match args.task.as_str() {
        "walking" => ServoParams::walking(),
        "stepping" => ServoParams::stepping(),
        t => bail!("task `{t}`: expected `stepping` or `walking`"),
    };
    for kv in &args.sets {
        let (k, v) = kv
            .split_once('=')
            .with_context(|| format!("`{kv}`: expected KEY=VALUE"))?;
        let v: f64 = v.parse().with_context(|| format!("`{kv}`: not a number"))?;
        match k {
            "roll_sign" => p.roll_sign = v,
            "lift_sign" => p.lift_sign = v,
            "a_roll" => {
                p.a_hip_roll_deg = v;
                p.a_ankle_roll_deg = v;
            }
            "a_pitch" => p.a_pitch_deg = v,
            "a_walk" => p.a_walk_nominal_deg = v,
            "delta" => p.walk_phase_deg = v,
            "kp" => p.kp = [v; 10],
            "kd" => p.kd = [v; 10],
            "ankle" => p.walk_ankle_offset_deg = v,
            "kc" => p.k_c = v,
            "wstart" => p.walk_start_s = v,
            "a_step" => p.a_step_nominal_deg = v,
            "wramp" => p.walk_ramp_s = v,
            _ => bail!("unknown parameter `{k}`"),
        }
    }
    let mut sim = match &args.urdf {
        Some(path) => Sim::new(
            cb_physics::Model::load(path)?,
            cb_physics::SimConfig::default(),
        )?,
        None => Sim::default_robot()?,
    };
    let mut servo = Servo::new(p);
    let mut s = sim.state();
    let n = (secs * 1000.0) as usize;
    let mut secs_list = vec![];
    let mut minf = [f64::MAX; 2];
    for k in 0..n {
        let out = servo.step(Some(&s));
        if let Some(sec) = out.section {
            secs_list.push(sec);
        }
        s = sim.step(&out.command.torque);
        if s.flags & 1 != 0 {
            println!(
                "FELL at {:.2}s base {:.3?} rpy {:.3?}",
                s.time_s, s.base_pos, s.base_rpy
            );
            break;
        }
        if k > 3000 {
            minf[0] = minf[0].min(s.foot_force[0]);
            minf[1] = minf[1].min(s.foot_force[1]);
        }
        if k % args.every.max(1) == 0 {
            println!("t {:5.1} x {:+.3} y {:+.3} z {:.3} rpy {:+.3} {:+.3} {:+.3} F {:4.0} {:4.0} psi {:+.2}deg phi {:.2} osc {:.2}",
              s.time_s, s.base_pos[0], s.base_pos[1], s.base_pos[2], s.base_rpy[0], s.base_rpy[1], s.base_rpy[2], s.foot_force[0], s.foot_force[1], out.oscillator.psi_roll.to_degrees(), out.oscillator.robot_phase, out.oscillator.phase[0]);
        }
    }
    let periods: Vec<f64> = secs_list
        .windows(2)
        .map(|w| w[1].time_s - w[0].time_s)
        .collect();
    let mean_p = periods.iter().sum::<f64>() / periods.len().max(1) as f64;
    let psis: Vec<f64> = secs_list.iter().map(|s| s.psi_roll.to_degrees()).collect();
    println!(
        "sections {} mean period {:.3}s psi_roll at sections: {:.2?}",
        secs_list.len(),
        mean_p,
        &psis[psis.len().saturating_sub(8)..]
    );
    println!(
        "min foot force after 3s: R {:.0} L {:.0} (0 = foot lifted)",
        minf[0], minf[1]
    );
    println!(
        "final x {:.3} speed {:.3} m/s",
        s.base_pos[0],
        s.base_pos[0] / s.time_s
    );
    Ok(())
}
