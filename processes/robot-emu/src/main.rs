//! `cb-robot-emu`: an emulated CB robot controller. The sim's physics (`cb_sim::Sim`, same model,
//! same settings) behind the CB wire protocol on UDP, so the hardware bridge and everything
//! above it run here as they would on the robot. It joins the group only for its heartbeat and
//! loop statistics; its data path is the UDP link alone.
//!
//! * realtime: the controller's 1 kHz loop. Each cycle applies the newest command received,
//!   steps, sends the state, and waits up to 0.5 ms for that tick's command (its arrival is the
//!   hardware-loop round trip). With no command for 20 ticks it holds the robot passively.
//! * lockstep: sends the state of tick k and steps once the command of tick k arrives
//!   (re-sending the state every 100 ms while none comes: time stands still), like `cb-sim`.
//!
//! A reset request (control packet) replaces the next step, as in `cb-sim`. At exit it writes
//! `latency-<member>.json`: the round-trip histogram and what it received, by kind of command.

use anyhow::{Context, Result};
use cb_hw_bridge::link::{LinkConfig, UdpLink};
use cb_hw_bridge::protocol::{command_flags, Packet, PacketKind, WireCommand};
use cb_runtime::clock::monotonic_ns;
use cb_runtime::lockstep::REALTIME_SPIN_NS;
use cb_runtime::member::Heartbeater;
use cb_runtime::periodic::{CycleMeter, PeriodicLoop};
use cb_runtime::{report, rt, signals, Histogram, MemberEnv, Mode};
use cb_shm_types::{member_state, LoopStats, SimControl, N_JOINTS};
use cb_sim::{CMD_WAIT_NS, HOLD_AFTER_TICKS, RESEND_NS};
use clap::Parser;
use std::net::SocketAddr;

#[derive(Parser)]
#[command(about = "Emulated CB robot controller: rapier physics behind the CB UDP protocol")]
struct Args {
    /// UDP address the controller binds.
    #[arg(long, default_value = cb_hw_bridge::DEFAULT_ROBOT_ADDR)]
    listen: SocketAddr,
    /// UDP address of the bridge (states go there; only its packets are accepted).
    #[arg(long, default_value = cb_hw_bridge::DEFAULT_BRIDGE_ADDR)]
    bridge: SocketAddr,
    /// Robot id on the link.
    #[arg(long, default_value_t = cb_hw_bridge::DEFAULT_ROBOT_ID)]
    robot_id: u32,
    #[command(flatten)]
    sim: cb_sim::SimArgs,
}

/// What the controller received, by kind, and when.
#[derive(Default)]
struct Received {
    commands: u64,
    normal: u64,
    watchdog: u64,
    estop: u64,
    clamped: u64,
    rejected: u64,
    resets: u64,
    /// Lockstep: states said again because their command had not come within `RESEND_NS`.
    resent_states: u64,
    /// Arrival of the last command without a safety flag, ns.
    last_normal_ns: u64,
    /// From the last normal command to the first watchdog command after it, ns (largest).
    watchdog_gap_ns: u64,
    /// Largest interval between two commands, ns.
    longest_gap_ns: u64,
    last_ns: u64,
    in_watchdog: bool,
}

impl Received {
    fn note(&mut self, w: &WireCommand, now: u64) {
        self.commands += 1;
        if self.last_ns != 0 {
            self.longest_gap_ns = self.longest_gap_ns.max(now - self.last_ns);
        }
        self.last_ns = now;
        self.clamped += u64::from(w.flags & command_flags::CLAMPED != 0);
        self.rejected += u64::from(w.flags & command_flags::REJECTED != 0);
        self.estop += u64::from(w.flags & command_flags::ESTOP != 0);
        if w.flags & command_flags::WATCHDOG != 0 {
            self.watchdog += 1;
            if !self.in_watchdog && self.last_normal_ns != 0 {
                self.watchdog_gap_ns = self.watchdog_gap_ns.max(now - self.last_normal_ns);
            }
            self.in_watchdog = true;
        } else if w.flags & (command_flags::ESTOP | command_flags::REJECTED) == 0 {
            self.normal += 1;
            self.last_normal_ns = now;
            self.in_watchdog = false;
        }
    }
}

