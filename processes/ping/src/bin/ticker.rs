//! `cb-ticker`: the clock master of the ping pair. See the crate docs.

use anyhow::Context;
use cb_ping::TickerReport;
use cb_runtime::lockstep::{wait_for, WaitPolicy};
use cb_runtime::member::Heartbeater;
use cb_runtime::periodic::PeriodicLoop;
use cb_runtime::{rt, signals, MemberEnv, Mode};
use cb_shm_types::{member_state, JointCommand, SensorState};
use clap::Parser;

#[derive(Parser)]
#[command(about = "1 kHz ticker: publishes sensor-sized samples and checks their echoes")]
struct Args {
    /// Stop after this many ticks (default: the run's duration at 1 kHz, or forever).
    #[arg(long)]
    ticks: Option<u64>,
    /// Tick period in realtime mode, µs.
    #[arg(long, default_value_t = 1000)]
    period_us: u64,
    /// First tick number (two groups with different offsets prove they never cross).
    #[arg(long, default_value_t = 1)]
    first_tick: u64,
}

fn main() -> anyhow::Result<()> {
    // The error it exits with also reaches `cb launch`'s message (CB_ERROR_FILE).
    cb_runtime::member::reporting_errors(run)
}

fn run() -> anyhow::Result<()> {
    let args = Args::parse();
    signals::install();
    let env = MemberEnv::from_env("ticker").map_err(anyhow::Error::msg)?;
    let rt = rt::configure(env.rt);
    if let Some(w) = rt.warning_line() {
        eprintln!("[{}] {w}", env.member);
    }
    let ctx = env.connect().context("joining the group")?;
    let mut sensor = ctx.publisher::<SensorState>()?;
    let mut command = ctx.subscriber::<JointCommand>(4096)?;
    let mut stats = ctx.publisher::<cb_shm_types::LoopStats>()?;
    let mut hb = Heartbeater::new(&ctx)?;
    let total = args
        .ticks
        .or(env
            .duration_s
            .map(|d| (d * 1e6 / args.period_us as f64).round() as u64))
        .unwrap_or(u64::MAX);
    let first = args.first_tick.max(1);
    let late_from = first.saturating_add(total - total / 5);
    let mut report = TickerReport::default();
    report.window = (first, first.saturating_add(total));
    let mut sample = SensorState::default();
    hb.beat(member_state::RUNNING, 0, true)?;
    match env.mode {
        Mode::Lockstep => {
            let policy = WaitPolicy::from_env();
            let mut meter = cb_runtime::periodic::CycleMeter::new();
            let mut tick = first;
            while tick - first < total && !signals::terminate_requested() {
                meter.start();
                sample.time_s = tick as f64 * 1e-3;
                sensor.publish(sample, tick)?;
                report.sent += 1;
                // Wait for the echo of this tick; re-send after 100 ms (the echo may be
                // restarting), give up on SIGTERM.
                let mut got = false;
                while !got && !signals::terminate_requested() {
                    let r = wait_for(
                        &policy,
                        || command.receive().ok().flatten(),
                        |waited| waited > 100_000_000 || signals::terminate_requested(),
                    );
                    match r {
                        Some(c) if c.header.tick == tick => {
                            report.on_echo(c.header.tick, late_from);
                            got = true;
                        }
                        // A second echo of an earlier tick, answering a re-send.
                        Some(c) if c.header.tick < tick => {}
                        Some(c) => report.on_echo(c.header.tick, late_from),
                        None => {
                            if signals::terminate_requested() {
                                break;
                            }
                            report.resends += 1;
                            sensor.publish(sample, tick)?;
                            hb.beat(member_state::RUNNING, tick, false)?;
                        }
                    }
                }
                meter.end();
                hb.beat(member_state::RUNNING, tick, false)?;
                if tick.is_multiple_of(1000) {
                    stats.publish(meter.stats(&env.member, command.missed()), tick)?;
                }
                tick += 1;
            }
            stats.publish(meter.stats(&env.member, command.missed()), tick)?;
        }
        Mode::Realtime => {
            let mut lp = PeriodicLoop::new(args.period_us * 1000);
            let mut tick = first;
            while tick - first < total && !signals::terminate_requested() {
                let w = lp.wait();
                tick = first + w.cycle;
                if tick - first >= total {
                    break;
                }
                sample.time_s = tick as f64 * args.period_us as f64 * 1e-6;
                sensor.publish(sample, tick)?;
                report.sent += 1;
                while let Some(c) = command.receive()? {
                    report.on_echo(c.header.tick, late_from);
                }
                hb.beat(member_state::RUNNING, tick, false)?;
                lp.end_cycle();
                if tick.is_multiple_of(1000) {
                    stats.publish(
                        lp.stats(&env.member, command.missed(), rt.fifo, rt.memory_locked),
                        tick,
                    )?;
                }
            }
            // Collect the last echoes.
            cb_runtime::clock::sleep_ns(5_000_000);
            while let Some(c) = command.receive()? {
                report.on_echo(c.header.tick, late_from);
            }
            stats.publish(
                lp.stats(&env.member, command.missed(), rt.fifo, rt.memory_locked),
                tick,
            )?;
        }
    }
    if let Some(out) = &env.out {
        let p = out.join(format!("{}.json", env.member));
        std::fs::write(&p, report.to_json()).with_context(|| format!("writing {}", p.display()))?;
    }
    eprintln!("[{}] {}", env.member, report.to_json());
    Ok(())
}
