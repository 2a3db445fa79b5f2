//! `cb-zenoh`: the Zenoh bridge as a member of a launch file.
//!
//! ```text
//! cb-zenoh --side robot --listen tls/0.0.0.0:7447 --export section \
//!          --import sim_control,policy,learner_stats --wait-for-peer \
//!          --tls-ca certs/ca.crt --tls-cert certs/robot.crt --tls-key certs/robot.key \
//!          --peer-name workstation
//! cb-zenoh --side workstation --connect tls/robot:7447 --import section \
//!          --export sim_control,policy,learner_stats \
//!          --tls-ca certs/ca.crt --tls-cert certs/workstation.crt \
//!          --tls-key certs/workstation.key --peer-name robot
//! ```
//!
//! Plain `tcp/` is for loopback only. A listening bridge with TLS counts the connections
//! refused before a session and the sessions under another certificate name; either makes
//! the run `degraded` (docs/SECURITY.md).
//!
//! With `--wait-for-peer` its first heartbeat waits for the peer's announcement, so members
//! started `after` it (the sim) start only once the link and the far learner are up (give the
//! launch file a `startup_timeout_s` to match). At its end it writes `link-<member>.json` and
//! `latency-<member>.json` into the run folder.

use anyhow::{Context, Result};
use cb_runtime::member::Heartbeater;
use cb_runtime::{report, signals, MemberEnv};
use cb_shm_types::{encode_name, member_state, LoopStats};
use cb_zenoh::{topics, Bridge, BridgeOptions};
use clap::Parser;
use std::time::{Duration, Instant};

/// Nap between rounds that moved nothing (chosen here: a section's round trip gains at most
/// this per hop, at a few per cent of a core while idle).
const IDLE_NAP: Duration = Duration::from_micros(50);

/// How often the loop statistics go out (chosen here: as the runner's, about once a second).
const STATS_EVERY: Duration = Duration::from_secs(1);

/// How long the goodbye is given to go out before the session closes (chosen here).
const GOODBYE_LINGER: Duration = Duration::from_millis(100);

#[derive(Debug, Parser)]
#[command(about = "Carry chosen soft topics of a group over a Zenoh link")]
struct Args {
    /// The link's name, the first chunk of every key; both ends give the same.
    #[arg(long, default_value = "cb")]
    link: String,
    /// This end's name (default: the group's name).
    #[arg(long)]
    side: Option<String>,
    /// Zenoh endpoint to listen on (`tcp/0.0.0.0:7447`); may be repeated.
    #[arg(long)]
    listen: Vec<String>,
    /// Zenoh endpoint to connect to (`tcp/robot.local:7447`); may be repeated.
    #[arg(long)]
    connect: Vec<String>,
    /// Topics to send, comma separated, in the order their publisher sends them.
    #[arg(long)]
    export: Vec<String>,
    /// Topics to receive, comma separated; `A:B` lands topic A on local topic B.
    #[arg(long)]
    import: Vec<String>,
    /// Allow the hard loop's topics (sensor, command, oscillator, estop): a test bench only.
    #[arg(long)]
    allow_hard: bool,
    /// Measure section→policy on the local `policy` topic too (beside `--import policy:X`).
    #[arg(long)]
    probe_local: bool,
    /// Report ready only once the peer has announced itself.
    #[arg(long)]
    wait_for_peer: bool,
    /// End (cleanly: as a clock master, the group's run) when the peer's group ends cleanly;
    /// a cut link does not end it.
    #[arg(long)]
    end_with_peer: bool,
    /// How long `--wait-for-peer` waits, s.
    #[arg(long, default_value_t = 60.0)]
    wait_s: f64,
    /// The lab CA's certificate (PEM; `cb certs new`): mutual TLS on `tls/` endpoints.
    #[arg(long)]
    tls_ca: Option<std::path::PathBuf>,
    /// This end's certificate (PEM), signed by the CA.
    #[arg(long)]
    tls_cert: Option<std::path::PathBuf>,
    /// This end's private key (PEM).
    #[arg(long)]
    tls_key: Option<std::path::PathBuf>,
    /// The common name of the peer's certificate: the only subject the access control allows.
    #[arg(long)]
    peer_name: Option<String>,
}

fn main() -> Result<()> {
    // The error it exits with also reaches `cb launch`'s message (CB_ERROR_FILE).
    cb_runtime::member::reporting_errors(run)
}

