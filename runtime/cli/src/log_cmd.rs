//! `cb log`: attach a logger to a running group; `cb log info`; `cb log recover`.

use anyhow::{bail, Context, Result};
use cb_logger::{record, RecordOptions, RunInfo, SinkOptions};
use cb_runtime::ipc::list_services;
use cb_runtime::signals;
use std::path::{Path, PathBuf};

#[derive(clap::Subcommand)]
pub enum LogCmd {
    /// Topics, message counts, time range and losses of a log.
    Info {
        /// The MCAP file.
        file: PathBuf,
        /// One JSON object instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Rewrite an unfinished log (a killed logger, a full disk) into a valid indexed file.
    Recover {
        /// The unfinished file.
        input: PathBuf,
        /// The new file.
        output: PathBuf,
    },
    /// Write the ROS 2 interface package `cb_msgs` (a `.msg` per payload, package.xml,
    /// CMakeLists.txt) so that a ROS 2 workspace can build the types of a CDR log.
    Msgs {
        /// The package folder to create (`…/src/cb_msgs` in a colcon workspace).
        #[arg(long)]
        out: PathBuf,
    },
}

/// `cb log`'s arguments.
#[derive(clap::Args)]
pub struct LogArgs {
    #[command(subcommand)]
    pub cmd: Option<LogCmd>,
    /// The group to record.
    #[arg(long)]
    pub group: Option<String>,
    /// Output file (default `<group>-<unix time>.mcap`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Stop after this many seconds (default: at Ctrl-C).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Leave out the robot description, transform and joint-state channels.
    #[arg(long)]
    pub no_foxglove: bool,
    /// Message encoding: `cdr` (ROS 2, with `ros2msg` schemas) or `json`.
    #[arg(long, default_value = "cdr")]
    pub encoding: cb_logger::Encoding,
}

/// `cb log`: attach to a group, or a subcommand on a file.
pub fn main(a: LogArgs) -> Result<()> {
    match a.cmd {
        Some(LogCmd::Info { file, json }) => info(&file, json),
        Some(LogCmd::Recover { input, output }) => recover(&input, &output),
        Some(LogCmd::Msgs { out }) => msgs(&out),
        None => {
            let Some(group) = a.group else {
                anyhow::bail!("cb log: give --group G (or a subcommand: info, recover)");
            };
            let out = a.out.unwrap_or_else(|| default_out(&group));
            attach(&group, &out, a.duration, !a.no_foxglove, a.encoding)
        }
    }
}

/// Records `group` into `out` until Ctrl-C or `duration` s.
pub fn attach(
    group: &str,
    out: &Path,
    duration: Option<f64>,
    foxglove: bool,
    encoding: cb_logger::Encoding,
) -> Result<()> {
    if let Some(d) = duration {
        if !(d.is_finite() && d > 0.0) {
            bail!("--duration {d}: must be a positive number of seconds");
        }
    }
    signals::install();
    let (state, domain) = crate::attach::running(group)?;
    let state = Some(state);
    let deadline = crate::attach::open_deadline(group);
    let services = list_services(&domain, &format!("cb/{group}/"))
        .with_context(|| format!("listing the services of group `{group}`"))?;
    deadline.disarm();
    crate::attach::probe(group, &domain)?;
    if services.is_empty() {
        bail!(
            "group `{group}` is not running: no services under cb/{group}/ (iceoryx2 prefix `{}`)",
            domain.prefix()
        );
    }
    let mut run = RunInfo {
        group: group.to_string(),
        urdf: Some(("cb_biped.urdf".into(), cb_logger::DEFAULT_URDF.into())),
        ..Default::default()
    };
    run.extra
        .insert("git_revision".into(), cb_logger::GIT_REVISION.into());
    run.extra.insert("attached_by".into(), "cb log".into());
    if let Some(s) = &state {
        run.extra.insert(
            "mode".into(),
            s["mode"].as_str().unwrap_or_default().to_string(),
        );
        if let Some(p) = s["launch_file"].as_str() {
            if let Ok(text) = std::fs::read_to_string(p) {
                run.launch = Some((p.to_string(), text));
            }
        }
    }
    let opts = RecordOptions {
        group: group.to_string(),
        domain: Some(domain),
        member: format!("cblog{}", std::process::id()),
        out: out.to_path_buf(),
        subscribe_known: false,
        duration_s: duration,
        sink: SinkOptions {
            foxglove,
            encoding,
            ..Default::default()
        },
        run,
    };
    let bar = indicatif::ProgressBar::new_spinner();
    bar.set_style(
        indicatif::ProgressStyle::with_template("{spinner} {elapsed} {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_spinner()),
    );
    let mut prog = |n: u64, counts: &std::collections::BTreeMap<String, cb_logger::TopicCount>| {
        let lost: u64 = counts.values().map(|c| c.missed).sum();
        bar.set_message(format!(
            "{n} messages, {} topics, {lost} lost",
            counts.len()
        ));
        bar.tick();
    };
    let report = record(&opts, &mut signals::terminate_requested, &mut prog)
        .with_context(|| format!("recording group `{group}` into {}", out.display()))?;
    bar.finish_and_clear();
    println!(
        "{}: {} messages in {:.1} s, {} lost",
        report.path, report.messages, report.seconds, report.missed
    );
    for (topic, c) in &report.topics {
        println!(
            "  {topic:<32} {:>9} messages {:>6} lost  ({})",
            c.messages, c.missed, c.type_name
        );
    }
    for f in &report.foreign {
        println!("  not logged (unknown payload type): {f}");
    }
    if let Some(e) = report.error {
        bail!("recording stopped early: {e} (chunks flushed before it are in the file)");
    }
    Ok(())
}

/// `cb log msgs --out DIR`: the `cb_msgs` ROS 2 interface package.
pub fn msgs(out: &Path) -> Result<()> {
    let names = cb_logger::cdr::write_package(out, env!("CARGO_PKG_VERSION"))
        .with_context(|| format!("writing the cb_msgs package into {}", out.display()))?;
    println!(
        "{}: package cb_msgs, {} messages ({}); build it in a ROS 2 workspace with `colcon build --packages-select cb_msgs`",
        out.display(),
        names.len(),
        names.join(", ")
    );
    Ok(())
}

/// `cb log info FILE`.
pub fn info(file: &Path, as_json: bool) -> Result<()> {
    let i = cb_logger::info(file)?;
    if as_json {
        println!("{}", serde_json::to_string_pretty(&i)?);
        return Ok(());
    }
    println!(
        "{}: {} ({} messages, {:.3} s, {} lost)",
        i.path,
        if i.finished {
            "finished"
        } else {
            "UNFINISHED (run `cb log recover`)"
        },
        i.messages,
        i.end_ns.saturating_sub(i.start_ns) as f64 * 1e-9,
        i.missed
    );
    let encodings: Vec<&str> = i.encodings.iter().map(String::as_str).collect();
    println!(
        "  encoding {} (profile `{}`)",
        encodings.join(", "),
        i.profile
    );
    if let Some(s) = &i.stopped_at {
        println!("  reading stopped at: {s}");
    }
    println!(
        "  {:<32} {:<28} {:>9} {:>7} {:>10}",
        "topic", "schema", "messages", "lost", "rate Hz"
    );
    for (t, v) in &i.topics {
        let span = v.last_ns.saturating_sub(v.first_ns) as f64 * 1e-9;
        let rate = if span > 0.0 {
            (v.messages.saturating_sub(1)) as f64 / span
        } else {
            0.0
        };
        println!(
            "  {t:<32} {:<28} {:>9} {:>7} {:>10.1}",
            v.schema,
            v.messages,
            v.missed.map_or("-".into(), |m| m.to_string()),
            rate
        );
    }
    if !i.attachments.is_empty() {
        println!("  attachments: {}", i.attachments.join(", "));
    }
    if let Some(run) = i.metadata.get(cb_logger::sink::RUN_METADATA) {
        for (k, v) in run {
            println!("  {k}: {v}");
        }
    }
    Ok(())
}

/// `cb log recover IN OUT`.
pub fn recover(input: &Path, output: &Path) -> Result<()> {
    let r = cb_logger::recover(input, output)?;
    println!(
        "{}: kept {} messages, {} channels, {} attachments, {} metadata records",
        output.display(),
        r.messages,
        r.channels,
        r.attachments,
        r.metadata
    );
    if let Some(s) = r.stopped_at {
        println!("  the input ends in an unreadable record (an unclosed chunk): {s}");
    }
    Ok(())
}

/// Default output of `cb log`: `<group>-<unix seconds>.mcap`.
pub fn default_out(group: &str) -> PathBuf {
    let t = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    PathBuf::from(format!("{group}-{t}.mcap"))
}

/// The sink alone: `n` samples (sensor, command, oscillator in turn, as a stepping group
/// publishes them) encoded and written; returns (messages/s, MB/s on disk, bytes on disk).
fn sink_throughput(n: u64, dir: &Path, encoding: cb_logger::Encoding) -> Result<(f64, f64, u64)> {
    use cb_shm_types::describe::as_bytes;
    use cb_shm_types::*;
    let path = dir.join("bench-sink.mcap");
    let _ = std::fs::remove_file(&path);
    // As a group's logger writes: with the robot model channels (/tf, joint_states).
    let run = RunInfo {
        group: "bench".into(),
        urdf: Some(("cb_biped.urdf".into(), cb_logger::DEFAULT_URDF.into())),
        ..Default::default()
    };
    let opts = SinkOptions {
        encoding,
        ..Default::default()
    };
    let mut sink = cb_logger::McapSink::create(&path, opts, &run)?;
    let t0 = cb_runtime::clock::monotonic_ns();
    let (mut s, mut c, mut o) = (
        SensorState::zeroed(),
        JointCommand::zeroed(),
        OscillatorState::zeroed(),
    );
    for k in 0..n / 3 {
        let t = k as f64 * 1e-3;
        for i in 0..N_JOINTS {
            s.joint_pos[i] = (t * (i as f64 + 1.0)).sin() * 0.3;
            s.joint_vel[i] = (t * 3.0 + i as f64).cos();
            s.joint_torque[i] = (t * 7.0 + i as f64).sin() * 40.0;
            c.torque[i] = s.joint_torque[i];
            o.desired_pos[i] = s.joint_pos[i] * 0.9;
        }
        s.base_rpy = [0.1 * t.sin(), 0.02, 0.0];
        s.header = Header {
            tick: k,
            stamp_ns: k * 1_000_000,
            seq: k + 1,
        };
        c.header = Header {
            tick: k,
            stamp_ns: k * 1_000_000 + 9_000,
            seq: k + 1,
        };
        o.header = c.header;
        sink.write("cb/bench/sensor", SensorState::TYPE_NAME, as_bytes(&s), 1)?;
        sink.write("cb/bench/command", JointCommand::TYPE_NAME, as_bytes(&c), 2)?;
        sink.write(
            "cb/bench/oscillator",
            OscillatorState::TYPE_NAME,
            as_bytes(&o),
            3,
        )?;
        sink.maybe_flush(cb_runtime::clock::monotonic_ns())?;
    }
    sink.finish()?;
    let dt = (cb_runtime::clock::monotonic_ns() - t0) as f64 * 1e-9;
    let bytes = std::fs::metadata(&path)?.len();
    let _ = std::fs::remove_file(&path);
    Ok((n as f64 / dt, bytes as f64 / 1e6 / dt, bytes))
}

/// `cb bench log`: logger throughput, and the servo's tick-to-command latency with and without
/// the logger attached, in one invocation.
pub fn bench(seconds: f64, as_json: bool) -> Result<()> {
    use crate::latency::{measure, LatencyOptions, Load};
    let dir = std::env::temp_dir().join(format!("cb-bench-log-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let (rate_json, mbps_json, bytes_json) =
        sink_throughput(300_000, &dir, cb_logger::Encoding::Json)?;
    let (rate, mbps, bytes) = sink_throughput(300_000, &dir, cb_logger::Encoding::Cdr)?;
    // The stepping group publishes sensor, command and oscillator every 1 ms, plus a few
    // heartbeats and statistics: ~3 000 messages/s.
    let group_rate = 3000.0;
    let mut runs = Vec::new();
    for logger in [false, true] {
        let o = LatencyOptions {
            launch: None,
            duration_s: seconds,
            load: Load::None,
            logger,
            echo: false,
            out: dir.join(if logger { "with" } else { "without" }),
            priority: 80,
            udp_samples: 1000,
        };
        let (series, counters) = measure(&o)?;
        let t2c = &series
            .iter()
            .find(|s| s.name == "tick_to_cmd")
            .expect("measured")
            .hist;
        let wake = &series
            .iter()
            .find(|s| s.name == "servo_wakeup")
            .expect("measured")
            .hist;
        let info = if logger {
            cb_logger::info(&o.out.join("log.mcap")).ok()
        } else {
            None
        };
        runs.push((
            crate::stats::us(t2c),
            crate::stats::us(wake),
            counters,
            info,
        ));
    }
    let (without, with) = (&runs[0], &runs[1]);
    let ratio = with.0[1] / without.0[1].max(1e-9);
    let logged = with.3.as_ref().map_or(0, |i| i.messages);
    let lost = with.3.as_ref().map_or(0, |i| i.missed);
    let v = serde_json::json!({
        "logger_msgs_per_s": rate,
        "logger_mb_per_s_on_disk": mbps,
        "logger_bytes_per_msg_on_disk": bytes as f64 / 300_000.0,
        "logger_msgs_per_s_json": rate_json,
        "logger_mb_per_s_on_disk_json": mbps_json,
        "logger_bytes_per_msg_on_disk_json": bytes_json as f64 / 300_000.0,
        "cdr_to_json_rate_ratio": rate / rate_json.max(1e-9),
        "cdr_to_json_size_ratio": bytes as f64 / (bytes_json as f64).max(1.0),
        "group_msgs_per_s": group_rate,
        "throughput_ratio": rate / group_rate,
        "tick_to_cmd_us_p99_without_logger": without.0[1],
        "tick_to_cmd_us_p99_with_logger": with.0[1],
        "tick_to_cmd_us_p50_without_logger": without.0[0],
        "tick_to_cmd_us_p50_with_logger": with.0[0],
        "servo_wakeup_us_p99_without_logger": without.1[1],
        "servo_wakeup_us_p99_with_logger": with.1[1],
        "tick_to_cmd_p99_ratio": ratio,
        "logged_messages": logged,
        "logged_lost": lost,
        "seconds": seconds,
    });
    let _ = std::fs::remove_dir_all(&dir);
    if as_json {
        println!("{}", serde_json::to_string(&v)?);
        return Ok(());
    }
    println!(
        "logger sink, 300 000 payload messages (+ /tf and joint_states per sensor state), zstd 3:"
    );
    println!(
        "{:<8} {:>14} {:>14} {:>12} {:>12}",
        "encoding", "messages/s", "MB/s on disk", "B/message", "file MB"
    );
    for (name, r, m, b) in [
        ("cdr", rate, mbps, bytes),
        ("json", rate_json, mbps_json, bytes_json),
    ] {
        println!(
            "{name:<8} {r:>14.0} {m:>14.1} {:>12.1} {:>12.2}",
            b as f64 / 300_000.0,
            b as f64 / 1e6
        );
    }
    println!(
        "cdr/json: {:.2}x the rate, {:.2}x the size; cdr is {:.0}x the stepping group's ~{group_rate:.0} messages/s",
        rate / rate_json.max(1e-9),
        bytes as f64 / (bytes_json as f64).max(1.0),
        rate / group_rate
    );
    println!("realtime stepping group, {seconds} s each, SCHED_FIFO 80 where permitted:");
    println!(
        "{:<34} {:>9} {:>9} {:>9} {:>10}",
        "tick-to-command µs", "p50", "p99", "p99.9", "max"
    );
    for (name, r) in [("without logger", without), ("with logger attached", with)] {
        println!(
            "{name:<34} {:>9.1} {:>9.1} {:>9.1} {:>10.1}",
            r.0[0], r.0[1], r.0[2], r.0[3]
        );
    }
    println!("with/without at p99: {ratio:.2}x; the logger wrote {logged} messages, lost {lost}");
    Ok(())
}
