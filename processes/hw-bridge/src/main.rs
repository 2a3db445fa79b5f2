//! `cb-hw-bridge`: stands in for `cb-sim` in a group, with a robot controller behind it.
//!
//! The robot is the clock master. Each turn of the loop: read the robot's next state (sleeping
//! until shortly before it is due, then polling; polling while the newest state waits for its
//! command),
//! publish it on `sensor`; forward each fresh servo command from `command` through the safety
//! core; pass `estop` and `sim_control` requests on; let the watchdog answer an unanswered state
//! with damping. Nothing in the loop allocates or prints. At exit it writes
//! `latency-<member>.json` (counters and histograms) into the run folder.

use anyhow::{Context, Result};
use cb_hw_bridge::{Bridge, BridgeConfig, HardwareInterface, Limits, UdpRobot};
use cb_runtime::clock::monotonic_ns;
use cb_runtime::member::Heartbeater;
use cb_runtime::periodic::CycleMeter;
use cb_runtime::{report, rt, signals, Histogram, MemberEnv, Mode};
use cb_shm_types::{estop_command, member_state};
use clap::Parser;
use std::net::SocketAddr;
use std::path::PathBuf;

/// Longest blocking read of the robot while no state is pending, ns (chosen here: one
/// controller period, so e-stop and control requests wait at most this long).
const IDLE_READ_NS: u64 = 1_000_000;
/// Default watchdog in realtime mode, ms (see `BridgeConfig::default`).
const WATCHDOG_MS_REALTIME: f64 = 5.0;
/// Default watchdog in lockstep mode, ms of wall time (chosen here: robot time is virtual
/// there, and the servo holds a tick for up to 10 s while the learner answers a section, e.g.
/// during its KDR fit).
const WATCHDOG_MS_LOCKSTEP: f64 = 15_000.0;
/// While a state waits for its command: busy-spin this long, ns (chosen here, as
/// `cb_runtime::lockstep::REALTIME_SPIN_NS`)...
const AWAIT_SPIN_NS: u64 = 2_000;
/// ...then `sched_yield` until this long, ns (chosen here: the servo answers in ~10–100 µs)...
const AWAIT_YIELD_NS: u64 = 300_000;
/// ...then sleep this long per turn, ns (chosen here: a late or dead servo must not keep a
/// SCHED_FIFO core busy until the watchdog, or the kernel's RT throttling stalls every member).
const AWAIT_NAP_NS: u64 = 20_000;
/// Open the polling window this long before the next state is due, ns; until then the bridge
/// sleeps in `ppoll`. Chosen here by `cb bench hw`: with 50 µs the state usually came before the
/// window opened (the arrivals the bridge measures include its own wake-up, ~40 µs, so the
/// prediction runs late) and one hop cost 54–65 µs at p50; with 150 µs, 21 µs.
const ARRIVAL_LEAD_NS: u64 = 150_000;
/// Close it this long after the state was due, ns, and sleep again (chosen here).
const ARRIVAL_WINDOW_NS: u64 = 200_000;

/// When the robot's next state is due: the last arrival plus a running mean of the intervals.
/// Polling (instead of sleeping) from shortly before it saves a wake-up per tick; in lockstep
/// the intervals are short and the bridge polls throughout.
struct Arrival {
    last_ns: u64,
    period_ns: u64,
}

impl Arrival {
    fn note(&mut self, now: u64) {
        if self.last_ns != 0 {
            let dt = now.saturating_sub(self.last_ns).min(2 * IDLE_READ_NS);
            if self.period_ns == 0 {
                self.period_ns = dt;
            } else {
                // Running mean over ~8 intervals.
                self.period_ns = (7 * self.period_ns + dt) / 8;
            }
        }
        self.last_ns = now;
    }

    /// How long a read may block now: up to the window's opening, 0 inside the window.
    fn read_timeout(&self, now: u64) -> u64 {
        if self.period_ns == 0 {
            return IDLE_READ_NS;
        }
        let due = self.last_ns + self.period_ns;
        let open = due.saturating_sub(ARRIVAL_LEAD_NS);
        if now < open {
            (open - now).min(IDLE_READ_NS)
        } else if now < due + ARRIVAL_WINDOW_NS {
            0
        } else {
            IDLE_READ_NS
        }
    }
}

