//! `cb topic list|echo|hz`: a running group's topics, read from shared memory, as `ros2 topic`.
//!
//! `echo` and `hz` join the group as one more subscriber. iceoryx2 publishers never wait for a
//! subscriber (safe overflow), so attaching changes nothing for the hard loops but the CPU it
//! takes: `cb bench topic` measures the servo's tick-to-command latency with and without an
//! `echo` attached.

use anyhow::{bail, Context, Result};
use cb_logger::Recorder;
use cb_runtime::clock::{monotonic_ns, sleep_ns};
use cb_runtime::histogram::Histogram;
use cb_runtime::ipc::{list_services, Domain};
use cb_runtime::signals;
use cb_shm_types::describe::fields_of;
use std::collections::{BTreeSet, HashMap};
use std::io::Write;
use std::path::PathBuf;

#[derive(clap::Subcommand)]
pub enum TopicCmd {
    /// Every topic of the group with its payload type.
    List {
        /// The group.
        #[arg(long)]
        group: String,
        /// JSON on stdout.
        #[arg(long)]
        json: bool,
    },
    /// Each sample's decoded fields, one JSON object a line.
    Echo {
        /// The group.
        #[arg(long)]
        group: String,
        /// Topic: `sensor` or `cb/<group>/sensor`.
        topic: String,
        /// Stop after this many samples.
        #[arg(long)]
        count: Option<u64>,
        /// Print every Nth sample.
        #[arg(long, default_value_t = 1)]
        every: u64,
        /// Write to this file instead of stdout.
        #[arg(long)]
        output: Option<PathBuf>,
    },
    /// The topic's rate from the publishers' stamps, its period spread and lost samples: a
    /// line a second, and the whole run at the end.
    Hz {
        /// The group.
        #[arg(long)]
        group: String,
        /// Topic: `sensor` or `cb/<group>/sensor`.
        topic: String,
        /// Stop after this many seconds (default: at Ctrl-C).
        #[arg(long)]
        duration: Option<f64>,
        /// Only the final figures, as one JSON object.
        #[arg(long)]
        json: bool,
    },
}

/// `cb topic`.
pub fn main(cmd: TopicCmd) -> Result<()> {
    match cmd {
        TopicCmd::List { group, json } => list(&group, json),
        TopicCmd::Echo {
            group,
            topic,
            count,
            every,
            output,
        } => echo(&EchoOptions {
            group,
            topic,
            count,
            every,
            output,
        }),
        TopicCmd::Hz {
            group,
            topic,
            duration,
            json,
        } => hz(&group, &topic, duration, json),
    }
}

/// How often `echo` and `hz` drain their subscription, ns (chosen here: 1 ms, a 1 kHz topic's
/// period; a subscription holds 4 s of it, so a late drain loses nothing).
const POLL_NS: u64 = 1_000_000;
/// How long `echo` and `hz` wait for the topic to appear before giving up, ns: a group still
/// starting (no service yet), and a running group that lacks it (chosen here).
const APPEAR_NS: u64 = 10_000_000_000;
const ABSENT_NS: u64 = 2_000_000_000;

/// The iceoryx2 domain of a running group, from its state file.
fn domain_of(group: &str) -> Result<Domain> {
    Ok(crate::attach::running(group)?.1)
}

/// The service name of `topic` in `group`: `sensor` and `cb/<group>/sensor` both name it.
pub fn service_of(group: &str, topic: &str) -> String {
    let full = format!("cb/{group}/");
    if topic.starts_with(&full) {
        topic.to_string()
    } else {
        format!("{full}{}", topic.trim_start_matches('/'))
    }
}

