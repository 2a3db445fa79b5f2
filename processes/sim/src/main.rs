//! `cb-sim`: the physics process and clock master of the group.
//!
//! * lockstep: publishes the state of tick k, waits for the joint command of tick k (spin,
//!   then yield, then nap; see `cb_runtime::lockstep`), steps, publishes tick k+1. Without a
//!   servo it keeps re-publishing the current state every 100 ms: time stands still. It does
//!   not publish a tick far ahead of a live logger (`cb_runtime::pacing`).
//! * realtime: a 1 kHz absolute-deadline loop; each cycle applies the newest command. When no
//!   command came for [`HOLD_AFTER_TICKS`], the sim holds the robot passively (a stiff PD to the
//!   initial posture, like a parked hydraulic robot's locked valves) and keeps publishing.
//!
//! Both modes honour the `estop` topic as the hardware bridge does: while engaged (latched
//! until released) the joints get damping only and the state carries `ESTOP`.

use anyhow::{Context, Result};
use cb_runtime::lockstep::{wait_for, WaitPolicy};
use cb_runtime::member::Heartbeater;
use cb_runtime::pacing::{stall_ns_from_env, PacingGate};
use cb_runtime::periodic::{CycleMeter, PeriodicLoop};
use cb_runtime::{report, rt, signals, Histogram, MemberEnv, Mode};
use cb_shm_types::{
    decode_name, estop_command, member_state, sensor_flags, EStop, SensorState, SimControl,
    N_JOINTS,
};
use cb_sim::{Sim, CMD_WAIT_NS, HOLD_AFTER_TICKS, RESEND_NS};
use clap::Parser;

/// Damping while the e-stop is engaged, N·m·s/rad (the bridge's default, the servo's
/// safe-mode `kd_safe`).
const ESTOP_KD: f64 = 20.0;

/// Lockstep: after this long without the command, hand the state to newly connected
/// subscribers (topic history), ns (chosen here: beyond the ~2 µs hand-over and the servo's
/// compute, so the fast path never pays for it).
const CONNECT_AFTER_NS: u64 = 1_000_000;

/// Drains the e-stop topic into `engaged` (latched until a release).
fn poll_estop(sub: &mut cb_runtime::Subscriber<EStop>, engaged: &mut bool) {
    while let Ok(Some(e)) = sub.receive() {
        *engaged = e.engage == estop_command::ENGAGE;
    }
}

/// The state as published: flagged while the e-stop is engaged.
fn flagged(s: SensorState, estop: bool) -> SensorState {
    let mut out = s;
    if estop {
        out.flags |= sensor_flags::ESTOP;
    }
    out
}

#[derive(Parser)]
#[command(about = "The simulated CB biped (rapier3d), 1 kHz clock master")]
struct Args {
    #[command(flatten)]
    sim: cb_sim::SimArgs,
}

