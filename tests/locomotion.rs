//! The robot's processes as a group: sim and servo in separate processes over shared memory.

use cb_integration_tests::*;
use cb_runtime::{MemberName, MemberSpec};

fn launch(file: &str, tag: &str, duration: &str) -> serde_json::Value {
    let dir = temp_dir(tag);
    let group = unique_group(tag);
    let out = dir.join("run");
    let o = run(cb(&[
        "launch",
        file,
        "--duration",
        duration,
        "--group",
        &group,
        "--out",
        out.to_str().unwrap(),
        "--verbose",
    ]));
    assert!(o.status.success(), "cb launch {file} failed");
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains("psi_roll ="),
        "no per-section ψ_roll lines printed with --verbose"
    );
    let s = read_json(&out.join("summary.json"));
    assert!(group_shm_files(&group).is_empty());
    s
}

#[test]
fn stepping_as_separate_processes_steps_without_falling_and_is_deterministic() {
    let a = launch("assets/launch/stepping-nominal.toml", "step1", "12");
    assert_eq!(a["status"], "ok");
    assert_eq!(a["falls"], 0);
    assert!((a["sim_seconds"].as_f64().unwrap() - 12.0).abs() < 1e-6);
    assert!(a["sections"].as_u64().unwrap() >= 5, "{}", a["sections"]);
    assert_eq!(a["servo_overruns"], 0);
    // The control path lost nothing (the supervisor's own monitor may drop samples when the
    // machine is busy; it is not in the data path).
    assert_eq!(a["members"]["servo"]["loop_stats"]["missed_samples"], 0);
    assert_eq!(a["members"]["sim"]["loop_stats"]["missed_samples"], 0);
    // Lockstep is deterministic across process launches.
    let b = launch("assets/launch/stepping-nominal.toml", "step2", "12");
    assert_eq!(a["psi_roll_deg_mean"], b["psi_roll_deg_mean"]);
    assert_eq!(a["forward_distance_m"], b["forward_distance_m"]);
}

#[test]
fn a_fall_is_counted_once_and_put_in_the_summarys_timeline() {
    // A roll amplitude four times the nominal one throws the robot over within a few
    // seconds; with no learner nobody resets it, so it falls once and lies there.
    let dir = temp_dir("fallgroup");
    let params = dir.join("params.toml");
    std::fs::write(
        &params,
        "task = \"stepping\"\na_hip_roll_deg = 20.0\na_ankle_roll_deg = 20.0\n",
    )
    .unwrap();
    let mut nominal = shipped_launch("stepping-nominal.toml");
    nominal
        .member_mut("servo")
        .unwrap()
        .set_arg("--params", params.to_str().unwrap());
    let file = dir.join("group.toml");
    nominal.write(&file).unwrap();
    let s = launch(file.to_str().unwrap(), "fall", "8");
    assert_eq!(s["falls"], 1, "{s}");
    let fell: Vec<&serde_json::Value> = s["events"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["member"] == "robot" && e["what"] == "fell")
        .collect();
    assert_eq!(fell.len(), 1, "{s}");
    // The fall is stamped after the group was up, at a tick within the run.
    let up = s["events"]
        .as_array()
        .unwrap()
        .iter()
        .find(|e| e["what"] == "up")
        .and_then(|e| e["stamp_ns"].as_u64())
        .unwrap();
    assert!(fell[0]["stamp_ns"].as_u64().unwrap() >= up, "{s}");
    let detail = fell[0]["detail"].as_str().unwrap();
    let tick: u64 = detail
        .split_whitespace()
        .nth(4)
        .and_then(|t| t.parse().ok())
        .unwrap_or_else(|| panic!("no tick in {detail:?}"));
    assert!(tick > 0 && tick <= 8000, "{detail}");
}

#[test]
fn walking_as_separate_processes_walks_forward() {
    let s = launch("assets/launch/walking.toml", "walk", "20");
    assert_eq!(s["falls"], 0);
    let v = s["avg_forward_speed_mps"].as_f64().unwrap();
    eprintln!("walking: {v:.3} m/s over 20 s");
    assert!(v > 0.08, "{v} m/s");
}

/// Waits (up to 5 s) until process `pid` is stopped by a signal.
fn wait_stopped(pid: i32) {
    let t0 = std::time::Instant::now();
    while t0.elapsed() < std::time::Duration::from_secs(5) {
        if cb_runtime::process::state(pid) == Some('T') {
            return;
        }
        std::thread::sleep(std::time::Duration::from_micros(200));
    }
    panic!("process {pid} did not stop");
}

