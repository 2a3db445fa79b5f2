//! `cb bench ipc`: round trip of a sensor-state-sized payload between two processes.
//!
//! Four transports, measured one after the other in one invocation, each against a child
//! process (`cb bench-peer`) that echoes every sample:
//! * `runtime`: the runtime's `Publisher`/`Subscriber` helpers, both ends busy-polling;
//! * `bare`: a bare iceoryx2 publish-subscribe ping-pong of the same payload (the baseline the
//!   helpers must stay within 1.2x of);
//! * `event`: the runtime's helpers woken by iceoryx2 events instead of polling;
//! * `udp`: a UDP loopback round trip of the same number of bytes.

use crate::stats;
use anyhow::{bail, Context, Result};
use cb_runtime::clock::monotonic_ns;
use cb_runtime::ipc::{Domain, GroupContext};
use cb_runtime::Histogram;
use cb_shm_types::SensorState;
use iceoryx2::prelude::*;
use serde_json::json;
use std::process::{Child, Command};
use std::time::Duration;

/// `cb bench-peer`'s arguments.
#[derive(clap::Args)]
pub struct PeerArgs {
    /// Which transport.
    pub kind: String,
    /// iceoryx2 prefix / group / UDP port.
    pub tag: String,
}

const WARMUP: usize = 500;
const PAYLOAD_BYTES: usize = core::mem::size_of::<SensorState>();

/// The benchmark's own iceoryx2 domain, made once per process and passed to the peer in its
/// environment (the members' `CB_IOX_PREFIX` and `CB_IOX_ROOT`); removed when the run ends.
fn bench_domain() -> Result<Domain> {
    if let Some(d) = Domain::from_env() {
        return Ok(d);
    }
    Ok(Domain::create("bench")?)
}

static DOMAIN: std::sync::OnceLock<Domain> = std::sync::OnceLock::new();

/// This process's benchmark domain ([`bench_domain`], made at the first call).
fn shared_domain() -> Result<Domain> {
    if let Some(d) = DOMAIN.get() {
        return Ok(d.clone());
    }
    let d = bench_domain()?;
    Ok(DOMAIN.get_or_init(|| d).clone())
}

fn bench_domain_env() -> Vec<(&'static str, String)> {
    DOMAIN.get().map_or_else(Vec::new, |d| {
        vec![
            (cb_runtime::domain::PREFIX_ENV, d.prefix().to_string()),
            (cb_runtime::domain::ROOT_ENV, d.root().display().to_string()),
        ]
    })
}

fn spawn_peer(kind: &str, tag: &str) -> Result<Child> {
    let exe = std::env::current_exe()?;
    Command::new(exe)
        .args(["bench-peer", kind, tag])
        .envs(bench_domain_env())
        .spawn()
        .context("spawning the bench peer")
}

fn spin_until<T>(mut f: impl FnMut() -> Option<T>, timeout_ns: u64) -> Option<T> {
    let t0 = monotonic_ns();
    loop {
        if let Some(v) = f() {
            return Some(v);
        }
        if monotonic_ns() - t0 > timeout_ns {
            return None;
        }
        core::hint::spin_loop();
    }
}

