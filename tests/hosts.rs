//! Two groups on one machine over a Zenoh link on 127.0.0.1, as a robot's computer and a
//! workstation: the robot's group runs the sim and the servo, the workstation's the learner,
//! and `cb-zenoh` carries the soft topics between them (docs/SCALING.md). The shipped split
//! files speak mutual TLS with access control (docs/SECURITY.md), and the robot's bridge counts
//! the connections its guard saw refused. Each test also runs the two groups in two network
//! namespaces joined by a veth pair: the lockstep split job over TLS, and the realtime
//! section→policy latency over loopback TCP and across the namespaces over TLS in one test.

use cb_integration_tests::*;
use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// The tests of this file one at a time: each runs two groups, and the realtime figures are
/// read without a second pair beside them.
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

/// A free TCP port on loopback (bound, read, released).
fn free_tcp_port() -> u16 {
    let l = std::net::TcpListener::bind("127.0.0.1:0").expect("bind");
    l.local_addr().expect("addr").port()
}

/// `cb` with `args`, in network namespace `ns` (`ip netns exec`) or here.
fn cb_at(ns: Option<&str>, args: &[&str]) -> Command {
    match ns {
        Some(ns) => cb_in(ns, args),
        None => cb(args),
    }
}

/// `cb launch FILE` for `group`, in the background, with its own state folder and run folder.
fn launch(file: &Path, group: &str, dir: &Path, extra: &[&str]) -> Child {
    launch_at(None, file, group, dir, extra)
}

/// [`launch`] in network namespace `ns` (or here).
fn launch_at(ns: Option<&str>, file: &Path, group: &str, dir: &Path, extra: &[&str]) -> Child {
    let mut args = vec![
        "launch",
        file.to_str().unwrap(),
        "--group",
        group,
        "--out",
        dir.to_str().unwrap(),
        "--quiet",
    ];
    args.extend_from_slice(extra);
    let mut c = cb_at(ns, &args);
    c.env("CB_STATE_DIR", dir.join("state"))
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped());
    c.spawn().expect("spawn cb launch")
}