#[test]
fn a_learner_killed_mid_run_leaves_the_servo_stepping_on_the_nominal_amplitude() {
    use cb_shm_types::{OscillatorState, PolicyCommand, SectionSample};
    use std::time::{Duration, Instant};
    let dir = temp_dir("learnerkill");
    let group = unique_group("learnerkill");
    // The learner explores uniformly over ±3° (`explore_sd_deg = 0`) and is killed after an
    // answer within 0.5° of the nominal amplitude. On the N(0°, 0.25°) default that answer is
    // the first one, right after the ramp-in, where a single step of +0.55° topples this gait
    // with no kill at all (`sectiontrace --draws 1`, docs/EXPERIMENTS.md); the test failed
    // there 2 of 3 times locally, and once in CI also when killing only after answers at or
    // below the nominal amplitude (perhaps the learner answered once more before the kill
    // landed; not confirmed). With the uniform draws it passed every run.
    let settings = dir.join("learner.toml");
    std::fs::write(&settings, "explore_sd_deg = 0.0\n").unwrap();
    // The nominal group, with a learner that may die (optional) started last.
    let mut kill = shipped_launch("stepping-nominal.toml");
    kill.group = group.clone();
    without_rt_priority(&mut kill);
    let mut learner = MemberSpec::new("learner", "cb-learner").unwrap();
    learner.args = ["--task", "stepping", "--features", "kdr"]
        .map(String::from)
        .to_vec();
    learner.set_arg("--settings", settings.to_str().unwrap());
    learner.after = vec![MemberName("servo".into())];
    learner.optional = true;
    kill.add_member(learner).unwrap();
    let lf = dir.join("kill.toml");
    kill.write(&lf).unwrap();
    let state_dir = dir.join("state");
    let mut sup = cb(&[
        "launch",
        lf.to_str().unwrap(),
        "--duration",
        "300",
        "--quiet",
    ])
    .env("CB_STATE_DIR", &state_dir)
    .spawn()
    .unwrap();
    assert!(wait_members_alive(
        &group,
        &state_dir,
        3,
        Duration::from_secs(10)
    ));
    let learner_pid = pid_of(
        &member_pids(&state_dir, &group, 3, Duration::from_secs(10)),
        "learner",
    );
    let state = read_json(&state_dir.join(format!("{group}.json")));
    let ctx = cb_runtime::GroupContext::new(
        &group,
        "killcheck",
        &cb_runtime::Domain::from_state(&state).unwrap(),
    )
    .unwrap();
    let mut policy = ctx.subscriber::<PolicyCommand>(256).unwrap();
    let mut osc = ctx.subscriber::<OscillatorState>(4096).unwrap();
    let mut sections = ctx.subscriber::<SectionSample>(256).unwrap();
    // The nominal amplitude: what the servo applies before any policy command.
    let mut nominal = None;
    let mut kill_tick = None;
    let mut after: Vec<(u64, f64, u32)> = Vec::new();
    let mut sections_after = Vec::new();
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(120) {
        while let Ok(Some(o)) = osc.receive() {
            if nominal.is_none() && o.policy_active == 0 {
                nominal = Some(o.a_step);
            }
            // Samples from before the kill may still be queued (published between this
            // drain and the policy answer): they are not "after".
            if let Some(k) = kill_tick.filter(|k| o.header.tick >= *k) {
                after.push((o.header.tick - k, o.a_step, o.policy_active));
            }
        }
        if let (None, Some(n)) = (kill_tick, nominal) {
            while let Ok(Some(p)) = policy.receive() {
                // Mid-run (exploring): kill it after an answer near the nominal amplitude, and
                // before its next answer. On a busy machine this loop may see the answer late,
                // after the learner has answered again, so the learner is stopped first and
                // killed only if no later answer came before the stop.
                if (p.a_step - n).abs() < 0.5f64.to_radians() && p.request_reset == 0 {
                    // SAFETY: plain signals to the learner child.
                    assert_eq!(unsafe { libc::kill(learner_pid, libc::SIGSTOP) }, 0);
                    wait_stopped(learner_pid);
                    let mut answered_again = false;
                    while let Ok(Some(_)) = policy.receive() {
                        answered_again = true;
                    }
                    if answered_again {
                        assert_eq!(unsafe { libc::kill(learner_pid, libc::SIGCONT) }, 0);
                        continue;
                    }
                    assert_eq!(unsafe { libc::kill(learner_pid, libc::SIGKILL) }, 0);
                    kill_tick = Some(p.header.tick);
                    break;
                }
            }
        }
        while let Ok(Some(s)) = sections.receive() {
            if kill_tick.is_some_and(|k| s.header.tick > k + 6000) {
                sections_after.push(s);
            }
        }
        if after.last().is_some_and(|a| a.0 > 20_000) {
            break;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let _ = run(cb(&["stop", "--group", &group]).env("CB_STATE_DIR", &state_dir));
    let _ = sup.wait();
    let nominal = nominal.expect("no oscillator state before the first policy command");
    assert!(kill_tick.is_some(), "the learner never answered a section");
    // The stale policy command is dropped two sections after the one it answered, or at the
    // latest after its age limit (5 000 ticks); from then on the servo runs the nominal pattern.
    let late: Vec<_> = after.iter().filter(|a| a.0 > 5_100).collect();
    assert!(
        late.len() > 100,
        "too few oscillator samples after the kill"
    );
    assert!(late.iter().all(|a| a.2 == 0), "a policy is still applied");
    assert!(
        late.iter().all(|a| a.1 == nominal),
        "not the nominal amplitude"
    );
    eprintln!(
        "nominal A_step {:.2} deg; {} sections more than 6 s after the kill, fallen: {}",
        nominal.to_degrees(),
        sections_after.len(),
        sections_after.iter().filter(|s| s.fallen != 0).count()
    );
    assert!(sections_after.len() >= 5, "the robot stopped stepping");
    assert!(sections_after.iter().all(|s| s.fallen == 0), "it fell");
}

#[test]
fn a_group_run_is_the_same_in_every_runner_over_the_bridge_and_in_an_experiment() {
    // The learner's answer holds its section's tick (lockstep), so a whole run (exploration,
    // KDR fit, trials with resets) repeats exactly; the bridge carries every bit, so the
    // emulated robot gives the same run as the sim.
    let dir = temp_dir("repro");
    // The main job without its logger, shortened, on the sim and on the emulated robot
    // over the bridge (free ports). The learner starts first, so its answers are awaited
    // from the first section on.
    let mut sim = shipped_launch("stepping.toml");
    let mut hw = shipped_launch("stepping-hw.toml");
    let (robot, bridge) = free_udp_ports();
    let (robot, bridge) = (format!("127.0.0.1:{robot}"), format!("127.0.0.1:{bridge}"));
    for (lf, tag) in [(&mut sim, "reprosim"), (&mut hw, "reprohw")] {
        lf.group = unique_group(tag);
        lf.remove_member("logger");
        without_rt_priority(lf);
        shorten_learner(lf, 30, 3);
    }
    let emu = hw.member_mut("robot-emu").unwrap();
    emu.set_arg("--listen", &robot);
    emu.set_arg("--bridge", &bridge);
    let hb = hw.member_mut("hw-bridge").unwrap();
    hb.set_arg("--listen", &bridge);
    hb.set_arg("--robot", &robot);
    let mut outs = Vec::new();
    for (name, mut file) in [("sim", sim), ("hw", hw)] {
        let lf = dir.join(format!("{name}.toml"));
        file.write(&lf).unwrap();
        let out = dir.join(name);
        let o = run(cb(&[
            "launch",
            lf.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--quiet",
        ]));
        assert!(o.status.success(), "{name} run failed");
        assert!(
            !String::from_utf8_lossy(&o.stderr).contains("no answer from the learner"),
            "the servo gave up waiting for the learner"
        );
        outs.push(out);
    }
    // The same group in one process, and as run 0 of an experiment on the same launch file
    // and seed: the three runners agree byte for byte.
    let sim_file = dir.join("sim.toml");
    let inproc = dir.join("in-process");
    let o = run(cb(&[
        "launch",
        sim_file.to_str().unwrap(),
        "--in-process",
        "--out",
        inproc.to_str().unwrap(),
    ]));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let exp = dir.join("experiment");
    let t_exp = std::time::Instant::now();
    let o = run(cb(&[
        "experiment",
        "stepping",
        "--launch",
        sim_file.to_str().unwrap(),
        "--features",
        "kdr",
        "--runs",
        "1",
        "--trials",
        "3",
        "--jobs",
        "1",
        "--seed",
        "1",
        "--out",
        exp.to_str().unwrap(),
    ]));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // Its stderr is a pipe: a progress line every 10 s instead of the bars.
    if t_exp.elapsed() > std::time::Duration::from_secs(12) {
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            err.lines()
                .any(|l| l.starts_with("[experiment] 1") && l.contains("runs (")),
            "no progress line in {:?}: {err}",
            t_exp.elapsed()
        );
    }
    outs.push(inproc);
    outs.push(exp.join("runs").join("kdr-0"));
    let read = |o: &std::path::Path, f: &str| std::fs::read_to_string(o.join(f)).unwrap();
    let curve = read(&outs[0], "learning_curve.csv");
    assert_eq!(curve.lines().count(), 4, "3 trials: {curve}");
    for o in &outs[1..] {
        assert_eq!(curve, read(o, "learning_curve.csv"), "{}", o.display());
    }
    let sections = read(&outs[0], "sections.csv");
    assert!(
        sections.lines().count() > 40,
        "{} sections",
        sections.lines().count()
    );
    for o in &outs[1..] {
        assert_eq!(
            sections,
            read(o, "sections.csv"),
            "section by section (tick, ψ_roll, amplitude, reward, feature): {}",
            o.display()
        );
    }
    // A different group seed is a different run.
    let other = dir.join("seed2");
    let o = run(cb(&[
        "launch",
        sim_file.to_str().unwrap(),
        "--in-process",
        "--seed",
        "2",
        "--out",
        other.to_str().unwrap(),
    ]));
    assert!(o.status.success());
    assert_ne!(
        sections,
        read(&other, "sections.csv"),
        "seed 2 ran as seed 1"
    );
    for o in &outs[..2] {
        assert!(o.join("learning_curve.png").is_file() && o.join("section_psi_roll.png").is_file());
    }
}

#[test]
fn experiment_learner_settings_are_applied_and_a_bad_file_is_refused_before_any_run() {
    let dir = temp_dir("learnerset");
    // A bad key: refused by name, before any run (nothing written).
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "[ac]\nalpha_actr = 0.3\n").unwrap();
    let out_bad = dir.join("bad-out");
    let o = run(cb(&[
        "experiment",
        "walking",
        "--learner",
        bad.to_str().unwrap(),
        "--out",
        out_bad.to_str().unwrap(),
    ]));
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("bad.toml:2: `ac.alpha_actr`: unknown setting"),
        "{err}"
    );
    assert!(!out_bad.join("summary.json").exists());

    // A good file: a short exploration and an action range of 0–3° instead of 0–16°.
    let good = dir.join("good.toml");
    std::fs::write(
        &good,
        "n_explore = 20\n[ac]\nu_range = [0.0, 3.0]\nu_init = 1.5\n",
    )
    .unwrap();
    let out = dir.join("out");
    let o = short_experiment("walking", "random", &good, &out);
    assert!(o.status.success());
    let csv = std::fs::read_to_string(out.join("learning_curves.csv")).unwrap();
    let rows: Vec<Vec<f64>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').skip(2).map(|v| v.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 2, "{csv}");
    for r in &rows {
        // trial, return, mean_u_deg, sigma_deg
        assert!(
            (0.0..=3.0).contains(&r[2]),
            "mean amplitude {} outside 0–3°: {csv}",
            r[2]
        );
        assert!((0.5..=2.0).contains(&r[3]), "σ {}: {csv}", r[3]);
    }
    // projection.csv: the run's 26 × 3 B, named, with orthonormal columns (the random B).
    let rows = read_csv_rows(&out.join("projection.csv"));
    assert_eq!(rows.len(), 26 * 3, "{rows:?}");
    assert_eq!(rows[0][..4], ["random", "0", "0", "base_roll"], "{rows:?}");
    assert_eq!(rows[25][3], "l_ankle_roll_rate", "{rows:?}");
    for c in 0..3 {
        let col: Vec<f64> = rows[c * 26..(c + 1) * 26]
            .iter()
            .map(|r| r[4].parse().unwrap())
            .collect();
        let norm: f64 = col.iter().map(|v| v * v).sum();
        assert!((norm - 1.0).abs() < 1e-6, "column {c}: |b|² = {norm}");
    }
    // exploration.csv: the 20 exploration transitions, each inside its trial (sections 1–19
    // of 20), with the amplitude drawn over the range and a 3-D feature.
    let rows = read_csv_rows(&out.join("exploration.csv"));
    assert_eq!(rows.len(), 20, "{rows:?}");
    for r in &rows {
        assert_eq!(r[..2], ["random", "0"], "{r:?}");
        let section: usize = r[2].parse().unwrap();
        assert!((1..20).contains(&section), "section {section}: {r:?}");
        let u: f64 = r[3].parse().unwrap();
        assert!((0.0..=3.0).contains(&u), "u {u}: {r:?}");
        assert_eq!(r[6].split(' ').count(), 3, "{r:?}");
        // Then the whole state x^f(k), 26 columns, every one a finite number.
        assert_eq!(r.len(), 7 + 26, "{r:?}");
        assert!(
            r[7..]
                .iter()
                .all(|v| v.parse::<f64>().is_ok_and(f64::is_finite)),
            "{r:?}"
        );
    }
    let header = std::fs::read_to_string(out.join("exploration.csv")).unwrap();
    let header = header.lines().next().unwrap();
    let names = cb_shm_types::STATE_NAMES.join(",");
    assert_eq!(
        header,
        format!("features,run,section,u_deg,psi_roll_deg,y_next,feature,{names}")
    );
}

