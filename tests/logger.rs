//! The MCAP logger against real groups: what it writes decodes to what was published, it
//! keeps up with a lockstep group at full speed, a SIGKILL loses only the open chunk, and a
//! bad output path stops the logger, not the group.

use cb_integration_tests::*;
use cb_runtime::ipc::{default_prefix, GroupContext};
use cb_shm_types::*;
use mcap::read::{MessageStream, Options, Summary};
use std::collections::BTreeMap;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// `cb-logger` as a member of `group`, writing `out`.
fn spawn_logger(group: &str, out: &std::path::Path, extra: &[&str]) -> Child {
    Command::new(bin("cb-logger"))
        .args(["--out", out.to_str().unwrap()])
        .args(extra)
        .env("CB_GROUP", group)
        .env("CB_MEMBER", "logger")
        .env("CB_IOX_PREFIX", default_prefix(group))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn cb-logger")
}

/// Waits for the logger's first heartbeat: from then on it is subscribed to every topic.
fn wait_ready(ctx: &GroupContext) {
    let mut hb = ctx.subscriber::<Heartbeat>(64).unwrap();
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(20) {
        if let Ok(Some(h)) = hb.receive() {
            if decode_name(&h.member) == "logger" {
                return;
            }
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    panic!("the logger sent no heartbeat within 20 s");
}

fn sigterm_and_wait(mut child: Child, sig: i32) -> std::process::Output {
    // SAFETY: plain kill(2) on our own child.
    unsafe { libc::kill(child.id() as i32, sig) };
    let t0 = Instant::now();
    while child.try_wait().unwrap().is_none() {
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "logger did not exit"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    let o = child.wait_with_output().unwrap();
    eprintln!("--- logger stderr\n{}", String::from_utf8_lossy(&o.stderr));
    o
}

fn sensor(k: u64) -> SensorState {
    let mut s = SensorState::zeroed();
    s.header = Header {
        tick: k,
        stamp_ns: 1_000_000_000 + k * 1_000_000,
        seq: k,
    };
    s.time_s = k as f64 * 1e-3;
    for i in 0..N_JOINTS {
        s.joint_pos[i] = (k as f64 * 0.001 * (i + 1) as f64).sin() / 3.0;
        s.joint_vel[i] = -(k as f64) / 7.0 + i as f64;
        s.joint_torque[i] = 1e-9 * k as f64 - 40.0;
    }
    s.base_rpy = [0.01 * k as f64, -0.2, 1.0 / (k as f64 + 1.0)];
    s.foot_cop = [[k as f64, 0.5], [f64::MAX, -1e-300]];
    s.flags = (k % 7) as u32;
    s.rejected_commands = u64::MAX - k;
    s
}

fn command(k: u64) -> JointCommand {
    let mut c = JointCommand::zeroed();
    c.header = Header {
        tick: k,
        stamp_ns: 1_000_000_000 + k * 1_000_000 + 5_000,
        seq: k,
    };
    c.sensor_stamp_ns = 1_000_000_000 + k * 1_000_000;
    for i in 0..N_JOINTS {
        c.torque[i] = (k as f64 + i as f64).cos() * 60.0;
    }
    c.mode = (k % 2) as u32;
    c
}

/// Messages of `topic` in a finished or unfinished file, as (seq, data) in file order.
fn messages_of(buf: &[u8], topic: &str) -> Vec<(u32, Vec<u8>)> {
    MessageStream::new_with_options(buf, Options::IgnoreEndMagic.into())
        .unwrap()
        .map_while(Result::ok)
        .filter(|m| m.channel.topic == topic)
        .map(|m| (m.sequence, m.data.into_owned()))
        .collect()
}

fn header_of(data: &[u8]) -> Header {
    let v: serde_json::Value = serde_json::from_slice(data).unwrap();
    Header {
        tick: v["header"]["tick"].as_u64().unwrap(),
        stamp_ns: v["header"]["stamp_ns"].as_u64().unwrap(),
        seq: v["header"]["seq"].as_u64().unwrap(),
    }
}

#[test]
fn every_logged_message_decodes_to_the_value_published() {
    let dir = temp_dir("logrt");
    let group = unique_group("logrt");
    let out = dir.join("a.mcap");
    let logger = spawn_logger(&group, &out, &[]);
    let ctx = GroupContext::new(&group, "producer", &default_prefix(&group)).unwrap();
    wait_ready(&ctx);
    let mut sp = ctx.publisher::<SensorState>().unwrap();
    let mut cp = ctx.publisher::<JointCommand>().unwrap();
    let mut lp = ctx.publisher::<LoopStats>().unwrap();
    const N: u64 = 3000;
    for k in 1..=N {
        sp.publish_raw(sensor(k)).unwrap();
        cp.publish_raw(command(k)).unwrap();
        if k % 100 == 0 {
            let mut l = LoopStats::zeroed();
            l.header.seq = k / 100;
            l.member = encode_name("producer-ü");
            l.wakeup_ns = [k, 2 * k, 3 * k, u64::MAX];
            lp.publish_raw(l).unwrap();
        }
        if k % 500 == 0 {
            std::thread::sleep(Duration::from_millis(20));
        }
    }
    std::thread::sleep(Duration::from_millis(300));
    let o = sigterm_and_wait(logger, libc::SIGTERM);
    assert!(o.status.success(), "the logger failed on SIGTERM");

    let buf = std::fs::read(&out).unwrap();
    let summary = Summary::read(&buf)
        .unwrap()
        .expect("a finished file has a summary");
    let stats = summary.stats.as_ref().unwrap();
    assert!(stats.chunk_count >= 1);
    for ch in summary.channels.values() {
        assert_eq!(ch.message_encoding, "json");
        assert_eq!(ch.schema.as_ref().unwrap().encoding, "jsonschema");
    }
    let (sf, ssize) = describe::fields_of(SensorState::TYPE_NAME).unwrap();
    let sensors = messages_of(&buf, &format!("cb/{group}/sensor"));
    assert_eq!(
        sensors.len() as u64,
        N,
        "every sensor sample is in the file"
    );
    for (i, (_, data)) in sensors.iter().enumerate() {
        let back = cb_logger::json::decode(data, sf, ssize).unwrap();
        let want = sensor(i as u64 + 1);
        assert_eq!(
            back,
            describe::as_bytes(&want),
            "sensor sample {} differs",
            i + 1
        );
    }
    let (cf, csize) = describe::fields_of(JointCommand::TYPE_NAME).unwrap();
    let commands = messages_of(&buf, &format!("cb/{group}/command"));
    assert_eq!(commands.len() as u64, N);
    for (i, (_, data)) in commands.iter().enumerate() {
        let back = cb_logger::json::decode(data, cf, csize).unwrap();
        assert_eq!(back, describe::as_bytes(&command(i as u64 + 1)));
    }
    let stats_msgs = messages_of(&buf, &format!("cb/{group}/loop_stats"));
    assert_eq!(stats_msgs.len() as u64, N / 100);
    let v: serde_json::Value = serde_json::from_slice(&stats_msgs[4].1).unwrap();
    assert_eq!(v["member"], "producer-ü");
    assert_eq!(v["wakeup_ns"][3], u64::MAX);
    // Foxglove's shapes, one per sensor sample, and the robot model for its URDF layer.
    let poses = messages_of(&buf, &format!("cb/{group}/base_pose"));
    assert_eq!(poses.len() as u64, N);
    let p: serde_json::Value = serde_json::from_slice(&poses[9].1).unwrap();
    let q = &p["rotation"];
    let norm: f64 = ["x", "y", "z", "w"]
        .iter()
        .map(|k| q[k].as_f64().unwrap().powi(2))
        .sum();
    assert!((norm - 1.0).abs() < 1e-9);
    assert_eq!(
        messages_of(&buf, &format!("cb/{group}/joint_states")).len() as u64,
        N
    );
    let names: Vec<&str> = summary
        .attachment_indexes
        .iter()
        .map(|a| a.name.as_str())
        .collect();
    assert!(names.contains(&"cb_biped.urdf"), "{names:?}");
    let info = cb(&["log", "info", out.to_str().unwrap(), "--json"])
        .output()
        .unwrap();
    let info: serde_json::Value = serde_json::from_slice(&info.stdout).unwrap();
    assert_eq!(info["finished"], true);
    assert_eq!(info["missed"], 0);
    assert_eq!(info["topics"][format!("cb/{group}/sensor")]["messages"], N);
    assert_eq!(info["metadata"]["cb.run"]["group"], group.as_str());
    assert!(
        info["metadata"]["cb.run"]["git_revision"]
            .as_str()
            .unwrap()
            .len()
            >= 7
    );

    // An independent reader: the Python `mcap` package (installed by .ci/run) decodes the file
    // and checks each JSON message against its channel's JSON Schema's required fields.
    let script = repo_root().join("tests/python/check_mcap.py");
    match Command::new("python3").arg(&script).arg(&out).output() {
        Ok(o) if o.status.success() => {
            let text = String::from_utf8_lossy(&o.stdout);
            eprintln!("{text}");
            assert!(text.contains(&format!("cb/{group}/sensor {N}")), "{text}");
        }
        Ok(o) if String::from_utf8_lossy(&o.stderr).contains("No module named 'mcap'") => {
            eprintln!("NOTE: python package `mcap` not installed: independent reader check not run (pip install mcap)");
        }
        Ok(o) => panic!(
            "python mcap reader failed:\n{}\n{}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        ),
        Err(e) => eprintln!("NOTE: no python3 ({e}): independent reader check not run"),
    }
}

#[test]
fn a_lockstep_group_at_full_speed_is_logged_without_a_gap() {
    let run = logged_lockstep_run("logls", 60.0, None, None);
    let (group, file, info) = (&run.group, &run.file, &run.info);
    eprintln!("{info:#}");
    assert_eq!(info["missed"], 0, "the logger lost samples");
    let buf = std::fs::read(file).unwrap();
    let mut counts = BTreeMap::new();
    for topic in ["sensor", "command", "oscillator"] {
        let msgs = messages_of(&buf, &format!("cb/{group}/{topic}"));
        let heads: Vec<Header> = msgs.iter().map(|(_, d)| header_of(d)).collect();
        // One publisher per topic: seq runs 1, 2, 3, ... with no gap; ticks never go back.
        for (i, h) in heads.iter().enumerate() {
            assert_eq!(h.seq, i as u64 + 1, "{topic}: seq gap at message {i}");
        }
        for w in heads.windows(2) {
            assert!(
                w[1].tick >= w[0].tick && w[1].tick <= w[0].tick + 1,
                "{topic}: tick jump {} -> {}",
                w[0].tick,
                w[1].tick
            );
        }
        counts.insert(topic, (heads.len(), heads.last().map_or(0, |h| h.tick)));
    }
    eprintln!("{counts:?}");
    // 60 s of robot time at 1 kHz: every tick's state and command.
    assert!(counts["sensor"].1 >= 60_000, "{counts:?}");
    assert!(counts["command"].0 >= 60_000, "{counts:?}");
}

#[test]
fn a_killed_logger_keeps_every_flushed_chunk_and_recover_makes_it_whole() {
    let dir = temp_dir("logkill");
    let group = unique_group("logkill");
    let out = dir.join("killed.mcap");
    let logger = spawn_logger(&group, &out, &["--flush-ms", "200"]);
    let ctx = GroupContext::new(&group, "producer", &default_prefix(&group)).unwrap();
    wait_ready(&ctx);
    let mut sp = ctx.publisher::<SensorState>().unwrap();
    // ~2 kHz for 2 s, then the kill, then a little more nobody logs.
    let t0 = Instant::now();
    let mut k = 0u64;
    let mut published_at = Vec::new();
    while t0.elapsed() < Duration::from_millis(2000) {
        k += 1;
        sp.publish_raw(sensor(k)).unwrap();
        published_at.push(t0.elapsed());
        std::thread::sleep(Duration::from_micros(500));
    }
    let killed_at = t0.elapsed();
    let o = sigterm_and_wait(logger, libc::SIGKILL);
    assert!(!o.status.success());
    let info = cb(&["log", "info", out.to_str().unwrap(), "--json"])
        .output()
        .unwrap();
    let info: serde_json::Value = serde_json::from_slice(&info.stdout).unwrap();
    assert_eq!(
        info["finished"], false,
        "a killed logger cannot have finished its file"
    );
    let buf = std::fs::read(&out).unwrap();
    let linear = messages_of(&buf, &format!("cb/{group}/sensor")).len();
    // Chunks close every 200 ms: what was published more than 200 ms (plus scheduling slack)
    // before the kill is in a closed chunk.
    let safe = published_at
        .iter()
        .filter(|t| **t + Duration::from_millis(450) < killed_at)
        .count();
    assert!(
        linear >= safe,
        "linear reader got {linear}, published >= {safe} before the last flush"
    );

    let fixed = dir.join("fixed.mcap");
    let o = run(cb(&[
        "log",
        "recover",
        out.to_str().unwrap(),
        fixed.to_str().unwrap(),
    ]));
    assert!(o.status.success());
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("kept"), "{stdout}");
    let fbuf = std::fs::read(&fixed).unwrap();
    assert!(
        Summary::read(&fbuf).unwrap().is_some(),
        "the recovered file is indexed"
    );
    let rec = messages_of(&fbuf, &format!("cb/{group}/sensor"));
    assert_eq!(rec.len(), linear, "recover keeps every readable message");
    for (i, (_, d)) in rec.iter().enumerate() {
        assert_eq!(
            header_of(d).seq,
            i as u64 + 1,
            "recovered stream has a gap at {i}"
        );
    }
    let info = cb(&["log", "info", fixed.to_str().unwrap(), "--json"])
        .output()
        .unwrap();
    let info: serde_json::Value = serde_json::from_slice(&info.stdout).unwrap();
    assert_eq!(info["finished"], true);
    assert!(info["attachments"]
        .as_array()
        .unwrap()
        .iter()
        .any(|a| a == "cb_biped.urdf"));
    // Recovering onto an existing file is refused, not an overwrite.
    let o = run(cb(&[
        "log",
        "recover",
        out.to_str().unwrap(),
        fixed.to_str().unwrap(),
    ]));
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("exists"));
}

#[test]
fn an_unwritable_path_or_a_full_disk_stops_the_logger_not_the_group() {
    let dir = temp_dir("logfull");
    let group = unique_group("logfull");
    // A realtime ping pair for 6 s, with an optional logger member writing to a full disk.
    let lf = ping_launch(&dir, &group, "realtime", &["--ticks", "6000"]);
    let mut txt = std::fs::read_to_string(&lf).unwrap();
    txt.push_str(&format!(
        "\n[[member]]\nname = \"logger\"\nbinary = \"{}\"\nargs = [\"--out\", \"/dev/full\"]\noptional = true\n",
        bin("cb-logger").display()
    ));
    std::fs::write(&lf, txt).unwrap();
    let state_dir = dir.join("state");
    let out = dir.join("run");
    let sup = cb(&[
        "launch",
        lf.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ])
    .env("CB_STATE_DIR", &state_dir)
    .stdout(Stdio::piped())
    .stderr(Stdio::piped())
    .spawn()
    .unwrap();
    // Wait for the group's services, then try to attach with bad outputs.
    assert!(
        wait_members_alive(&group, &state_dir, 2, Duration::from_secs(20)),
        "the group never came up"
    );
    let o = run(cb(&[
        "log",
        "--group",
        &group,
        "--out",
        "/nonexistent-dir/x.mcap",
        "--duration",
        "1",
    ])
    .env("CB_STATE_DIR", &state_dir));
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("cannot create /nonexistent-dir/x.mcap"));
    let o = run(cb(&[
        "log",
        "--group",
        &group,
        "--out",
        "/dev/full",
        "--duration",
        "2",
    ])
    .env("CB_STATE_DIR", &state_dir));
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("No space left on device"),
        "a full disk is named"
    );
    let o = run(cb(&[
        "log",
        "--group",
        "no-such-group-here",
        "--duration",
        "1",
    ]));
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("is not running"));
    let o = sup.wait_with_output().unwrap();
    eprintln!("{}", String::from_utf8_lossy(&o.stdout));
    assert!(o.status.success(), "the group must run to its end");
    let s = read_json(&out.join("summary.json"));
    assert_eq!(s["status"], "ok");
    assert_eq!(s["members"]["ticker"]["exit"], "exit code 0");
    assert!(
        s["members"]["logger"]["exit"]
            .as_str()
            .unwrap_or("")
            .contains("exit code 1"),
        "{}",
        s["members"]["logger"]
    );
    // The ticker's echoes kept coming: nothing stopped the pair.
    assert!(shm_files(&format!("cb_{group}_")).is_empty());
}

