//! Why the walking speed stops growing with A_walk: the gait at constant amplitudes from
//! perturbed resets, 30 s each, measured over the sections after 12 s (past the ramp) of the
//! walks that stay up: the step period (section to section), the step length (base x advance
//! per section), their ratio, the hip pitch swing (range of the joint angle, both legs), and
//! the share of ticks at which a hip or knee pitch torque is at its effort limit (300 N·m).
//!
//! Regenerates docs/EXPERIMENTS.md's gait table ("Why the walking speed stops growing"):
//! `cargo run --release --manifest-path research/Cargo.toml --bin gaitceiling` (39 s).

use cb_research::ServoFlags;
use cb_servo::Servo;
use cb_shm_types::joint::{HIP_PITCH, KNEE_PITCH, LEFT_OFFSET};
use cb_shm_types::PolicyCommand;
use cb_sim::Sim;
use clap::Parser;

/// The hip and knee pitch effort limit of the URDF, N·m (assets/cb_biped.urdf).
const EFFORT_LIMIT_NM: f64 = 300.0;

#[derive(Parser)]
#[command(about = "The gait at constant walking amplitudes: period, step length, saturation")]
struct Args {
    /// The amplitudes, degrees.
    #[arg(default_values_t = [12.0, 14.0, 16.0, 16.5, 17.0, 18.0, 19.0, 20.0])]
    amps: Vec<f64>,
    /// Resets per amplitude (seeded 2000, 2001, ...).
    #[arg(long, default_value_t = 6)]
    seeds: u64,
    #[command(flatten)]
    servo: ServoFlags,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let (amps, seeds) = (args.amps, args.seeds);
    let base = args.servo.params()?;
    println!("A_walk  up/of  period_s  step_m  speed_mps  hip_swing_deg  hip_sat  knee_sat");
    for a in amps {
        let mut p = base.clone();
        p.a_walk_range_deg[1] = p.a_walk_range_deg[1].max(a);
        let (mut up, mut period, mut step, mut swing, mut hip_sat, mut knee_sat, mut ticks) =
            (0u64, 0.0, 0.0, 0.0, 0u64, 0u64, 0u64);
        let mut n_sec = 0u64;
        for seed in 0..seeds {
            let mut sim = Sim::default_robot()?;
            let mut s = sim.reset(0.01, 2000 + seed)?;
            let mut servo = Servo::new(p.clone());
            let mut last: Option<(f64, f64)> = None;
            let (mut lo, mut hi) = (f64::MAX, f64::MIN);
            let (mut per, mut len, mut n, mut hs, mut ks, mut t) = (0.0, 0.0, 0u64, 0, 0, 0);
            let mut fell = false;
            for _ in 0..30_000 {
                let out = servo.step(Some(&s));
                if let Some(sec) = out.section {
                    if sec.fallen != 0 {
                        fell = true;
                        break;
                    }
                    if sec.time_s > 12.0 {
                        if let Some((t0, x0)) = last {
                            per += sec.time_s - t0;
                            len += sec.base_pos[0] - x0;
                            n += 1;
                        }
                        last = Some((sec.time_s, sec.base_pos[0]));
                    }
                    let mut c = PolicyCommand::default();
                    c.section_index = sec.section_index;
                    c.a_walk = a.to_radians();
                    servo.set_policy(c);
                }
                if s.time_s > 12.0 {
                    for leg in [0, LEFT_OFFSET] {
                        let q = s.joint_pos[leg + HIP_PITCH];
                        lo = lo.min(q);
                        hi = hi.max(q);
                        let tq = out.command.torque;
                        hs += u64::from(tq[leg + HIP_PITCH].abs() >= 0.99 * EFFORT_LIMIT_NM);
                        ks += u64::from(tq[leg + KNEE_PITCH].abs() >= 0.99 * EFFORT_LIMIT_NM);
                    }
                    t += 2;
                }
                s = sim.step(&out.command.torque);
            }
            if !fell && n > 0 {
                up += 1;
                period += per / n as f64;
                step += len / n as f64;
                swing += (hi - lo).to_degrees();
                hip_sat += hs;
                knee_sat += ks;
                ticks += t;
                n_sec += n;
            }
        }
        let k = up.max(1) as f64;
        let share = |v: u64| v as f64 / ticks.max(1) as f64;
        println!(
            "{a:6.2}  {up:2}/{seeds:<2}  {:8.3}  {:6.3}  {:9.3}  {:13.1}  {:7.3}  {:8.3}   ({n_sec} sections)",
            period / k,
            step / k,
            step / period.max(1e-9),
            swing / k,
            share(hip_sat),
            share(knee_sat),
        );
    }
    Ok(())
}
