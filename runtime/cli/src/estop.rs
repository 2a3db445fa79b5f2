//! `cb estop --group G [--release]`: engage (or release) the e-stop of a running group and wait
//! until the robot's source (the hardware bridge or the sim) confirms it in its sensor state.
//!
//! It never waits without end. The group is found through its state file; its shared memory
//! must open within [`OPEN_DEADLINE`]. When it does not (a damaged or held segment), the
//! e-stop takes its second path, which does not go through iceoryx2: [`ESTOP_SIGNAL`] to the
//! robot's source, recorded in the state file with its start time, which latches its e-stop.
//! `cb estop` then exits non-zero saying which path it took. A release has no second path.

use anyhow::{bail, Context, Result};
use cb_runtime::clock::{monotonic_ns, sleep_ns};
use cb_runtime::deadline::OpenDeadline;
use cb_runtime::ipc::{Domain, GroupContext};
use cb_runtime::process::same_process;
use cb_runtime::signals::ESTOP_SIGNAL;
use cb_runtime::supervisor;
use cb_shm_types::{encode_name, estop_command, sensor_flags, EStop, SensorState};
use std::time::Duration;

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

/// How long the group's shared memory may take to open before the e-stop takes its second
/// path (300 ms; chosen here: a healthy open takes ~20 ms on this machine, and the second path
/// then still lands well inside the one second docs/SECURITY.md states).
pub const OPEN_DEADLINE: Duration = Duration::from_millis(300);

/// The binaries that latch their e-stop on [`ESTOP_SIGNAL`]: the robot's sources.
const ROBOT_SOURCES: [&str; 2] = ["cb-hw-bridge", "cb-sim"];

/// The e-stop's second path: [`ESTOP_SIGNAL`] to each running robot source the state file
/// names (only while its pid is still the recorded process). Returns what it did, in words.
pub fn second_path(state: &serde_json::Value) -> String {
    let mut sent = Vec::new();
    for m in state["members"].as_array().into_iter().flatten() {
        let binary = m["binary"].as_str().unwrap_or_default();
        if !ROBOT_SOURCES.contains(&binary) {
            continue;
        }
        let pid = m["pid"].as_i64().unwrap_or(0) as i32;
        if pid > 0 && same_process(pid, m["pid_start"].as_u64()) {
            // SAFETY: a plain kill of the pid the group recorded, checked to be that process.
            if unsafe { libc::kill(pid, ESTOP_SIGNAL) } == 0 {
                sent.push(format!("{binary} pid {pid}"));
            }
        }
    }
    if sent.is_empty() {
        "no robot source to signal: the e-stop was NOT delivered".into()
    } else {
        format!(
            "e-stop sent by the second path (SIGUSR1 to {}), which latches it; not confirmed",
            sent.join(", ")
        )
    }
}

/// Engages (`release == false`) or releases the e-stop of `group`; returns once a sensor state
/// with the matching `ESTOP` flag arrives, or fails after `timeout_s`. Fails within
/// [`OPEN_DEADLINE`] when the shared memory does not open, the e-stop sent by its second path.
pub fn run(group: &str, release: bool, reason: &str, timeout_s: f64) -> Result<()> {
    let state = supervisor::state::load_state(group).map_err(anyhow::Error::msg)?;
    let domain = Domain::from_state(&state)
        .with_context(|| format!("group `{group}`'s state file names no shared memory"))?;
    let t0 = monotonic_ns();
    let fallback_state = state.clone();
    let deadline = OpenDeadline::arm(
        OPEN_DEADLINE,
        format!("group `{group}`'s shared memory"),
        move || {
            if release {
                "the release was not sent (it has no second path)".into()
            } else {
                second_path(&fallback_state)
            }
        },
    );
    let ctx = GroupContext::new(group, &format!("estop{}", std::process::id()), &domain)
        .with_context(|| format!("joining group `{group}`"))?;
    let mut publisher = ctx.publisher::<EStop>()?;
    let mut sensor = ctx.subscriber::<SensorState>(64)?;
    deadline.disarm();
    let mut req = EStop::default();
    req.engage = if release {
        estop_command::RELEASE
    } else {
        estop_command::ENGAGE
    };
    req.source = encode_name("cb estop");
    req.reason = encode_name(reason);
    let want = !release;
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
            if want {
                bail!(
                    "group `{group}`: no sensor state within {timeout_s} s; {}",
                    second_path(&state)
                );
            }
            bail!("group `{group}`: no sensor state within {timeout_s} s (is the group running, with a sim or a hardware bridge?)");
        }
        sleep_ns(200_000);
    }
}