/// A finished run of `assets/launch/stepping-logged.toml`.
struct LoggedRun {
    /// Its group.
    group: String,
    /// The supervisor's stderr (the members' lines).
    stderr: String,
    /// The log file.
    file: std::path::PathBuf,
    /// `cb log info --json` of the file.
    info: serde_json::Value,
}

/// Runs `assets/launch/stepping-logged.toml` (lockstep, full speed) for `robot_s` of robot
/// time; with `stopped`, the logger member is stopped (SIGSTOP) that long a second into the
/// run. `stall_ms` sets the sim's `CB_PACING_STALL_MS` (its default, 1 s, when `None`). Checks
/// that the run ended ok at its robot time with a finished file and no shared memory left.
fn logged_lockstep_run(
    tag: &str,
    robot_s: f64,
    stopped: Option<Duration>,
    stall_ms: Option<u64>,
) -> LoggedRun {
    let dir = temp_dir(tag);
    let group = unique_group(tag);
    let out = dir.join("run");
    let state_dir = dir.join("state");
    let sup = cb(&[
        "launch",
        "assets/launch/stepping-logged.toml",
        "--duration",
        &robot_s.to_string(),
        "--group",
        &group,
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ])
    .env("CB_STATE_DIR", &state_dir)
    .envs(stall_ms.map(|ms| ("CB_PACING_STALL_MS", ms.to_string())))
    .stdout(Stdio::piped())
    .stderr(Stdio::piped())
    .spawn()
    .unwrap();
    if let Some(stopped) = stopped {
        let logger = pid_of(
            &member_pids(&state_dir, &group, 3, Duration::from_secs(20)),
            "logger",
        );
        std::thread::sleep(Duration::from_secs(1));
        // SAFETY: plain kill(2) on a member of our own group.
        assert_eq!(unsafe { libc::kill(logger, libc::SIGSTOP) }, 0);
        std::thread::sleep(stopped);
        // SAFETY: as above.
        assert_eq!(unsafe { libc::kill(logger, libc::SIGCONT) }, 0);
    }
    let o = sup.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
    eprintln!("{stderr}");
    assert!(o.status.success(), "cb launch failed");
    let s = read_json(&out.join("summary.json"));
    assert_eq!(s["status"], "ok", "{s}");
    assert!(
        (s["sim_seconds"].as_f64().unwrap_or(0.0) - robot_s).abs() < 0.01,
        "the run did not reach its robot time: {s}"
    );
    let file = out.join("log.mcap");
    let info = cb(&["log", "info", file.to_str().unwrap(), "--json"])
        .output()
        .unwrap();
    let info: serde_json::Value = serde_json::from_slice(&info.stdout).unwrap();
    assert_eq!(info["finished"], true);
    assert!(shm_files(&format!("cb_{group}_")).is_empty());
    LoggedRun {
        group,
        stderr,
        file,
        info,
    }
}