/// Ping-pong with the runtime's helpers; `event` wakes by iceoryx2 events instead of polling.
fn runtime_rtt(samples: usize, event: bool) -> Result<Histogram> {
    let tag = format!("cbb{}{}", std::process::id(), if event { "e" } else { "r" });
    let domain = shared_domain()?;
    let ping_ctx = GroupContext::new(&format!("{tag}a"), "bench", &domain)?;
    let pong_ctx = GroupContext::new(&format!("{tag}b"), "bench", &domain)?;
    let mut ping = ping_ctx.publisher::<SensorState>()?;
    let mut pong = pong_ctx.subscriber::<SensorState>(16)?;
    let (notifier, listener) = if event {
        let n = ping_ctx
            .node()
            .service_builder(
                &ServiceName::new(&format!("{tag}/ev_ping"))
                    .map_err(|e| anyhow::anyhow!("{e:?}"))?,
            )
            .event()
            .open_or_create()
            .map_err(|e| anyhow::anyhow!("{e:?}"))?;
        let l = ping_ctx
            .node()
            .service_builder(
                &ServiceName::new(&format!("{tag}/ev_pong"))
                    .map_err(|e| anyhow::anyhow!("{e:?}"))?,
            )
            .event()
            .open_or_create()
            .map_err(|e| anyhow::anyhow!("{e:?}"))?;
        (
            Some(
                n.notifier_builder()
                    .create()
                    .map_err(|e| anyhow::anyhow!("{e:?}"))?,
            ),
            Some(
                l.listener_builder()
                    .create()
                    .map_err(|e| anyhow::anyhow!("{e:?}"))?,
            ),
        )
    } else {
        (None, None)
    };
    let mut child = spawn_peer(if event { "event" } else { "runtime" }, &tag)?;
    let mut h = Histogram::new();
    let payload = SensorState::default();
    // Connect: ping until the first pong comes back.
    let mut up = false;
    for _ in 0..500 {
        ping.publish(payload, 0)?;
        if let Some(n) = &notifier {
            let _ = n.notify();
        }
        if spin_until(|| pong.receive().ok().flatten(), 10_000_000).is_some() {
            up = true;
            break;
        }
    }
    if !up {
        let _ = child.kill();
        bail!("bench peer did not answer");
    }
    while pong.receive()?.is_some() {}
    for i in 0..samples + WARMUP {
        let t0 = monotonic_ns();
        ping.publish(payload, i as u64 + 1)?;
        let got = if let (Some(n), Some(l)) = (&notifier, &listener) {
            let _ = n.notify();
            let mut r = pong.receive()?;
            while r.is_none() {
                let _ = l.timed_wait(|_| {}, Duration::from_millis(100));
                r = pong.receive()?;
            }
            r
        } else {
            spin_until(|| pong.receive().ok().flatten(), 1_000_000_000)
        };
        let dt = monotonic_ns() - t0;
        if got.is_none() {
            bail!("lost a pong");
        }
        if i >= WARMUP {
            h.record(dt);
        }
    }
    ping.publish(payload, u64::MAX)?; // tells the peer to stop
    if let Some(n) = &notifier {
        let _ = n.notify();
    }
    let _ = child.wait();
    Ok(h)
}

type BareSvc =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, SensorState, ()>;

fn bare_service(node: &Node<ipc::Service>, name: &str) -> Result<BareSvc> {
    node.service_builder(&ServiceName::new(name).map_err(|e| anyhow::anyhow!("{e:?}"))?)
        .publish_subscribe::<SensorState>()
        .open_or_create()
        .map_err(|e| anyhow::anyhow!("{e:?}"))
}

fn bare_node() -> Result<Node<ipc::Service>> {
    let config = shared_domain()?.config()?;
    NodeBuilder::new()
        .config(&config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| anyhow::anyhow!("{e:?}"))
}

/// Ping-pong with bare iceoryx2 calls (the baseline).
fn bare_rtt(samples: usize) -> Result<Histogram> {
    let tag = format!("cbb{}b", std::process::id());
    let node = bare_node()?;
    let ping_s = bare_service(&node, &format!("{tag}/ping"))?;
    let pong_s = bare_service(&node, &format!("{tag}/pong"))?;
    let ping = ping_s
        .publisher_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let pong = pong_s
        .subscriber_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let mut child = spawn_peer("bare", &tag)?;
    let mut payload = SensorState::default();
    let mut up = false;
    for _ in 0..500 {
        ping.send_copy(payload)
            .map_err(|e| anyhow::anyhow!("{e:?}"))?;
        if spin_until(|| pong.receive().ok().flatten(), 10_000_000).is_some() {
            up = true;
            break;
        }
    }
    if !up {
        let _ = child.kill();
        bail!("bare peer did not answer");
    }
    while pong.receive().ok().flatten().is_some() {}
    let mut h = Histogram::new();
    for i in 0..samples + WARMUP {
        payload.header.tick = i as u64 + 1;
        let t0 = monotonic_ns();
        ping.send_copy(payload)
            .map_err(|e| anyhow::anyhow!("{e:?}"))?;
        let got = spin_until(|| pong.receive().ok().flatten(), 1_000_000_000);
        let dt = monotonic_ns() - t0;
        if got.is_none() {
            bail!("lost a pong");
        }
        if i >= WARMUP {
            h.record(dt);
        }
    }
    payload.header.tick = u64::MAX;
    ping.send_copy(payload)
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    let _ = child.wait();
    Ok(h)
}

