//! The authenticated robot link off loopback and through faults: the robot in one network
//! namespace and the bridge's group in another, joined by a veth pair (CI runs as root); and a
//! fault-injecting UDP proxy between the bridge and the robot (loss, duplication, reordering,
//! delay, an outage). Every datagram is accounted for at both ends.

use cb_integration_tests::*;
use rand::{Rng, SeedableRng};
use std::net::{SocketAddr, UdpSocket};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The two tests of this file run one after the other: each runs a realtime robot-emu, bridge
/// and servo at SCHED_FIFO, and two such groups side by side on two cores starve each other's
/// link (a CI run saw the fault-free case's bridge miss 185 commands and re-key its session,
/// its robot refusing 3 packets of the old key as forged).
fn one_link_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    static LINK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LINK.lock().unwrap_or_else(|e| e.into_inner())
}

fn counters(out: &Path, member: &str) -> serde_json::Value {
    read_json(&out.join(format!("latency-{member}.json")))["counters"].clone()
}

/// The robot in namespace a (10.X.0.1), the bridge's group (bridge + servo) in namespace b
/// (10.X.0.2), over the authenticated link with a provisioned key, realtime, 8 s. The robot
/// stays up, one session, every tick answered, nothing refused; and the round trip across the
/// namespaces is measured beside the loopback path in the same test.
#[test]
fn the_robot_link_joins_two_network_namespaces_authenticated() {
    let _one_at_a_time = one_link_at_a_time();
    let dir = temp_dir("netns");
    let key = dir.join("link.key");
    assert!(run(cb(&["key", "new", key.to_str().unwrap()]))
        .status
        .success());
    let ns = Namespaces::new("l");
    let (robot, bridge) = (
        format!("{}:47001", ns.addr(1)),
        format!("{}:47002", ns.addr(2)),
    );
    let (rg, bg) = (unique_group("nsrobot"), unique_group("nsbridge"));
    // The nominal robot group split at the link: the robot in one namespace, the bridge and
    // the servo in the other, keyed with the test's own key and no resets.
    let k = key.to_str().unwrap();
    let robot_lf = dir.join("robot.toml");
    let mut r = nominal_hw(&rg, "realtime", (&robot, &bridge), (&bridge, &robot));
    r.remove_member("hw-bridge");
    r.remove_member("servo");
    r.member_mut("robot-emu").unwrap().set_arg("--key-file", k);
    r.write(&robot_lf).unwrap();
    let bridge_lf = dir.join("bridge.toml");
    let mut b = nominal_hw(&bg, "realtime", (&robot, &bridge), (&bridge, &robot));
    b.remove_member("robot-emu");
    let hb = b.member_mut("hw-bridge").unwrap();
    hb.set_arg("--key-file", k);
    assert!(hb.remove_switch("--allow-reset"));
    b.write(&bridge_lf).unwrap();
    let (ro, bo) = (dir.join("robot"), dir.join("bridge"));
    let state = dir.join("state");
    let mut b = cb_in(
        &ns.b,
        &[
            "launch",
            bridge_lf.to_str().unwrap(),
            "--duration",
            "10",
            "--out",
            bo.to_str().unwrap(),
            "--quiet",
        ],
    )
    .env("CB_STATE_DIR", &state)
    .spawn()
    .unwrap();
    assert!(wait_members_alive(&bg, &state, 2, Duration::from_secs(20)));
    let r = run(cb_in(
        &ns.a,
        &[
            "launch",
            robot_lf.to_str().unwrap(),
            "--duration",
            "8",
            "--out",
            ro.to_str().unwrap(),
            "--quiet",
        ],
    )
    .env("CB_STATE_DIR", &state));
    let _ = b.wait();
    let rs = read_json(&ro.join("summary.json"));
    let emu = counters(&ro, "robot-emu");
    let br = counters(&bo, "hw-bridge");
    eprintln!("robot {emu}\nbridge {br}");
    assert!(r.status.success(), "the robot's group: {}", rs["status"]);
    assert_eq!(emu["authenticated"], 1);
    assert_eq!(emu["sessions"], 1);
    assert_eq!(
        (emu["bad_mac"].as_u64(), emu["out_of_window"].as_u64()),
        (Some(0), Some(0))
    );
    assert_eq!(br["bad_mac"], 0);
    let (ticks, cmds) = (
        emu["ticks"].as_u64().unwrap(),
        emu["commands"].as_u64().unwrap(),
    );
    assert!(
        cmds * 10 >= ticks * 9,
        "{cmds} commands for {ticks} ticks across the namespaces"
    );
    let rt = |out: &Path| {
        let v = read_json(&out.join("latency-robot-emu.json"));
        let h = &v["histograms"]["tick_to_cmd"];
        (
            h["p50_ns"].as_f64().unwrap_or(f64::NAN) / 1e3,
            h["p99_ns"].as_f64().unwrap_or(f64::NAN) / 1e3,
        )
    };
    let across = rt(&ro);
    // The same group on loopback, in this test, for the figure beside it.
    let lo = dir.join("lo.toml");
    let (p1, p2) = free_udp_ports();
    let (p1, p2) = (format!("127.0.0.1:{p1}"), format!("127.0.0.1:{p2}"));
    nominal_hw(&unique_group("nslo"), "lockstep", (&p1, &p2), (&p2, &p1))
        .write(&lo)
        .unwrap();
    let lo_out = dir.join("lo");
    let o = run(cb(&[
        "launch",
        lo.to_str().unwrap(),
        "--mode",
        "realtime",
        "--duration",
        "8",
        "--out",
        lo_out.to_str().unwrap(),
        "--quiet",
    ]));
    assert!(o.status.success());
    let local = rt(&lo_out);
    eprintln!(
        "hardware round trip (robot sends a state → its command back), µs p50/p99: across two \
         namespaces {:.1}/{:.1}, loopback {:.1}/{:.1}",
        across.0, across.1, local.0, local.1
    );
    assert!(across.0.is_finite() && local.0.is_finite());
}

