//! Trace of a walking trial from a perturbed reset (0.01 rad, as `cb experiment`): every
//! 0.25 s, base pitch, the feet's pitch, COM velocity, COM–COP offset, foot forces, base roll
//! and ψ_roll (rad).
//! `cargo run --release -p cb-cli --features probes --example falltrace -- SEED`; `KT=0 KW=0` turns the torso
//! balance off (seed 1006 then falls at 11.4 s), `AWALK=6` sets the nominal A_walk (with both:
//! session 4's gait, seed 1006 falls at 8.1 s); `PARAMS=FILE` starts from a servo parameter
//! file instead of the walking defaults (and the other overrides of
//! `common::servo_params_from_env`).
mod common;

use cb_servo::Servo;
use cb_sim::Sim;

fn main() -> anyhow::Result<()> {
    let seed: u64 = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(1000);
    let p = common::servo_params_from_env()?;
    let mut sim = Sim::default_robot()?;
    let mut s = sim.reset(0.01, seed)?;
    let mut servo = Servo::new(p);
    for k in 0..20_000u64 {
        let out = servo.step(Some(&s));
        if k % 250 == 0 {
            println!(
                "t {:5.2} pitch {:+.3} footR {:+.3} footL {:+.3} vx {:+.3} com-cop {:+.3} ff {:4.0} {:4.0} x {:+.2} roll {:+.3} ψ_roll {:+.3}",
                s.time_s, s.base_rpy[1],
                s.base_rpy[1] + s.joint_pos[1] + s.joint_pos[2] + s.joint_pos[3],
                s.base_rpy[1] + s.joint_pos[6] + s.joint_pos[7] + s.joint_pos[8],
                s.com_vel[0], s.com[0] - s.cop[0],
                s.foot_force[0], s.foot_force[1], s.base_pos[0],
                s.base_rpy[0], out.oscillator.psi_roll
            );
        }
        if let Some(sec) = out.section {
            if sec.fallen != 0 {
                println!("fell at {:.2}", sec.time_s);
                break;
            }
        }
        s = sim.step(&out.command.torque);
    }
    Ok(())
}
