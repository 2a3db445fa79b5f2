//! Poincaré sections of a trial from a perturbed reset (0.01 rad, as
//! `cb experiment`): for each section, its time, the interval since the last one, ψ_roll, the
//! COM's lateral velocity and the feet's forces. `TRACE=1` also prints ψ_roll, its rate and
//! the COP every 10 ms. `SD=0.5` sets A_step at each section to a draw from N(0°, 0.5°), as
//! the stepping learner's exploration does with `explore_sd_deg = 0.5`; `DRAWS=N` stops after N draws (the nominal
//! amplitude then applies again, as after a learner's death).
//! `PARAMS=assets/params/stepping.toml cargo run --release -p cb-cli --features probes --example sectiontrace --
//! SEED SECONDS` (without `PARAMS` the walking defaults, as in the other probes; the other
//! overrides of `common::servo_params_from_env` apply too).
mod common;

use cb_servo::Servo;
use cb_shm_types::PolicyCommand;
use cb_sim::Sim;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let seed: u64 = args.next().and_then(|a| a.parse().ok()).unwrap_or(1000);
    let secs: f64 = args.next().and_then(|a| a.parse().ok()).unwrap_or(20.0);
    let trace = std::env::var("TRACE").is_ok_and(|v| v == "1");
    let p = common::servo_params_from_env()?;
    let steps = (secs / p.dt) as u64;
    let mut sim = Sim::default_robot()?;
    let mut s = sim.reset(0.01, seed)?;
    let mut servo = Servo::new(p);
    let mut last = 0.0;
    let sd = std::env::var("SD")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0.0);
    let normal = Normal::new(0.0, sd)?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut draws_left: u64 = std::env::var("DRAWS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(u64::MAX);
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