#[test]
fn a_stepping_experiment_writes_the_learned_policy_over_its_exploration_states() {
    let dir = temp_dir("policycsv");
    let settings = dir.join("short.toml");
    std::fs::write(&settings, "n_explore = 20\n").unwrap();
    let out = dir.join("out");
    let o = short_experiment("stepping", "kdr", &settings, &out);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // One row per exploration transition, at that transition's ψ_roll, with the learned mean
    // inside the stepping range of ±3°.
    let explored = read_csv_rows(&out.join("exploration.csv"));
    let policy = read_csv_rows(&out.join("policy.csv"));
    assert_eq!(explored.len(), 20, "{explored:?}");
    assert_eq!(policy.len(), explored.len(), "{policy:?}");
    for (p, e) in policy.iter().zip(&explored) {
        // Stepping's samples skip each trial's three start-up sections.
        let section: usize = e[2].parse().unwrap();
        assert!((4..20).contains(&section), "section {section}: {e:?}");
        assert_eq!(p[..2], ["kdr", "0"], "{p:?}");
        assert_eq!(p[2], e[4], "ψ_roll of {p:?} against {e:?}");
        let mu: f64 = p[3].parse().unwrap();
        assert!((-3.0..=3.0).contains(&mu), "μ {mu}: {p:?}");
    }
    assert!(out.join("policy.png").exists());
}

