//! `cb estop --group G [--release]`: engage (or release) the e-stop of a running group and wait
//! until the robot's source (the hardware bridge or the sim) confirms it in its sensor state.

use anyhow::{bail, Context, Result};
use cb_runtime::clock::{monotonic_ns, sleep_ns};
use cb_runtime::ipc::{default_prefix, GroupContext};
use cb_runtime::supervisor;
use cb_shm_types::{encode_name, estop_command, sensor_flags, EStop, SensorState};

/// `cb estop`'s arguments.
#[derive(clap::Args)]
pub struct EstopArgs {
    /// The group.
    #[arg(long, default_value = "default")]
    pub group: String,
    /// Release instead of engage.
    #[arg(long)]
    pub release: bool,
    /// Why (recorded in the request).
    #[arg(long, default_value = "operator")]
    pub reason: String,
    /// Fail when not confirmed within this many seconds.
    #[arg(long, default_value_t = 2.0)]
    pub timeout: f64,
}

/// `cb estop`.
pub fn main(a: &EstopArgs) -> Result<()> {
    run(&a.group, a.release, &a.reason, a.timeout)
}

/// Re-publish the request this often until it is confirmed, ns (chosen here).
const REPEAT_NS: u64 = 10_000_000;

/// Engages (`release == false`) or releases the e-stop of `group`; returns once a sensor state
/// with the matching `ESTOP` flag arrives, or fails after `timeout_s`.
pub fn run(group: &str, release: bool, reason: &str, timeout_s: f64) -> Result<()> {
    let prefix = supervisor::read_state(group)
        .and_then(|s| s["prefix"].as_str().map(str::to_string))
        .unwrap_or_else(|| default_prefix(group));
    let ctx = GroupContext::new(group, &format!("estop{}", std::process::id()), &prefix)
        .with_context(|| format!("joining group `{group}`"))?;
    let mut publisher = ctx.publisher::<EStop>()?;
    let mut sensor = ctx.subscriber::<SensorState>(64)?;
    let mut req = EStop::default();
    req.engage = if release {
        estop_command::RELEASE
    } else {
        estop_command::ENGAGE
    };
    req.source = encode_name("cb estop");
    req.reason = encode_name(reason);
    let want = !release;
    let t0 = monotonic_ns();
    let limit = (timeout_s.max(0.0) * 1e9) as u64;
    let mut next = t0;
    let mut seen_any = false;
    loop {
        let now = monotonic_ns();
        if now >= next {
            publisher.publish(req, 0)?;
            next = now + REPEAT_NS;
        }
        while let Some(s) = sensor.receive()? {
            seen_any = true;
            if (s.flags & sensor_flags::ESTOP != 0) == want && s.header.stamp_ns > t0 {
                println!(
                    "e-stop {} in group `{group}`: confirmed by the sensor state of tick {} after {:.1} ms{}",
                    if want { "ENGAGED" } else { "released" },
                    s.header.tick,
                    (monotonic_ns() - t0) as f64 / 1e6,
                    if s.flags & sensor_flags::HARDWARE != 0 {
                        " (hardware bridge)"
                    } else {
                        " (sim)"
                    }
                );
                return Ok(());
            }
        }
        if now - t0 > limit {
            if seen_any {
                bail!("group `{group}`: the robot's source did not confirm the e-stop within {timeout_s} s");
            }
            bail!("group `{group}`: no sensor state within {timeout_s} s (is the group running, with a sim or a hardware bridge?)");
        }
        sleep_ns(200_000);
    }
}