/// The sim's closing pacing figures, from its line `[sim] paced by the recorders: waited at N
/// ticks, T s in all; gave up on M`: (N, M); (0, 0) without the line.
fn pacing_counts(stderr: &str) -> (u64, u64) {
    let Some(line) = stderr
        .lines()
        .find(|l| l.contains("paced by the recorders"))
    else {
        return (0, 0);
    };
    let words: Vec<&str> = line.split_whitespace().collect();
    let after = |w: &str| -> u64 {
        let i = words.iter().position(|x| *x == w).expect(line);
        words[i + 1].trim_end_matches(',').parse().expect(line)
    };
    (after("at"), after("on"))
}

#[test]
fn a_lockstep_run_waits_for_a_stopped_logger_and_the_log_loses_nothing() {
    // Stopped for 3 s with a 60 s stall limit: at any lockstep speed above 0.35x real time the
    // sim gets more than 1024 ticks ahead of it and must wait; without pacing the 4096-sample
    // buffers would overflow at any speed above 1.4x.
    let LoggedRun { stderr, info, .. } =
        logged_lockstep_run("logstop", 20.0, Some(Duration::from_secs(3)), Some(60_000));
    let (waits, given_up) = pacing_counts(&stderr);
    assert!(waits > 0, "the sim never waited for the stopped logger");
    assert_eq!(
        given_up, 0,
        "a logger stopped 3 s was given up under a 60 s limit"
    );
    assert_eq!(info["missed"], 0, "the logger lost samples: {info:#}");
    assert!(
        info["topics"]
            .as_object()
            .unwrap()
            .iter()
            .any(|(t, v)| t.ends_with("/sensor") && v["messages"].as_u64() >= Some(20_000)),
        "{info:#}"
    );
}

