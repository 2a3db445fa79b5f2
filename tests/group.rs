//! The process group end to end: real processes, real shared memory.

use cb_integration_tests::*;
use std::time::Duration;

#[test]
fn a_lockstep_pair_exchanges_10000_samples_in_order_without_loss() {
    let dir = temp_dir("lockstep10k");
    let group = unique_group("ls");
    let lf = ping_launch(&dir, &group, "lockstep", &["--ticks", "10000"]);
    let out = dir.join("run");
    let o = run(cb(&[
        "launch",
        lf.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]));
    assert!(o.status.success(), "cb launch failed");
    let r = read_json(&out.join("ticker.json"));
    assert_eq!(r["sent"], 10000);
    assert_eq!(r["received"], 10000);
    assert_eq!(r["out_of_order"], 0);
    assert_eq!(r["missed"], 0);
    assert_eq!(r["foreign"], 0);
    assert_eq!(r["last_echo_tick"], 10000);
    let s = read_json(&out.join("summary.json"));
    assert_eq!(s["status"], "ok");
    assert_eq!(s["members"]["ticker"]["exit_code"], 0);
    assert_eq!(s["members"]["echo"]["restarts"], 0);
    // A clean stop leaves nothing of the group in /dev/shm.
    assert!(
        group_shm_files(&group).is_empty(),
        "left in /dev/shm: {:?}",
        group_shm_files(&group)
    );
    assert_eq!(s["shm_leftovers"].as_array().map(Vec::len), Some(0));
}

#[test]
fn two_groups_on_one_machine_never_see_each_others_samples() {
    let dir = temp_dir("twogroups");
    let ga = unique_group("ga");
    let gb = unique_group("gb");
    let la = ping_launch(
        &dir,
        &ga,
        "realtime",
        &["--ticks", "1500", "--first-tick", "1"],
    );
    let lb = ping_launch(
        &dir,
        &gb,
        "realtime",
        &["--ticks", "1500", "--first-tick", "1000000"],
    );
    let (oa, ob) = (dir.join("a"), dir.join("b"));
    let mut a = cb(&[
        "launch",
        la.to_str().unwrap(),
        "--out",
        oa.to_str().unwrap(),
        "--quiet",
    ])
    .spawn()
    .unwrap();
    let mut b = cb(&[
        "launch",
        lb.to_str().unwrap(),
        "--out",
        ob.to_str().unwrap(),
        "--quiet",
    ])
    .spawn()
    .unwrap();
    assert!(a.wait().unwrap().success());
    assert!(b.wait().unwrap().success());
    for out in [oa, ob] {
        let r = read_json(&out.join("ticker.json"));
        assert_eq!(
            r["foreign"],
            0,
            "{}: saw the other group's samples",
            out.display()
        );
        // Realtime tickers skip cycles when the machine is busy; isolation is the point here.
        assert!(r["received"].as_u64().unwrap() > 200, "{r}");
        assert_eq!(r["out_of_order"], 0);
    }
}

#[test]
fn a_killed_member_is_reported_dead_restarted_and_the_group_keeps_working() {
    let dir = temp_dir("kill");
    let group = unique_group("kill");
    let lf = ping_launch(&dir, &group, "realtime", &["--ticks", "4000"]);
    let out = dir.join("run");
    let state_dir = dir.join("state");
    let mut sup = cb(&[
        "launch",
        lf.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ])
    .env("CB_STATE_DIR", &state_dir)
    .spawn()
    .unwrap();
    // Wait until the group is up, then SIGKILL the echo.
    let echo_pid = pid_of(
        &member_pids(&state_dir, &group, 2, Duration::from_secs(4)),
        "echo",
    );
    assert!(echo_pid > 0, "the group never came up");
    std::thread::sleep(Duration::from_millis(800));
    let kill_ns = monotonic_ns();
    // SAFETY: plain kill of the echo child.
    assert_eq!(unsafe { libc::kill(echo_pid, libc::SIGKILL) }, 0);
    assert!(
        sup.wait().unwrap().success(),
        "the run failed after a restart"
    );
    let s = read_json(&out.join("summary.json"));
    assert_eq!(s["members"]["echo"]["restarts"], 1, "{s}");
    let died = death_event(&s, "echo");
    assert!(
        died["detail"].as_str().unwrap().contains("signal 9"),
        "{died}"
    );
    let detect_ms = (died["stamp_ns"].as_u64().unwrap() - kill_ns) as f64 / 1e6;
    eprintln!("dead member reported {detect_ms:.1} ms after SIGKILL");
    assert!(detect_ms < 1000.0, "reported after {detect_ms} ms");
    let r = read_json(&out.join("ticker.json"));
    assert!(
        r["received_late"].as_u64().unwrap() > 50,
        "no echoes after the restart: {r}"
    );
}

