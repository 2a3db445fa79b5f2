//! `cb-servo`: the 1 kHz servo process.
//!
//! * lockstep: driven by each sensor sample; answers every one with a joint command. At a
//!   Poincaré section it holds the tick until the learner (when one publishes policy commands)
//!   has answered that section, at most 10 s: the amplitude and any reset land on the same tick
//!   in every run.
//! * realtime: its own absolute-deadline 1 kHz loop, in phase with the sim: it wakes
//!   `--lead-us` before the sim's expected publication, waits for that sensor state (at most
//!   0.4 ms; none for more than 5 ticks, or non-finite data: safe mode) and publishes the
//!   command at once. At exit it writes `latency-<member>.json` into the run folder.
//!
//! Every tick it also publishes the oscillator state, and at each Poincaré section a section
//! sample. It applies the newest policy command it holds; in realtime it never waits for the
//! learner.

use anyhow::{Context, Result};
use cb_runtime::lockstep::{wait_for, WaitPolicy};
use cb_runtime::member::Heartbeater;
use cb_runtime::periodic::{CycleMeter, PeriodicLoop};
use cb_runtime::{report, rt, signals, Histogram, MemberEnv, Mode};
use cb_servo::{Servo, ServoOutput, ServoParams};
use cb_shm_types::{
    member_state, JointCommand, LoopStats, OscillatorState, PolicyCommand, SectionSample,
    SensorState,
};
use clap::Parser;
use std::path::PathBuf;

/// Realtime: longest wait for the sensor state of a period, ns (chosen here: past it the servo
/// steps on stale data and counts a timeout; five in a row enter safe mode).
const SENSOR_WAIT_NS: u64 = 400_000;

/// Lockstep: longest wait for the learner's answer to a section, ns of wall time (chosen here:
/// well above its KDR fit, ~1–2 s, the slowest answer it gives).
const LEARNER_WAIT_NS: u64 = 10_000_000_000;

/// Realtime: largest phase correction per cycle, ns (chosen here: follows the sim's phase
/// within a few ms after a start or a hiccup, and ignores a single late publication).
const PHASE_STEP_NS: u64 = 20_000;

#[derive(Parser)]
#[command(about = "The hard-real-time servo: oscillators, patterns, PD, Poincaré sections")]
struct Args {
    /// Parameter file (TOML, see assets/params/).
    #[arg(long)]
    params: Option<PathBuf>,
    /// Built-in defaults when no file is given: `stepping` or `walking`.
    #[arg(long, default_value = "stepping")]
    task: String,
    /// Realtime: wake this long before the sim's expected publication and wait for it, µs.
    #[arg(long, default_value_t = 30)]
    lead_us: u64,
}

struct Ports {
    command: cb_runtime::Publisher<JointCommand>,
    oscillator: cb_runtime::Publisher<OscillatorState>,
    section: cb_runtime::Publisher<SectionSample>,
}

impl Ports {
    #[inline]
    fn publish(&mut self, out: &ServoOutput, tick: u64) -> Result<()> {
        self.command.publish(out.command, tick)?;
        self.oscillator.publish(out.oscillator, tick)?;
        if let Some(sec) = out.section {
            self.section.publish(sec, tick)?;
        }
        Ok(())
    }
}