/// `cb topic list --group G`: every service of the group, with its payload type.
pub fn list(group: &str, as_json: bool) -> Result<()> {
    let domain = domain_of(group)?;
    let deadline = crate::attach::open_deadline(group);
    let services = list_services(&domain, &format!("cb/{group}/"))
        .with_context(|| format!("listing the services of group `{group}`"))?;
    deadline.disarm();
    if services.is_empty() {
        bail!(
            "group `{group}` is not running: no services under cb/{group}/ (iceoryx2 prefix `{}`)",
            domain.prefix()
        );
    }
    if as_json {
        let v: Vec<_> = services
            .iter()
            .map(|s| {
                serde_json::json!({
                    "topic": s.name,
                    "type": s.type_name,
                    "known": fields_of(&s.type_name).is_some(),
                })
            })
            .collect();
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    for s in &services {
        let known = if fields_of(&s.type_name).is_some() {
            ""
        } else {
            "  (unknown to this build)"
        };
        println!("{:<36} {}{known}", s.name, s.type_name);
    }
    Ok(())
}

/// Joins `group` and subscribes to `service` alone, waiting up to [`APPEAR_NS`] for it.
fn subscribe(group: &str, service: &str, what: &str) -> Result<Recorder> {
    // A group that is starting has its state file within moments: wait for it as for a topic.
    let start = monotonic_ns();
    let domain = loop {
        match domain_of(group) {
            Ok(d) => break d,
            Err(e) if monotonic_ns() - start > APPEAR_NS || signals::terminate_requested() => {
                return Err(e)
            }
            Err(_) => sleep_ns(100_000_000),
        }
    };
    let mut only = BTreeSet::new();
    only.insert(service.to_string());
    let member = format!("cbtopic{what}{}", std::process::id());
    let deadline = crate::attach::open_deadline(group);
    let mut r = Recorder::only(group, &member, &domain, only)
        .with_context(|| format!("joining group `{group}`"))?;
    deadline.disarm();
    while r.topics().is_empty() {
        let names: Vec<String> = list_services(&domain, &format!("cb/{group}/"))
            .unwrap_or_default()
            .into_iter()
            .map(|s| s.name)
            .collect();
        let limit = if names.is_empty() {
            APPEAR_NS
        } else {
            ABSENT_NS
        };
        if monotonic_ns() - start > limit || signals::terminate_requested() {
            bail!(
                "no topic {service} in group `{group}` after {} s (topics: {})",
                limit / 1_000_000_000,
                if names.is_empty() {
                    "none: is the group running?".to_string()
                } else {
                    names.join(", ")
                }
            );
        }
        sleep_ns(100_000_000);
        r.rescan()?;
    }
    Ok(r)
}

/// What `cb topic echo` does.
#[derive(Debug, Clone)]
pub struct EchoOptions {
    /// Group.
    pub group: String,
    /// Topic (`sensor` or `cb/<group>/sensor`).
    pub topic: String,
    /// Stop after this many samples printed.
    pub count: Option<u64>,
    /// Print every Nth sample (1: all).
    pub every: u64,
    /// Write here instead of stdout.
    pub output: Option<PathBuf>,
}

/// `cb topic echo`: each sample's decoded fields, one JSON object a line (the logger's JSON
/// encoding: header, then every field of the payload's field table).
pub fn echo(o: &EchoOptions) -> Result<()> {
    if o.every == 0 {
        bail!("--every 0: must be at least 1");
    }
    signals::install();
    let service = service_of(&o.group, &o.topic);
    let mut r = subscribe(&o.group, &service, "echo")?;
    let mut out: Box<dyn Write> = match &o.output {
        Some(p) => Box::new(std::io::BufWriter::new(
            std::fs::File::create(p).with_context(|| format!("creating {}", p.display()))?,
        )),
        None => Box::new(std::io::BufWriter::new(std::io::stdout().lock())),
    };
    let (mut seen, mut printed) = (0u64, 0u64);
    let mut line = Vec::with_capacity(4096);
    let mut failed: Option<std::io::Error> = None;
    while !signals::terminate_requested() && o.count.is_none_or(|c| printed < c) {
        r.poll_with(&mut |_, type_name, bytes, _| {
            seen += 1;
            if !(seen - 1).is_multiple_of(o.every) || o.count.is_some_and(|c| printed >= c) {
                return Ok(());
            }
            if let Some((fields, _)) = fields_of(type_name) {
                line.clear();
                cb_logger::json::encode(bytes, fields, &mut line);
                line.push(b'\n');
                if let Err(e) = out.write_all(&line) {
                    failed.get_or_insert(e);
                }
                printed += 1;
            }
            Ok(())
        })?;
        if let Some(e) = failed.take() {
            // A closed pipe (`| head`) ends the echo quietly, as ros2's does.
            if e.kind() == std::io::ErrorKind::BrokenPipe {
                return Ok(());
            }
            return Err(e).context("writing the echo");
        }
        let _ = out.flush();
        sleep_ns(POLL_NS);
    }
    let _ = out.flush();
    Ok(())
}

/// What `cb topic hz` reports, over its window or its whole run.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct Rate {
    /// Topic.
    pub topic: String,
    /// Samples received.
    pub samples: u64,
    /// Mean rate, Hz, from the publishers' stamps (first to last sample).
    pub rate_hz: f64,
    /// Period between consecutive samples of one publisher, µs: min, p50, p99, max.
    pub period_us_min: f64,
    /// Median period.
    pub period_us_p50: f64,
    /// 99th percentile.
    pub period_us_p99: f64,
    /// Longest.
    pub period_us_max: f64,
    /// Samples lost (gaps in the publishers' `seq`).
    pub missed: u64,
    /// Publishers seen.
    pub publishers: usize,
}

