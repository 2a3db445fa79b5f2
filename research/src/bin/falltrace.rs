//! Trace of a walking trial from a perturbed reset (0.01 rad, as `cb experiment`): every
//! 0.25 s, base pitch, the feet's pitch, COM velocity, COM–COP offset, foot forces, base roll
//! and ψ_roll (rad).
//! `--kt 0 --kw 0` turns the torso balance off (seed 1006 then falls at 11.4 s), `--a-walk 6`
//! sets the nominal A_walk (with both, seed 1006 falls at 8.1 s).
//!
//! Regenerates the fall trace of docs/CONTROLLER.md ("Walking": the base pitching forward
//! over a few steps):
//! `cargo run --release --manifest-path research/Cargo.toml --bin falltrace -- 1006 --kt 0 --kw 0 --a-walk 6`.

use cb_research::ServoFlags;
use cb_servo::Servo;
use cb_sim::Sim;
use clap::Parser;

#[derive(Parser)]
#[command(about = "Trace of a walking trial from a perturbed reset")]
struct Args {
    /// The reset's seed.
    #[arg(default_value_t = 1000)]
    seed: u64,
    #[command(flatten)]
    servo: ServoFlags,
}

fn main() -> anyhow::Result<()> {
    let a = Args::parse();
    let seed = a.seed;
    let p = a.servo.params()?;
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