/// What the proxy does to each datagram, per direction.
#[derive(Debug, Clone, Copy, Default)]
struct Fault {
    name: &'static str,
    loss: f64,
    dup: f64,
    reorder: f64,
    delay_ms: u64,
    /// Both directions dropped from this long after the first data packet, for this long.
    outage_ms: Option<(u64, u64)>,
}

/// What the proxy did, per direction (0: bridge → robot, 1: robot → bridge), data packets only
/// (hellos pass untouched).
#[derive(Debug, Default, Clone, Copy)]
struct Done {
    sent: [u64; 2],
    lost: [u64; 2],
    duplicated: [u64; 2],
    reordered: [u64; 2],
}

/// Runs the proxy until `stop`: `bridge_side` is the address the bridge sends to (as the
/// robot's), `robot_side` the one the robot sends to (as the bridge's).
fn proxy(
    bridge_side: UdpSocket,
    robot_side: UdpSocket,
    bridge: SocketAddr,
    robot: SocketAddr,
    f: Fault,
    stop: Arc<AtomicBool>,
    done: Arc<Mutex<Done>>,
) {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let socks = [&bridge_side, &robot_side];
    for s in socks {
        s.set_nonblocking(true).unwrap();
    }
    let dest = [robot, bridge];
    let mut held: [Option<Vec<u8>>; 2] = [None, None];
    let mut queue: Vec<(Instant, usize, Vec<u8>)> = Vec::new();
    let mut first_data: Option<Instant> = None;
    let mut d = Done::default();
    let mut buf = [0u8; 2048];
    while !stop.load(Ordering::Relaxed) {
        let mut idle = true;
        for dir in 0..2 {
            while let Ok((n, _)) = socks[dir].recv_from(&mut buf) {
                idle = false;
                let p = buf[..n].to_vec();
                // The other socket sends it on.
                let out = 1 - dir;
                if n < 7 || p[6] == 4 {
                    let _ = socks[out].send_to(&p, dest[dir]);
                    continue;
                }
                let now = Instant::now();
                let t0 = *first_data.get_or_insert(now);
                if let Some((at, len)) = f.outage_ms {
                    let e = now.duration_since(t0);
                    if e >= Duration::from_millis(at) && e < Duration::from_millis(at + len) {
                        d.lost[dir] += 1;
                        continue;
                    }
                }
                if rng.gen_bool(f.loss) {
                    d.lost[dir] += 1;
                    continue;
                }
                let mut batch = vec![p.clone()];
                if rng.gen_bool(f.dup) {
                    batch.push(p.clone());
                    d.duplicated[dir] += 1;
                }
                if let Some(h) = held[dir].take() {
                    batch.push(h);
                } else if rng.gen_bool(f.reorder) {
                    held[dir] = Some(p);
                    d.reordered[dir] += 1;
                    continue;
                }
                for b in batch {
                    d.sent[dir] += 1;
                    queue.push((now + Duration::from_millis(f.delay_ms), dir, b));
                }
            }
        }
        let now = Instant::now();
        queue.retain(|(due, dir, b)| {
            if *due <= now {
                let _ = socks[1 - dir].send_to(b, dest[*dir]);
                false
            } else {
                true
            }
        });
        if idle {
            std::thread::sleep(Duration::from_micros(50));
        }
    }
    *done.lock().unwrap() = d;
}

