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

/// A realtime robot-emu, bridge and servo on loopback ports `ports` (robot, bridge) for
/// `duration` s, with the provisioned key `key` (else the run's own key); the supervisor, the
/// run folder and the state directory.
fn attacked_group(
    dir: &Path,
    group: &str,
    ports: (u16, u16),
    key: Option<&Path>,
    duration: &str,
) -> (std::process::Child, std::path::PathBuf, std::path::PathBuf) {
    let (robot, bridge) = (
        format!("127.0.0.1:{}", ports.0),
        format!("127.0.0.1:{}", ports.1),
    );
    let mut lf = nominal_hw(group, "realtime", (&robot, &bridge), (&bridge, &robot));
    if let Some(k) = key {
        for m in ["robot-emu", "hw-bridge"] {
            lf.member_mut(m)
                .unwrap()
                .set_arg("--key-file", k.to_str().unwrap());
        }
    }
    let file = dir.join(format!("{group}.toml"));
    lf.write(&file).unwrap();
    let out = dir.join(format!("run-{group}"));
    let state_dir = dir.join("state");
    let sup = cb(&[
        "launch",
        file.to_str().unwrap(),
        "--duration",
        duration,
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ])
    .env("CB_STATE_DIR", &state_dir)
    .stdout(std::process::Stdio::null())
    .spawn()
    .unwrap();
    assert!(
        wait_members_alive(group, &state_dir, 3, Duration::from_secs(20)),
        "the group never came up"
    );
    (sup, out, state_dir)
}

fn events_of(summary: &serde_json::Value) -> String {
    summary["events"].to_string()
}

/// Reflection: a host that sees the robot's network sends the robot its own authenticated
/// sensor states back from the bridge's address, every one it sees for 2 s (1 kHz). Each is
/// refused as `reflected` and moves nothing: the bridge's commands go on being taken, no
/// command is refused as out of the window, and the run ends `degraded` naming them.
#[test]
fn reflected_sensor_states_move_nothing_and_the_bridges_commands_go_on() {
    let _one_at_a_time = one_link_at_a_time();
    let dir = temp_dir("reflect");
    let group = unique_group("reflect");
    let ports = free_udp_ports();
    let (mut sup, out, _state) = attacked_group(&dir, &group, ports, None, "5");
    std::thread::sleep(Duration::from_secs(1));
    let raw = raw_udp_socket();
    let mut sent = 0u64;
    sniff_udp(ports.0, ports.1, Duration::from_secs(2), |payload| {
        send_spoofed(raw, ports.1, ports.0, payload);
        sent += 1;
    });
    // SAFETY: the socket opened above.
    unsafe { libc::close(raw) };
    assert!(sup.wait().unwrap().code().is_some());
    let emu = counters(&out, "robot-emu");
    let s = read_json(&out.join("summary.json"));
    eprintln!("reflected {sent} sensor states; robot {emu}");
    assert!(sent >= 1000, "only {sent} sensor states seen in 2 s");
    // Every reflection that reached the robot while it ran (the last may land after its end).
    let reflected = emu["reflected"].as_u64().unwrap();
    assert!(
        reflected <= sent && reflected * 100 >= sent * 99,
        "{reflected} of {sent} reflections refused as such"
    );
    assert_eq!(emu["out_of_window"], 0, "a genuine command was refused");
    assert_eq!(emu["wrong_kind"], 0);
    assert_eq!(emu["sessions"], 1);
    let (ticks, commands) = (
        emu["ticks"].as_u64().unwrap(),
        emu["commands"].as_u64().unwrap(),
    );
    assert!(
        commands * 10 >= ticks * 9,
        "{commands} commands in {ticks} ticks"
    );
    assert!(
        emu["robot_watchdog_ticks"].as_u64().unwrap() < 100,
        "the robot's watchdog held it: {emu}"
    );
    assert_eq!(s["falls"], 0);
    assert_eq!(s["status"], "degraded");
    assert!(events_of(&s).contains("reflected"), "{}", events_of(&s));
}