#[derive(Default)]
struct RateMeter {
    samples: u64,
    first_ns: Option<u64>,
    last_ns: u64,
    periods: Histogram,
    last: HashMap<u128, (u64, u64)>,
    missed: u64,
}

impl RateMeter {
    fn add(&mut self, bytes: &[u8], publisher: u128) {
        let word = |i: usize| {
            let mut a = [0u8; 8];
            a.copy_from_slice(&bytes[8 * i..8 * i + 8]);
            u64::from_ne_bytes(a)
        };
        // Header: tick, stamp_ns, seq (cb_shm_types::Header).
        let (stamp, seq) = (word(1), word(2));
        self.samples += 1;
        self.first_ns.get_or_insert(stamp);
        self.last_ns = self.last_ns.max(stamp);
        if let Some((s0, q0)) = self.last.insert(publisher, (stamp, seq)) {
            if seq > q0 + 1 {
                self.missed += seq - q0 - 1;
            } else if seq == q0 + 1 {
                self.periods.record(stamp.saturating_sub(s0));
            }
        }
    }

    fn rate(&self, topic: &str) -> Rate {
        let span = self.last_ns.saturating_sub(self.first_ns.unwrap_or(0));
        let p = |q: f64| self.periods.percentile(q) as f64 * 1e-3;
        Rate {
            topic: topic.to_string(),
            samples: self.samples,
            rate_hz: if span > 0 && self.samples > 1 {
                (self.samples - 1) as f64 * 1e9 / span as f64
            } else {
                0.0
            },
            period_us_min: self.periods.min() as f64 * 1e-3,
            period_us_p50: p(50.0),
            period_us_p99: p(99.0),
            period_us_max: self.periods.max() as f64 * 1e-3,
            missed: self.missed,
            publishers: self.last.len(),
        }
    }
}

/// `cb topic hz`: the topic's rate, from the publishers' own stamps (so a late drain here does
/// not show as jitter), and the samples lost; a line a second, and the whole run at the end.
pub fn hz(group: &str, topic: &str, duration: Option<f64>, as_json: bool) -> Result<()> {
    if let Some(d) = duration {
        if !(d.is_finite() && d > 0.0) {
            bail!("--duration {d}: must be a positive number of seconds");
        }
    }
    signals::install();
    let service = service_of(group, topic);
    let mut r = subscribe(group, &service, "hz")?;
    let (mut all, mut window) = (RateMeter::default(), RateMeter::default());
    let start = monotonic_ns();
    let mut next_line = start + 1_000_000_000;
    let end = duration.map(|d| start + (d * 1e9) as u64);
    while !signals::terminate_requested() && end.is_none_or(|e| monotonic_ns() < e) {
        r.poll_with(&mut |_, _, bytes, publisher| {
            all.add(bytes, publisher);
            window.add(bytes, publisher);
            Ok(())
        })?;
        let now = monotonic_ns();
        if now >= next_line && !as_json {
            let w = window.rate(&service);
            println!(
                "average rate: {:.1} Hz   period µs min {:.0} p50 {:.0} p99 {:.0} max {:.0}   lost {}   window: {}",
                w.rate_hz, w.period_us_min, w.period_us_p50, w.period_us_p99, w.period_us_max, w.missed, w.samples
            );
            window = RateMeter::default();
            next_line = now + 1_000_000_000;
        }
        sleep_ns(POLL_NS);
    }
    let total = all.rate(&service);
    if as_json {
        println!("{}", serde_json::to_string(&total)?);
    } else {
        println!(
            "{}: {:.1} Hz over {} samples from {} publisher(s), {} lost",
            total.topic, total.rate_hz, total.samples, total.publishers, total.missed
        );
    }
    Ok(())
}