fn run() -> Result<()> {
    use std::io::IsTerminal;
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| "info,zenoh=warn,zenoh_transport=warn".into()),
        )
        .init();
    let args = Args::parse();
    signals::install();
    cb_runtime::runner::stop_with_parent();
    let env = MemberEnv::from_env("zenoh").map_err(anyhow::Error::msg)?;
    let (exports, imports) = topics::routes(&args.export, &args.import, args.allow_hard)?;
    let opts = BridgeOptions {
        link: args.link.clone(),
        side: args.side.clone().unwrap_or_else(|| env.group.clone()),
        listen: args.listen.clone(),
        connect: args.connect.clone(),
        exports,
        imports,
        probe_local: args.probe_local,
        tls: match (&args.tls_ca, &args.tls_cert, &args.tls_key, &args.peer_name) {
            // Relative paths resolve as every member's do: against the launch file's folder.
            (Some(ca), Some(cert), Some(key), Some(peer)) => Some(cb_zenoh::security::Tls {
                ca: env.resolve(ca),
                cert: env.resolve(cert),
                key: env.resolve(key),
                peer_name: peer.clone(),
            }),
            (None, None, None, None) => None,
            _ => anyhow::bail!(
                "--tls-ca, --tls-cert, --tls-key and --peer-name go together (cb certs new --out DIR writes the files)"
            ),
        },
    };
    let ctx = env.connect().context("joining the group")?;
    let mut hb = Heartbeater::new(&ctx)?;
    let mut stats = ctx.publisher::<LoopStats>()?;
    let mut stats_due = Instant::now();
    let mut rounds = 0u64;
    let mut bridge = Bridge::open(ctx, opts).context("opening the Zenoh link")?;
    let m = &env.member;
    if args.wait_for_peer {
        let t0 = Instant::now();
        while !bridge.peer_up() {
            if signals::terminate_requested() {
                return Ok(());
            }
            if t0.elapsed().as_secs_f64() > args.wait_s {
                anyhow::bail!(
                    "no peer announced itself on link `{}` within {} s (listening on {:?}, connecting to {:?})",
                    args.link,
                    args.wait_s,
                    args.listen,
                    args.connect
                );
            }
            bridge.step()?;
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    let mut result = Ok(());
    while !signals::terminate_requested() {
        let _ = hb.beat(member_state::RUNNING, 0, false);
        rounds += 1;
        if stats_due.elapsed() >= STATS_EVERY {
            // What `cb status` shows of this member: rounds, and the refused connections.
            stats_due = Instant::now();
            let mut s = LoopStats::default();
            s.member = encode_name(m);
            s.cycles = rounds;
            s.refused = bridge.alarms().iter().map(|(_, n)| n).sum();
            let _ = stats.publish(s, rounds);
        }
        if args.end_with_peer {
            if let Some(peer) = bridge.peer_ended() {
                tracing::info!("ending with peer `{peer}`");
                break;
            }
        }
        match bridge.step() {
            Ok(true) => {}
            Ok(false) => std::thread::sleep(IDLE_NAP),
            Err(e) => {
                result = Err(anyhow::Error::new(e).context("bridging"));
                break;
            }
        }
    }
    if result.is_ok() {
        // What is left, then a goodbye: the peer tells a clean end from a cut link.
        bridge.step()?;
        bridge.goodbye(GOODBYE_LINGER)?;
    }
    let r = bridge.report();
    if let Some(dir) = &env.out {
        std::fs::create_dir_all(dir).ok();
        let path = dir.join(format!("link-{m}.json"));
        std::fs::write(&path, serde_json::to_vec_pretty(&r)?)
            .with_context(|| format!("writing {}", path.display()))?;
        report::write(dir, m, &bridge.histograms(), &[])?;
        report::write_alarms(dir, m, &bridge.alarms())?;
    }
    let list = |v: &std::collections::BTreeMap<String, u64>| {
        v.iter()
            .map(|(k, n)| format!("{k} {n}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    eprintln!(
        "[{m}] link `{}`: sent {}; received {}; link lost {} time(s)",
        r.link,
        list(&r.sent),
        list(&r.received),
        r.events.iter().filter(|e| e.what == "lost").count()
    );
    if r.rejected.values().any(|n| *n > 0) {
        eprintln!("[{m}]   refused: {}", list(&r.rejected));
    }
    if r.refused_connections > 0 || r.foreign_peers > 0 {
        eprintln!(
            "[{m}]   {} connection(s) refused before a session, {} session(s) under another certificate name",
            r.refused_connections, r.foreign_peers
        );
    }
    for (name, l) in [
        ("over the link", &r.section_to_policy_link),
        ("local", &r.section_to_policy_local),
    ] {
        if let Some(l) = l {
            eprintln!(
                "[{m}]   section→policy {name}: p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs ({} sections)",
                l.p50_us, l.p99_us, l.max_us, l.n
            );
        }
    }
    result
}