fn main() -> Result<()> {
    let args = Args::parse();
    signals::install();
    let env = MemberEnv::from_env("sim").map_err(anyhow::Error::msg)?;
    let stall_ns = stall_ns_from_env()?;
    let mut sim = args.sim.build().context("building the simulation")?;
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
    let mut estop = false;
    let mut hb = Heartbeater::new(&ctx)?;
    let total_ticks = env
        .duration_s
        .map_or(u64::MAX, |d| (d / sim.config().dt).round() as u64);
    let mut ticks: u64 = 0; // ticks stepped in this run (across resets)
    let mut state = sim.state();
    hb.beat(member_state::RUNNING, 0, true)?;

    let handle_control = |sim: &mut Sim,
                          control_sub: &mut cb_runtime::Subscriber<SimControl>|
     -> Result<Option<SensorState>> {
        let mut out = None;
        while let Some(c) = control_sub.receive()? {
            if let Some(s) = sim.apply_control(&c)? {
                out = Some(s);
            }
        }
        Ok(out)
    };

    match env.mode {
        Mode::Lockstep => {
            let policy = WaitPolicy::from_env();
            // Lockstep only: the recorders (loggers) keep up, however busy the machine.
            let mut pacing = PacingGate::new(&ctx)?.with_stall_ns(stall_ns);
            let mut meter = CycleMeter::new();
            // Ticks are numbered across resets so every stream stays monotonic.
            sensor_pub.publish(flagged(state, estop), ticks)?;
            while ticks < total_ticks && !signals::terminate_requested() {
                let want = ticks;
                let cmd = wait_for(
                    &policy,
                    || match command_sub.receive() {
                        Ok(Some(c)) if c.header.tick == want => Some(Ok(c)),
                        Ok(_) => None,
                        Err(e) => Some(Err(e)),
                    },
                    |waited| {
                        // Past the fast hand-over: a servo that subscribed after this state
                        // was sent gets it from the topic's history now.
                        if waited > CONNECT_AFTER_NS {
                            let _ = sensor_pub.update_connections();
                        }
                        waited > RESEND_NS || signals::terminate_requested()
                    },
                );
                match cmd {
                    Some(c) => {
                        let c = c?;
                        meter.start();
                        poll_estop(&mut estop_sub, &mut estop);
                        if let Some(s) = handle_control(&mut sim, &mut control_sub)? {
                            state = s;
                        } else if estop {
                            state = sim.step(&Sim::damping_torque(&state, ESTOP_KD));
                        } else {
                            state = sim.step(&c.torque);
                        }
                        ticks += 1;
                        meter.end();
                        // Outside the meter: the cycle's cost is the sim's, not the logger's.
                        if !pacing.wait(ticks, &policy, signals::terminate_requested)? {
                            break;
                        }
                        if let Some(g) = pacing.take_given_up() {
                            eprintln!(
                                "[{}] recorder `{}` (pid {}) silent for {:.1} s at tick {}: no longer waited for",
                                env.member,
                                decode_name(&g.member),
                                g.pid,
                                pacing.stall_ns() as f64 * 1e-9,
                                g.drained_tick
                            );
                        }
                        sensor_pub.publish(flagged(state, estop), ticks)?;
                        if ticks.is_multiple_of(1000) {
                            stats_pub
                                .publish(meter.stats(&env.member, command_sub.missed()), ticks)?;
                        }
                    }
                    None => {
                        // No servo: time stands still; keep the state visible.
                        if let Some(s) = handle_control(&mut sim, &mut control_sub)? {
                            state = s;
                        }
                        poll_estop(&mut estop_sub, &mut estop);
                        sensor_pub.publish(flagged(state, estop), ticks)?;
                    }
                }
                hb.beat(member_state::RUNNING, ticks, false)?;
            }
            stats_pub.publish(meter.stats(&env.member, command_sub.missed()), ticks)?;
            if pacing.waits() > 0 || pacing.given_up_count() > 0 {
                eprintln!(
                    "[{}] paced by the recorders: waited at {} ticks, {:.3} s in all; gave up on {}",
                    env.member,
                    pacing.waits(),
                    pacing.waited_ns() as f64 * 1e-9,
                    pacing.given_up_count()
                );
            }
        }
        Mode::Realtime => {
            let mut lp = PeriodicLoop::new(1_000_000);
            let mut last_cmd_tick = 0u64;
            let mut torque = [0.0; N_JOINTS];
            let mut have_cmd = false;
            // Preallocated before the loop: recording never allocates.
            let mut tick_to_cmd = Histogram::new();
            let mut cmd_ipc = Histogram::new();
            let mut late = 0u64;
            let mut waits = 0u64;
            let mut out_of_order = 0u64;
            let mut last_seen_cmd_tick = 0u64;
            let wait = WaitPolicy::realtime(CMD_WAIT_NS);
            while ticks < total_ticks && !signals::terminate_requested() {
                let w = lp.wait();
                // A command that came after last cycle's wait window still applies now.
                if let Some(c) = command_sub.latest()? {
                    if c.header.tick >= last_seen_cmd_tick {
                        torque = c.torque;
                        last_cmd_tick = ticks;
                        have_cmd = true;
                    }
                }
                if let Some(s) = handle_control(&mut sim, &mut control_sub)? {
                    state = s;
                }
                poll_estop(&mut estop_sub, &mut estop);
                let t = if estop {
                    Sim::damping_torque(&state, ESTOP_KD)
                } else if have_cmd && ticks - last_cmd_tick <= HOLD_AFTER_TICKS {
                    torque
                } else {
                    sim.hold_torque(&state)
                };
                state = sim.step(&t);
                ticks += 1 + w.skipped;
                let stamp = sensor_pub.publish(flagged(state, estop), ticks)?;
                lp.end_cycle();
                // Like a robot controller, wait (briefly) for this tick's command; it is
                // applied at the next step. Its arrival time is the tick-to-command latency.
                let want = ticks;
                waits += u64::from(have_cmd);
                // Until a servo has answered once, poll once instead of waiting.
                let policy = if have_cmd {
                    wait
                } else {
                    WaitPolicy::poll_once()
                };
                let got = wait_for(
                    &policy,
                    || match command_sub.receive() {
                        Ok(Some(c)) if c.header.tick == want => Some(Some(c)),
                        Ok(Some(c)) => {
                            if c.header.tick < last_seen_cmd_tick {
                                out_of_order += 1;
                            }
                            last_seen_cmd_tick = last_seen_cmd_tick.max(c.header.tick);
                            None
                        }
                        Ok(None) => None,
                        Err(_) => Some(None),
                    },
                    |_| true,
                );
                match got.flatten() {
                    Some(c) => {
                        let now = cb_runtime::clock::monotonic_ns();
                        tick_to_cmd.record(now.saturating_sub(stamp));
                        cmd_ipc.record(now.saturating_sub(c.header.stamp_ns));
                        last_seen_cmd_tick = c.header.tick;
                        torque = c.torque;
                        last_cmd_tick = ticks;
                        have_cmd = true;
                    }
                    None => {
                        if have_cmd {
                            late += 1;
                        }
                    }
                }
                hb.beat(member_state::RUNNING, ticks, false)?;
                if ticks.is_multiple_of(1000) {
                    stats_pub.publish(
                        lp.stats(&env.member, command_sub.missed(), rt.fifo, rt.memory_locked),
                        ticks,
                    )?;
                }
            }
            stats_pub.publish(
                lp.stats(&env.member, command_sub.missed(), rt.fifo, rt.memory_locked),
                ticks,
            )?;
            if let Some(dir) = &env.out {
                report::write_loop(
                    dir,
                    &env.member,
                    &lp,
                    &[("tick_to_cmd", &tick_to_cmd), ("command_ipc", &cmd_ipc)],
                    &[
                        ("ticks", ticks),
                        ("late_commands", late),
                        ("command_waits", waits),
                        ("out_of_order_commands", out_of_order),
                        ("missed_commands", command_sub.missed()),
                        ("realtime", u64::from(rt.fifo)),
                    ],
                )
                .context("writing the latency report")?;
            }
        }
    }
    eprintln!(
        "[{}] {} ticks, robot time {:.3} s, {} commands rejected",
        env.member,
        ticks,
        state.time_s,
        sim.rejected_commands()
    );
    Ok(())
}