/// `cb bench topic`: the servo's tick-to-command latency in two realtime runs of the built-in
/// sim + servo group (SCHED_FIFO 80 where permitted), without and then with `cb topic echo` of
/// the 1 kHz sensor topic attached (decoding every sample into a file).
pub fn bench(seconds: f64, as_json: bool) -> Result<()> {
    use crate::latency::{measure, LatencyOptions, Load};
    let dir = std::env::temp_dir().join(format!("cb-bench-topic-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let mut runs = Vec::new();
    for echo in [false, true] {
        let o = LatencyOptions {
            launch: None,
            duration_s: seconds,
            load: Load::None,
            logger: false,
            echo,
            out: dir.join(if echo { "with" } else { "without" }),
            priority: 80,
            udp_samples: 1000,
        };
        let (series, _) = measure(&o)?;
        let t2c = &series
            .iter()
            .find(|s| s.name == "tick_to_cmd")
            .expect("measured")
            .hist;
        let lines = std::fs::read_to_string(o.out.join("echo.jsonl"))
            .map_or(0, |t| t.lines().count() as u64);
        runs.push((crate::stats::us(t2c), t2c.count(), lines));
    }
    let (without, with) = (&runs[0], &runs[1]);
    let ratio = with.0[1] / without.0[1].max(1e-9);
    let _ = std::fs::remove_dir_all(&dir);
    if as_json {
        let v = serde_json::json!({
            "tick_to_cmd_us_without_echo": without.0,
            "tick_to_cmd_us_with_echo": with.0,
            "tick_to_cmd_p99_ratio": ratio,
            "ticks_without_echo": without.1,
            "ticks_with_echo": with.1,
            "echoed_samples": with.2,
            "seconds": seconds,
        });
        println!("{}", serde_json::to_string(&v)?);
        return Ok(());
    }
    println!("realtime sim + servo group, {seconds} s each, SCHED_FIFO 80 where permitted:");
    println!(
        "{:<34} {:>9} {:>9} {:>9} {:>10}",
        "tick-to-command µs", "p50", "p99", "p99.9", "max"
    );
    for (name, r) in [
        ("without echo", without),
        ("with `cb topic echo sensor`", with),
    ] {
        println!(
            "{name:<34} {:>9.1} {:>9.1} {:>9.1} {:>10.1}",
            r.0[0], r.0[1], r.0[2], r.0[3]
        );
    }
    println!(
        "with/without at p99: {ratio:.2}x; the echo decoded {} sensor samples",
        with.2
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use cb_shm_types::describe::as_bytes;
    use cb_shm_types::SensorState;

    #[test]
    fn a_topic_is_named_short_or_in_full() {
        assert_eq!(service_of("g", "sensor"), "cb/g/sensor");
        assert_eq!(service_of("g", "cb/g/sensor"), "cb/g/sensor");
        assert_eq!(service_of("g", "/sensor"), "cb/g/sensor");
    }

    #[test]
    fn the_rate_comes_from_the_stamps_and_gaps_count_as_lost() {
        let mut m = RateMeter::default();
        for k in 1..=1001u64 {
            if k == 500 {
                continue; // one sample lost
            }
            let mut s = SensorState::default();
            s.header.seq = k;
            s.header.stamp_ns = 5_000_000_000 + k * 1_000_000;
            m.add(as_bytes(&s), 7);
        }
        let r = m.rate("cb/g/sensor");
        assert_eq!((r.samples, r.missed, r.publishers), (1000, 1, 1));
        // 999 intervals over 1 s: the lost sample's gap is not a period.
        assert!((r.rate_hz - 999.0).abs() < 1e-6, "{}", r.rate_hz);
        assert!(
            (r.period_us_p50 - 1000.0).abs() < 20.0,
            "{}",
            r.period_us_p50
        );
        assert!(r.period_us_max < 1100.0, "{}", r.period_us_max);
    }
}
