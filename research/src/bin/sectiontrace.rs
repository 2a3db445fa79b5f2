//! Poincaré sections of a trial from a perturbed reset (0.01 rad, as
//! `cb experiment`): for each section, its time, the interval since the last one, ψ_roll, the
//! COM's lateral velocity and the feet's forces (`--trace`: also every 10 ms).
//!
//! Regenerates docs/CONTROLLER.md's stepping section table (the start-up over by section 4,
//! A_step −1° against the nominal) and the start-up figures of docs/DECISIONS.md:
//! `cargo run --release --manifest-path research/Cargo.toml --bin sectiontrace -- 1000 40 --params assets/params/stepping.toml`
//! (without `--params` the walking defaults, as in the other probes).

use cb_research::ServoFlags;
use cb_servo::Servo;
use cb_shm_types::PolicyCommand;
use cb_sim::Sim;
use clap::Parser;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

#[derive(Parser)]
#[command(about = "The Poincaré sections of a trial from a perturbed reset")]
struct Args {
    /// The reset's seed.
    #[arg(default_value_t = 1000)]
    seed: u64,
    /// The trial's length, s.
    #[arg(default_value_t = 20.0)]
    seconds: f64,
    /// Also print ψ_roll, its rate and the COP every 10 ms.
    #[arg(long)]
    trace: bool,
    /// Set A_step at each section to a draw from N(0°, SD°), as the stepping learner's
    /// exploration does.
    #[arg(long, default_value_t = 0.0)]
    sd: f64,
    /// Stop drawing after this many draws (the nominal amplitude then applies again, as after
    /// a learner's death).
    #[arg(long)]
    draws: Option<u64>,
    #[command(flatten)]
    servo: ServoFlags,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let (seed, secs, trace, sd) = (args.seed, args.seconds, args.trace, args.sd);
    let p = args.servo.params()?;
    let steps = (secs / p.dt) as u64;
    let mut sim = Sim::default_robot()?;
    let mut s = sim.reset(0.01, seed)?;
    let mut servo = Servo::new(p);
    let mut last = 0.0;
    let normal = Normal::new(0.0, sd)?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut draws_left: u64 = args.draws.unwrap_or(u64::MAX);
    for k in 0..steps {
        let out = servo.step(Some(&s));
        let o = &out.oscillator;
        if trace && k % 10 == 0 {
            println!(
                "  t {:6.3} ψ_roll {:+.4} rate {:+.4} cop_y {:+.4} com_y {:+.4} vy {:+.4} ff {:4.0} {:4.0}",
                s.time_s, o.psi_roll, o.psi_roll_rate, s.cop[1], s.com[1], s.com_vel[1],
                s.foot_force[0], s.foot_force[1]
            );
        }
        if let Some(sec) = out.section {
            println!(
                "section {:3} t {:6.3} dt {:5.3} ψ_roll {:+6.2}° vy {:+.3} ff {:4.0} {:4.0}{}",
                sec.section_index,
                sec.time_s,
                sec.time_s - last,
                sec.psi_roll.to_degrees(),
                s.com_vel[1],
                s.foot_force[0],
                s.foot_force[1],
                if sec.fallen != 0 { " FELL" } else { "" }
            );
            last = sec.time_s;
            if sd > 0.0 && draws_left > 0 {
                draws_left -= 1;
                let u: f64 = normal.sample(&mut rng);
                let mut c = PolicyCommand::default();
                c.section_index = sec.section_index;
                c.a_step = u.to_radians();
                servo.set_policy(c);
                println!("    A_step {u:+.2}°");
            }
            if sec.fallen != 0 {
                break;
            }
        }
        s = sim.step(&out.command.torque);
    }
    Ok(())
}