#[test]
fn an_experiment_of_both_kinds_learns_exactly_as_one_experiment_of_each() {
    // `--features both` explores once per run index and gives that exploration to both
    // learners; each must come out as it does when its kind runs alone.
    let dir = temp_dir("bothkinds");
    let settings = dir.join("short.toml");
    std::fs::write(&settings, "n_explore = 20\n").unwrap();
    let mut outputs = Vec::new();
    for kinds in ["both", "kdr", "random"] {
        let out = dir.join(kinds);
        let o = short_experiment("stepping", kinds, &settings, &out);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let curves = read_csv_rows(&out.join("learning_curves.csv"));
        let explored = read_csv_rows(&out.join("exploration.csv"));
        outputs.push((curves, explored));
    }
    let (both, alone) = (&outputs[0], [&outputs[1], &outputs[2]]);
    for (kind, single) in ["kdr", "random"].iter().zip(alone) {
        let of_kind = |rows: &Vec<Vec<String>>| -> Vec<Vec<String>> {
            rows.iter().filter(|r| r[0] == *kind).cloned().collect()
        };
        let curves = of_kind(&both.0);
        assert_eq!(curves.len(), 2, "{kind}: {curves:?}");
        assert_eq!(
            curves, single.0,
            "{kind}'s learning differs with both kinds"
        );
        assert_eq!(
            of_kind(&both.1),
            single.1,
            "{kind}'s exploration or feature differs"
        );
    }
    // The two kinds share the exploration's transitions but not the feature fitted on them.
    let (k, r): (Vec<_>, Vec<_>) = both.1.iter().partition(|r| r[0] == "kdr");
    assert_eq!(k.len(), r.len());
    for (a, b) in k.iter().zip(&r) {
        assert_eq!(a[1..6], b[1..6], "transition {a:?} against {b:?}");
        assert_eq!(a[7..], b[7..]);
    }
    assert!(
        k.iter().zip(&r).any(|(a, b)| a[6] != b[6]),
        "the same feature for both kinds"
    );
}

