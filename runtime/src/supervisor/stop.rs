//! Stopping a group: the supervisor's own stop of its members (SIGTERM in reverse start
//! order, SIGKILL after [`STOP_GRACE_NS`]), and `cb stop` of a group from outside, including
//! one whose supervisor is gone.

use super::shm::{remove_domain_if_unused, remove_stale_resources, shm_leftovers};
use super::state::{load_state, state_file};
use super::Supervisor;
use crate::clock::{monotonic_ns, sleep_ns};
use crate::process::{pid_alive, same_process};
use serde_json::Value;

/// How long members get to exit after SIGTERM before SIGKILL, ns (chosen here: a member's
/// runner stops within a period; 5 s covers a logger closing its file).
pub const STOP_GRACE_NS: u64 = 5_000_000_000;

impl Supervisor {
    /// Stops every member still running: SIGTERM (and SIGCONT) in reverse start order, then
    /// SIGKILL for those still there after [`STOP_GRACE_NS`].
    pub(super) fn stop_all(&mut self) {
        // Reverse start order: consumers first, the clock master last.
        let order = self.launch.start_order().unwrap_or_default();
        for &i in order.iter().rev() {
            if let Some(child) = self.members[i].child.as_ref() {
                // SAFETY: plain kills on our own child. SIGCONT lets a stopped member act on
                // the SIGTERM (go to its safe state) rather than wait for the SIGKILL.
                unsafe {
                    libc::kill(child.id() as i32, libc::SIGTERM);
                    libc::kill(child.id() as i32, libc::SIGCONT);
                }
            }
        }
        let t0 = monotonic_ns();
        loop {
            let mut running = 0;
            for i in 0..self.members.len() {
                if let Some(child) = self.members[i].child.as_mut() {
                    match child.try_wait() {
                        Ok(Some(st)) => {
                            self.members[i].exit = Some(st);
                            self.members[i].child = None;
                        }
                        _ => running += 1,
                    }
                }
            }
            if running == 0 {
                break;
            }
            if monotonic_ns() - t0 > STOP_GRACE_NS {
                for i in 0..self.members.len() {
                    if let Some(mut child) = self.members[i].child.take() {
                        let _ = child.kill();
                        self.members[i].exit = child.wait().ok();
                        let name = self.name(i);
                        self.event(&name, "killed", "did not stop within 5 s of SIGTERM".into());
                    }
                }
                break;
            }
            sleep_ns(2_000_000);
        }
    }
}

/// Sends SIGTERM to the supervisor of `group` and waits up to `timeout_ns` for it to go.
/// Returns its pid. Signals nothing whose pid is no longer the process the state file
/// recorded.
pub fn stop_group(group: &str, timeout_ns: u64) -> Result<StopReport, String> {
    let v = load_state(group)?;
    let p = state_file(group);
    let pid = v["supervisor_pid"].as_i64().unwrap_or(0) as i32;
    if !pid_alive(pid) {
        return Ok(stop_orphans(group, &v, pid));
    }
    if !same_process(pid, v["supervisor_start"].as_u64()) {
        return Err(format!(
            "{}: pid {pid} is not the supervisor this file recorded (its start time differs, \
             or the file has none): not signalled; remove the file if the group is gone",
            p.display()
        ));
    }
    // SAFETY: plain kill.
    unsafe { libc::kill(pid, libc::SIGTERM) };
    let t0 = monotonic_ns();
    while pid_alive(pid) && monotonic_ns() - t0 < timeout_ns {
        sleep_ns(10_000_000);
    }
    if pid_alive(pid) {
        Err(format!("supervisor {pid} still running after SIGTERM"))
    } else {
        Ok(StopReport {
            supervisor_pid: pid,
            supervisor_was_gone: false,
            orphans_stopped: 0,
            shm_left: 0,
        })
    }
}

/// What [`stop_group`] did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StopReport {
    /// The group's supervisor.
    pub supervisor_pid: i32,
    /// It had died before the stop (killed, crashed): the stop cleaned up after it.
    pub supervisor_was_gone: bool,
    /// Members still running without it, stopped by their recorded pids.
    pub orphans_stopped: usize,
    /// Files of the group left in /dev/shm afterwards.
    pub shm_left: usize,
}

/// Grace before an orphaned member that ignores SIGTERM gets SIGKILL, ns (chosen here: its
/// runner stops within a period; 1 s covers a learner finishing its fit).
const ORPHAN_GRACE_NS: u64 = 1_000_000_000;

/// The stop of a group whose supervisor is gone: its members still alive are stopped by their
/// recorded pids (SIGTERM, then SIGKILL after [`ORPHAN_GRACE_NS`]), the group's shared memory
/// of dead nodes and its domain segment are removed, and so is its state file.
fn stop_orphans(group: &str, state: &Value, supervisor_pid: i32) -> StopReport {
    let pids: Vec<i32> = state["members"]
        .as_array()
        .map(|m| {
            m.iter()
                .filter_map(|m| Some((m["pid"].as_i64()? as i32, m["pid_start"].as_u64())))
                // Only the processes the group recorded: a recycled pid is left alone.
                .filter(|&(p, start)| p > 0 && pid_alive(p) && same_process(p, start))
                .map(|(p, _)| p)
                .collect()
        })
        .unwrap_or_default();
    for &p in &pids {
        // SAFETY: plain kill of a pid the group recorded.
        unsafe { libc::kill(p, libc::SIGTERM) };
    }
    let t0 = monotonic_ns();
    while pids.iter().any(|p| pid_alive(*p)) && monotonic_ns() - t0 < ORPHAN_GRACE_NS {
        sleep_ns(10_000_000);
    }
    for &p in pids.iter().filter(|p| pid_alive(**p)) {
        // SAFETY: as above.
        unsafe { libc::kill(p, libc::SIGKILL) };
    }
    // Orphans are reaped by init; their nodes count as dead once reaped.
    let t0 = monotonic_ns();
    while pids.iter().any(|p| pid_alive(*p)) && monotonic_ns() - t0 < ORPHAN_GRACE_NS {
        sleep_ns(10_000_000);
    }
    let domain = crate::domain::Domain::from_state(state);
    if let Some(d) = &domain {
        let _ = remove_stale_resources(d);
        let _ = remove_domain_if_unused(d);
    }
    let _ = std::fs::remove_file(state_file(group));
    StopReport {
        supervisor_pid,
        supervisor_was_gone: true,
        orphans_stopped: pids.len(),
        shm_left: domain.as_ref().map_or(0, |d| shm_leftovers(d).len()),
    }
}
