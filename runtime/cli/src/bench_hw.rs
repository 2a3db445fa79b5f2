//! `cb bench hw`: the hardware-loop latency, against the sim path, in one invocation.
//!
//! Two realtime runs of the same servo, one after the other, each `seconds` long:
//! 1. the sim path (`cb latency`'s default group: sim + servo over shared memory), with the
//!    plain `clock_nanosleep` baseline and a UDP loopback round trip alongside;
//! 2. the hardware path: `cb-robot-emu` (the 1 kHz controller) ⇄ UDP ⇄ `cb-hw-bridge` ⇄ shared
//!    memory ⇄ `cb-servo`.
//!
//! The figure is the same in both: from the state leaving the robot's side (the sim's publish,
//! the emulator's `sendto`) to the matching command arriving back there. The hardware path adds
//! two UDP hops and the bridge.

use crate::latency::{self, LatencyOptions, Load, Series};
use crate::stats;
use anyhow::{Context, Result};
use cb_runtime::supervisor::{RunOptions, Supervisor};
use cb_runtime::Mode;
use serde_json::{json, Value};
use std::path::{Path, PathBuf};

/// Two free UDP ports on loopback (both held while asked, so they differ).
pub(crate) fn free_ports() -> Result<(u16, u16)> {
    let a = std::net::UdpSocket::bind("127.0.0.1:0")?;
    let b = std::net::UdpSocket::bind("127.0.0.1:0")?;
    Ok((a.local_addr()?.port(), b.local_addr()?.port()))
}

fn read_report(dir: &Path, member: &str) -> Result<Value> {
    let p = cb_runtime::report::report_path(dir, member);
    let txt = std::fs::read_to_string(&p)
        .with_context(|| format!("{member} wrote no report ({})", p.display()))?;
    Ok(serde_json::from_str(&txt)?)
}

/// Runs the hardware group for `seconds`, its link authenticated (v2, the run's key) or not
/// (v1); returns its series and counters.
fn hardware_run(seconds: f64, out: &Path, auth: bool) -> Result<(Vec<Series>, Value)> {
    let (robot, bridge) = free_ports()?;
    // The shipped nominal robot group (SCHED_FIFO 80 for every member) on free ports,
    // without resets; unkeyed (v1) when not `auth`.
    let (robot, bridge) = (format!("127.0.0.1:{robot}"), format!("127.0.0.1:{bridge}"));
    let mut lf = crate::assets::shipped_launch("stepping-nominal-hw.toml")?;
    lf.group = "benchhw".into();
    let emu = lf
        .member_mut("robot-emu")
        .context("stepping-nominal-hw.toml has no robot-emu")?;
    emu.set_arg("--listen", robot.clone());
    emu.set_arg("--bridge", bridge.clone());
    if !auth {
        emu.remove_arg("--key-file");
    }
    let hw = lf
        .member_mut("hw-bridge")
        .context("stepping-nominal-hw.toml has no hw-bridge")?;
    hw.set_arg("--listen", bridge);
    hw.set_arg("--robot", robot);
    hw.remove_switch("--allow-reset");
    if !auth {
        hw.remove_arg("--key-file");
    }
    let sup = Supervisor::new(
        lf,
        RunOptions {
            group: Some(format!("benchhw{}", std::process::id())),
            mode: Some(Mode::Realtime),
            duration_s: Some(seconds),
            out: Some(out.to_path_buf()),
            monitor: Some(cb_locomotion::monitor::factory()),
            ..Default::default()
        },
    )?;
    let summary = sup.run().context("the hardware-path run")?;
    let emu = read_report(out, "robot-emu")?;
    let br = read_report(out, "hw-bridge")?;
    let servo = read_report(out, "servo")?;
    let h = |v: &Value, k: &str| latency::histogram_from_report(&v["histograms"][k]);
    let n = |a: &'static str, b: &'static str| if auth { a } else { b };
    let series = vec![
        Series {
            name: n("hw_round_trip", "hw_v1_round_trip"),
            what: "robot-emu sends a state → its command back at robot-emu (UDP, bridge, servo)",
            hist: h(&emu, "tick_to_cmd"),
        },
        Series {
            name: n("hw_robot_to_publish", "hw_v1_robot_to_publish"),
            what: "robot-emu sends a state → the bridge has published it",
            hist: h(&br, "robot_to_publish"),
        },
        Series {
            name: n("hw_bridge_turnaround", "hw_v1_bridge_turnaround"),
            what: "bridge publishes a state → forwards its command (servo path)",
            hist: h(&br, "turnaround"),
        },
        Series {
            name: n("hw_servo_wakeup", "hw_v1_servo_wakeup"),
            what: "servo wake-up latency, hardware path",
            hist: h(&servo, "wakeup"),
        },
        Series {
            name: n("hw_robot_wakeup", "hw_v1_robot_wakeup"),
            what: "robot-emu wake-up latency",
            hist: h(&emu, "wakeup"),
        },
    ];
    let counters = json!({
        "robot": emu["counters"],
        "bridge": br["counters"],
        "servo": servo["counters"],
        "group_status": summary["status"],
    });
    Ok((series, counters))
}

