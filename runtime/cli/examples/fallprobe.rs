//! Falls in 20-section walking trials from perturbed resets, with per-section amplitude noise:
//! `cargo run --release -p cb-cli --features probes --example fallprobe -- MEAN_DEG SD_DEG [TRIALS]`, servo
//! parameters from the environment (`common::servo_params_from_env`: PARAMS=FILE, OFFSET,
//! APITCH, AROLL, RAMP, START, KPA, KT/KW (`KT=0 KW=0`: torso balance off), TREF), and PERT:
//! reset perturbation, UMAX: largest amplitude, default 8° (with a stepping PARAMS file the
//! noise is on A_step, clipped to ±UMAX).
mod common;

use cb_servo::Servo;
use cb_shm_types::PolicyCommand;
use cb_sim::Sim;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

fn main() -> anyhow::Result<()> {
    let args: Vec<f64> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    let (mean, sd) = (
        args.first().copied().unwrap_or(6.0),
        args.get(1).copied().unwrap_or(0.0),
    );
    let trials = args.get(2).copied().unwrap_or(20.0) as u64;
    let mut p = common::servo_params_from_env()?;
    let stepping = p.task == cb_servo::params::Task::Stepping;
    let env = common::env_f64;
    let umax = env("UMAX").unwrap_or(8.0);
    p.a_walk_range_deg[1] = p.a_walk_range_deg[1].max(umax);
    let umin = if stepping { -umax } else { 0.0 };
    let pert = env("PERT").unwrap_or(0.01);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let (mut falls, mut dist, mut x20) = (0, 0.0, 0.0);
    let (mut fall_t, mut roll) = (Vec::new(), Vec::new());
    for t in 0..trials {
        let mut sim = Sim::default_robot()?;
        let mut s = sim.reset(pert, 1000 + t)?;
        let mut servo = Servo::new(p.clone());
        let mut n = 0;
        for _ in 0..120_000 {
            let out = servo.step(Some(&s));
            if let Some(sec) = out.section {
                if sec.fallen != 0 {
                    falls += 1;
                    fall_t.push(format!("{:.1}", sec.time_s));
                    break;
                }
                roll.push(sec.psi_roll.to_degrees());
                n += 1;
                if n >= 20 {
                    dist += sec.base_pos[0] / sec.time_s;
                    break;
                }
                let u: f64 = Normal::new(mean, sd)?.sample(&mut rng);
                let mut c = PolicyCommand::default();
                c.section_index = sec.section_index;
                if stepping {
                    c.a_step = u.clamp(umin, umax).to_radians();
                } else {
                    c.a_walk = u.clamp(umin, umax).to_radians();
                }
                servo.set_policy(c);
            }
            s = sim.step(&out.command.torque);
            if (s.time_s - 20.0).abs() < 5e-4 {
                x20 += s.base_pos[0];
            }
        }
    }
    let ok = trials - falls;
    let rm = roll.iter().sum::<f64>() / roll.len().max(1) as f64;
    println!(
        "falls at t = [{}] s; ψ_roll at the sections {rm:.2}° (n = {})",
        fall_t.join(", "),
        roll.len()
    );
    println!(
        "mean {mean} sd {sd}: {falls}/{trials} falls; mean speed of the others {:.3} m/s; x(20 s)/20 s over all trials {:.3} m/s",
        dist / ok.max(1) as f64,
        x20 / 20.0 / trials.max(1) as f64
    );
    Ok(())
}