/// UDP loopback round trip of the same number of bytes (blocking sockets).
pub fn udp_rtt(samples: usize) -> Result<Histogram> {
    let sock = std::net::UdpSocket::bind("127.0.0.1:0")?;
    sock.set_read_timeout(Some(Duration::from_secs(2)))?;
    let port = sock.local_addr()?.port();
    let mut child = spawn_peer("udp", &port.to_string())?;
    let mut buf = [0u8; PAYLOAD_BYTES];
    // The peer sends a hello from its own port.
    let (_, peer) = sock
        .recv_from(&mut buf)
        .context("udp peer did not say hello")?;
    sock.connect(peer)?;
    let mut h = Histogram::new();
    let msg = [7u8; PAYLOAD_BYTES];
    for i in 0..samples + WARMUP {
        let t0 = monotonic_ns();
        sock.send(&msg)?;
        sock.recv(&mut buf)?;
        let dt = monotonic_ns() - t0;
        if i >= WARMUP {
            h.record(dt);
        }
    }
    sock.send(&[0u8; 1])?; // stop
    let _ = child.wait();
    Ok(h)
}

/// The far end: echoes until told to stop.
pub fn peer(kind: &str, tag: &str) -> Result<()> {
    match kind {
        "runtime" | "event" => {
            let event = kind == "event";
            let domain = shared_domain()?;
            let ping_ctx = GroupContext::new(&format!("{tag}a"), "peer", &domain)?;
            let pong_ctx = GroupContext::new(&format!("{tag}b"), "peer", &domain)?;
            let mut ping = ping_ctx.subscriber::<SensorState>(16)?;
            let mut pong = pong_ctx.publisher::<SensorState>()?;
            let (notifier, listener) = if event {
                let l = ping_ctx
                    .node()
                    .service_builder(
                        &ServiceName::new(&format!("{tag}/ev_ping"))
                            .map_err(|e| anyhow::anyhow!("{e:?}"))?,
                    )
                    .event()
                    .open_or_create()
                    .map_err(|e| anyhow::anyhow!("{e:?}"))?;
                let n = ping_ctx
                    .node()
                    .service_builder(
                        &ServiceName::new(&format!("{tag}/ev_pong"))
                            .map_err(|e| anyhow::anyhow!("{e:?}"))?,
                    )
                    .event()
                    .open_or_create()
                    .map_err(|e| anyhow::anyhow!("{e:?}"))?;
                (
                    Some(
                        n.notifier_builder()
                            .create()
                            .map_err(|e| anyhow::anyhow!("{e:?}"))?,
                    ),
                    Some(
                        l.listener_builder()
                            .create()
                            .map_err(|e| anyhow::anyhow!("{e:?}"))?,
                    ),
                )
            } else {
                (None, None)
            };
            let t_end = monotonic_ns() + 120_000_000_000;
            while monotonic_ns() < t_end {
                let got = if let Some(l) = &listener {
                    match ping.receive()? {
                        Some(s) => Some(s),
                        None => {
                            let _ = l.timed_wait(|_| {}, Duration::from_millis(100));
                            ping.receive()?
                        }
                    }
                } else {
                    ping.receive()?
                };
                if let Some(s) = got {
                    if s.header.tick == u64::MAX {
                        break;
                    }
                    pong.publish(s, s.header.tick)?;
                    if let Some(n) = &notifier {
                        let _ = n.notify();
                    }
                } else if listener.is_none() {
                    core::hint::spin_loop();
                }
            }
            Ok(())
        }
        "bare" => {
            let node = bare_node()?;
            let ping_s = bare_service(&node, &format!("{tag}/ping"))?;
            let pong_s = bare_service(&node, &format!("{tag}/pong"))?;
            let ping = ping_s
                .subscriber_builder()
                .create()
                .map_err(|e| anyhow::anyhow!("{e:?}"))?;
            let pong = pong_s
                .publisher_builder()
                .create()
                .map_err(|e| anyhow::anyhow!("{e:?}"))?;
            let t_end = monotonic_ns() + 120_000_000_000;
            while monotonic_ns() < t_end {
                if let Some(s) = ping.receive().map_err(|e| anyhow::anyhow!("{e:?}"))? {
                    if s.header.tick == u64::MAX {
                        break;
                    }
                    pong.send_copy(*s).map_err(|e| anyhow::anyhow!("{e:?}"))?;
                } else {
                    core::hint::spin_loop();
                }
            }
            Ok(())
        }
        "udp" => {
            let port: u16 = tag.parse()?;
            let sock = std::net::UdpSocket::bind("127.0.0.1:0")?;
            sock.set_read_timeout(Some(Duration::from_secs(5)))?;
            sock.connect(("127.0.0.1", port))?;
            sock.send(&[1u8])?;
            let mut buf = [0u8; PAYLOAD_BYTES];
            loop {
                let n = sock.recv(&mut buf)?;
                if n == 1 {
                    break;
                }
                sock.send(&buf[..n])?;
            }
            Ok(())
        }
        _ => bail!("unknown bench peer `{kind}`"),
    }
}