/// `cb bench hw`.
pub fn run(seconds: f64, out: Option<PathBuf>, as_json: bool) -> Result<()> {
    let out = out.unwrap_or_else(|| {
        std::env::temp_dir().join(format!("cb-bench-hw-{}", std::process::id()))
    });
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let (sim_series, sim_counters) = latency::measure(&LatencyOptions {
        launch: None,
        duration_s: seconds,
        load: Load::None,
        logger: false,
        echo: false,
        out: out.join("sim"),
        priority: 80,
        udp_samples: 20_000,
    })?;
    let (v1_series, v1) = hardware_run(seconds, &out.join("hw-v1"), false)?;
    let (hw_series, hw) = hardware_run(seconds, &out.join("hw"), true)?;
    let macs = mac_cost();
    let mut series: Vec<Series> = Vec::new();
    for s in sim_series {
        let name = match s.name {
            "tick_to_cmd" => "sim_tick_to_cmd",
            "servo_wakeup" => "sim_servo_wakeup",
            "baseline_wakeup" | "udp_rtt" => s.name,
            _ => continue,
        };
        series.push(Series { name, ..s });
    }
    series.extend(hw_series);
    series.extend(v1_series);
    series.extend(macs);
    let find = |n: &str| &series.iter().find(|s| s.name == n).expect("series").hist;
    let (hwh, simh) = (find("hw_round_trip"), find("sim_tick_to_cmd"));
    let v1h = find("hw_v1_round_trip");
    let ratio = |p: f64| hwh.percentile(p) as f64 / (simh.percentile(p).max(1)) as f64;
    let auth_ratio = |p: f64| hwh.percentile(p) as f64 / (v1h.percentile(p).max(1)) as f64;
    let mut v = stats::merge(
        &series
            .iter()
            .map(|s| stats::keys(s.name, &s.hist))
            .collect::<Vec<_>>(),
    );
    let extra = json!({
        "seconds": seconds,
        "ratio_p50": ratio(50.0),
        "ratio_p99": ratio(99.0),
        "added_us_p50": (hwh.percentile(50.0) as f64 - simh.percentile(50.0) as f64) / 1e3,
        "added_us_p99": (hwh.percentile(99.0) as f64 - simh.percentile(99.0) as f64) / 1e3,
        "hw_round_trips": hwh.count(),
        "sim_round_trips": simh.count(),
        "hw_ticks": hw["robot"]["ticks"],
        "hw_dropped_packets": hw["robot"]["dropped"].as_u64().unwrap_or(0)
            + hw["bridge"]["dropped"].as_u64().unwrap_or(0),
        "hw_watchdog_commands": hw["bridge"]["watchdog_commands"],
        "hw_robot_overruns": hw["robot"]["overruns"],
        "hw_servo_overruns": hw["servo"]["overruns"],
        "sim_servo_overruns": sim_counters["servo"]["overruns"],
        "sim_overruns": sim_counters["sim"]["overruns"],
        "hw_servo_realtime": hw["servo"]["realtime"],
        "hw_group_status": hw["group_status"],
        "auth_ratio_p50": auth_ratio(50.0),
        "auth_ratio_p99": auth_ratio(99.0),
        "auth_ratio_p999": auth_ratio(99.9),
        "hw_v1_group_status": v1["group_status"],
        "hw_v1_dropped_packets": v1["robot"]["dropped"].as_u64().unwrap_or(0)
            + v1["bridge"]["dropped"].as_u64().unwrap_or(0),
        "hw_sessions": hw["bridge"]["sessions"],
    });
    v = stats::merge(&[v, extra]);
    latency::write_csv(&out.join("bench-hw.csv"), &series)?;
    latency::write_plot(
        &out.join("bench-hw.png"),
        &series,
        &[
            "hw_round_trip",
            "hw_v1_round_trip",
            "sim_tick_to_cmd",
            "hw_bridge_turnaround",
            "hw_robot_to_publish",
            "udp_rtt",
            "baseline_wakeup",
        ],
    )?;
    std::fs::write(out.join("bench-hw.json"), serde_json::to_vec_pretty(&v)?)?;
    if as_json {
        println!("{}", serde_json::to_string(&v)?);
        return Ok(());
    }
    println!(
        "cb bench hw: {seconds} s realtime on each path (SCHED_FIFO servo: {})",
        v["hw_servo_realtime"]
    );
    println!("{}", stats::header());
    for s in &series {
        println!("{}   {}", stats::row(s.name, &s.hist), s.what);
    }
    println!(
        "hardware loop / sim path: p50 {:.2}x, p99 {:.2}x (added {:.1} µs at p50, {:.1} µs at p99)",
        v["ratio_p50"].as_f64().unwrap_or(f64::NAN),
        v["ratio_p99"].as_f64().unwrap_or(f64::NAN),
        v["added_us_p50"].as_f64().unwrap_or(f64::NAN),
        v["added_us_p99"].as_f64().unwrap_or(f64::NAN),
    );
    println!(
        "authenticated / unauthenticated hardware loop: p50 {:.2}x, p99 {:.2}x, p99.9 {:.2}x \
         (v2 tags {} ns per sensor packet at p50, v1 CRC {} ns)",
        v["auth_ratio_p50"].as_f64().unwrap_or(f64::NAN),
        v["auth_ratio_p99"].as_f64().unwrap_or(f64::NAN),
        v["auth_ratio_p999"].as_f64().unwrap_or(f64::NAN),
        find("mac_tag_sensor").percentile(50.0),
        find("crc_sensor").percentile(50.0),
    );
    println!(
        "hardware path: {} ticks, {} round trips, {} packets dropped, {} watchdog commands, \
         overruns robot {} servo {} (sim path: sim {} servo {})",
        v["hw_ticks"],
        v["hw_round_trips"],
        v["hw_dropped_packets"],
        v["hw_watchdog_commands"],
        v["hw_robot_overruns"],
        v["hw_servo_overruns"],
        v["sim_overruns"],
        v["sim_servo_overruns"]
    );
    println!(
        "histograms: {}  plot: {}",
        out.join("bench-hw.csv").display(),
        out.join("bench-hw.png").display()
    );
    Ok(())
}