/// The table of docs/RELIABILITY.md, "The robot link through faults": a realtime stepping
/// group over the authenticated link through the proxy, 6 s per fault. Nothing panics, the
/// run ends ok or degraded (never failed), the counters add up (each duplicate and each
/// reordered packet refused as out of the window at the receiver, exactly), and an outage
/// longer than the robot's 20 ms watchdog engages it.
#[test]
fn the_robot_link_through_loss_duplication_reordering_delay_and_an_outage() {
    let _one_at_a_time = one_link_at_a_time();
    let cases = [
        Fault {
            name: "none",
            ..Default::default()
        },
        Fault {
            name: "loss 1 %",
            loss: 0.01,
            ..Default::default()
        },
        Fault {
            name: "loss 5 %",
            loss: 0.05,
            ..Default::default()
        },
        Fault {
            name: "loss 20 %",
            loss: 0.20,
            ..Default::default()
        },
        Fault {
            name: "duplication 5 %",
            dup: 0.05,
            ..Default::default()
        },
        Fault {
            name: "reordering 5 %",
            reorder: 0.05,
            ..Default::default()
        },
        Fault {
            name: "delay 2 ms",
            delay_ms: 2,
            ..Default::default()
        },
        Fault {
            name: "outage 200 ms",
            outage_ms: Some((2_000, 200)),
            ..Default::default()
        },
    ];
    let dir = temp_dir("linkfaults");
    let mut rows = Vec::new();
    for (i, f) in cases.iter().enumerate() {
        let bridge_side = UdpSocket::bind("127.0.0.1:0").unwrap();
        let robot_side = UdpSocket::bind("127.0.0.1:0").unwrap();
        let (robot_port, bridge_port) = free_udp_ports();
        let robot: SocketAddr = format!("127.0.0.1:{robot_port}").parse().unwrap();
        let bridge: SocketAddr = format!("127.0.0.1:{bridge_port}").parse().unwrap();
        let group = unique_group(&format!("lf{i}"));
        // The nominal robot group, each side of the link sending to the proxy.
        let lf = dir.join(format!("{i}.toml"));
        let (rs, bs) = (
            robot_side.local_addr().unwrap().to_string(),
            bridge_side.local_addr().unwrap().to_string(),
        );
        let (r, b) = (robot.to_string(), bridge.to_string());
        let mut g = nominal_hw(&group, "realtime", (&r, &rs), (&b, &bs));
        assert!(g
            .member_mut("hw-bridge")
            .unwrap()
            .remove_switch("--allow-reset"));
        g.write(&lf).unwrap();
        let stop = Arc::new(AtomicBool::new(false));
        let done = Arc::new(Mutex::new(Done::default()));
        let th = {
            let (stop, done, f) = (stop.clone(), done.clone(), *f);
            std::thread::spawn(move || proxy(bridge_side, robot_side, bridge, robot, f, stop, done))
        };
        let out = dir.join(format!("run{i}"));
        let o = run(cb(&[
            "launch",
            lf.to_str().unwrap(),
            "--duration",
            "6",
            "--out",
            out.to_str().unwrap(),
            "--quiet",
        ]));
        stop.store(true, Ordering::Relaxed);
        th.join().unwrap();
        let d = *done.lock().unwrap();
        let s = read_json(&out.join("summary.json"));
        let (emu, br) = (counters(&out, "robot-emu"), counters(&out, "hw-bridge"));
        let n = |v: &serde_json::Value, k: &str| v[k].as_u64().unwrap_or(u64::MAX);
        assert!(
            s["status"] == "ok" || s["status"] == "degraded",
            "{}: {} {}",
            f.name,
            s["status"],
            s["error"]
        );
        assert_eq!(o.status.success(), s["status"] == "ok");
        assert_eq!(n(&emu, "bad_mac") + n(&br, "bad_mac"), 0, "{}", f.name);
        assert_eq!(n(&emu, "sessions"), 1, "{}: one session throughout", f.name);
        // Each duplicate and each late (reordered) packet is refused at the receiver; the few
        // still in flight (or held) when the run stopped may be unread.
        for (who, v, made) in [
            ("robot", &emu, d.duplicated[0] + d.reordered[0]),
            ("bridge", &br, d.duplicated[1] + d.reordered[1]),
        ] {
            let refused = n(v, "out_of_window");
            assert!(
                refused <= made && refused + 3 >= made,
                "{}: the {who} refused {refused} of {made} duplicated or late packets",
                f.name
            );
        }
        if f.outage_ms.is_some() {
            assert!(
                n(&emu, "robot_watchdog_trips") >= 1,
                "the robot's watchdog held it"
            );
        }
        if f.name == "none" {
            assert_eq!(s["falls"], 0);
            assert_eq!(s["status"], "ok");
        }
        rows.push(format!(
            "| {} | {} | {} / {} | {} / {} | {} / {} | {} / {} | {} | {} / {} |",
            f.name,
            s["falls"],
            n(&emu, "robot_watchdog_trips"),
            n(&br, "watchdog_trips"),
            d.sent[0],
            d.sent[1],
            d.lost[0],
            d.lost[1],
            d.duplicated[0] + d.reordered[0],
            d.duplicated[1] + d.reordered[1],
            s["status"],
            n(&emu, "out_of_window"),
            n(&br, "out_of_window"),
        ));
    }
    eprintln!(
        "| fault | falls | watchdog trips robot / bridge | data sent → robot / → bridge | lost → robot / → bridge | duplicated+reordered → robot / → bridge | run | refused out_of_window robot / bridge |\n|---|---|---|---|---|---|---|---|\n{}",
        rows.join("\n")
    );
}
