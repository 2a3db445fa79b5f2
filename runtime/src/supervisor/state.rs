//! The group's state file, in the private state directory ([`crate::state_dir`]): what
//! `cb status` shows and `cb stop` signals — the supervisor's pid and start time, each
//! member's pid, start time, restarts and health.

use super::Supervisor;
use crate::process::{self, pid_alive, same_process};
use crate::state_dir::{self as private_dir};
use serde_json::{json, Value};
use std::path::{Path, PathBuf};

pub use crate::state_dir::state_dir;

/// The state file of `group`, in [`state_dir`].
pub fn state_file(group: &str) -> PathBuf {
    state_dir().join(state_file_name(group))
}

/// The name of `group`'s state file.
pub(super) fn state_file_name(group: &str) -> String {
    format!("{group}.json")
}

impl Supervisor {
    /// The state file's contents now.
    fn state(&self) -> Value {
        let members: Vec<Value> = (0..self.members.len())
            .map(|i| {
                let m = &self.members[i];
                let spec = &self.launch.members[m.idx];
                json!({
                    "name": self.name(i),
                    "binary": m.binary.file_name().map(|b| b.to_string_lossy().into_owned()),
                    "pid": m.pid,
                    "pid_start": m.pid_start,
                    "restarts": m.restarts,
                    "running": m.child.is_some(),
                    "stalled": m.health.stalled_since.is_some(),
                    "restart_pending": m.restart_at.is_some(),
                    "class": spec.class(),
                    "stall_ms": spec.stall_ms(),
                })
            })
            .collect();
        json!({
            "group": self.group,
            "mode": self.mode.to_string(),
            "prefix": self.domain.as_ref().map(|d| d.prefix()),
            "iox_root": self.domain.as_ref().map(|d| d.root().display().to_string()),
            "supervisor_pid": std::process::id(),
            "supervisor_start": process::start_time(std::process::id() as i32),
            "launch_file": self.launch.path.display().to_string(),
            "members": members,
        })
    }

    /// Writes the state file. The directory was made private by `run`; a write that fails
    /// leaves the last state.
    pub(super) fn write_state(&self) {
        let _ = private_dir::write_file(
            &state_dir(),
            &state_file_name(&self.group),
            &serde_json::to_vec_pretty(&self.state()).unwrap_or_default(),
        );
    }
}

/// The supervisor a state file names, if it still runs: its pid is alive and is still the
/// process the file recorded (same start time), and is not this process.
pub(super) fn running_supervisor(state: &Value) -> Option<i32> {
    let pid = state["supervisor_pid"].as_i64().unwrap_or(0) as i32;
    (pid > 0
        && pid != std::process::id() as i32
        && pid_alive(pid)
        && same_process(pid, state["supervisor_start"].as_u64()))
    .then_some(pid)
}

/// `group`'s state file in `dir`, parsed: read from a directory private to this user, without
/// following a link; the error says which of these failed.
fn load_state_in(dir: &Path, group: &str) -> Result<Value, String> {
    // A name is checked before anything is read: `../x` is not a group, it is a path.
    crate::launch::check_group_name(group).map_err(|e| e.to_string())?;
    private_dir::check_private(dir).map_err(|e| e.to_string())?;
    let p = dir.join(state_file_name(group));
    let txt = private_dir::read_file(dir, &state_file_name(group))
        .map_err(|_| format!("group `{group}` is not running (no {})", p.display()))?;
    serde_json::from_str(&txt).map_err(|e| format!("{}: {e}", p.display()))
}

/// `group`'s state file, parsed ([`load_state_in`] of the state directory); the error says
/// why there is none (a bad group name, a state directory that is not private, no file).
pub fn load_state(group: &str) -> Result<Value, String> {
    load_state_in(&state_dir(), group)
}

/// Reads the state file of `group` (for `cb status`); `None` also when the state directory
/// is not private to this user.
pub fn read_state(group: &str) -> Option<Value> {
    load_state(group).ok()
}

/// Every group with a state file in `dir`, sorted.
fn groups_in(dir: &Path) -> Vec<String> {
    if private_dir::check_private(dir).is_err() {
        return Vec::new();
    }
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .map(|rd| {
            rd.filter_map(|e| e.ok())
                .filter_map(|e| {
                    let n = e.file_name().to_string_lossy().into_owned();
                    n.strip_suffix(".json")
                        .filter(|s| !s.starts_with('.'))
                        .map(String::from)
                })
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

/// Every group with a state file.
pub fn running_groups() -> Vec<String> {
    groups_in(&state_dir())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn private_tmp(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("cb-state-test-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        private_dir::ensure_private(&d).unwrap();
        d
    }

    #[test]
    fn groups_are_listed_from_their_files_and_read_back() {
        let d = private_tmp("list");
        private_dir::write_file(&d, "walk.json", br#"{"group":"walk","supervisor_pid":0}"#)
            .unwrap();
        private_dir::write_file(&d, "step.json", br#"{"group":"step"}"#).unwrap();
        private_dir::write_file(&d, "step.run-key", b"secret").unwrap();
        assert_eq!(groups_in(&d), ["step", "walk"]);
        assert_eq!(load_state_in(&d, "walk").unwrap()["group"], "walk");
        let e = load_state_in(&d, "run").unwrap_err();
        assert!(e.contains("`run` is not running"), "{e}");
        private_dir::write_file(&d, "bad.json", b"{not json").unwrap();
        let e = load_state_in(&d, "bad").unwrap_err();
        assert!(e.contains("bad.json"), "{e}");
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_directory_open_to_others_is_refused() {
        use std::os::unix::fs::PermissionsExt;
        let d = private_tmp("open");
        private_dir::write_file(&d, "g.json", b"{}").unwrap();
        std::fs::set_permissions(&d, std::fs::Permissions::from_mode(0o777)).unwrap();
        assert!(groups_in(&d).is_empty());
        assert!(load_state_in(&d, "g").is_err());
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn only_a_live_supervisor_that_is_still_the_recorded_process_counts_as_running() {
        // This test's own parent: alive, and its start time is known.
        let parent = std::os::unix::process::parent_id() as i32;
        let start = process::start_time(parent);
        let live = json!({"supervisor_pid": parent, "supervisor_start": start});
        assert_eq!(running_supervisor(&live), Some(parent));
        // The same pid with another start time is a recycled pid: not running.
        let recycled = json!({"supervisor_pid": parent, "supervisor_start": start.map(|s| s + 1)});
        assert_eq!(running_supervisor(&recycled), None);
        // No pid, or this process's own (a file it left itself), is not another supervisor.
        assert_eq!(running_supervisor(&json!({})), None);
        let me = std::process::id() as i32;
        let own = json!({"supervisor_pid": me, "supervisor_start": process::start_time(me)});
        assert_eq!(running_supervisor(&own), None);
    }
}
