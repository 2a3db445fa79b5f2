//! dψ_pitch/dt at the walking section at fixed A_walk, two estimators, four reset seeds.
//! "servo" is the section's value as the servo computes it; "pivot-fixed" is the pendulum's
//! rotation about the COP (`cb_servo::pivot_pitch_rate`) recomputed here from the sensor
//! states through 10 Hz filtered differences; base v_x is the sim's ground truth. Sections
//! after 12 s of 60 s.
//!
//! Regenerates docs/DECISIONS.md's table of the two estimators ("dψ_pitch/dt about the COP"),
//! which was measured without the torso balance:
//! `cargo run --release --manifest-path research/Cargo.toml --bin walkprobe -- --kt 0 --kw 0`.
use cb_research::ServoFlags;
use cb_servo::{oscillator::RateFilter, Servo};
use cb_sim::Sim;
use clap::Parser;

#[derive(Parser)]
#[command(about = "dψ_pitch/dt at the walking section, two estimators")]
struct Args {
    #[command(flatten)]
    servo: ServoFlags,
}

fn main() -> anyhow::Result<()> {
    let base = Args::parse().servo.params()?;
    for seed in 1..=4u64 {
        for a in [4.0, 6.0, 7.0, 8.0] {
            let mut p = base.clone();
            p.a_walk_nominal_deg = a;
            let mut sim = Sim::default_robot()?;
            let mut s = sim.reset(0.01, seed)?;
            let mut servo = Servo::new(p.clone());
            let (mut fx, mut fz) = (
                RateFilter::new(p.rate_filter_hz, p.dt),
                RateFilter::new(p.rate_filter_hz, p.dt),
            );
            let (mut servo_rate, mut new, mut vel) = (Vec::new(), Vec::new(), Vec::new());
            let mut x20 = 0.0;
            for _ in 0..60_000 {
                let out = servo.step(Some(&s));
                let xd = fx.update(s.com[0]);
                let zd = fz.update(s.com[2]);
                if let Some(sec) = out.section {
                    if sec.time_s > 12.0 && sec.fallen == 0 {
                        let dx = s.com[0] - s.cop[0];
                        let z = s.com[2];
                        servo_rate.push(sec.psi_pitch_rate);
                        new.push((xd * z - dx * zd) / (z * z + dx * dx));
                        vel.push(sec.base_lin_vel[0]);
                    }
                    if sec.fallen != 0 {
                        print!("fell at {:.1} ", sec.time_s);
                        break;
                    }
                }
                s = sim.step(&out.command.torque);
                if (s.time_s - 20.0).abs() < 5e-4 {
                    x20 = s.base_pos[0];
                }
            }
            let ms = |v: &[f64]| {
                let n = v.len() as f64;
                let m = v.iter().sum::<f64>() / n;
                (
                    m,
                    (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n).sqrt(),
                )
            };
            let (a1, b1) = ms(&servo_rate);
            let (a2, b2) = ms(&new);
            let (a3, b3) = ms(&vel);
            println!("seed {seed} A_walk {a}: n {} servo {a1:.3}±{b1:.3}  pivot-fixed {a2:.3}±{b2:.3}  base vx {a3:.3}±{b3:.3}  x(20s)/20 {:.3}", servo_rate.len(), x20 / 20.0);
        }
    }
    Ok(())
}