/// After this long without a state the robot counts as silent once, ns (chosen here).
const SILENCE_NS: u64 = 100_000_000;

#[derive(Parser)]
#[command(
    about = "Hardware bridge: the group's sensor/command topics ⇄ the CB wire protocol over UDP"
)]
struct Args {
    /// UDP address the bridge binds.
    #[arg(long, default_value = cb_hw_bridge::DEFAULT_BRIDGE_ADDR)]
    listen: SocketAddr,
    /// UDP address of the robot controller (only its packets are accepted).
    #[arg(long, default_value = cb_hw_bridge::DEFAULT_ROBOT_ADDR)]
    robot: SocketAddr,
    /// Robot id on the link.
    #[arg(long, default_value_t = cb_hw_bridge::DEFAULT_ROBOT_ID)]
    robot_id: u32,
    /// URDF whose joint and effort limits clamp the commands (default: the embedded CB).
    #[arg(long)]
    urdf: Option<PathBuf>,
    /// Command watchdog, ms (default 5 in realtime mode, 15 000 of wall time in lockstep).
    #[arg(long)]
    watchdog_ms: Option<f64>,
    /// Damping gain of safe commands, N·m·s/rad.
    #[arg(long, default_value_t = BridgeConfig::default().damping)]
    damping: f64,
}