fn main() -> Result<()> {
    let args = Args::parse();
    signals::install();
    let env = MemberEnv::from_env("servo").map_err(anyhow::Error::msg)?;
    let params = match &args.params {
        Some(p) => ServoParams::load(p)?,
        None => match args.task.as_str() {
            "stepping" => ServoParams::stepping(),
            "walking" => ServoParams::walking(),
            t => anyhow::bail!("--task {t}: expected `stepping` or `walking`"),
        },
    };
    let mut servo = Servo::new(params);
    let rt = rt::configure(env.rt);
    if let Some(w) = rt.warning_line() {
        eprintln!("[{}] {w}", env.member);
    }
    let ctx = env.connect().context("joining the group")?;
    let mut sensor_sub = ctx.subscriber::<SensorState>(64)?;
    let mut policy_sub = ctx.subscriber::<PolicyCommand>(16)?;
    let mut ports = Ports {
        command: ctx.publisher()?,
        oscillator: ctx.publisher()?,
        section: ctx.publisher()?,
    };
    let mut stats_pub = ctx.publisher::<LoopStats>()?;
    let mut hb = Heartbeater::new(&ctx)?;
    hb.beat(member_state::RUNNING, 0, true)?;
    let mut ticks = 0u64;

    match env.mode {
        Mode::Lockstep => {
            let policy = WaitPolicy::from_env();
            let mut meter = CycleMeter::new();
            let mut last: Option<(u64, ServoOutput)> = None;
            // Set when the learner did not answer a section: then sections no longer wait.
            let mut learner_silent = false;
            while !signals::terminate_requested() {
                let got = wait_for(
                    &policy,
                    || sensor_sub.receive().ok().flatten(),
                    |waited| waited > 50_000_000 || signals::terminate_requested(),
                );
                if let Some(s) = got {
                    // The sim re-sends a tick it got no answer for: answer it again, unchanged.
                    if let Some((t, out)) = &last {
                        if *t == s.header.tick {
                            ports.command.publish(out.command, *t)?;
                            continue;
                        }
                    }
                    meter.start();
                    if let Some(p) = policy_sub.latest()? {
                        servo.set_policy(p);
                        learner_silent = false;
                    }
                    let out = servo.step(Some(&s));
                    let tick = s.header.tick;
                    match out.section {
                        // Lockstep: a section holds the tick until the learner has answered,
                        // so its amplitude (and a reset it asks for) lands on the same tick in
                        // every run: group runs are reproducible.
                        Some(sec) if !learner_silent && policy_sub.publishers() > 0 => {
                            ports.oscillator.publish(out.oscillator, tick)?;
                            ports.section.publish(sec, tick)?;
                            let t0 = cb_runtime::clock::monotonic_ns();
                            let answer = wait_for(
                                &policy,
                                || match policy_sub.receive() {
                                    Ok(Some(p)) if p.header.tick == tick => Some(Some(p)),
                                    Ok(Some(p)) => {
                                        servo.set_policy(p);
                                        None
                                    }
                                    // The learner is gone (its ports were cleaned up).
                                    Ok(None) if policy_sub.publishers() == 0 => Some(None),
                                    Ok(None) => None,
                                    Err(_) => Some(None),
                                },
                                |waited| waited > LEARNER_WAIT_NS || signals::terminate_requested(),
                            );
                            match answer.flatten() {
                                Some(p) => servo.set_policy(p),
                                None => {
                                    learner_silent = true;
                                    eprintln!(
                                        "[{}] no answer from the learner to the section at tick {tick} within {:.1} s: not waiting for it again until it speaks",
                                        env.member,
                                        (cb_runtime::clock::monotonic_ns() - t0) as f64 / 1e9
                                    );
                                }
                            }
                            ports.command.publish(out.command, tick)?;
                        }
                        _ => ports.publish(&out, tick)?,
                    }
                    last = Some((tick, out));
                    meter.end();
                    ticks += 1;
                    if ticks.is_multiple_of(1000) {
                        stats_pub.publish(
                            meter.stats(&env.member, sensor_sub.missed()),
                            s.header.tick,
                        )?;
                    }
                }
                let state = if servo.safe_mode() {
                    member_state::SAFE
                } else {
                    member_state::RUNNING
                };
                hb.beat(state, ticks, false)?;
            }
            stats_pub.publish(meter.stats(&env.member, sensor_sub.missed()), ticks)?;
        }
        Mode::Realtime => {
            // Phase: wait for the first sample, then wake `lead_us` before each of the sim's
            // expected publications and wait (spinning, at most SENSOR_WAIT_NS) for it, so the
            // command follows the state by the IPC latency plus the servo's compute.
            let first = loop {
                if signals::terminate_requested() {
                    return Ok(());
                }
                if let Some(s) = sensor_sub.latest()? {
                    break s;
                }
                hb.beat(member_state::STARTING, 0, false)?;
                cb_runtime::clock::sleep_ns(200_000);
            };
            let period = 1_000_000;
            let lead = args.lead_us * 1000;
            let mut lp = PeriodicLoop::starting_at(
                period,
                first.header.stamp_ns + period - lead.min(period),
            );
            let wait = WaitPolicy::realtime(SENSOR_WAIT_NS);
            let mut last_tick = first.header.tick;
            let mut sensor_ipc = Histogram::new();
            let mut timeouts = 0u64;
            let mut out_of_order = 0u64;
            while !signals::terminate_requested() {
                let w = lp.wait();
                let got = wait_for(
                    &wait,
                    || {
                        let mut newest: Option<SensorState> = None;
                        while let Ok(Some(s)) = sensor_sub.receive() {
                            if s.header.tick <= last_tick {
                                out_of_order += u64::from(s.header.tick < last_tick);
                                continue;
                            }
                            newest = Some(s);
                        }
                        newest
                    },
                    |_| true,
                );
                lp.begin_compute();
                if let Some(s) = &got {
                    sensor_ipc.record(
                        cb_runtime::clock::monotonic_ns().saturating_sub(s.header.stamp_ns),
                    );
                    last_tick = s.header.tick;
                    // Phase lock: the next wake-up `lead` before the next expected publication.
                    lp.retarget(s.header.stamp_ns + period - lead.min(period), PHASE_STEP_NS);
                } else {
                    timeouts += 1;
                }
                if let Some(p) = policy_sub.latest()? {
                    servo.set_policy(p);
                }
                let out = servo.step(got.as_ref());
                // A command answers the newest state the servo has seen (on a timeout: the last one).
                let tick = got.map_or(last_tick, |s| s.header.tick);
                ports.publish(&out, tick)?;
                ticks += 1 + w.skipped;
                lp.end_cycle();
                let state = if servo.safe_mode() {
                    member_state::SAFE
                } else {
                    member_state::RUNNING
                };
                hb.beat(state, ticks, false)?;
                if ticks.is_multiple_of(1000) {
                    stats_pub.publish(
                        lp.stats(&env.member, sensor_sub.missed(), rt.fifo, rt.memory_locked),
                        tick,
                    )?;
                }
            }
            stats_pub.publish(
                lp.stats(&env.member, sensor_sub.missed(), rt.fifo, rt.memory_locked),
                ticks,
            )?;
            if let Some(dir) = &env.out {
                report::write_loop(
                    dir,
                    &env.member,
                    &lp,
                    &[("sensor_ipc", &sensor_ipc)],
                    &[
                        ("sensor_timeouts", timeouts),
                        ("out_of_order_sensor", out_of_order),
                        ("missed_sensor", sensor_sub.missed()),
                        ("realtime", u64::from(rt.fifo)),
                    ],
                )
                .context("writing the latency report")?;
            }
        }
    }
    Ok(())
}