#[test]
fn a_malformed_launch_file_names_the_field_and_a_missing_binary_names_the_binary() {
    let dir = temp_dir("malformed");
    let bad = dir.join("bad.toml");
    std::fs::write(
        &bad,
        "group = \"g\"\nmode = \"lockstep\"\n\n[[member]]\nname = \"a\"\nbinary = \"cb-echo\"\nrt_priority = 300\n",
    )
    .unwrap();
    let o = run(cb(&["launch", bad.to_str().unwrap()]));
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("bad.toml:7") && err.contains("rt_priority"),
        "{err}"
    );

    let missing = dir.join("missing.toml");
    std::fs::write(
        &missing,
        "group = \"g\"\nmode = \"lockstep\"\n\n[[member]]\nname = \"a\"\nbinary = \"cb-no-such-member\"\n",
    )
    .unwrap();
    let o = run(cb(&["launch", missing.to_str().unwrap()]));
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("cb-no-such-member"), "{err}");
}

/// `cb launch` of the main job by a `cb` whose members are not built beside it (as after a
/// build of only some packages) names the missing member's package and the exact build line,
/// with `--release` only for a release `cb`, and starts nothing.
#[test]
fn a_member_that_is_not_built_is_named_with_its_package_and_the_build_command() {
    let dir = temp_dir("unbuilt");
    for (folder, flag) in [("release", " --release"), ("debug", "")] {
        let alone = dir.join(folder);
        std::fs::create_dir_all(&alone).unwrap();
        let cb_copy = alone.join("cb");
        std::fs::copy(bin("cb"), &cb_copy).unwrap();
        let mut c = std::process::Command::new(&cb_copy);
        c.args(["launch", "assets/launch/stepping.toml", "--quiet"])
            .current_dir(repo_root())
            .env("PATH", "/usr/bin:/bin")
            .env("CB_STATE_DIR", dir.join("state"));
        let o = run(c);
        assert!(!o.status.success());
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            err.contains("binary `cb-logger` not found")
                && err.contains("hint: `cb-logger` is built by package `cb-logger`")
                && err.contains(&format!("`cargo build{flag} -p cb-logger`")),
            "{folder}: {err}"
        );
        if flag.is_empty() {
            assert!(!err.contains("--release"), "{err}");
        }
    }
}

/// Another local user who made the state directory first (mode 0777) could plant pids for
/// `cb stop` or links for the supervisor: `cb launch` refuses the directory by name and starts
/// nothing.
#[test]
fn a_state_directory_writable_by_others_is_refused_by_name() {
    use std::os::unix::fs::PermissionsExt;
    let dir = temp_dir("sharedstate");
    let state = dir.join("state");
    std::fs::create_dir_all(&state).unwrap();
    std::fs::set_permissions(&state, std::fs::Permissions::from_mode(0o777)).unwrap();
    let lf = ping_launch(
        &dir,
        &unique_group("sharedstate"),
        "lockstep",
        &["--ticks", "2000"],
    );
    let o = run(cb(&["launch", lf.to_str().unwrap(), "--quiet"]).env("CB_STATE_DIR", &state));
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains(&state.display().to_string())
            && err.contains("not private")
            && err.contains("0777"),
        "{err}"
    );
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        !err.contains("members, mode") && !out.contains("members, mode"),
        "the group started: {out}{err}"
    );
    // The same directory made private is taken.
    std::fs::set_permissions(&state, std::fs::Permissions::from_mode(0o700)).unwrap();
    let o = run(cb(&["launch", lf.to_str().unwrap(), "--quiet"]).env("CB_STATE_DIR", &state));
    assert!(o.status.success());
}