/// Waits for `child` (at most `limit`), returning its success and stderr.
fn finish(child: Child, limit: Duration, what: &str) -> (bool, String) {
    let pid = child.id() as i32;
    let t0 = Instant::now();
    let waiter = std::thread::spawn(move || child.wait_with_output());
    while !waiter.is_finished() {
        if t0.elapsed() > limit {
            // SAFETY: plain kill of our own child.
            unsafe { libc::kill(pid, libc::SIGTERM) };
            let o = waiter.join().unwrap().unwrap();
            panic!(
                "{what} did not end within {limit:?}: {}",
                String::from_utf8_lossy(&o.stderr)
            );
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let o = waiter.join().unwrap().unwrap();
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    eprintln!("--- {what} stderr\n{err}");
    (o.status.success(), err)
}

/// The repository's split launch files, shortened (30 exploration samples, 3 trials) and on
/// `port`, with certificates made by `cb certs new` in `dir/certs`, written into `dir`:
/// (robot, workstation).
fn split_files(dir: &Path, port: u16, mode: &str) -> (PathBuf, PathBuf) {
    let certs = dir.join("certs");
    if !certs.join("ca.crt").exists() {
        let o = run(cb(&[
            "certs",
            "new",
            "--out",
            certs.to_str().unwrap(),
            "--names",
            "robot,workstation,intruder",
        ]));
        assert!(
            o.status.success(),
            "cb certs new: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
    let cert = |f: &str| certs.join(f).to_str().unwrap().to_string();
    let mode: cb_runtime::Mode = mode.parse().unwrap();
    let mut robot = shipped_launch("stepping-robot.toml");
    let mut ws = shipped_launch("stepping-workstation.toml");
    for (lf, me, peer) in [
        (&mut robot, "robot", "workstation"),
        (&mut ws, "workstation", "robot"),
    ] {
        lf.mode = mode;
        let z = lf.member_mut("zenoh").unwrap();
        assert!(
            z.args.iter().any(|a| a.ends_with(":7447")),
            "the port moved"
        );
        z.set_arg("--tls-ca", cert("ca.crt"));
        z.set_arg("--tls-cert", cert(&format!("{me}.crt")));
        z.set_arg("--tls-key", cert(&format!("{me}.key")));
        assert_eq!(
            z.args[z.args.iter().position(|a| a == "--peer-name").unwrap() + 1],
            peer
        );
    }
    let endpoint = format!("tls/127.0.0.1:{port}");
    robot
        .member_mut("zenoh")
        .unwrap()
        .set_arg("--listen", &endpoint);
    ws.member_mut("zenoh")
        .unwrap()
        .set_arg("--connect", &endpoint);
    shorten_learner(&mut ws, 30, 3);
    let (r, w) = (dir.join("robot.toml"), dir.join("workstation.toml"));
    robot.write(&r).unwrap();
    ws.write(&w).unwrap();
    (r, w)
}

#[test]
fn the_split_main_job_learns_exactly_as_the_single_group_in_lockstep() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = temp_dir("zenoh-lockstep");
    // The single group: stepping.toml shortened the same way.
    let single_file = dir.join("single.toml");
    let mut single = shipped_launch("stepping.toml");
    shorten_learner(&mut single, 30, 3);
    single.write(&single_file).unwrap();
    let single_out = dir.join("single");
    let o = run(cb(&[
        "launch",
        single_file.to_str().unwrap(),
        "--group",
        &unique_group("zsingle"),
        "--out",
        single_out.to_str().unwrap(),
        "--quiet",
    ])
    .env("CB_STATE_DIR", dir.join("state")));
    assert!(o.status.success(), "the single-group run failed");

    let port = free_tcp_port();
    let (robot_file, ws_file) = split_files(&dir, port, "lockstep");
    let (robot_out, ws_out) = (dir.join("robot"), dir.join("workstation"));
    // The workstation first, then the robot: the robot's sim waits for the far learner.
    let ws = launch(&ws_file, &unique_group("zws"), &ws_out, &[]);
    std::thread::sleep(Duration::from_millis(500));
    let robot = launch(&robot_file, &unique_group("zrobot"), &robot_out, &[]);
    // Four intruders on the robot's port while the run goes: plain TCP, TLS without a
    // certificate, TLS with a certificate of another CA, and TLS with a certificate of the
    // lab's CA whose name is not the workstation's (it gets a session: the access control
    // must stop it). Each puts 1 000 policy answers, 10 resets and a goodbye in the
    // workstation's name, as valid envelopes.
    let other = dir.join("other-ca");
    assert!(run(cb(&["certs", "new", "--out", other.to_str().unwrap()]))
        .status
        .success());
    let intruders: Vec<_> = [
        (format!("tcp/127.0.0.1:{port}"), None),
        (
            format!("tls/127.0.0.1:{port}"),
            Some((dir.join("certs/ca.crt"), None)),
        ),
        (
            format!("tls/127.0.0.1:{port}"),
            Some((dir.join("certs/ca.crt"), Some(other.join("workstation")))),
        ),
        (
            format!("tls/127.0.0.1:{port}"),
            Some((dir.join("certs/ca.crt"), Some(dir.join("certs/intruder")))),
        ),
    ]
    .into_iter()
    .map(|(endpoint, tls)| std::thread::spawn(move || intrude(&endpoint, tls)))
    .collect();
    let sessions: Vec<bool> = intruders.into_iter().map(|t| t.join().unwrap()).collect();
    eprintln!("intruders that opened a session (tcp, no cert, other CA, lab CA as `intruder`): {sessions:?}");
    assert_eq!(
        sessions,
        [false, false, false, true],
        "only the lab-CA intruder gets a session"
    );
    let (ws_ok, ws_err) = finish(ws, Duration::from_secs(600), "the workstation group");
    let (robot_ok, robot_err) = finish(robot, Duration::from_secs(60), "the robot group");
    assert!(ws_ok, "the workstation group failed: {ws_err}");
    // The robot's run ended with the workstation's (cb-zenoh --end-with-peer), and it is
    // `degraded`: its bridge refused the intruders, and says so.
    assert!(
        !robot_ok && robot_err.contains("the run is degraded"),
        "the robot group: {robot_err}"
    );
    assert!(
        !robot_err.contains("no answer from the learner"),
        "the servo gave up waiting for the far learner"
    );
    let summary = read_json(&robot_out.join("summary.json"));
    assert_eq!(summary["status"], "degraded", "{summary}");
    let alarms = &summary["alarms"]["zenoh"];
    eprintln!("the robot's alarms: {alarms}");
    // Plain TCP, no certificate and another CA never became a session: at least one
    // refused connection each (Zenoh's clients retry); the lab-CA intruder under another name
    // is a foreign peer.
    assert!(
        alarms["refused_connections"].as_u64().unwrap_or(0) >= 3,
        "{summary}"
    );
    assert!(
        alarms["foreign_peers"].as_u64().unwrap_or(0) >= 1,
        "{summary}"
    );
    assert!(
        summary["events"]
            .as_array()
            .unwrap()
            .iter()
            .any(|e| e["what"] == "refused" && e["member"] == "zenoh"),
        "{summary}"
    );

    let read = |d: &Path, f: &str| {
        std::fs::read_to_string(d.join(f))
            .unwrap_or_else(|e| panic!("{}: {e}", d.join(f).display()))
    };
    let curve = read(&single_out, "learning_curve.csv");
    assert_eq!(curve.lines().count(), 4, "3 trials: {curve}");
    assert_eq!(
        curve,
        read(&ws_out, "learning_curve.csv"),
        "the split run learned otherwise"
    );
    assert_eq!(
        read(&single_out, "sections.csv"),
        read(&ws_out, "sections.csv"),
        "section by section (tick, ψ_roll, amplitude, reward, feature)"
    );
    // Every section crossed the link once, and every answer came back once.
    let link = read_json(&robot_out.join("link-zenoh.json"));
    let sections = read(&ws_out, "sections.csv").lines().count() as u64 - 1;
    assert!(
        link["sent"]["section"].as_u64().unwrap() >= sections,
        "{link}"
    );
    assert!(
        link["received"]["policy"].as_u64().unwrap() >= sections,
        "{link}"
    );
    assert_eq!(link["rejected"]["policy"], 0, "{link}");
    assert!(
        link["events"]
            .as_array()
            .unwrap()
            .iter()
            .any(|e| e["what"] == "ended"),
        "{link}"
    );
    // Nothing of the intruders arrived: the robot received exactly what the workstation sent
    // (and its run ended with the workstation's, sections equal above, not at a forged bye).
    let ws_link = read_json(&ws_out.join("link-zenoh.json"));
    for t in ["policy", "sim_control", "learner_stats"] {
        assert_eq!(
            link["received"][t], ws_link["sent"][t],
            "{t}: {link} vs {ws_link}"
        );
        assert_eq!(link["rejected"][t], 0, "{t}");
    }

    // Two hosts for real: the robot's group in one network namespace, the workstation's in
    // another, joined by a veth pair on a private /24, over the same mutual TLS. The split run
    // is again the single group's, byte for byte.
    let ns = Namespaces::new("z");
    let nsdir = dir.join("ns");
    std::fs::create_dir_all(&nsdir).unwrap();
    let (rf, wf) = split_files(&nsdir, 7447, "lockstep");
    // The robot listens on its namespace's address, where the workstation connects.
    let at = |f: &Path, flag: &str| {
        let mut lf = cb_runtime::LaunchFile::load(f).unwrap();
        lf.member_mut("zenoh")
            .unwrap()
            .set_arg(flag, format!("tls/{}:7447", ns.addr(1)));
        lf.write(f).unwrap();
    };
    at(&rf, "--listen");
    at(&wf, "--connect");
    let (r_out, w_out) = (nsdir.join("robot"), nsdir.join("workstation"));
    let ws = launch_at(Some(&ns.b), &wf, &unique_group("znsws"), &w_out, &[]);
    std::thread::sleep(Duration::from_millis(500));
    let robot = launch_at(Some(&ns.a), &rf, &unique_group("znsrobot"), &r_out, &[]);
    let (ws_ok, ws_err) = finish(
        ws,
        Duration::from_secs(600),
        "the workstation group (namespace b)",
    );
    let (robot_ok, robot_err) = finish(
        robot,
        Duration::from_secs(60),
        "the robot group (namespace a)",
    );
    assert!(
        ws_ok && robot_ok,
        "across namespaces: {ws_err}\n{robot_err}"
    );
    let rl = read_json(&r_out.join("link-zenoh.json"));
    eprintln!(
        "across two namespaces over TLS: robot link {}",
        rl["received"]
    );
    for f in ["sections.csv", "learning_curve.csv"] {
        assert_eq!(
            read(&single_out, f),
            read(&w_out, f),
            "{f} across two namespaces"
        );
    }
}

/// A Zenoh client that connects to `endpoint` (with the lab CA and, if given, the certificate
/// and key at `<prefix>.crt` / `<prefix>.key`) and puts 1 000 policy answers, 10 resets and a
/// goodbye in the workstation's name, as valid envelopes, over about 2 s. Returns whether it
/// had a session with the robot's bridge.
fn intrude(endpoint: &str, tls: Option<(PathBuf, Option<PathBuf>)>) -> bool {
    use zenoh::Wait;
    let mut c = zenoh::Config::default();
    let set = |c: &mut zenoh::Config, k: &str, v: String| c.insert_json5(k, &v).unwrap();
    set(&mut c, "mode", "\"peer\"".into());
    set(&mut c, "scouting/multicast/enabled", "false".into());
    set(
        &mut c,
        "connect/endpoints",
        serde_json::json!([endpoint]).to_string(),
    );
    set(&mut c, "connect/timeout_ms", "2000".into());
    set(&mut c, "connect/exit_on_failure", "false".into());
    if let Some((ca, cert)) = &tls {
        let q = |p: &Path| serde_json::json!(p.display().to_string()).to_string();
        set(&mut c, "transport/link/tls/root_ca_certificate", q(ca));
        set(
            &mut c,
            "transport/link/tls/verify_name_on_connect",
            "false".into(),
        );
        if let Some(prefix) = cert {
            set(
                &mut c,
                "transport/link/tls/connect_certificate",
                q(&prefix.with_extension("crt")),
            );
            set(
                &mut c,
                "transport/link/tls/connect_private_key",
                q(&prefix.with_extension("key")),
            );
            set(&mut c, "transport/link/tls/enable_mtls", "true".into());
        }
    }
    let Ok(s) = zenoh::open(c).wait() else {
        return false; // refused before a session: nothing to send through
    };
    let t0 = Instant::now();
    while s.info().peers_zid().wait().next().is_none() && t0.elapsed() < Duration::from_secs(3) {
        std::thread::sleep(Duration::from_millis(50));
    }
    let connected = s.info().peers_zid().wait().next().is_some();
    let mut buf = Vec::new();
    let mut p = cb_shm_types::PolicyCommand::default();
    p.a_step = 0.5;
    for i in 0..1000 {
        p.header.seq = 1_000_000 + i;
        cb_zenoh::envelope::encode(&p, &mut buf);
        let _ = s.put("cb/policy", buf.clone()).wait();
        if i % 100 == 0 {
            std::thread::sleep(Duration::from_millis(200));
        }
    }
    let mut r = cb_shm_types::SimControl::default();
    r.command = cb_shm_types::sim_command::RESET;
    for _ in 0..10 {
        cb_zenoh::envelope::encode(&r, &mut buf);
        let _ = s.put("cb/sim_control", buf.clone()).wait();
    }
    let _ = s.put("cb/bye/workstation", Vec::<u8>::new()).wait();
    let _ = s.close().wait();
    connected
}

/// Where the two groups of a realtime latency run are.
enum Placement {
    /// Both on this machine's loopback, plain TCP.
    Loopback,
    /// Robot and workstation in two network namespaces joined by a veth pair, mutual TLS.
    Namespaces(Namespaces),
}

/// One realtime run of the robot (sim, servo, a local learner, `cb-zenoh --probe-local`) and
/// the workstation (a second, identical learner) for `secs`: the robot's link report.
fn latency_run(dir: &Path, place: &Placement, secs: &str) -> serde_json::Value {
    std::fs::create_dir_all(dir).unwrap();
    let (listen, connect, tls_r, tls_w) = match place {
        Placement::Loopback => {
            let port = free_tcp_port();
            let e = format!("tcp/127.0.0.1:{port}");
            (e.clone(), e, Vec::new(), Vec::new())
        }
        Placement::Namespaces(ns) => {
            let certs = dir.join("certs");
            assert!(run(cb(&["certs", "new", "--out", certs.to_str().unwrap()]))
                .status
                .success());
            let c = certs.display();
            let tls = |me: &str, peer: &str| {
                vec![
                    "--tls-ca".to_string(),
                    format!("{c}/ca.crt"),
                    "--tls-cert".into(),
                    format!("{c}/{me}.crt"),
                    "--tls-key".into(),
                    format!("{c}/{me}.key"),
                    "--peer-name".into(),
                    peer.into(),
                ]
            };
            let e = format!("tls/{}:7447", ns.addr(1));
            (
                e.clone(),
                e,
                tls("robot", "workstation"),
                tls("workstation", "robot"),
            )
        }
    };
    // The robot: sim, servo and a local learner that drives the servo; cb-zenoh sends the
    // sections to a second, identical learner on the "workstation" and lands its answers on
    // `policy_remote`, where they are timed beside the local learner's, section by section.
    let args = |a: &[&str]| a.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    let learner = || {
        let mut l = cb_runtime::MemberSpec::new("learner", "cb-learner").unwrap();
        l.args = args(&[
            "--task",
            "stepping",
            "--features",
            "kdr",
            "--explore",
            "30",
            "--trials",
            "1000",
        ]);
        l
    };
    let realtime = |lf: &mut cb_runtime::LaunchFile| {
        lf.mode = cb_runtime::Mode::Realtime;
        lf.startup_timeout_s = 60.0;
        lf.duration_s = None;
        without_rt_priority(lf);
    };
    let mut robot = shipped_launch("stepping-robot.toml");
    realtime(&mut robot);
    robot.group = "r".into();
    robot.remove_member("logger");
    let z = robot.member_mut("zenoh").unwrap();
    z.args = args(&[
        "--side",
        "robot",
        "--listen",
        &listen,
        "--export",
        "section",
        "--import",
        "policy:policy_remote",
        "--probe-local",
        "--wait-for-peer",
        "--wait-s",
        "50",
    ]);
    z.args.extend(tls_r);
    z.clock_master = false;
    z.after = vec![cb_runtime::MemberName("learner".into())];
    robot.add_member(learner()).unwrap();
    let mut ws = shipped_launch("stepping-workstation.toml");
    realtime(&mut ws);
    ws.group = "w".into();
    let z = ws.member_mut("zenoh").unwrap();
    z.args = args(&[
        "--side",
        "workstation",
        "--connect",
        &connect,
        "--import",
        "section",
        "--export",
        "sim_control,policy,learner_stats",
    ]);
    z.args.extend(tls_w);
    ws.remove_member("learner");
    let mut l = learner();
    l.after = vec![cb_runtime::MemberName("zenoh".into())];
    ws.add_member(l).unwrap();
    let (rf, wf) = (dir.join("robot.toml"), dir.join("ws.toml"));
    robot.write(&rf).unwrap();
    ws.write(&wf).unwrap();
    let (robot_out, ws_out) = (dir.join("robot"), dir.join("workstation"));
    let ws_group = unique_group("zlatws");
    let robot_group = unique_group("zlatrobot");
    let (ns_r, ns_w) = match place {
        Placement::Loopback => (None, None),
        Placement::Namespaces(ns) => (Some(ns.a.as_str()), Some(ns.b.as_str())),
    };
    let ws = launch_at(ns_w, &wf, &ws_group, &ws_out, &[]);
    let robot = launch_at(ns_r, &rf, &robot_group, &robot_out, &["--duration", secs]);
    let limit = Duration::from_secs(100 + secs.parse::<u64>().unwrap_or(20));
    let (robot_ok, robot_err) = finish(robot, limit, "the robot group");
    let mut c = cb_at(ns_w, &["stop", "--group", &ws_group]);
    assert!(run(c.env("CB_STATE_DIR", ws_out.join("state")))
        .status
        .success());
    let _ = finish(ws, Duration::from_secs(30), "the workstation group");
    assert!(robot_ok, "the robot group failed: {robot_err}");
    // The histograms are in the latency report too, for `cb latency`-style tools.
    let lat = read_json(&robot_out.join("latency-zenoh.json"));
    assert!(lat["histograms"]["section_to_policy_zenoh"]["count"].as_u64() > Some(0));
    read_json(&robot_out.join("link-zenoh.json"))
}

#[test]
fn section_to_policy_over_zenoh_is_measured_beside_the_local_path_in_one_realtime_run() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = temp_dir("zenoh-latency");
    // 20 s by default; CB_ZENOH_LATENCY_S=120 for the figures of docs/SCALING.md.
    let secs = std::env::var("CB_ZENOH_LATENCY_S").unwrap_or_else(|_| "20".into());
    for (name, place) in [
        ("loopback, plain TCP", Placement::Loopback),
        (
            "two namespaces, mutual TLS",
            Placement::Namespaces(Namespaces::new("l")),
        ),
    ] {
        let link = latency_run(&dir.join(name.split(',').next().unwrap()), &place, &secs);
        eprintln!("link report ({name}): {link:#}");
        let zenoh = &link["section_to_policy_link"];
        let local = &link["section_to_policy_local"];
        let n = |v: &serde_json::Value| v["n"].as_u64().unwrap_or(0);
        // 20 s of stepping: about 13 sections, each answered by both learners.
        assert!(n(zenoh) >= 5 && n(local) >= 5, "{name}: {link}");
        let us = |v: &serde_json::Value, k: &str| v[k].as_f64().unwrap();
        eprintln!(
            "section→policy, realtime, {name}: local p50 {:.0} µs p99 {:.0} µs; over Zenoh p50 {:.0} µs p99 {:.0} µs ({} / {} sections)",
            us(local, "p50_us"),
            us(local, "p99_us"),
            us(zenoh, "p50_us"),
            us(zenoh, "p99_us"),
            n(local),
            n(zenoh)
        );
        // Generous bounds only: both paths answer well inside a section (~0.6 s).
        assert!(us(zenoh, "p50_us") < 100_000.0, "{name}: {link}");
        assert!(us(local, "p50_us") < 100_000.0, "{name}: {link}");
        // The genuine peer only: nothing refused at the door.
        assert_eq!(link["refused_connections"], 0, "{name}: {link}");
        assert_eq!(link["foreign_peers"], 0, "{name}: {link}");
    }
}

#[test]
fn a_cut_link_leaves_the_robot_stepping_on_nominal_and_the_robot_side_reports_it() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = temp_dir("zenoh-cut");
    let port = free_tcp_port();
    let (robot_file, ws_file) = split_files(&dir, port, "realtime");
    // A long run: the cut comes first.
    let mut ws = cb_runtime::LaunchFile::load(&ws_file).unwrap();
    ws.member_mut("learner")
        .unwrap()
        .set_arg("--trials", "1000");
    ws.write(&ws_file).unwrap();
    let (robot_out, ws_out) = (dir.join("robot"), dir.join("workstation"));
    let (robot_group, ws_group) = (unique_group("zcutrobot"), unique_group("zcutws"));
    let mut ws = launch(&ws_file, &ws_group, &ws_out, &[]);
    let robot = launch(&robot_file, &robot_group, &robot_out, &["--duration", "60"]);
    let ws_pids = member_pids(&ws_out.join("state"), &ws_group, 2, Duration::from_secs(60));
    assert!(
        wait_members_alive(
            &robot_group,
            &robot_out.join("state"),
            4,
            Duration::from_secs(60)
        ),
        "the robot group never came up"
    );
    // Some sections answered from afar first.
    std::thread::sleep(Duration::from_secs(6));
    // The cut: the workstation's bridge dies without a word, then the rest of its group.
    // SAFETY: plain kills of processes this test started.
    unsafe { libc::kill(pid_of(&ws_pids, "zenoh"), libc::SIGKILL) };
    let cut = Instant::now();
    unsafe { libc::kill(ws.id() as i32, libc::SIGKILL) };
    unsafe { libc::kill(pid_of(&ws_pids, "learner"), libc::SIGKILL) };
    let _ = ws.wait();
    // What the dead workstation group left in shared memory: `cb stop` clears it.
    let _ = run(cb(&["stop", "--group", &ws_group]).env("CB_STATE_DIR", ws_out.join("state")));
    // The robot steps on: read its sections from its shared memory after the cut.
    std::thread::sleep(Duration::from_secs(2));
    let o = run(cb(&[
        "topic",
        "echo",
        "--group",
        &robot_group,
        "section",
        "--count",
        "6",
    ])
    .env("CB_STATE_DIR", robot_out.join("state")));
    assert!(
        o.status.success(),
        "the robot's sections stopped after the cut"
    );
    let sections: Vec<serde_json::Value> = String::from_utf8_lossy(&o.stdout)
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect();
    assert_eq!(sections.len(), 6);
    assert!(cut.elapsed() < Duration::from_secs(30));
    // Not fallen, and from the third section after the cut on the nominal amplitude
    // (a_step_nominal_deg = 0 in assets/params/stepping.toml): the far policy expired.
    for s in &sections {
        assert_eq!(s["fallen"], 0, "the robot fell after the cut: {s}");
    }
    for s in &sections[2..] {
        assert_eq!(s["u"].as_f64(), Some(0.0), "not on nominal: {s}");
    }
    // The robot's group is still running, and says the link went.
    let o = run(cb(&["status", "--group", &robot_group, "--json"])
        .env("CB_STATE_DIR", robot_out.join("state")));
    let st: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap_or_default();
    let alive = st[0]["members"]
        .as_array()
        .map_or(0, |m| m.iter().filter(|m| m["alive"] == true).count());
    assert_eq!(alive, 4, "{st}");
    let o =
        run(cb(&["stop", "--group", &robot_group]).env("CB_STATE_DIR", robot_out.join("state")));
    assert!(o.status.success());
    let (robot_ok, robot_err) = finish(robot, Duration::from_secs(30), "the robot group");
    assert!(robot_ok, "{robot_err}");
    assert!(
        robot_err.contains("peer `workstation` lost"),
        "the robot side did not report the cut: {robot_err}"
    );
    let link = read_json(&robot_out.join("link-zenoh.json"));
    assert!(
        link["events"]
            .as_array()
            .unwrap()
            .iter()
            .any(|e| e["what"] == "lost" && e["peer"] == "workstation"),
        "{link}"
    );
    assert!(link["received"]["policy"].as_u64().unwrap() > 0, "{link}");
}

#[test]
fn a_hard_topic_is_refused_with_the_reason_and_the_group_does_not_start() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let o = run(Command::new(bin("cb-zenoh"))
        .args(["--export", "sensor", "--listen", "tcp/127.0.0.1:0"])
        .env("CB_GROUP", unique_group("zhard")));
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("`sensor` is a hard-loop topic") && err.contains("stays on one host"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
}
