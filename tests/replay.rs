//! `cb replay`: a node fed its logged inputs gives its logged outputs, on a realtime log and
//! on a lockstep one, and a changed node (other gains, another seed) is caught where it first
//! differs.

use cb_integration_tests::*;

fn replay_json(log: &std::path::Path, extra: &[&str]) -> (bool, serde_json::Value) {
    let mut args = vec!["replay", log.to_str().unwrap(), "--json"];
    args.extend_from_slice(extra);
    let o = run(cb(&args));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout)
        .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&o.stdout)));
    (o.status.success(), v)
}

#[test]
fn the_servo_of_a_realtime_run_replays_identically_and_other_gains_are_caught() {
    let dir = temp_dir("replay-rt");
    let out = dir.join("run");
    let group = unique_group("replayrt");
    let o = run(cb(&[
        "launch",
        "assets/launch/stepping-logged.toml",
        "--mode",
        "realtime",
        "--duration",
        "5",
        "--group",
        &group,
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]));
    assert!(o.status.success(), "the run failed");
    let log = out.join("log.mcap");
    let (ok, v) = replay_json(&log, &["--node", "servo"]);
    assert!(ok, "{v}");
    assert_eq!(v["mismatches"], 0, "{v}");
    assert!(v["first_mismatch_tick"].is_null(), "{v}");
    // Most periods of 5 s at 1 kHz are a step. Start-up and overruns take some: on a loaded
    // 2-core machine (CI, beside another test's group) about 1 in 5, so the bound is generous.
    let ticks = v["ticks"].as_u64().unwrap();
    assert!(ticks > 2500, "{v}");
    assert_eq!(v["mode"], "realtime");
    // Stiffer knees: the first command after the ramp starts moving them differs.
    let params = dir.join("stiff.toml");
    std::fs::write(&params, "task = \"stepping\"\nkp = [2500.0, 2500.0, 2500.0, 2500.0, 2500.0, 2500.0, 2500.0, 2500.0, 2500.0, 2500.0]\n").unwrap();
    let (ok, v) = replay_json(
        &log,
        &["--node", "servo", "--params", params.to_str().unwrap()],
    );
    assert!(!ok, "a changed servo replayed as identical: {v}");
    assert!(v["mismatches"].as_u64().unwrap() > 0, "{v}");
    assert!(v["first_mismatch_tick"].as_u64().is_some(), "{v}");
    assert_eq!(v["first_mismatch"]["topic"], "command", "{v}");
}

#[test]
fn the_learner_and_servo_of_a_lockstep_run_replay_identically_and_another_seed_is_caught() {
    let dir = temp_dir("replay-ls");
    // The main job, shortened, its logger keeping every tick of every topic.
    let mut g = shipped_launch("stepping.toml");
    g.group = unique_group("replayls");
    without_rt_priority(&mut g);
    shorten_learner(&mut g, 30, 2);
    let logger = g.member_mut("logger").unwrap();
    assert!(logger.remove_arg("--decimate"));
    let lf = dir.join("g.toml");
    g.write(&lf).unwrap();
    let out = dir.join("run");
    let o = run(cb(&[
        "launch",
        lf.to_str().unwrap(),
        "--seed",
        "5",
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]));
    assert!(o.status.success(), "the run failed");
    let log = out.join("log.mcap");
    for node in ["learner", "servo"] {
        let (ok, v) = replay_json(&log, &["--node", node]);
        assert!(ok && v["mismatches"] == 0, "{node}: {v}");
        assert!(v["ticks"].as_u64().unwrap() > 30, "{node}: {v}");
    }
    // The log records seed 5; the learner of seed 4 explores otherwise.
    let (ok, v) = replay_json(&log, &["--node", "learner", "--seed", "4"]);
    assert!(!ok && v["mismatches"].as_u64().unwrap() > 0, "{v}");
    assert_eq!(v["first_mismatch"]["topic"], "policy", "{v}");
}

#[test]
fn the_learner_replays_from_the_main_jobs_own_decimated_log_and_the_servo_is_refused_with_why() {
    // The main job's launch file as it ships (its logger keeps every 20th tick of the 1 kHz
    // topics), shortened to 30 exploration samples and 2 trials.
    let dir = temp_dir("replay-main");
    let lf = dir.join("stepping.toml");
    let mut text = shipped_launch("stepping.toml");
    shorten_learner(&mut text, 30, 2);
    assert!(text
        .member("logger")
        .unwrap()
        .args
        .contains(&"--decimate".to_string()));
    text.write(&lf).unwrap();
    let out = dir.join("run");
    let o = run(cb(&[
        "launch",
        lf.to_str().unwrap(),
        "--group",
        &unique_group("replaymain"),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]));
    assert!(o.status.success(), "the run failed");
    let log = out.join("log.mcap");
    let (ok, v) = replay_json(&log, &["--node", "learner"]);
    assert!(ok && v["mismatches"] == 0, "{v}");
    assert!(v["compared"].as_u64().unwrap() > 30, "{v}");
    // The servo needs every tick: refused, saying why and what to do.
    let o = run(cb(&["replay", log.to_str().unwrap(), "--node", "servo"]));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        err.contains("every 20th tick")
            && err.contains("--decimate")
            && err.contains("--node learner"),
        "{err}"
    );
}