/// A state file that names a process the group did not start (planted, or a pid the kernel
/// gave to another process since) makes `cb stop` refuse to signal it, as supervisor and as
/// orphaned member alike; the process lives on.
#[test]
fn stop_never_signals_a_pid_that_is_not_the_process_the_group_recorded() {
    use std::os::unix::fs::DirBuilderExt;
    let dir = temp_dir("plantedpid");
    let state = dir.join("state");
    std::fs::DirBuilder::new()
        .mode(0o700)
        .create(&state)
        .unwrap();
    let mut victim = std::process::Command::new("sleep")
        .arg("30")
        .spawn()
        .unwrap();
    let pid = victim.id();
    let group = unique_group("plantedpid");
    let file = state.join(format!("{group}.json"));
    // As supervisor: no start time recorded, or a wrong one.
    for start in ["null", "1"] {
        std::fs::write(
            &file,
            format!(
                r#"{{"group":"{group}","prefix":"cb_{group}_","supervisor_pid":{pid},"supervisor_start":{start},"members":[]}}"#
            ),
        )
        .unwrap();
        let o = run(cb(&["stop", "--group", &group]).env("CB_STATE_DIR", &state));
        assert!(!o.status.success());
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains("not signalled"), "{err}");
        assert!(
            victim.try_wait().unwrap().is_none(),
            "the process was signalled"
        );
    }
    // As a member of a group whose supervisor is gone.
    std::fs::write(
        &file,
        format!(
            r#"{{"group":"{group}","prefix":"cb_{group}_","supervisor_pid":999999999,"members":[{{"name":"a","pid":{pid},"pid_start":1}}]}}"#
        ),
    )
    .unwrap();
    let o = run(cb(&["stop", "--group", &group]).env("CB_STATE_DIR", &state));
    assert!(o.status.success());
    std::thread::sleep(Duration::from_millis(200));
    assert!(
        victim.try_wait().unwrap().is_none(),
        "the process was signalled"
    );
    let _ = victim.kill();
    let _ = victim.wait();
}
#[test]
fn status_shows_a_running_group_and_stop_ends_it_cleanly() {
    let dir = temp_dir("status");
    let group = unique_group("st");
    let lf = ping_launch(&dir, &group, "realtime", &[]);
    let state_dir = dir.join("state");
    let out = dir.join("run");
    let mut sup = cb(&[
        "launch",
        lf.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ])
    .env("CB_STATE_DIR", &state_dir)
    .spawn()
    .unwrap();
    let up = wait_members_alive(&group, &state_dir, 2, Duration::from_secs(5));
    assert!(up, "cb status never showed both members alive");
    // A second launch of the running group is refused by name, and leaves the first running.
    let o = run(cb(&["launch", lf.to_str().unwrap(), "--quiet"]).env("CB_STATE_DIR", &state_dir));
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains(&format!("group `{group}` is already running")) && err.contains("cb stop"),
        "{err}"
    );
    assert!(wait_members_alive(
        &group,
        &state_dir,
        2,
        Duration::from_secs(2)
    ));
    let o = run(cb(&["stop", "--group", &group]).env("CB_STATE_DIR", &state_dir));
    assert!(o.status.success());
    assert!(sup.wait().unwrap().success());
    let s = read_json(&out.join("summary.json"));
    assert_eq!(s["status"], "ok");
    let o = cb(&["status", "--group", &group, "--json"])
        .env("CB_STATE_DIR", &state_dir)
        .output()
        .unwrap();
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v[0]["running"], false);
    assert!(group_shm_files(&group).is_empty());
}

#[test]
fn members_of_a_killed_supervisor_stop_within_a_second_and_stop_cleans_up_after_it() {
    // The supervisor dies without a word (SIGKILL): each member is asked to stop by the kernel
    // (PR_SET_PDEATHSIG, set by the runner) instead of running on unsupervised.
    let dir = temp_dir("orphans");
    let group = unique_group("orph");
    let state_dir = dir.join("state");
    let mut sup = cb(&[
        "launch",
        "assets/launch/stepping-nominal.toml",
        "--mode",
        "realtime",
        "--duration",
        "60",
        "--group",
        &group,
        "--quiet",
    ])
    .env("CB_STATE_DIR", &state_dir)
    .stdout(std::process::Stdio::null())
    .stderr(std::process::Stdio::null())
    .spawn()
    .unwrap();
    assert!(
        wait_members_alive(&group, &state_dir, 2, Duration::from_secs(10)),
        "the group never came up"
    );
    let o = cb(&["status", "--group", &group, "--json"])
        .env("CB_STATE_DIR", &state_dir)
        .output()
        .unwrap();
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let pids: Vec<i32> = v[0]["members"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m["pid"].as_i64().unwrap() as i32)
        .collect();
    assert_eq!(pids.len(), 2, "{v}");
    sup.kill().unwrap();
    sup.wait().unwrap();
    std::thread::sleep(Duration::from_millis(1000));
    // A member that stopped is gone (reaped by init) or at most a zombie.
    let running = |pid: i32| {
        std::fs::read_to_string(format!("/proc/{pid}/stat"))
            .ok()
            .and_then(|s| {
                s.rsplit(')')
                    .next()
                    .map(|r| r.trim_start().starts_with(|c| c != 'Z'))
            })
            .unwrap_or(false)
    };
    let alive: Vec<i32> = pids.iter().copied().filter(|p| running(*p)).collect();
    for p in &alive {
        // SAFETY: kill only signals; cleaning up after a failed test.
        unsafe {
            libc::kill(*p, libc::SIGKILL);
        }
    }
    assert!(
        alive.is_empty(),
        "members still running 1 s after the supervisor died: {alive:?}"
    );
    // `cb stop` cleans up after the dead supervisor: its state file and its shared memory.
    let o = run(cb(&["stop", "--group", &group]).env("CB_STATE_DIR", &state_dir));
    assert!(o.status.success());
    assert!(
        group_shm_files(&group).is_empty(),
        "{:?}",
        group_shm_files(&group)
    );
}

