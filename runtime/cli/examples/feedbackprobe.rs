//! Can a state feedback of A_walk at the Poincaré section hold walks that a constant A_walk
//! does not? Walks of 30 s from SEEDS perturbed resets (0.01 rad, seeds 2000.., not the
//! experiment's evaluation resets), the amplitude set at each section by a hand-made rule
//! around the nominal A_DEG:
//! - `RULE_P=θ` / `RULE_V=v`: back off to RULE_LOW degrees (default 15) for the next step when
//!   the base pitch is above θ rad / the base's forward velocity below v m/s (ground truth);
//! - `FB_V`, `FB_P`, `FB_W`: add gain·(x − x̄) degrees per m/s, per rad, per rad/s of the
//!   forward velocity, base pitch, base pitch rate, x̄ each one's running mean (weight 0.1) at
//!   this kind of section (the sections alternate between the two stance feet; the pitch rate
//!   tells them apart), from 10 s on;
//! - `ALT=A2`: A2 at every other section (the one with the lower pitch rate), A_DEG at the rest;
//! - the servo parameters from the environment (`common::servo_params_from_env`, `TAU`: the
//!   amplitude's smoothing time constant).
//!
//! Prints per amplitude the falls, each fall's time, the speed of the walks that stayed up
//! (base x from the first section after 10 s to 30 s), and how often a back-off fired; with
//! `TRACE` set, each walk's last sections (time, pitch, pitch rate, forward velocity) on stderr.
//! `PARAMS=assets/params/walking-offset1.toml SEEDS=20 FB_P=-60 cargo run --release -p cb-cli
//! --features probes --example feedbackprobe -- 20.5` (docs/EXPERIMENTS.md, "State feedback at the cliff").
mod common;

use cb_servo::Servo;
use cb_shm_types::PolicyCommand;
use cb_sim::Sim;

/// The pitch rate that tells the two kinds of section apart, rad/s (chosen here from traces:
/// ≈ 0.5–0.65 at one stance foot's sections, ≈ 0.15–0.3 at the other's, 16–21°).
const SECTION_KIND_RATE: f64 = 0.33;
/// Walk length, ticks (30 s at 1 kHz).
const TICKS: usize = 30_000;

fn main() -> anyhow::Result<()> {
    let env = common::env_f64;
    let amps: Vec<f64> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    let seeds = env("SEEDS").unwrap_or(10.0) as u64;
    let base = common::servo_params_from_env()?;
    let (rule_p, rule_v) = (env("RULE_P"), env("RULE_V"));
    let low = env("RULE_LOW").unwrap_or(15.0);
    let alt = env("ALT");
    let gains = ["FB_V", "FB_P", "FB_W"].map(|k| env(k).unwrap_or(0.0));
    let trace = std::env::var("TRACE").is_ok();
    println!("A_walk  falls  fall_times_s  speed_standing_mps  backoffs/sections");
    for a in amps {
        let mut p = base.clone();
        // Room for the feedback above the nominal amplitude.
        p.a_walk_range_deg[1] = p.a_walk_range_deg[1].max(a + 5.0).max(alt.unwrap_or(0.0));
        let (mut falls, mut times, mut speeds) = (0u64, Vec::new(), Vec::new());
        let (mut sections, mut backoffs) = (0u64, 0u64);
        for seed in 0..seeds {
            let mut sim = Sim::default_robot()?;
            let mut s = sim.reset(0.01, 2000 + seed)?;
            let mut servo = Servo::new(p.clone());
            let mut fell = None;
            let mut start: Option<(f64, f64)> = None;
            let mut mean = [([0.0f64; 3], false); 2];
            let mut hist: Vec<[f64; 4]> = Vec::new();
            for _ in 0..TICKS {
                let out = servo.step(Some(&s));
                if let Some(sec) = out.section {
                    if sec.fallen != 0 {
                        fell = Some(sec.time_s);
                        break;
                    }
                    let x = [s.base_lin_vel[0], s.base_rpy[1], s.base_ang_vel[1]];
                    if trace {
                        hist.push([sec.time_s, x[1], x[2], x[0]]);
                    }
                    let kind = usize::from(x[2] < SECTION_KIND_RATE);
                    let (m, seen) = &mut mean[kind];
                    let fb = if sec.time_s > 10.0 && *seen {
                        (0..3).map(|i| gains[i] * (x[i] - m[i])).sum::<f64>()
                    } else {
                        0.0
                    };
                    if *seen {
                        for i in 0..3 {
                            m[i] += 0.1 * (x[i] - m[i]);
                        }
                    } else {
                        (*m, *seen) = (x, true);
                    }
                    let back_off =
                        rule_p.is_some_and(|t| x[1] > t) || rule_v.is_some_and(|t| x[0] < t);
                    let nominal = match alt {
                        Some(a2) if kind == 1 => a2,
                        _ => a,
                    };
                    servo.set_policy(PolicyCommand {
                        header: Default::default(),
                        section_index: sec.section_index,
                        a_step: 0.0,
                        a_walk: if back_off { low } else { nominal + fb }.to_radians(),
                        request_reset: 0,
                        reset_seed: 0,
                    });
                    sections += 1;
                    backoffs += u64::from(back_off);
                    if sec.time_s > 10.0 && start.is_none() {
                        start = Some((sec.time_s, s.base_pos[0]));
                    }
                }
                s = sim.step(&out.command.torque);
            }
            match fell {
                Some(t) => {
                    falls += 1;
                    times.push(format!("{t:.1}"));
                }
                None => {
                    if let Some((t0, x0)) = start {
                        speeds.push((s.base_pos[0] - x0) / (s.time_s - t0));
                    }
                }
            }
            if trace {
                let tail: Vec<String> = hist[hist.len().saturating_sub(6)..]
                    .iter()
                    .map(|[t, p, w, v]| format!("[{t:.1} p{p:+.3} w{w:+.2} v{v:+.2}]"))
                    .collect();
                let end = fell.map_or("up".to_string(), |t| format!("fell at {t:.2} s"));
                eprintln!("A {a} seed {seed} {end}: {}", tail.join(" "));
            }
        }
        let speed = if speeds.is_empty() {
            "-".to_string()
        } else {
            format!("{:.3}", speeds.iter().sum::<f64>() / speeds.len() as f64)
        };
        let times = if times.is_empty() {
            "-".to_string()
        } else {
            times.join(",")
        };
        println!("{a:6.2}  {falls:2}/{seeds:<2}  {times}  {speed}  {backoffs}/{sections}");
    }
    Ok(())
}
