//! Can a state feedback of A_walk at the Poincaré section hold walks that a constant A_walk
//! does not? Walks of 30 s from `--seeds` perturbed resets (0.01 rad, seeds 2000.., not the
//! experiment's evaluation resets), the amplitude set at each section by a hand-made rule
//! around each nominal amplitude given (see the flags).
//!
//! Prints per amplitude the falls, each fall's time, the speed of the walks that stayed up
//! (base x from the first section after 10 s to 30 s), and how often a back-off fired; with
//! `--trace`, each walk's last sections (time, pitch, pitch rate, forward velocity) on stderr.
//!
//! Regenerates docs/EXPERIMENTS.md's table "State feedback at the cliff", one row per rule:
//! `cargo run --release --manifest-path research/Cargo.toml --bin feedbackprobe -- 20.5 --seeds 20 --fb-p -60 --params assets/params/walking-offset1.toml`.

use cb_research::ServoFlags;
use cb_servo::Servo;
use cb_shm_types::PolicyCommand;
use cb_sim::Sim;
use clap::Parser;

/// The pitch rate that tells the two kinds of section apart, rad/s (chosen here from traces:
/// ≈ 0.5–0.65 at one stance foot's sections, ≈ 0.15–0.3 at the other's, 16–21°).
const SECTION_KIND_RATE: f64 = 0.33;
/// Walk length, ticks (30 s at 1 kHz).
const TICKS: usize = 30_000;

#[derive(Parser)]
#[command(about = "Hand-made state feedback of A_walk at the section, against constant amplitudes")]
struct Args {
    /// The nominal amplitudes, degrees.
    #[arg(required = true)]
    amps: Vec<f64>,
    /// Resets per amplitude (seeded 2000, 2001, ...).
    #[arg(long, default_value_t = 10)]
    seeds: u64,
    /// Back off to `--rule-low` for the next step when the base pitch is above this, rad.
    #[arg(long)]
    rule_p: Option<f64>,
    /// Back off to `--rule-low` for the next step when the base's forward velocity (ground
    /// truth) is below this, m/s.
    #[arg(long)]
    rule_v: Option<f64>,
    /// The back-off amplitude, degrees.
    #[arg(long, default_value_t = 15.0)]
    rule_low: f64,
    /// A second amplitude at every other section (the one with the lower pitch rate), degrees.
    #[arg(long)]
    alt: Option<f64>,
    /// Feedback gain on the forward velocity's deviation from its running mean at this kind
    /// of section (weight 0.1; the sections alternate between the stance feet), degrees per
    /// m/s, from 10 s on.
    #[arg(long, default_value_t = 0.0)]
    fb_v: f64,
    /// Feedback gain on the base pitch's deviation, degrees per rad.
    #[arg(long, default_value_t = 0.0)]
    fb_p: f64,
    /// Feedback gain on the base pitch rate's deviation, degrees per rad/s.
    #[arg(long, default_value_t = 0.0)]
    fb_w: f64,
    /// Print each walk's last sections on stderr.
    #[arg(long)]
    trace: bool,
    #[command(flatten)]
    servo: ServoFlags,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let amps = args.amps.clone();
    let seeds = args.seeds;
    let base = args.servo.params()?;
    let (rule_p, rule_v) = (args.rule_p, args.rule_v);
    let low = args.rule_low;
    let alt = args.alt;
    let gains = [args.fb_v, args.fb_p, args.fb_w];
    let trace = args.trace;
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
                        torso_gain_log2: 0.0,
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