fn main() -> Result<()> {
    let args = Args::parse();
    signals::install();
    let env = MemberEnv::from_env("robot-emu").map_err(anyhow::Error::msg)?;
    let mut sim = args.sim.build().context("building the simulation")?;
    let mut link = UdpLink::bind(LinkConfig {
        local: args.listen,
        peer: args.bridge,
        robot_id: args.robot_id,
        accept: &[PacketKind::Command, PacketKind::Control],
    })
    .context("opening the controller's UDP port")?;
    let rt = rt::configure(env.rt);
    if let Some(w) = rt.warning_line() {
        eprintln!("[{}] {w}", env.member);
    }
    let ctx = env.connect().context("joining the group")?;
    let mut stats_pub = ctx.publisher::<LoopStats>()?;
    let mut hb = Heartbeater::new(&ctx)?;
    let total_ticks = env
        .duration_s
        .map_or(u64::MAX, |d| (d / sim.config().dt).round() as u64);
    let mut ticks: u64 = 0;
    let mut state = sim.state();
    let mut got = Received::default();
    let mut round_trip = Histogram::new();
    let mut pending_reset: Option<SimControl> = None;
    hb.beat(member_state::RUNNING, 0, true)?;

    let lp = match env.mode {
        Mode::Lockstep => {
            let mut meter = CycleMeter::new();
            let mut sent_ns = link.send_sensor(ticks, &state)?;
            while ticks < total_ticks && !signals::terminate_requested() {
                let cmd = match link.recv(RESEND_NS)? {
                    Some(Packet::Command(_, w)) if w.tick == ticks => w,
                    Some(Packet::Control(_, c)) => {
                        pending_reset = Some(c);
                        continue;
                    }
                    Some(_) => continue,
                    None => {
                        // No answer: time stands still; say the state again.
                        sent_ns = link.send_sensor(ticks, &state)?;
                        got.resent_states += 1;
                        hb.beat(member_state::RUNNING, ticks, false)?;
                        continue;
                    }
                };
                let now = monotonic_ns();
                round_trip.record(now.saturating_sub(sent_ns));
                got.note(&cmd, now);
                meter.start();
                state = match pending_reset.take() {
                    Some(c) => match sim.apply_control(&c)? {
                        Some(s) => {
                            got.resets += 1;
                            s
                        }
                        None => sim.step(&cmd.torque),
                    },
                    None => sim.step(&cmd.torque),
                };
                ticks += 1;
                sent_ns = link.send_sensor(ticks, &state)?;
                meter.end();
                if ticks.is_multiple_of(1000) {
                    stats_pub
                        .publish(meter.stats(&env.member, link.counters().dropped()), ticks)?;
                }
                hb.beat(member_state::RUNNING, ticks, false)?;
            }
            stats_pub.publish(meter.stats(&env.member, link.counters().dropped()), ticks)?;
            None
        }
        Mode::Realtime => {
            let mut lp = PeriodicLoop::new(1_000_000);
            let mut torque = [0.0; N_JOINTS];
            let mut last_cmd_tick = 0u64;
            let mut have_cmd = false;
            while ticks < total_ticks && !signals::terminate_requested() {
                let w = lp.wait();
                // Commands that came after last cycle's wait window: the newest applies.
                while let Some(p) = link.recv(0)? {
                    match p {
                        Packet::Command(_, c) => {
                            got.note(&c, monotonic_ns());
                            torque = c.torque;
                            last_cmd_tick = ticks;
                            have_cmd = true;
                        }
                        Packet::Control(_, c) => pending_reset = Some(c),
                        Packet::Sensor(..) => {}
                    }
                }
                if let Some(c) = pending_reset.take() {
                    if let Some(s) = sim.apply_control(&c)? {
                        got.resets += 1;
                        state = s;
                    }
                }
                let t: [f64; N_JOINTS] = if have_cmd && ticks - last_cmd_tick <= HOLD_AFTER_TICKS {
                    torque
                } else {
                    sim.hold_torque(&state)
                };
                state = sim.step(&t);
                ticks += 1 + w.skipped;
                let sent_ns = link.send_sensor(ticks, &state)?;
                lp.end_cycle();
                // Like the real controller: wait briefly for this tick's command, polling
                // (spin, then yield) as `cb-sim` does, not sleeping: a sleeping wait adds a
                // wake-up (~25 µs here) to every round trip.
                let deadline = sent_ns + CMD_WAIT_NS;
                loop {
                    let now = monotonic_ns();
                    if now >= deadline {
                        break;
                    }
                    match link.recv(0)? {
                        Some(Packet::Command(_, c)) => {
                            let now = monotonic_ns();
                            got.note(&c, now);
                            torque = c.torque;
                            last_cmd_tick = ticks;
                            have_cmd = true;
                            if c.tick == ticks {
                                round_trip.record(now.saturating_sub(sent_ns));
                                break;
                            }
                        }
                        Some(Packet::Control(_, c)) => pending_reset = Some(c),
                        Some(Packet::Sensor(..)) => {}
                        None if now - sent_ns < REALTIME_SPIN_NS => core::hint::spin_loop(),
                        None => std::thread::yield_now(),
                    }
                }
                hb.beat(member_state::RUNNING, ticks, false)?;
                if ticks.is_multiple_of(1000) {
                    stats_pub.publish(
                        lp.stats(
                            &env.member,
                            link.counters().dropped(),
                            rt.fifo,
                            rt.memory_locked,
                        ),
                        ticks,
                    )?;
                }
            }
            stats_pub.publish(
                lp.stats(
                    &env.member,
                    link.counters().dropped(),
                    rt.fifo,
                    rt.memory_locked,
                ),
                ticks,
            )?;
            Some(lp)
        }
    };

    let link_counters = *link.counters();
    let mut counters: Vec<(&str, u64)> = vec![
        ("ticks", ticks),
        ("commands", got.commands),
        ("normal_commands", got.normal),
        ("watchdog_commands", got.watchdog),
        ("estop_commands", got.estop),
        ("clamped_commands", got.clamped),
        ("rejected_commands", got.rejected),
        ("resets", got.resets),
        ("resent_states", got.resent_states),
        ("watchdog_gap_ns", got.watchdog_gap_ns),
        ("longest_command_gap_ns", got.longest_gap_ns),
        ("realtime", u64::from(rt.fifo)),
    ];
    counters.extend(link_counters.named().iter().map(|&(k, v)| (k, v)));
    if let Some(dir) = &env.out {
        let hs = [("tick_to_cmd", &round_trip)];
        match &lp {
            Some(lp) => report::write_loop(dir, &env.member, lp, &hs, &counters),
            None => report::write(dir, &env.member, &hs, &counters),
        }
        .context("writing the robot-emu report")?;
    }
    eprintln!(
        "[{}] {} ticks, robot time {:.3} s; {} commands ({} watchdog, {} e-stop, {} clamped); \
         {} packets dropped",
        env.member,
        ticks,
        state.time_s,
        got.commands,
        got.watchdog,
        got.estop,
        got.clamped,
        link_counters.dropped()
    );
    Ok(())
}