#[test]
fn a_logger_silent_past_the_stall_limit_is_given_up_and_the_run_goes_on() {
    // The default stall limit, 1 s; stopped for 3 s.
    let LoggedRun { stderr, info, .. } =
        logged_lockstep_run("loggone", 20.0, Some(Duration::from_secs(3)), None);
    assert!(
        stderr.contains("no longer waited for"),
        "the sim did not give the logger up"
    );
    let (waits, given_up) = pacing_counts(&stderr);
    assert!(
        waits > 0 && given_up >= 1,
        "waits {waits}, given up {given_up}"
    );
    // The resumed logger records on and counts what it lost while stopped.
    assert!(info["messages"].as_u64().unwrap_or(0) > 20_000, "{info:#}");
}

#[test]
fn a_malformed_stall_limit_is_a_clear_error_of_the_lockstep_sim() {
    let group = unique_group("badstall");
    let o = Command::new(bin("cb-sim"))
        .env("CB_GROUP", &group)
        .env("CB_MEMBER", "sim")
        .env("CB_MODE", "lockstep")
        .env("CB_DURATION_S", "0.01")
        .env("CB_IOX_PREFIX", default_prefix(&group))
        .env("CB_PACING_STALL_MS", "soon")
        .output()
        .expect("spawn cb-sim");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success(),
        "cb-sim accepted CB_PACING_STALL_MS=soon"
    );
    assert!(
        err.contains("CB_PACING_STALL_MS") && err.contains("soon") && !err.contains("panicked"),
        "{err}"
    );
    assert!(shm_files(&format!("cb_{group}_")).is_empty());
}
