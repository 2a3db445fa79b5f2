//! Python members and the Gymnasium environments (`python/cb`, docs/PYTHON.md).
//!
//! The tests run `python3` with the repository's `python/` on `PYTHONPATH`; they need the
//! PyPI packages `iceoryx2` (0.10), `gymnasium` and `numpy`. Without them a test says so and
//! passes, unless `CB_REQUIRE_PYTHON=1` (set by `.ci/run`, which installs them) makes that a
//! failure.

use cb_integration_tests::*;
use std::process::Command;
use std::time::Duration;

/// Whether `python3` can import every module of `modules`; with `CB_REQUIRE_PYTHON=1` a
/// missing one fails the test.
fn python_has(modules: &[&str]) -> bool {
    let code = modules
        .iter()
        .map(|m| format!("import {m}"))
        .collect::<Vec<_>>()
        .join("; ");
    let ok = Command::new("python3")
        .args(["-c", &code])
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok {
        assert!(
            std::env::var("CB_REQUIRE_PYTHON").is_err(),
            "python3 cannot import {modules:?} and CB_REQUIRE_PYTHON is set (pip install iceoryx2==0.10.0 gymnasium numpy)"
        );
        eprintln!("NOTE: python3 cannot import {modules:?}: test skipped");
    }
    ok
}

fn python_path() -> String {
    repo_root().join("python").display().to_string()
}

/// The shipped Python-learner group (`assets/launch/stepping-python.toml`) as `group`, with
/// the rule `rule` for `trials` trials, the learner a Python member (`python`) or its Rust
/// twin, and the package found on `PYTHONPATH`.
fn rule_group(group: &str, python: bool, rule: &str, trials: u32) -> cb_runtime::LaunchFile {
    let mut lf = shipped_launch("stepping-python.toml");
    lf.group = group.into();
    lf.remove_member("logger");
    without_rt_priority(&mut lf);
    let l = lf.member_mut("learner").expect("a learner");
    if !python {
        l.binary = "cb-learner".into();
        l.args.drain(..2); // "-m", "cb.rule"
    }
    l.set_arg("--rule", rule);
    l.set_arg("--trials", trials.to_string());
    l.env.insert("PYTHONPATH".into(), python_path());
    lf
}

fn launch(
    lf: &mut cb_runtime::LaunchFile,
    dir: &std::path::Path,
    name: &str,
) -> std::path::PathBuf {
    let path = dir.join(format!("{name}.toml"));
    lf.write(&path).expect("write the launch file");
    let out = dir.join(name);
    let o = run(cb(&[
        "launch",
        path.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ])
    .env("CB_STATE_DIR", dir.join("state")));
    assert!(o.status.success(), "{name}: the run failed");
    out
}

#[test]
fn a_python_rule_learner_gives_its_rust_twins_sections_byte_for_byte_in_lockstep() {
    if !python_has(&["iceoryx2"]) {
        return;
    }
    let dir = temp_dir("pytwin");
    let rule = "0.5,-0.1";
    let rust = launch(
        &mut rule_group(&unique_group("pytwinr"), false, rule, 3),
        &dir,
        "rust",
    );
    let py = launch(
        &mut rule_group(&unique_group("pytwinp"), true, rule, 3),
        &dir,
        "python",
    );
    for f in ["sections.csv", "learning_curve.csv"] {
        let a = std::fs::read(rust.join(f)).unwrap();
        let b = std::fs::read(py.join(f)).unwrap();
        assert!(a == b, "{f} differs between the Rust and the Python rule");
    }
    // Three trials of 20 sections, each with the rule's amplitudes: a run that never moved
    // would also be equal.
    let rows = read_csv_rows(&py.join("sections.csv"));
    assert_eq!(rows.len(), 60, "{rows:?}");
    let amplitudes: std::collections::BTreeSet<&str> = rows.iter().map(|r| r[7].as_str()).collect();
    assert!(amplitudes.len() > 10, "{amplitudes:?}");
    let s = read_json(&py.join("summary.json"));
    assert_eq!(s["status"], "ok", "{s}");
    // Its loop statistics reach the summary (and `cb status`) as a Rust member's do.
    assert!(
        s["members"]["learner"]["loop_stats"]["cycles"]
            .as_u64()
            .unwrap_or(0)
            > 0,
        "{s}"
    );
}