fn main() -> Result<()> {
    let args = Args::parse();
    signals::install();
    let env = MemberEnv::from_env("hw-bridge").map_err(anyhow::Error::msg)?;
    let limits = match &args.urdf {
        Some(p) => Limits::load(p)?,
        None => Limits::parse(
            cb_hw_bridge::DEFAULT_URDF,
            "assets/cb_biped.urdf (embedded)",
        )?,
    };
    let watchdog_ms = args.watchdog_ms.unwrap_or(match env.mode {
        Mode::Realtime => WATCHDOG_MS_REALTIME,
        Mode::Lockstep => WATCHDOG_MS_LOCKSTEP,
    });
    if !(watchdog_ms.is_finite() && watchdog_ms > 0.0) {
        anyhow::bail!("--watchdog-ms {watchdog_ms}: must be a positive number of ms");
    }
    if !(args.damping.is_finite() && args.damping >= 0.0) {
        anyhow::bail!("--damping {}: must be ≥ 0", args.damping);
    }
    let mut core = Bridge::new(
        BridgeConfig {
            watchdog_ns: (watchdog_ms * 1e6) as u64,
            damping: args.damping,
        },
        limits,
    );
    let rt = rt::configure(env.rt);
    if let Some(w) = rt.warning_line() {
        eprintln!("[{}] {w}", env.member);
    }
    let ctx = env.connect().context("joining the group")?;
    let cb_runtime::robot::RobotSourcePorts {
        sensor: mut sensor_pub,
        stats: mut stats_pub,
        command: mut command_sub,
        control: mut control_sub,
        estop: mut estop_sub,
    } = cb_runtime::robot::RobotSourcePorts::open(&ctx)?;
    let mut hb = Heartbeater::new(&ctx)?;
    // Bound last, right before the loop: states the robot sends earlier are refused by the
    // kernel (counted as its send errors) instead of queuing up as stale data.
    let mut hw =
        UdpRobot::bind(args.listen, args.robot, args.robot_id).context("opening the robot link")?;
    hb.beat(member_state::RUNNING, 0, true)?;

    // Preallocated: the loop only records.
    let mut robot_to_publish = Histogram::new();
    let mut turnaround = Histogram::new();
    let mut meter = CycleMeter::new();
    let mut published_ns = 0u64;
    let mut last_state_ns = monotonic_ns();
    let mut silences = 0u64;
    let mut silent = false;
    let mut last_tick = 0u64;
    let mut awaiting_since = 0u64;
    let mut arrival = Arrival {
        last_ns: 0,
        period_ns: 0,
    };
    while !signals::terminate_requested() {
        let awaiting = core.awaiting_command();
        let mut busy = false;
        let timeout = if awaiting {
            0
        } else {
            arrival.read_timeout(monotonic_ns())
        };
        if let Some(s) = hw.read(timeout)? {
            arrival.note(monotonic_ns());
            busy = true;
            meter.start();
            let out = core.on_state(&s);
            published_ns = sensor_pub.publish(out, s.header.tick)?;
            robot_to_publish.record(published_ns.saturating_sub(s.header.stamp_ns));
            last_state_ns = published_ns;
            awaiting_since = published_ns;
            silent = false;
            last_tick = s.header.tick;
            meter.end();
            if core.counters().states.is_multiple_of(1000) {
                stats_pub.publish(meter.stats(&env.member, command_sub.missed()), last_tick)?;
            }
        } else if !silent && monotonic_ns().saturating_sub(last_state_ns) > SILENCE_NS {
            silent = true;
            silences += 1;
        }
        while let Some(c) = command_sub.receive()? {
            busy = true;
            // Requests go out before the command that follows them: a reset the learner asked
            // for before the servo's command of that tick was published reaches the robot
            // first, as it reaches the sim (so lockstep runs are the same on both). Drained
            // here, after the command was seen, the request is certain to be queued already.
            while let Some(r) = control_sub.receive()? {
                hw.request(last_tick, &r)?;
            }
            if let Some(w) = core.on_command(&c, monotonic_ns()) {
                hw.write(&w)?;
                if w.sensor_stamp_ns != 0 {
                    turnaround.record(monotonic_ns().saturating_sub(published_ns));
                }
            }
        }
        while let Some(r) = control_sub.receive()? {
            hw.request(last_tick, &r)?;
        }
        while let Some(e) = estop_sub.receive()? {
            core.set_estop(e.engage == estop_command::ENGAGE);
        }
        if let Some(w) = core.poll(monotonic_ns()) {
            hw.write(&w)?;
        }
        if !busy && !awaiting && timeout == 0 {
            // Inside the arrival window.
            std::thread::yield_now();
        } else if awaiting && !busy {
            let waited = monotonic_ns().saturating_sub(awaiting_since);
            if waited < AWAIT_SPIN_NS {
                core::hint::spin_loop();
            } else if waited < AWAIT_YIELD_NS {
                std::thread::yield_now();
            } else {
                cb_runtime::clock::sleep_ns(AWAIT_NAP_NS);
            }
        }
        let state = if core.watchdog_active() || core.estop_engaged() {
            member_state::SAFE
        } else {
            member_state::RUNNING
        };
        hb.beat(state, core.counters().states, false)?;
    }
    stats_pub.publish(meter.stats(&env.member, command_sub.missed()), last_tick)?;

    let link = hw.counters();
    let bridge = *core.counters();
    let mut counters: Vec<(&str, u64)> = Vec::new();
    counters.extend(bridge.named());
    counters.extend(link.named().iter().map(|&(k, v)| (k, v)));
    counters.push(("robot_silences", silences));
    counters.push(("missed_commands", command_sub.missed()));
    counters.push(("realtime", u64::from(rt.fifo)));
    if let Some(dir) = &env.out {
        report::write(
            dir,
            &env.member,
            &[
                ("robot_to_publish", &robot_to_publish),
                ("turnaround", &turnaround),
            ],
            &counters,
        )
        .context("writing the bridge report")?;
    }
    eprintln!(
        "[{}] {} states, {} commands forwarded, {} watchdog ({} trips), {} e-stop, {} clamped, \
         {} rejected; link: {} packets dropped ({} out of order, {} bad CRC, {} foreign)",
        env.member,
        bridge.states,
        bridge.forwarded,
        bridge.watchdog_commands,
        bridge.watchdog_trips,
        bridge.estop_commands,
        bridge.clamped_commands,
        bridge.rejected_commands,
        link.dropped(),
        link.out_of_order,
        link.bad_crc,
        link.foreign_source + link.wrong_robot,
    );
    Ok(())
}