#[test]
fn a_servo_stopped_for_two_seconds_is_reported_stalled_live_and_in_the_summary() {
    // SIGSTOP freezes the servo's loop (and its heartbeat) without killing it: the watchdog
    // must tell a hung member from a live one, which `waitpid` cannot.
    let dir = temp_dir("stall");
    let group = unique_group("stall");
    let state_dir = dir.join("state");
    let out = dir.join("run");
    let mut sup = cb(&[
        "launch",
        "assets/launch/stepping-nominal.toml",
        "--mode",
        "realtime",
        "--duration",
        "6",
        "--group",
        &group,
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ])
    .env("CB_STATE_DIR", &state_dir)
    .stdout(std::process::Stdio::null())
    .spawn()
    .unwrap();
    let servo = pid_of(
        &member_pids(&state_dir, &group, 2, Duration::from_secs(10)),
        "servo",
    );
    assert!(servo > 0, "the group never came up");
    std::thread::sleep(Duration::from_millis(1000));
    let stop_ns = monotonic_ns();
    // SAFETY: plain signals to the servo child of this test's group.
    assert_eq!(unsafe { libc::kill(servo, libc::SIGSTOP) }, 0);
    std::thread::sleep(Duration::from_millis(600));
    let o = cb(&["status", "--group", &group, "--json"])
        .env("CB_STATE_DIR", &state_dir)
        .output()
        .unwrap();
    let rest_ms = 2_000u64.saturating_sub((monotonic_ns() - stop_ns) / 1_000_000);
    std::thread::sleep(Duration::from_millis(rest_ms));
    // SAFETY: as above.
    assert_eq!(unsafe { libc::kill(servo, libc::SIGCONT) }, 0);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let m = v[0]["members"]
        .as_array()
        .unwrap()
        .iter()
        .find(|m| m["name"] == "servo")
        .unwrap()
        .clone();
    assert_eq!(m["state"], "stalled", "cb status during the stop: {v}");
    assert_eq!(m["alive"], true, "{v}");
    let sim = v[0]["members"]
        .as_array()
        .unwrap()
        .iter()
        .find(|m| m["name"] == "sim")
        .unwrap()
        .clone();
    assert_eq!(sim["state"], "running", "{v}");
    let st = sup.wait().unwrap();
    assert!(!st.success(), "a run with a stalled hard member ended ok");
    let s = read_json(&out.join("summary.json"));
    assert_eq!(s["status"], "degraded", "{s}");
    assert_eq!(s["stalled"], serde_json::json!(["servo"]), "{s}");
    let servo_s = &s["members"]["servo"];
    assert_eq!(servo_s["stalls"], 1, "{s}");
    let longest = servo_s["longest_stall_ms"].as_f64().unwrap();
    assert!((1500.0..4000.0).contains(&longest), "{longest} ms");
    let ev = s["events"].as_array().unwrap();
    let stalled = ev
        .iter()
        .find(|e| e["member"] == "servo" && e["what"] == "stalled")
        .expect("a stalled event");
    let detect_ms = (stalled["stamp_ns"].as_u64().unwrap() - stop_ns) as f64 / 1e6;
    eprintln!(
        "stall reported {detect_ms:.0} ms after SIGSTOP (stall_ms 300); longest {longest:.0} ms"
    );
    assert!(detect_ms < 1500.0, "{detect_ms} ms");
    assert!(
        ev.iter()
            .any(|e| e["member"] == "servo" && e["what"] == "recovered"),
        "no recovery after SIGCONT: {ev:?}"
    );
    assert_eq!(s["members"]["sim"]["stalls"], 0, "{s}");
}