/// `cb experiment TASK --features FEATURES` for one run of 2 trials on one job, with the
/// learner settings in `learner`, into `out`.
fn short_experiment(
    task: &str,
    features: &str,
    learner: &std::path::Path,
    out: &std::path::Path,
) -> std::process::Output {
    run(cb(&[
        "experiment",
        task,
        "--features",
        features,
        "--runs",
        "1",
        "--trials",
        "2",
        "--jobs",
        "1",
        "--learner",
        learner.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]))
}

#[test]
fn a_learner_killed_mid_run_resumes_from_its_checkpoint_and_learns_as_an_uninterrupted_one() {
    // The main job shortened (30 exploration samples, 6 trials), with the learner restarted
    // by policy. Killed with SIGKILL during a trial, the learner resumes from the checkpoint
    // of the last trial's end, asks again for that trial's reset, and the run goes on as if
    // nothing had happened: in lockstep the learning curve is the uninterrupted one, byte for
    // byte, and every trial is in the files once.
    let dir = temp_dir("resume");
    // The main job without its logger, shortened; its learner restarts on failure.
    let launch_file = |group: &str| {
        let mut lf = shipped_launch("stepping.toml");
        lf.group = group.to_string();
        lf.remove_member("logger");
        without_rt_priority(&mut lf);
        shorten_learner(&mut lf, 30, 6);
        lf
    };
    let rows = |p: &std::path::Path| {
        std::fs::read_to_string(p)
            .map(|s| s.lines().count().saturating_sub(1))
            .unwrap_or(0)
    };
    let mut outs = Vec::new();
    for (name, kill_after) in [("whole", None), ("killed", Some(2))] {
        let group = unique_group(&format!("res{name}"));
        let lf = dir.join(format!("{name}.toml"));
        launch_file(&group).write(&lf).unwrap();
        let out = dir.join(name);
        let state_dir = dir.join(format!("state-{name}"));
        let sup = cb(&[
            "launch",
            lf.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--quiet",
        ])
        .env("CB_STATE_DIR", &state_dir)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
        if let Some(k) = kill_after {
            let learner = pid_of(
                &member_pids(&state_dir, &group, 3, std::time::Duration::from_secs(20)),
                "learner",
            );
            let t0 = std::time::Instant::now();
            // Into the trial after the k-th, a few sections in.
            let sections = out.join("sections.csv");
            let mut at = None;
            while t0.elapsed() < std::time::Duration::from_secs(300) {
                let n = rows(&out.join("learning_curve.csv"));
                if n >= k && at.is_none() {
                    at = Some(rows(&sections));
                }
                if at.is_some() {
                    std::thread::sleep(std::time::Duration::from_millis(300));
                    break;
                }
                std::thread::sleep(std::time::Duration::from_millis(20));
            }
            assert!(at.is_some(), "the learner never finished trial {k}");
            let done = rows(&out.join("learning_curve.csv"));
            assert!(done < 6, "the kill came after the last trial");
            // SAFETY: plain kill of this test's learner child.
            assert_eq!(unsafe { libc::kill(learner, libc::SIGKILL) }, 0);
        }
        let o = sup.wait_with_output().unwrap();
        let stderr = String::from_utf8_lossy(&o.stderr);
        std::fs::write(dir.join(format!("{name}.stderr")), &o.stderr).unwrap();
        assert!(o.status.success(), "{name}: {stderr}");
        if kill_after.is_some() {
            assert!(
                stderr.contains("[learner] resumed from"),
                "the log does not say where it resumed: {stderr}"
            );
            let s = read_json(&out.join("summary.json"));
            assert_eq!(s["members"]["learner"]["restarts"], 1, "{s}");
        }
        outs.push(out);
    }
    let read = |o: &std::path::Path, f: &str| std::fs::read_to_string(o.join(f)).unwrap();
    let curve = read(&outs[1], "learning_curve.csv");
    let trials: Vec<&str> = curve
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap())
        .collect();
    assert_eq!(trials, ["1", "2", "3", "4", "5", "6"], "{curve}");
    assert_eq!(read(&outs[0], "learning_curve.csv"), curve);
    // sections.csv: the same rows, but for the tick (robot time ran on while the learner was
    // down).
    let strip = |o: &std::path::Path| -> Vec<Vec<String>> {
        read_csv_rows(&o.join("sections.csv"))
            .into_iter()
            .map(|mut r| {
                r.remove(3);
                r
            })
            .collect()
    };
    let (a, b) = (strip(&outs[0]), strip(&outs[1]));
    assert_eq!(a.len(), b.len(), "sections.csv rows");
    assert!(a == b, "sections.csv differs beyond the tick");
}