/// Packets timed per operation of [`mac_cost`] (chosen here: 0.1 s of work).
const MAC_SAMPLES: usize = 100_000;

/// The cost of sealing and checking one packet: the v2 tag of a sensor packet (580 bytes) and
/// its check at the receiver, the tag of a command (160 bytes), and v1's CRC-32 of a sensor
/// packet, each timed call by call.
fn mac_cost() -> Vec<Series> {
    use cb_runtime::clock::monotonic_ns;
    use cb_wire::protocol::{self, Framing, PacketHeader, PacketKind, Seal, WireCommand};
    let key = cb_wire::mac::MacKey::new(&[0x5a; 32]);
    let h = |kind| PacketHeader {
        kind,
        robot_id: 1,
        session: 7,
        seq: 1,
        tick: 1,
        stamp_ns: 1,
    };
    let mut buf = [0u8; protocol::MAX_LEN];
    let s = cb_shm_types::SensorState::default();
    let c = WireCommand {
        tick: 1,
        sensor_stamp_ns: 1,
        torque: [1.0; cb_shm_types::N_JOINTS],
        mode: 0,
        flags: 0,
    };
    let time = |f: &mut dyn FnMut(&mut [u8]) -> usize| {
        let mut buf = [0u8; protocol::MAX_LEN];
        let mut hist = cb_runtime::Histogram::new();
        let mut sink = 0usize;
        for _ in 0..MAC_SAMPLES {
            let t0 = monotonic_ns();
            sink = sink.wrapping_add(f(&mut buf));
            hist.record(monotonic_ns() - t0);
        }
        std::hint::black_box(sink);
        hist
    };
    let tag_sensor = time(&mut |b| {
        protocol::encode_sensor_sealed(b, &h(PacketKind::Sensor), &s, Seal::Mac(&key))
    });
    let tag_command = time(&mut |b| {
        protocol::encode_command_sealed(b, &h(PacketKind::Command), &c, Seal::Mac(&key))
    });
    let crc_sensor = time(&mut |b| protocol::encode_sensor(b, &h(PacketKind::Sensor), &s));
    let n = protocol::encode_sensor_sealed(&mut buf, &h(PacketKind::Sensor), &s, Seal::Mac(&key));
    let packet = buf[..n].to_vec();
    let verify = time(&mut |_| {
        protocol::open(&packet, Framing::Mac).map_or(0, |f| usize::from(f.check_tag(&key)))
    });
    vec![
        Series {
            name: "mac_tag_sensor",
            what: "v2: encode and tag a sensor packet (580 B)",
            hist: tag_sensor,
        },
        Series {
            name: "mac_check_sensor",
            what: "v2: open and check a sensor packet's tag",
            hist: verify,
        },
        Series {
            name: "mac_tag_command",
            what: "v2: encode and tag a command packet (160 B)",
            hist: tag_command,
        },
        Series {
            name: "crc_sensor",
            what: "v1: encode a sensor packet with its CRC-32 (540 B)",
            hist: crc_sensor,
        },
    ]
}