#[test]
fn a_stalled_member_is_restarted_by_its_policy_or_stops_the_group_with_on_stall_stop() {
    let stall = |tag: &str, edit: &dyn Fn(&mut cb_runtime::LaunchFile), target: &str| {
        let dir = temp_dir(tag);
        let group = unique_group(tag);
        let mut ping = ping_group(&group, "realtime", &["--ticks", "6000"]);
        edit(&mut ping);
        let lf = dir.join(format!("{group}.toml"));
        ping.write(&lf).unwrap();
        let out = dir.join("run");
        let state_dir = dir.join("state");
        let mut sup = cb(&[
            "launch",
            lf.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--quiet",
        ])
        .env("CB_STATE_DIR", &state_dir)
        .spawn()
        .unwrap();
        let pid = pid_of(
            &member_pids(&state_dir, &group, 2, Duration::from_secs(10)),
            target,
        );
        std::thread::sleep(Duration::from_millis(500));
        // SAFETY: plain signals to a child of this test's group.
        assert_eq!(unsafe { libc::kill(pid, libc::SIGSTOP) }, 0);
        std::thread::sleep(Duration::from_millis(1000));
        // SAFETY: as above (it may be dead by now: killed by its policy).
        unsafe { libc::kill(pid, libc::SIGCONT) };
        let ok = sup.wait().unwrap().success();
        (ok, read_json(&out.join("summary.json")))
    };
    // The echo (soft, restarted on failure) stalls past its 200 ms: killed and restarted.
    let (ok, s) = stall(
        "stallrestart",
        &|lf| lf.member_mut("echo").unwrap().stall_ms = Some(200),
        "echo",
    );
    assert!(ok, "{s}");
    assert_eq!(s["members"]["echo"]["restarts"], 1, "{s}");
    assert_eq!(s["members"]["echo"]["stalls"], 1, "{s}");
    let ev = s["events"].as_array().unwrap();
    assert!(
        ev.iter().any(|e| e["member"] == "echo"
            && e["what"] == "killed"
            && e["detail"].as_str().unwrap().contains("stalled")),
        "{ev:?}"
    );
    // The ticker (no restart policy) stalls in a group with on_stall = "stop": the group stops
    // and the run fails, naming it.
    let (ok, s) = stall(
        "stallstop",
        &|lf| {
            lf.on_stall = cb_runtime::launch::OnStall::Stop;
            lf.member_mut("ticker").unwrap().stall_ms = Some(200);
        },
        "ticker",
    );
    assert!(!ok, "{s}");
    assert_eq!(s["status"], "failed", "{s}");
    assert!(
        s["error"].as_str().unwrap().contains("`ticker` stalled"),
        "{s}"
    );
}

#[test]
fn a_member_that_exits_before_its_first_heartbeat_has_its_own_error_in_cb_launchs() {
    // The servo cannot read its parameters: `cb launch` names the member, its exit status and
    // the servo's own error, not only that it "did not come up".
    let dir = temp_dir("own-error");
    let mut nominal = shipped_launch("stepping-nominal.toml");
    nominal.group = unique_group("ownerr");
    nominal.duration_s = Some(5.0);
    without_rt_priority(&mut nominal);
    nominal
        .member_mut("servo")
        .unwrap()
        .set_arg("--params", "no-such-params.toml");
    let lf = dir.join("bad-params.toml");
    nominal.write(&lf).unwrap();
    let o = run(
        cb(&["launch", lf.to_str().unwrap(), "--quiet"]).env("CB_STATE_DIR", dir.join("state"))
    );
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    let line = err
        .lines()
        .find(|l| l.contains("did not come up"))
        .unwrap_or_else(|| panic!("no startup error in: {err}"));
    assert!(line.contains("member `servo`"), "{line}");
    assert!(line.contains("exit code 1"), "{line}");
    // Its own words, with the path resolved against the folder of the file it came from
    // (the written file's `base_dir`).
    let named = repo_root().join("assets/launch/no-such-params.toml");
    assert!(line.contains(named.to_str().unwrap()), "{line}");
    assert!(line.contains("No such file"), "{line}");
    // Nothing of the error file is left in the state directory.
    let left: Vec<_> = std::fs::read_dir(dir.join("state"))
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    assert!(left.iter().all(|f| !f.ends_with(".error")), "{left:?}");
}