#[test]
fn the_console_shows_a_header_and_a_progress_line_every_10_s_and_sections_only_when_asked() {
    // stderr is a pipe here, as in a batch job: no bar, a line every 10 s instead.
    let group = unique_group("console");
    let o = run(cb(&[
        "launch",
        "assets/launch/stepping-nominal.toml",
        "--mode",
        "realtime",
        // 13 s: the line comes 10 s after the group is up, and the sim's robot time starts
        // before that (a slow start-up of the servo eats into the run's end).
        "--duration",
        "13",
        "--group",
        &group,
    ]));
    assert!(o.status.success());
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        stdout.starts_with("cb launch assets/launch/stepping-nominal.toml: group"),
        "no header: {stdout}"
    );
    assert!(stdout.contains("realtime, members sim, servo"), "{stdout}");
    assert!(
        !stdout.contains("psi_roll ="),
        "section lines without --verbose"
    );
    let lines: Vec<&str> = stderr
        .lines()
        .filter(|l| l.starts_with("[cb] 1") && l.contains("/13 s of robot time"))
        .collect();
    assert_eq!(lines.len(), 1, "one progress line in 13 s: {stderr}");
    assert!(lines[0].contains("x real time"), "{}", lines[0]);
    assert!(lines[0].contains("s left"), "{}", lines[0]);
}

