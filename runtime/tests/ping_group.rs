//! The runtime on its own: a group of only the ping members (`cb-ticker`, `cb-echo`),
//! supervised through `cb-runtime` with no locomotion crate linked (this test's crate
//! depends on `cb-runtime` alone). The watchdog sees a stopped member, its restart policy
//! restarts it after a kill, the summary holds the supervisor's own fields and no robot's,
//! and a launch file that names a run monitor this program does not have is refused.
//!
//! The ping binaries come from `cargo build --workspace` (the README's test command builds
//! them first); the test says so when they are missing.

use cb_runtime::launch::{resolve_binary, LaunchFile};
use cb_runtime::supervisor::{self, RunOptions, Supervisor, SupervisorError};
use serde_json::Value;
use std::path::Path;
use std::time::{Duration, Instant};

/// The shipped ping pair (assets/launch/ping.toml) as group `group`, 4 s long, the echo
/// seen stalled after 200 ms of silence, with run monitor `monitor`.
fn ping_launch(group: &str, monitor: Option<&str>) -> LaunchFile {
    for b in ["cb-ticker", "cb-echo"] {
        assert!(
            resolve_binary(b).is_ok(),
            "{b} is not built: run `cargo build --workspace` (or `-p cb-ping`) first"
        );
    }
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/launch/ping.toml");
    let mut lf = LaunchFile::load(&file).expect("the shipped ping.toml parses");
    lf.group = group.to_string();
    lf.duration_s = Some(4.0);
    lf.monitor = monitor.map(str::to_string);
    lf.member_mut("echo").expect("an echo").stall_ms = Some(200);
    // The default scheduling: the test shares two cores with others.
    lf.member_mut("ticker").expect("a ticker").rt_priority = None;
    lf
}

/// The echo's pid once the group's state file names a running one other than `not`.
fn echo_pid(group: &str, not: i32, within: Duration) -> i32 {
    let t0 = Instant::now();
    while t0.elapsed() < within {
        if let Some(v) = supervisor::read_state(group) {
            if let Some(m) = v["members"]
                .as_array()
                .and_then(|m| m.iter().find(|m| m["name"] == "echo"))
            {
                let pid = m["pid"].as_i64().unwrap_or(0) as i32;
                if pid > 0 && pid != not && m["running"] == true {
                    return pid;
                }
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    panic!("no running echo in {group}'s state file within {within:?}");
}

fn events_of<'a>(summary: &'a Value, member: &str) -> Vec<&'a str> {
    summary["events"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["member"] == member)
        .map(|e| e["what"].as_str().unwrap())
        .collect()
}

#[test]
fn a_group_of_other_nodes_is_watched_restarted_and_summarised_without_any_robot() {
    let group = format!("pingonly{}", std::process::id());
    let sup = Supervisor::new(ping_launch(&group, None), RunOptions::default()).unwrap();
    let run = std::thread::spawn(move || sup.run());
    // Stop the echo for longer than its stall_ms: the watchdog sees it stalled and, by its
    // policy, kills it; then kill the restarted one outright.
    let first = echo_pid(&group, 0, Duration::from_secs(10));
    std::thread::sleep(Duration::from_millis(300));
    // SAFETY: plain signals to the child the state file names.
    unsafe { libc::kill(first, libc::SIGSTOP) };
    let second = echo_pid(&group, first, Duration::from_secs(5));
    std::thread::sleep(Duration::from_millis(300));
    // SAFETY: as above.
    unsafe { libc::kill(second, libc::SIGKILL) };
    let third = echo_pid(&group, second, Duration::from_secs(5));
    assert_ne!(third, first);
    let summary = run
        .join()
        .unwrap()
        .expect("the run ends without a supervisor error");

    let echo = events_of(&summary, "echo");
    for what in ["stalled", "killed", "died", "restarting", "restarted"] {
        assert!(echo.contains(&what), "echo's events {echo:?} lack `{what}`");
    }
    assert_eq!(summary["members"]["echo"]["restarts"], 2, "{summary:#}");
    assert_eq!(summary["members"]["echo"]["stalls"], 1, "{summary:#}");
    assert!(
        summary["members"]["echo"]["longest_stall_ms"]
            .as_f64()
            .unwrap()
            >= 200.0
    );
    assert_eq!(
        summary["members"]["ticker"]["exit"], "exit code 0",
        "{summary:#}"
    );
    assert!(events_of(&summary, "group").contains(&"up"));
    // The supervisor's own summary, and nothing of a robot's: no monitor was given.
    for k in [
        "group",
        "mode",
        "status",
        "members",
        "events",
        "wall_s",
        "shm_leftovers",
    ] {
        assert!(summary.get(k).is_some(), "summary lacks `{k}`");
    }
    for k in ["sim_seconds", "falls", "sections", "servo_overruns"] {
        assert!(summary.get(k).is_none(), "summary has the robot's `{k}`");
    }
    assert_eq!(summary["shm_leftovers"].as_array().unwrap().len(), 0);
    assert!(
        supervisor::read_state(&group).is_none(),
        "the state file is gone"
    );
}

#[test]
fn a_launch_file_that_names_a_monitor_this_program_lacks_is_refused_before_any_member_starts() {
    let group = format!("pingmon{}", std::process::id());
    let lf = ping_launch(&group, Some("locomotion"));
    let err = Supervisor::new(lf, RunOptions::default())
        .unwrap()
        .run()
        .unwrap_err();
    assert!(matches!(err, SupervisorError::Monitor(_)), "{err}");
    assert!(err.to_string().contains("`locomotion`"), "{err}");
}
