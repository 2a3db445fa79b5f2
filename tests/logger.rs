//! The MCAP logger against real groups: what it writes decodes to what was published, it
//! keeps up with a lockstep group at full speed, a SIGKILL loses only the open chunk, and a
//! bad output path stops the logger, not the group.

use cb_integration_tests::*;
use cb_runtime::ipc::{Domain, GroupContext};
use cb_shm_types::*;
use mcap::read::{MessageStream, Options, Summary};
use std::collections::BTreeMap;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// `cb-logger` as a member of `group`, writing `out`.
fn spawn_logger(group: &str, d: &Domain, out: &std::path::Path, extra: &[&str]) -> Child {
    spawn_logger_as(group, d, out, extra, "logger")
}

/// `cb-logger` as member `member` of `group`, writing `out`.
fn spawn_logger_as(
    group: &str,
    d: &Domain,
    out: &std::path::Path,
    extra: &[&str],
    member: &str,
) -> Child {
    Command::new(bin("cb-logger"))
        .args(["--out", out.to_str().unwrap()])
        .args(extra)
        .env("CB_GROUP", group)
        .env("CB_MEMBER", member)
        .envs(domain_env(d))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn cb-logger")
}

/// Waits for the first heartbeat of every logger named in `members`: from then on each is
/// subscribed to every topic.
fn wait_ready_all(ctx: &GroupContext, members: &[&str]) {
    let mut hb = ctx.subscriber::<Heartbeat>(64).unwrap();
    let mut waiting: Vec<&str> = members.to_vec();
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(20) {
        if let Ok(Some(h)) = hb.receive() {
            let name = decode_name(&h.member);
            waiting.retain(|m| *m != name);
            if waiting.is_empty() {
                return;
            }
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    panic!("no heartbeat within 20 s from {waiting:?}");
}

/// Waits for the logger's first heartbeat.
fn wait_ready(ctx: &GroupContext) {
    wait_ready_all(ctx, &["logger"]);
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

/// The header of a logged payload message, CDR (the default) or JSON.
fn header_of(data: &[u8]) -> Header {
    if data.starts_with(&[0, 1, 0, 0]) {
        let w = |i: usize| u64::from_le_bytes(data[4 + 8 * i..12 + 8 * i].try_into().unwrap());
        return Header {
            tick: w(0),
            stamp_ns: w(1),
            seq: w(2),
        };
    }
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
    let out_json = dir.join("a.json.mcap");
    // Two loggers of the same samples: the default encoding (CDR) and JSON.
    let d = scratch_domain(&group);
    let logger = spawn_logger(&group, &d, &out, &[]);
    let logger_json = spawn_logger_as(
        &group,
        &d,
        &out_json,
        &["--encoding", "json"],
        "logger-json",
    );
    let ctx = GroupContext::new(&group, "producer", &d).unwrap();
    wait_ready_all(&ctx, &["logger", "logger-json"]);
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
    let o = sigterm_and_wait(logger_json, libc::SIGTERM);
    assert!(o.status.success(), "the JSON logger failed on SIGTERM");

    let buf = std::fs::read(&out).unwrap();
    let buf_json = std::fs::read(&out_json).unwrap();
    let summary = Summary::read(&buf)
        .unwrap()
        .expect("a finished file has a summary");
    let stats = summary.stats.as_ref().unwrap();
    assert!(stats.chunk_count >= 1);
    for ch in summary.channels.values() {
        assert_eq!(ch.message_encoding, "cdr");
        assert_eq!(ch.schema.as_ref().unwrap().encoding, "ros2msg");
    }
    assert_eq!(
        summary
            .channels
            .values()
            .find(|c| c.topic.ends_with("/sensor"))
            .unwrap()
            .schema
            .as_ref()
            .unwrap()
            .name,
        "cb_msgs/msg/SensorState"
    );
    let (sf, ssize) = describe::fields_of(SensorState::TYPE_NAME).unwrap();
    let sensors = messages_of(&buf, &format!("cb/{group}/sensor"));
    assert_eq!(
        sensors.len() as u64,
        N,
        "every sensor sample is in the file"
    );
    for (i, (_, data)) in sensors.iter().enumerate() {
        let back = cb_logger::cdr::decode(data, sf, ssize).unwrap();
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
        let back = cb_logger::cdr::decode(data, cf, csize).unwrap();
        assert_eq!(back, describe::as_bytes(&command(i as u64 + 1)));
    }
    let stats_msgs = messages_of(&buf, &format!("cb/{group}/loop_stats"));
    assert_eq!(stats_msgs.len() as u64, N / 100);
    let (lf, lsize) = describe::fields_of(LoopStats::TYPE_NAME).unwrap();
    let l: LoopStats =
        describe::from_bytes(&cb_logger::cdr::decode(&stats_msgs[4].1, lf, lsize).unwrap())
            .unwrap();
    assert_eq!(decode_name(&l.member), "producer-ü");
    assert_eq!(l.wakeup_ns[3], u64::MAX);
    // The JSON log of the same samples decodes to the same values.
    let json_sensors = messages_of(&buf_json, &format!("cb/{group}/sensor"));
    assert_eq!(json_sensors.len() as u64, N);
    for (i, (_, data)) in json_sensors.iter().enumerate().step_by(97) {
        let back = cb_logger::json::decode(data, sf, ssize).unwrap();
        assert_eq!(back, describe::as_bytes(&sensor(i as u64 + 1)));
    }
    // The robot model channels: the URDF once, every link's transform and the joints per
    // sensor sample, on the robot's time (tick x 1 ms).
    assert_eq!(messages_of(&buf, "/robot_description").len(), 1);
    assert_eq!(messages_of(&buf, "/tf").len() as u64, N);
    let tf = messages_of(&buf_json, "/tf");
    assert_eq!(tf.len() as u64, N);
    let t: serde_json::Value = serde_json::from_slice(&tf[9].1).unwrap();
    let ts = t["transforms"].as_array().unwrap();
    assert_eq!(ts.len(), 11, "world -> torso and one per joint");
    assert_eq!(ts[0]["header"]["frame_id"], "world");
    assert_eq!(ts[0]["child_frame_id"], "torso");
    assert_eq!(
        ts[0]["header"]["stamp"]["nanosec"], 10_000_000,
        "tick 10 is 10 ms"
    );
    for tr in ts {
        let q = &tr["transform"]["rotation"];
        let norm: f64 = ["x", "y", "z", "w"]
            .iter()
            .map(|k| q[k].as_f64().unwrap().powi(2))
            .sum();
        assert!((norm - 1.0).abs() < 1e-9);
    }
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

    // Independent readers (installed by .ci/run): the Python `mcap` package checks each JSON
    // message against its channel's JSON Schema's required fields; with `mcap-ros2-support` it
    // decodes every CDR message from its ros2msg schema alone and compares it, field by field,
    // with the JSON message of the same sample.
    let script = repo_root().join("tests/python/check_mcap.py");
    match Command::new("python3").arg(&script).arg(&out_json).output() {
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
    let script = repo_root().join("tests/python/check_cdr.py");
    match Command::new("python3")
        .arg(&script)
        .arg(&out)
        .arg(&out_json)
        .arg("/health,/recorder")
        .output()
    {
        Ok(o) if o.status.success() => {
            let text = String::from_utf8_lossy(&o.stdout);
            eprintln!("{text}");
            assert!(text.contains(&format!("cb/{group}/sensor {N}")), "{text}");
            assert!(text.contains(&format!("/tf {N}")), "{text}");
        }
        Ok(o) if String::from_utf8_lossy(&o.stderr).contains("No module named") => {
            eprintln!("NOTE: python packages `mcap`, `mcap-ros2-support` not installed: the CDR check did not run");
        }
        Ok(o) => panic!(
            "the CDR check failed:\n{}\n{}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        ),
        Err(e) => eprintln!("NOTE: no python3 ({e}): the CDR check did not run"),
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
    let d = scratch_domain(&group);
    let logger = spawn_logger(&group, &d, &out, &["--flush-ms", "200"]);
    let ctx = GroupContext::new(&group, "producer", &d).unwrap();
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
    let mut ping = ping_group(&group, "realtime", &["--ticks", "6000"]);
    let mut logger = cb_runtime::MemberSpec::new("logger", "cb-logger").unwrap();
    logger.binary = bin("cb-logger").display().to_string();
    logger.set_arg("--out", "/dev/full");
    logger.optional = true;
    ping.add_member(logger).unwrap();
    let lf = dir.join(format!("{group}.toml"));
    ping.write(&lf).unwrap();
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
    assert!(group_shm_files(&group).is_empty());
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
/// run. `stall_ms` sets the sim's `pacing_stall_ms` (its default, 5 s, when `None`). Checks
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
    let mut logged = shipped_launch("stepping-logged.toml");
    logged.member_mut("sim").unwrap().pacing_stall_ms = stall_ms;
    let file = dir.join("logged.toml");
    logged.write(&file).unwrap();
    let sup = cb(&[
        "launch",
        file.to_str().unwrap(),
        "--duration",
        &robot_s.to_string(),
        "--group",
        &group,
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ])
    .env("CB_STATE_DIR", &state_dir)
    .stdout(Stdio::piped())
    .stderr(Stdio::piped())
    .spawn()
    .unwrap();
    if let Some(stopped) = stopped {
        let logger = pid_of(
            &member_pids(&state_dir, &group, 3, Duration::from_secs(20)),
            "logger",
        );
        // Once the whole group is up (the run is under way), not after a fixed delay: a fast
        // machine runs the 20 s of robot time in about 2 s.
        assert!(
            wait_members_alive(&group, &state_dir, 3, Duration::from_secs(20)),
            "the group never came up"
        );
        // SAFETY: plain kill(2) on a member of our own group.
        let signal = |sig| unsafe { libc::kill(logger, sig) } == 0;
        let failed = if !signal(libc::SIGSTOP) {
            Some("stopped")
        } else {
            std::thread::sleep(stopped);
            (!signal(libc::SIGCONT)).then_some("resumed")
        };
        if let Some(what) = failed {
            let o = sup.wait_with_output().unwrap();
            panic!(
                "the logger (pid {logger}) was gone before it could be {what}: {}",
                String::from_utf8_lossy(&o.stderr)
            );
        }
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
    assert!(group_shm_files(&group).is_empty());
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
    // A stall limit of 1 s (the default is 5 s); stopped for 3 s. Once the sim gives the
    // logger up it runs at full speed, so the run is long enough in robot time (90 s) to
    // outlast the stop on a fast machine (20 s of robot time take about 2 s there).
    let LoggedRun { stderr, info, .. } =
        logged_lockstep_run("loggone", 90.0, Some(Duration::from_secs(3)), Some(1_000));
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
    let d = scratch_domain(&group);
    let o = Command::new(bin("cb-sim"))
        .env("CB_GROUP", &group)
        .env("CB_MEMBER", "sim")
        .env("CB_MODE", "lockstep")
        .env("CB_DURATION_S", "0.01")
        .envs(domain_env(&d))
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
    assert!(group_shm_files(&group).is_empty());
}

#[test]
fn a_full_disk_stops_only_the_logger_and_leaves_a_finished_file_up_to_the_failure() {
    // The log goes to a 4 MiB tmpfs (mounting needs root, as CI runs the tests); the run folder
    // stays on the normal disk. Every 1 kHz topic at full rate, in chunks closed every 50 ms,
    // fills it within seconds.
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        eprintln!("SKIPPED: mounting a size-limited tmpfs needs root (CI runs the tests as root)");
        return;
    }
    let dir = temp_dir("fulldisk");
    let small = dir.join("small");
    std::fs::create_dir_all(&small).unwrap();
    let m = std::process::Command::new("mount")
        .args(["-t", "tmpfs", "-o", "size=4m", "tmpfs"])
        .arg(&small)
        .output()
        .expect("running mount");
    assert!(
        m.status.success(),
        "mount -t tmpfs failed as root: {}",
        String::from_utf8_lossy(&m.stderr)
    );
    struct Unmount(std::path::PathBuf);
    impl Drop for Unmount {
        fn drop(&mut self) {
            let _ = std::process::Command::new("umount").arg(&self.0).status();
        }
    }
    let _unmount = Unmount(small.clone());
    let group = unique_group("full");
    let log = small.join("log.mcap");
    // The logged nominal group, its logger on the small disk.
    let mut full = shipped_launch("stepping-logged.toml");
    full.group = group.clone();
    without_rt_priority(&mut full);
    let logger = full.member_mut("logger").unwrap();
    logger.set_arg("--out", log.to_str().unwrap());
    logger.set_arg("--flush-ms", "50");
    let lf = dir.join("full.toml");
    full.write(&lf).unwrap();
    let out = dir.join("run");
    let o = run(cb(&[
        "launch",
        lf.to_str().unwrap(),
        "--duration",
        "30",
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "the group did not carry on: {stderr}");
    let s = read_json(&out.join("summary.json"));
    assert_eq!(s["status"], "ok", "{s}");
    assert!(
        (s["sim_seconds"].as_f64().unwrap() - 30.0).abs() < 1e-6,
        "the robot stopped: {s}"
    );
    let ev = s["events"].as_array().unwrap();
    assert!(
        ev.iter()
            .any(|e| e["member"] == "logger" && e["what"] == "died"),
        "the summary does not say the logger stopped: {ev:?}"
    );
    assert!(
        ev.iter()
            .any(|e| e["member"] == "group" && e["what"] == "continuing"),
        "{ev:?}"
    );
    assert!(
        stderr.contains("No space left on device") && stderr.contains("sealed"),
        "{stderr}"
    );
    // The file: finished (footer and end magic), every message readable, up to the failure.
    let i = cb_logger::info(&log).unwrap();
    assert!(i.finished, "{i:?}");
    assert!(i.stopped_at.is_none(), "{:?}", i.stopped_at);
    assert!(i.messages > 1000, "{} messages", i.messages);
    let sensor = i
        .topics
        .iter()
        .find(|(t, _)| t.ends_with("/sensor"))
        .unwrap()
        .1;
    let span_s = (sensor.last_ns - sensor.first_ns) as f64 * 1e-9;
    eprintln!(
        "full disk: {} messages kept, sensor {} over {span_s:.2} s of log time, file {} bytes",
        i.messages,
        sensor.messages,
        std::fs::metadata(&log).unwrap().len()
    );
    assert!(
        !small.join("log.mcap.reserve").exists(),
        "the reserve is left"
    );
    // Another reader: the recovery path reads it the same.
    let rec = dir.join("recovered.mcap");
    let r = cb_logger::recover(&log, &rec).unwrap();
    assert_eq!(r.messages, i.messages);
    assert!(r.stopped_at.is_none());
}

/// The main job's own launch file, run for a few seconds: its log shows the CB model in
/// Foxglove's 3D panel and plays at robot speed. An independent reader (the Python `mcap`
/// package, tests/python/check_tf.py) follows every URDF link's transform chain to `world` at
/// several times and checks the centre of mass of the posed links against the sim's.
#[test]
fn the_main_jobs_log_poses_every_link_on_tf_and_runs_on_robot_time() {
    let dir = temp_dir("mainlog");
    let group = unique_group("mainlog");
    let out = dir.join("run");
    let o = run(cb(&[
        "launch",
        "assets/launch/stepping.toml",
        "--group",
        &group,
        "--duration",
        "12",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]));
    assert!(o.status.success(), "cb launch failed");
    let sim_s = read_json(&out.join("summary.json"))["sim_seconds"]
        .as_f64()
        .unwrap();
    let log = out.join("log.mcap");
    let info = cb(&["log", "info", log.to_str().unwrap(), "--json"])
        .output()
        .unwrap();
    let info: serde_json::Value = serde_json::from_slice(&info.stdout).unwrap();
    let span_s =
        (info["end_ns"].as_u64().unwrap() - info["start_ns"].as_u64().unwrap()) as f64 * 1e-9;
    eprintln!("log_time span {span_s:.3} s, robot time {sim_s:.3} s");
    assert_eq!(info["start_ns"], 0, "the robot description is at time 0");
    assert!(
        (span_s - sim_s).abs() <= 0.01 * sim_s,
        "log_time spans {span_s} s for {sim_s} s of robot time"
    );
    assert!(info["metadata"]["cb.run"]["time_base"]
        .as_str()
        .unwrap()
        .starts_with("log_time: robot time"));
    let script = repo_root().join("tests/python/check_tf.py");
    match Command::new("python3").arg(&script).arg(&log).output() {
        Ok(o) if o.status.success() => {
            let text = String::from_utf8_lossy(&o.stdout);
            eprintln!("{text}");
            assert!(text.contains("11 links chained to world"), "{text}");
        }
        Ok(o) if String::from_utf8_lossy(&o.stderr).contains("No module named 'mcap'") => {
            eprintln!("NOTE: python package `mcap` not installed: the /tf check did not run (pip install mcap)");
        }
        Ok(o) => panic!(
            "the /tf check failed:\n{}\n{}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        ),
        Err(e) => eprintln!("NOTE: no python3 ({e}): the /tf check did not run"),
    }
}

#[test]
fn a_realtime_sim_held_up_skips_periods_and_robot_time_stays_its_steps() {
    // A realtime group whose sim is stopped (SIGSTOP) for 60 ms mid-run: the sim's loop
    // overruns those periods. They are skipped and counted, not stepped, and robot time
    // (`tick × 1 ms`) stays the physics' time: the logged sensor ticks run on one by one, the
    // summary's robot time is the sim's ticks, and the log spans them.
    let dir = temp_dir("rtskip");
    let group = unique_group("rtskip");
    let out = dir.join("run");
    let state_dir = dir.join("state");
    let mut sup = cb(&[
        "launch",
        "assets/launch/stepping-logged.toml",
        "--mode",
        "realtime",
        "--duration",
        "4",
        "--group",
        &group,
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ])
    .env("CB_STATE_DIR", &state_dir)
    .spawn()
    .unwrap();
    let pids = member_pids(&state_dir, &group, 3, Duration::from_secs(20));
    std::thread::sleep(Duration::from_millis(1500));
    let sim = pid_of(&pids, "sim");
    // SAFETY: plain signals to the group's own member.
    unsafe { libc::kill(sim, libc::SIGSTOP) };
    std::thread::sleep(Duration::from_millis(60));
    // SAFETY: as above.
    unsafe { libc::kill(sim, libc::SIGCONT) };
    let _ = sup.wait().unwrap();
    let c = read_json(&out.join("latency-sim.json"))["counters"].clone();
    let skipped = c["skipped_periods"].as_u64().unwrap();
    let ticks = c["ticks"].as_u64().unwrap();
    eprintln!("sim: {ticks} ticks, {skipped} periods skipped, {}", c);
    assert!(skipped >= 40, "the stop skipped {skipped} periods");
    assert_eq!(
        ticks,
        c["realtime_steps"].as_u64().unwrap(),
        "a tick per step"
    );
    let sim_s = read_json(&out.join("summary.json"))["sim_seconds"]
        .as_f64()
        .unwrap();
    assert!(
        (sim_s - ticks as f64 * 1e-3).abs() < 1e-9,
        "{sim_s} s for {ticks} ticks"
    );
    let buf = std::fs::read(out.join("log.mcap")).unwrap();
    let sensor: Vec<u64> = messages_of(&buf, &format!("cb/{group}/sensor"))
        .iter()
        .map(|(_, d)| header_of(d).tick)
        .collect();
    assert!(sensor.len() > 1000, "{} sensor messages", sensor.len());
    let gaps: Vec<(u64, u64)> = sensor
        .windows(2)
        .filter(|w| w[1] != w[0] + 1)
        .map(|w| (w[0], w[1]))
        .collect();
    assert!(gaps.is_empty(), "sensor ticks jump: {gaps:?}");
}