/// Runs experiment `exp` (a closure over its run folder and extra arguments) whole into
/// `dir/whole`, and as two shards of one run each merged into `dir/merged`: (whole, merged).
fn whole_and_merged(
    dir: &std::path::Path,
    exp: impl Fn(&std::path::Path, &[&str]),
) -> (std::path::PathBuf, std::path::PathBuf) {
    let whole = dir.join("whole");
    exp(&whole, &[]);
    let (a, b) = (dir.join("a"), dir.join("b"));
    exp(&a, &["--runs-from", "0", "--runs-to", "1"]);
    exp(&b, &["--runs-from", "1", "--runs-to", "2"]);
    let merged = dir.join("merged");
    let o = run(cb(&[
        "experiment",
        "merge",
        a.to_str().unwrap(),
        b.to_str().unwrap(),
        "--out",
        merged.to_str().unwrap(),
    ]));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    (whole, merged)
}

#[test]
fn two_shards_of_one_run_merge_into_what_one_experiment_of_two_runs_writes() {
    let dir = temp_dir("shards");
    let settings = dir.join("learner.toml");
    std::fs::write(&settings, "n_explore = 20\n").unwrap();
    let exp = |out: &std::path::Path, slice: &[&str]| {
        let mut args = vec![
            "experiment",
            "stepping",
            "--features",
            "both",
            "--runs",
            "2",
            "--trials",
            "2",
            "--jobs",
            "2",
            "--learner",
            settings.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend_from_slice(slice);
        let o = run(cb(&args));
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    let (whole, merged) = whole_and_merged(&dir, exp);
    // The first shard, for the refusals below.
    let a = dir.join("a");
    assert_same_experiment(&whole, &merged);
    let want = experiment_files(&whole);
    assert!(want.iter().any(|p| p.ends_with("learning_curves.png")));
    assert!(want
        .iter()
        .any(|p| p.ends_with("runs/random-1/sections.csv")));
    // A shard of another setup is refused.
    let c = dir.join("c");
    let o = run(cb(&[
        "experiment",
        "stepping",
        "--features",
        "both",
        "--runs",
        "2",
        "--runs-from",
        "1",
        "--runs-to",
        "2",
        "--trials",
        "3",
        "--jobs",
        "1",
        "--learner",
        settings.to_str().unwrap(),
        "--out",
        c.to_str().unwrap(),
    ]));
    assert!(o.status.success());
    let o = run(cb(&[
        "experiment",
        "merge",
        a.to_str().unwrap(),
        c.to_str().unwrap(),
        "--out",
        dir.join("bad").to_str().unwrap(),
    ]));
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("another experiment"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// A disturbed `cb experiment TASK --disturbance pushes` of 2 runs of 2 trials (20 exploration
/// samples) with `extra` arguments, whole and as two merged shards, which must agree; the
/// whole folder. Its three arms of two runs each are checked, and the constant's amplitude in
/// every learning section is `constant_deg`.
fn disturbed_experiment(
    dir: &std::path::Path,
    task: &str,
    extra: &[&str],
    constant_deg: f64,
) -> std::path::PathBuf {
    let settings = dir.join("learner.toml");
    std::fs::write(&settings, "n_explore = 20\n").unwrap();
    let exp = |out: &std::path::Path, slice: &[&str]| {
        let mut args = vec![
            "experiment",
            task,
            "--disturbance",
            "pushes",
            "--runs",
            "2",
            "--trials",
            "2",
            "--learner",
            settings.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        args.extend_from_slice(slice);
        let o = run(cb(&args));
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    let (whole, merged) = whole_and_merged(dir, exp);
    // The constant baseline and the sweep merge as the learners do.
    assert_same_experiment(&whole, &merged);
    let rows = read_csv_rows(&whole.join("disturbed.csv"));
    let arms: Vec<&str> = rows.iter().map(|r| r[0].as_str()).collect();
    assert_eq!(
        arms,
        ["kdr", "kdr", "random", "random", "constant", "constant"]
    );
    let sections = std::fs::read_to_string(whole.join("runs/constant-0/sections.csv")).unwrap();
    let learn: Vec<&str> = sections.lines().filter(|l| l.contains(",learn,")).collect();
    assert!(!learn.is_empty());
    for l in &learn {
        // trial,phase,section_index,tick,time_s,psi_roll_deg,psi_pitch_rate,u_deg,...
        let u: f64 = l.split(',').nth(7).unwrap().parse().unwrap();
        assert_eq!(u, constant_deg, "{l}");
    }
    whole
}

#[test]
fn disturbed_walking_runs_kdr_random_and_the_constant_through_the_same_pushes_and_merges() {
    let dir = temp_dir("disturbed");
    let whole = disturbed_experiment(&dir, "walking", &["--sweep-max-deg", "1"], 16.0);
    let s: serde_json::Value =
        serde_json::from_slice(&std::fs::read(whole.join("summary.json")).unwrap()).unwrap();
    for k in [
        "disturbed_final_return_kdr_mean",
        "disturbed_final_return_random_std",
        "disturbed_final_return_constant_mean",
        "disturbed_p_value_kdr_vs_random",
        "walk_speed_mps_10_30s_kdr",
        "walk_speed_mps_10_30s_random",
    ] {
        assert!(s[k].is_number(), "{k}: {}", s[k]);
    }
    assert!(s["disturbed_falls_constant"].is_u64());
    assert_eq!(s["pushes"]["impulse_ns"], serde_json::json!([3.0, 8.0]));
    assert_eq!(s["sweep_amplitudes_deg"], serde_json::json!([0.0, 1.0]));
    // Every arm's first learning trial starts from the same reset (and so is pushed the same
    // way: the pushes are drawn from the reset's seed): its first section comes at the same
    // robot time.
    let first_tick = |arm: &str| -> Vec<String> {
        std::fs::read_to_string(whole.join(format!("runs/{arm}-1/sections.csv")))
            .unwrap()
            .lines()
            // The first section of the first learning trial (the KDR run's file also holds the
            // exploration, whose last section is marked `learn`).
            .filter(|l| l.contains(",learn,0,"))
            .map(|l| l.split(',').nth(4).unwrap().to_string())
            .take(1)
            .collect()
    };
    assert_eq!(first_tick("kdr"), first_tick("constant"));
    assert_eq!(first_tick("random"), first_tick("constant"));
}

#[test]
fn pushed_stepping_runs_kdr_random_and_the_constant_through_the_same_lateral_pushes_and_merges() {
    let dir = temp_dir("pushedstep");
    let whole = disturbed_experiment(&dir, "stepping", &["--constant-deg", "-1.5"], -1.5);
    let s = read_json(&whole.join("summary.json"));
    for k in [
        "disturbed_final_return_kdr_mean",
        "disturbed_final_return_random_std",
        "disturbed_final_return_constant_mean",
        "disturbed_p_value_kdr_vs_random",
        "disturbed_p_value_kdr_vs_constant",
        "best_constant_deg",
        "best_constant_return",
    ] {
        assert!(s[k].is_number(), "{k}: {}", s[k]);
    }
    assert!(s["pushes"]["direction"]
        .as_str()
        .unwrap()
        .contains("lateral axis"));
    // The sweep holds A_step over its whole range, each from both runs' resets.
    let sweep = read_csv_rows(&whole.join("constant_sweep.csv"));
    assert_eq!(sweep.len(), 13);
    assert_eq!((sweep[0][0].as_str(), sweep[12][0].as_str()), ("-3", "3"));
    assert!(sweep.iter().all(|r| r[4] == "2"), "{sweep:?}");
    assert!(whole.join("constant_sweep.png").is_file());
    assert!(whole.join("disturbed_learning_curves.png").is_file());
    // Fig. 6 of the first KDR run: its last sections (fewer if its evaluation fell early).
    assert!(whole.join("fig6_step.png").is_file());
    let n = read_csv_rows(&whole.join("fig6_step.csv")).len();
    assert!((1..=8).contains(&n), "{n} snapshots");
}

#[test]
fn a_launch_file_runs_from_any_folder_its_paths_resolving_against_its_own() {
    // `cb launch` from a folder outside the repository, in processes and in one process: the
    // servo's `--params ../params/stepping.toml` resolves against the launch file's folder,
    // not the working directory. Before, the servo "did not come up" from anywhere but the
    // repository's root.
    let dir = temp_dir("anywhere");
    let file = repo_root().join("assets/launch/stepping-nominal.toml");
    let file = file.to_str().unwrap();
    for (name, extra) in [("processes", None), ("in-process", Some("--in-process"))] {
        let out = dir.join(name);
        let group = unique_group("anywhere");
        let mut c = std::process::Command::new(bin("cb"));
        c.args([
            "launch",
            file,
            "--duration",
            "12",
            "--quiet",
            "--group",
            &group,
        ])
        .arg("--out")
        .arg(&out)
        .args(extra)
        .current_dir(&dir)
        .env("CB_STATE_DIR", dir.join("state"));
        let o = run(c);
        assert!(
            o.status.success(),
            "{name}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let s = read_json(&out.join("summary.json"));
        assert!(s["sections"].as_u64().unwrap() >= 5, "{name}: {s}");
        assert_eq!(s["falls"], 0, "{name}: {s}");
    }
}