pub fn run(samples: usize, as_json: bool) -> Result<()> {
    let samples = samples.max(100);
    let measured = (|| -> Result<_> {
        Ok((
            runtime_rtt(samples, false)?,
            bare_rtt(samples)?,
            runtime_rtt(samples / 4, true)?,
        ))
    })();
    // Every node is closed by now: the domain goes, whatever the measurements gave.
    if let Some(d) = DOMAIN.get() {
        d.remove();
    }
    let (rt, bare, ev) = measured?;
    let udp = udp_rtt(samples)?;
    let p = |h: &Histogram, q: f64| h.percentile(q) as f64 / 1e3;
    let v = stats::merge(&[
        stats::keys("rtt", &rt),
        stats::keys("bare_rtt", &bare),
        stats::keys("event_rtt", &ev),
        stats::keys("udp_rtt", &udp),
        json!({
            "samples": samples,
            "payload_bytes": PAYLOAD_BYTES,
            "ratio_runtime_to_bare_p50": p(&rt, 50.0) / p(&bare, 50.0),
            "ratio_runtime_to_bare_p99": p(&rt, 99.0) / p(&bare, 99.0),
            "ratio_udp_to_runtime_p99": p(&udp, 99.0) / p(&rt, 99.0),
        }),
    ]);
    if as_json {
        println!("{}", serde_json::to_string(&v)?);
    } else {
        println!(
            "IPC round trip, {PAYLOAD_BYTES}-byte payload, {samples} samples (event: {})",
            samples / 4
        );
        println!("{}", stats::header());
        println!("{}", stats::row("runtime helpers, busy-polled", &rt));
        println!("{}", stats::row("bare iceoryx2, busy-polled", &bare));
        println!("{}", stats::row("runtime helpers, event-woken", &ev));
        println!("{}", stats::row("UDP loopback", &udp));
        println!(
            "runtime/bare: p50 {:.2}x, p99 {:.2}x   UDP/runtime p99: {:.1}x",
            v["ratio_runtime_to_bare_p50"].as_f64().unwrap_or(0.0),
            v["ratio_runtime_to_bare_p99"].as_f64().unwrap_or(0.0),
            v["ratio_udp_to_runtime_p99"].as_f64().unwrap_or(0.0)
        );
    }
    Ok(())
}
