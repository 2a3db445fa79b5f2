//! Falls in 20-section walking trials from perturbed resets, with per-section amplitude noise
//! (with a stepping `--params` file the noise is on A_step, clipped to ±`--umax`).
//!
//! Regenerates docs/CONTROLLER.md's walking fall tables ("Walking": the falls against the
//! torso balance and the amplitude noise):
//! `cargo run --release --manifest-path research/Cargo.toml --bin fallprobe -- 6 0.5 --kt 0 --kw 0`.

use cb_research::ServoFlags;
use cb_servo::Servo;
use cb_shm_types::PolicyCommand;
use cb_sim::Sim;
use clap::Parser;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

#[derive(Parser)]
#[command(about = "Falls of walking trials from perturbed resets with per-section amplitude noise")]
struct Args {
    /// The amplitude's mean, degrees.
    #[arg(default_value_t = 6.0)]
    mean_deg: f64,
    /// The amplitude's standard deviation per section, degrees.
    #[arg(default_value_t = 0.0)]
    sd_deg: f64,
    /// Trials (resets seeded 1000, 1001, ...).
    #[arg(default_value_t = 20)]
    trials: u64,
    /// The largest amplitude, degrees (the noise is clipped to it).
    #[arg(long, default_value_t = 8.0)]
    umax: f64,
    /// The reset perturbation, rad.
    #[arg(long, default_value_t = 0.01)]
    pert: f64,
    #[command(flatten)]
    servo: ServoFlags,
}

fn main() -> anyhow::Result<()> {
    let a = Args::parse();
    let (mean, sd, trials, umax, pert) = (a.mean_deg, a.sd_deg, a.trials, a.umax, a.pert);
    let mut p = a.servo.params()?;
    let stepping = p.task == cb_servo::params::Task::Stepping;
    p.a_walk_range_deg[1] = p.a_walk_range_deg[1].max(umax);
    let umin = if stepping { -umax } else { 0.0 };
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
