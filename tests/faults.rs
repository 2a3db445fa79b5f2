//! The fault table of docs/RELIABILITY.md, run in CI: `cb faults` applies SIGKILL, a 2 s
//! SIGSTOP and SIGTERM to every member and to the supervisor, in realtime and lockstep, and
//! this test holds the targets: every fault seen, nothing of a group left running or in
//! /dev/shm, no fall the fault caused, and no recorded data lost.

use cb_integration_tests::*;
use serde_json::Value;

#[test]
fn every_fault_is_seen_and_leaves_no_orphan_no_shared_memory_and_no_fall() {
    let dir = temp_dir("faults");
    let out = dir.join("table");
    let o = run(cb(&["faults", "--out", out.to_str().unwrap(), "--json"]));
    assert!(
        o.status.success(),
        "cb faults failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let rows: Vec<Value> = serde_json::from_slice(&o.stdout).unwrap();
    // 7 targets x 3 faults x 2 modes, and an undisturbed run per setup and mode.
    assert_eq!(rows.len(), 46, "{rows:?}");
    assert!(out.join("faults.md").is_file() && out.join("faults.csv").is_file());
    let hard = ["sim", "servo", "robot-emu", "hw-bridge"];
    let mut failures = Vec::new();
    for r in &rows {
        let name = format!(
            "{} {} {} {}",
            r["setup"], r["mode"], r["target"], r["fault"]
        );
        let target = r["target"].as_str().unwrap();
        let fault = r["fault"].as_str().unwrap();
        let ms = |k: &str| r[k].as_f64();
        let mut check = |ok: bool, what: &str| {
            if !ok {
                failures.push(format!("{name}: {what}: {r}"));
            }
        };
        check(r["orphans"] == 0, "members left running");
        check(r["shm_left"] == 0, "shared memory left");
        // A fall while the fault was in effect (until the member was back, and 1 s more).
        // Falls after it are the run's own: the learner's exploration trials may end in
        // falls, and a run that learns on differs from the undisturbed one in which.
        check(
            r["fault_falls"].as_u64().unwrap_or(0) == 0,
            "a fall the fault caused",
        );
        if r["mode"] == "lockstep" {
            check(r["log_lost"].as_u64().unwrap_or(0) == 0, "samples lost");
        }
        // What the logger had written is readable: the file is finished, or recovered.
        check(
            r["log_messages"].as_u64().unwrap_or(0) > 0,
            "no messages in the log",
        );
        match (target, fault) {
            ("-", _) => check(r["status"] == "ok", "the undisturbed run is not ok"),
            ("supervisor", "SIGKILL") => check(
                ms("detection_ms").is_some_and(|d| d < 1000.0),
                "members lived on",
            ),
            ("supervisor", _) => check(r["status"] == "ok", "the run is not ok"),
            (t, "SIGSTOP 2 s") if hard.contains(&t) || t == "logger" => {
                check(
                    ms("detection_ms").is_some_and(|d| d < 1500.0),
                    "stall not seen",
                );
                check(ms("recovery_ms").is_some(), "recovery not seen");
                if hard.contains(&t) {
                    check(
                        r["status"] == "degraded",
                        "a hard member's stall is not degraded",
                    );
                }
            }
            ("learner", "SIGSTOP 2 s") => {
                // Within a soft member's 10 s stall limit: not a stall.
                check(
                    ms("detection_ms").is_none(),
                    "a 2 s pause of the learner reported",
                );
            }
            (_, "SIGKILL" | "SIGTERM") => {
                check(
                    ms("detection_ms").is_some_and(|d| d < 1000.0),
                    "death not seen",
                );
                if target == "learner" && fault == "SIGKILL" {
                    check(
                        ms("recovery_ms").is_some_and(|d| d < 2000.0),
                        "not restarted",
                    );
                }
                if hard.contains(&target) && fault == "SIGKILL" {
                    check(
                        r["status"] == "failed",
                        "a hard member's death is not a failure",
                    );
                }
            }
            _ => {}
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