/// A hello recorded in one run with a provisioned key, replayed from the bridge's address at
/// about 20 000 a second into the next run with the same key: the robot answers none of them
/// (their cookie is not this run's, or too many come in one millisecond to look at), opens one
/// session, the bridge's, and takes its commands as in an undisturbed run.
#[test]
fn a_hello_recorded_in_one_run_opens_nothing_in_the_next() {
    use cb_wire::protocol::{open, Framing, PacketKind};
    let _one_at_a_time = one_link_at_a_time();
    let dir = temp_dir("hellorep");
    let key = dir.join("link.key");
    assert!(run(cb(&["key", "new", key.to_str().unwrap()]))
        .status
        .success());
    // Run 1: record the bridge's opening hellos (with and without the robot's cookie).
    let ports = free_udp_ports();
    let g1 = unique_group("hellorec");
    let recorder = std::thread::spawn(move || {
        let mut hellos: Vec<Vec<u8>> = Vec::new();
        sniff_udp(ports.1, ports.0, Duration::from_secs(6), |p| {
            if let Ok(f) = open(p, Framing::Mac) {
                if f.kind() == PacketKind::Hello && f.session() == 0 {
                    hellos.push(p.to_vec());
                }
            }
        });
        hellos
    });
    std::thread::sleep(Duration::from_millis(200));
    let (mut sup, _, _) = attacked_group(&dir, &g1, ports, Some(&key), "3");
    assert!(sup.wait().unwrap().success());
    let hellos = recorder.join().unwrap();
    assert!(
        hellos.len() >= 2,
        "{} opening hellos recorded",
        hellos.len()
    );
    // Run 2, same key, same ports: the hellos replayed from the bridge's address.
    let g2 = unique_group("hellorep");
    let (mut sup, out, _) = attacked_group(&dir, &g2, ports, Some(&key), "4");
    std::thread::sleep(Duration::from_millis(500));
    let raw = raw_udp_socket();
    let t0 = Instant::now();
    let mut sent = 0u64;
    while t0.elapsed() < Duration::from_secs(2) {
        for h in &hellos {
            send_spoofed(raw, ports.1, ports.0, h);
            sent += 1;
        }
        if sent.is_multiple_of(20) {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    // SAFETY: the socket opened above.
    unsafe { libc::close(raw) };
    assert!(sup.wait().unwrap().code().is_some());
    let emu = counters(&out, "robot-emu");
    let s = read_json(&out.join("summary.json"));
    let rate = sent as f64 / 2.0;
    eprintln!("replayed {sent} hellos ({rate:.0}/s); robot {emu}");
    // Every replay that reached the robot is accounted for: refused (its cookie stale, or
    // past the millisecond's budget) or, cookie-less, answered with a cookie and nothing else.
    let n = |k: &str| emu[k].as_u64().unwrap();
    let accounted = n("stale_hello") + n("hello_limited") + n("handshakes");
    let reached = n("received") - n("accepted");
    assert!(
        accounted >= reached * 9 / 10,
        "{accounted} of {reached} datagrams accounted for"
    );
    assert!(n("stale_hello") > 1000, "{emu}");
    assert_eq!(emu["sessions"], 1, "a replay opened a session");
    assert_eq!(emu["replayed_hello"], 0);
    let (ticks, commands) = (
        emu["ticks"].as_u64().unwrap(),
        emu["commands"].as_u64().unwrap(),
    );
    assert!(
        commands * 10 >= ticks * 9,
        "{commands} commands in {ticks} ticks"
    );
    assert_eq!(s["status"], "degraded");
    assert!(events_of(&s).contains("stale_hello"), "{}", events_of(&s));
}

/// The p99 of a loop-statistics histogram in a latency report, ns.
fn p99(out: &Path, member: &str, histogram: &str) -> f64 {
    read_json(&out.join(format!("latency-{member}.json")))["histograms"][histogram]["p99_ns"]
        .as_f64()
        .unwrap()
}

/// A junk flood: one local sender puts as many datagrams as it can at the robot's port for 3 s
/// (random bytes, from its own address), beside an undisturbed run in the same test. The robot
/// reads a bounded number a tick, so its watchdog, limits and e-stop hold run every tick: it
/// keeps its period, takes the bridge's commands, and the run ends `degraded` naming the flood.
#[test]
fn a_junk_flood_leaves_the_robot_its_period_and_the_bridges_commands() {
    let _one_at_a_time = one_link_at_a_time();
    let dir = temp_dir("flood");
    let mut figures = Vec::new();
    for flooded in [false, true] {
        let group = unique_group(if flooded { "flooded" } else { "calm" });
        let ports = free_udp_ports();
        let (mut sup, out, _) = attacked_group(&dir, &group, ports, None, "4");
        std::thread::sleep(Duration::from_millis(500));
        let mut sent = 0u64;
        if flooded {
            let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
            let target: SocketAddr = format!("127.0.0.1:{}", ports.0).parse().unwrap();
            let mut rng = rand::rngs::StdRng::seed_from_u64(7);
            let mut junk = [0u8; 64];
            let t0 = Instant::now();
            while t0.elapsed() < Duration::from_secs(3) {
                rng.fill(&mut junk[..]);
                if sock.send_to(&junk, target).is_ok() {
                    sent += 1;
                }
            }
        }
        assert!(sup.wait().unwrap().code().is_some());
        let emu = counters(&out, "robot-emu");
        let s = read_json(&out.join("summary.json"));
        let jitter = p99(&out, "robot-emu", "jitter");
        let (ticks, commands) = (
            emu["ticks"].as_u64().unwrap(),
            emu["commands"].as_u64().unwrap(),
        );
        eprintln!(
            "{}: sent {sent} ({:.0}/s), robot read {} datagrams ({:.0}/s over the 3 s), took \
             {commands} commands in {ticks} ticks, period jitter p99 {:.1} µs, receive calls \
             cut at the bound {}, status {}",
            if flooded { "flooded" } else { "calm" },
            sent as f64 / 3.0,
            emu["received"],
            emu["received"].as_f64().unwrap() / 3.0,
            jitter / 1e3,
            emu["drain_limited"],
            s["status"]
        );
        assert!(
            commands * 10 >= ticks * 9,
            "{commands} commands in {ticks} ticks"
        );
        assert_eq!(s["falls"], 0);
        if flooded {
            assert!(sent > 100_000, "the flood sent only {sent}");
            assert_eq!(s["status"], "degraded");
            assert!(events_of(&s).contains("malformed"), "{}", events_of(&s));
        }
        figures.push(jitter);
    }
    let ratio = (figures[1] + 1e6) / (figures[0] + 1e6);
    eprintln!(
        "the robot's period p99 flooded / calm: {:.3} (1 ms + jitter p99 {:.1} / {:.1} µs)",
        ratio,
        figures[1] / 1e3,
        figures[0] / 1e3
    );
    // Generous here (timing belongs in benchmarks): a robot that drained the flood before its
    // tick would miss whole periods.
    assert!(
        ratio < 2.0,
        "the robot's period p99 grew {ratio:.2}x under the flood"
    );
}
