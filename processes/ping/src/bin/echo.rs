//! `cb-echo`: answers every sensor sample of the ping pair with a joint command of the same
//! tick. See the crate docs.

use anyhow::Context;
use cb_runtime::lockstep::{wait_for, WaitPolicy};
use cb_runtime::member::Heartbeater;
use cb_runtime::periodic::CycleMeter;
use cb_runtime::{signals, MemberEnv};
use cb_shm_types::{member_state, JointCommand, LoopStats, SensorState};

fn main() -> anyhow::Result<()> {
    // The error it exits with also reaches `cb launch`'s message (CB_ERROR_FILE).
    cb_runtime::member::reporting_errors(run)
}

fn run() -> anyhow::Result<()> {
    signals::install();
    let env = MemberEnv::from_env("echo").map_err(anyhow::Error::msg)?;
    let _ = cb_runtime::rt::configure(env.rt);
    let ctx = env.connect().context("joining the group")?;
    let mut sensor = ctx.subscriber::<SensorState>(4096)?;
    let mut command = ctx.publisher::<JointCommand>()?;
    let mut stats = ctx.publisher::<LoopStats>()?;
    let mut hb = Heartbeater::new(&ctx)?;
    let policy = WaitPolicy::from_env();
    let mut meter = CycleMeter::new();
    let mut reply = JointCommand::default();
    let mut n = 0u64;
    hb.beat(member_state::RUNNING, 0, true)?;
    while !signals::terminate_requested() {
        let got = wait_for(
            &policy,
            || sensor.receive().ok().flatten(),
            |waited| waited > 50_000_000 || signals::terminate_requested(),
        );
        if let Some(s) = got {
            meter.start();
            reply.sensor_stamp_ns = s.header.stamp_ns;
            command.publish(reply, s.header.tick)?;
            meter.end();
            n += 1;
            if n.is_multiple_of(1000) {
                stats.publish(meter.stats(&env.member, sensor.missed()), s.header.tick)?;
            }
        }
        hb.beat(member_state::RUNNING, n, false)?;
    }
    stats.publish(meter.stats(&env.member, sensor.missed()), n)?;
    Ok(())
}