#[test]
fn a_python_member_killed_with_sigkill_is_seen_dead_restarted_and_resumes() {
    if !python_has(&["iceoryx2"]) {
        return;
    }
    let dir = temp_dir("pykill");
    let group = unique_group("pykill");
    // A negative U0: the launch file hands `--rule` and `-0.2,-0.1` over as two words.
    let mut lf = rule_group(&group, true, "-0.2,-0.1", 4);
    let path = dir.join("kill.toml");
    lf.write(&path).unwrap();
    let out = dir.join("run");
    let state_dir = dir.join("state");
    let mut sup = cb(&[
        "launch",
        path.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ])
    .env("CB_STATE_DIR", &state_dir)
    .stdout(std::process::Stdio::null())
    .spawn()
    .unwrap();
    let pids = member_pids(&state_dir, &group, 3, Duration::from_secs(20));
    // Its heartbeat makes it a live member for `cb status`, as any other.
    assert!(
        wait_members_alive(&group, &state_dir, 3, Duration::from_secs(10)),
        "cb status never saw the three members alive"
    );
    // Kill it once it has finished a trial (rule.json written), in the middle of the next.
    let t0 = std::time::Instant::now();
    while !out.join("rule.json").is_file() && t0.elapsed() < Duration::from_secs(60) {
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(out.join("rule.json").is_file(), "no trial finished in 60 s");
    std::thread::sleep(Duration::from_millis(300));
    let kill_ns = monotonic_ns();
    // SAFETY: plain kill of this test's learner child.
    assert_eq!(
        unsafe { libc::kill(pid_of(&pids, "learner"), libc::SIGKILL) },
        0
    );
    assert!(
        sup.wait().unwrap().success(),
        "the run failed after the restart"
    );
    let s = read_json(&out.join("summary.json"));
    assert_eq!(s["members"]["learner"]["restarts"], 1, "{s}");
    let died = death_event(&s, "learner");
    assert!(
        died["detail"].as_str().unwrap().contains("signal 9"),
        "{died}"
    );
    let detect_ms = (died["stamp_ns"].as_u64().unwrap() - kill_ns) as f64 / 1e6;
    assert!(detect_ms < 1000.0, "reported {detect_ms} ms after the kill");
    // Resumed from rule.json: every trial in sections.csv once, the interrupted one run again.
    let rows = read_csv_rows(&out.join("sections.csv"));
    let trials: Vec<u64> = rows.iter().map(|r| r[0].parse().unwrap()).collect();
    assert_eq!(*trials.last().unwrap(), 3, "{trials:?}");
    assert!(
        trials.windows(2).all(|w| w[1] == w[0] || w[1] == w[0] + 1),
        "{trials:?}"
    );
    assert_eq!(read_csv_rows(&out.join("learning_curve.csv")).len(), 4);
}

#[test]
fn a_python_member_built_for_another_contract_refuses_to_start_and_says_why() {
    if !python_has(&["iceoryx2"]) {
        return;
    }
    let dir = temp_dir("pycontract");
    let mut lf = rule_group(&unique_group("pycontract"), true, "0,0", 1);
    // The group's binaries say another contract than the package's tables.
    lf.member_mut("learner")
        .unwrap()
        .env
        .insert("CB_CONTRACT".into(), "0123456789abcdef".into());
    let path = dir.join("contract.toml");
    lf.write(&path).unwrap();
    let o =
        run(cb(&["launch", path.to_str().unwrap(), "--quiet"])
            .env("CB_STATE_DIR", dir.join("state")));
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("ContractError") && err.contains("0123456789abcdef"),
        "{err}"
    );
    // The package's own check: its recorded fingerprint is the Rust side's.
    let o = Command::new("python3")
        .args(["-c", "import cb.payloads as p; print(p.fingerprint())"])
        .env("PYTHONPATH", python_path())
        .env_remove("CB_CONTRACT")
        .output()
        .unwrap();
    assert_eq!(
        String::from_utf8_lossy(&o.stdout).trim(),
        cb_runtime::contract::fingerprint_hex()
    );
}

#[test]
fn the_gymnasium_environments_pass_check_env_are_deterministic_and_match_the_group() {
    if !python_has(&["iceoryx2", "gymnasium", "numpy"]) {
        return;
    }
    let dir = temp_dir("pygym");
    let (u0, gain) = ("0.5", "-0.1");
    let group = launch(
        &mut rule_group(&unique_group("pygym"), false, &format!("{u0},{gain}"), 3),
        &dir,
        "group",
    );
    let o = run(Command::new("python3")
        .arg(repo_root().join("tests/python/check_gym.py"))
        .arg(group.join("sections.csv"))
        .args([u0, gain, "3"])
        .env("PYTHONPATH", python_path())
        .env("CB_NATIVE_LIB", bin_dir().join("lib_native.so")));
    assert!(o.status.success(), "check_gym.py failed");
    let said = String::from_utf8_lossy(&o.stdout);
    for line in [
        "check_env CbStepping-v0: ok",
        "check_env CbWalking-v0: ok",
        "equality: 60 sections",
    ] {
        assert!(said.contains(line), "{said}");
    }
}
