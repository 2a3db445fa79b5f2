//! `cb latency`: real-time evidence for a whole group, against the machine's own limit.
//!
//! Launches a group in realtime mode (the built-in sim + servo, or `--launch FILE`), and in the
//! same run a plain `clock_nanosleep` 1 kHz loop at the same SCHED_FIFO priority (the
//! cyclictest method), optionally the logger and a background load. The members write their
//! histograms into the run folder at exit (`cb_runtime::report`); this tool merges them with
//! the baseline and a UDP loopback round trip, and writes `latency.csv` (every histogram,
//! bucket by bucket), `latency.png` (exceedance curves) and `latency.json`.

use crate::stats;
use anyhow::{bail, Context, Result};
use cb_runtime::supervisor::{RunOptions, Supervisor};
use cb_runtime::{Histogram, LaunchFile, Mode};
use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// `cb latency`'s arguments.
#[derive(clap::Args)]
pub struct LatencyArgs {
    /// Launch file (default: the built-in sim + servo at SCHED_FIFO 80).
    #[arg(long)]
    pub launch: Option<PathBuf>,
    /// Run length, s.
    #[arg(long, default_value_t = 10.0)]
    pub duration: f64,
    /// Background load while measuring.
    #[arg(long, value_enum, default_value = "none")]
    pub load: Load,
    /// Attach the MCAP logger to the group while measuring.
    #[arg(long)]
    pub logger: bool,
    /// Run folder (reports, latency.csv, latency.png, latency.json).
    #[arg(long, default_value = "runs/latency")]
    pub out: PathBuf,
    /// SCHED_FIFO priority of the baseline loop (the members' own come from the file).
    #[arg(long, default_value_t = 80)]
    pub priority: u8,
    /// Fail when the servo misses more deadlines than this.
    #[arg(long)]
    pub max_miss: Option<u64>,
    /// Fail when tick-to-command p99.9 exceeds this, µs.
    #[arg(long)]
    pub p999_us: Option<f64>,
    /// Fail when tick-to-command p99 exceeds this, µs.
    #[arg(long)]
    pub p99_us: Option<f64>,
    /// One JSON object on stdout.
    #[arg(long)]
    pub json: bool,
}

/// `cb latency`.
pub fn main(a: LatencyArgs) -> Result<()> {
    run(
        LatencyOptions {
            launch: a.launch,
            duration_s: a.duration,
            load: a.load,
            logger: a.logger,
            echo: false,
            out: a.out,
            priority: a.priority,
            udp_samples: 20_000,
        },
        Thresholds {
            max_miss: a.max_miss,
            p999_us: a.p999_us,
            p99_us: a.p99_us,
        },
        a.json,
    )
}

/// The default group: the shipped `assets/launch/stepping-nominal.toml` (the sim and the servo
/// at SCHED_FIFO 80) as group `latency` in realtime, what `cb latency` measures without
/// `--launch`.
pub fn default_launch() -> Result<LaunchFile> {
    let mut lf = crate::assets::shipped_launch("stepping-nominal.toml")?;
    lf.group = "latency".into();
    lf.mode = Mode::Realtime;
    lf.duration_s = None;
    Ok(lf)
}

/// Background load during the run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Load {
    /// Nothing else.
    None,
    /// One busy thread per core at normal priority.
    Cpu,
    /// A thread writing and fsyncing 1 MiB blocks.
    Io,
}

/// What `cb latency` runs.
#[derive(Debug, Clone)]
pub struct LatencyOptions {
    /// Launch file; `None`: [`default_launch`].
    pub launch: Option<PathBuf>,
    /// Run length, s.
    pub duration_s: f64,
    /// Background load.
    pub load: Load,
    /// Attach the MCAP logger as a member.
    pub logger: bool,
    /// Attach `cb topic echo` of the sensor topic from outside the group (into `echo.jsonl`
    /// in `out`).
    pub echo: bool,
    /// Run folder.
    pub out: PathBuf,
    /// SCHED_FIFO priority of the baseline loop.
    pub priority: u8,
    /// UDP round trips for the network baseline.
    pub udp_samples: usize,
}

/// One measured series: its histogram (ns).
pub struct Series {
    /// Name in tables, CSV and JSON keys.
    pub name: &'static str,
    /// What it measures.
    pub what: &'static str,
    /// The histogram.
    pub hist: Histogram,
}

/// What the plain loop measured.
pub struct Baseline {
    /// Wake-up latency, ns.
    pub wakeup: Histogram,
    /// Period jitter, ns.
    pub jitter: Histogram,
    /// Deadlines missed.
    pub overruns: u64,
    /// Whether it ran under SCHED_FIFO.
    pub fifo: bool,
}

/// The machine's own limit: a plain 1 kHz absolute-deadline `clock_nanosleep` loop at
/// SCHED_FIFO `priority` (where permitted) for `seconds`, doing nothing (the cyclictest
/// method). Run it on its own thread beside the group being measured.
pub fn baseline_loop(priority: u8, seconds: f64) -> Baseline {
    let st = cb_runtime::rt::configure(cb_runtime::rt::RtRequest {
        priority: Some(priority),
        cpu: None,
        lock_memory: false,
    });
    let mut lp = cb_runtime::PeriodicLoop::new(1_000_000);
    for _ in 0..(seconds * 1000.0) as u64 {
        lp.wait();
        lp.end_cycle();
    }
    Baseline {
        wakeup: lp.wakeup_histogram().clone(),
        jitter: lp.jitter_histogram().clone(),
        overruns: lp.overruns(),
        fifo: st.fifo,
    }
}

/// Rebuilds a histogram from a member report's `buckets` array.
pub fn histogram_from_report(v: &Value) -> Histogram {
    let mut h = Histogram::new();
    for b in v["buckets"].as_array().into_iter().flatten() {
        if let (Some(u), Some(c)) = (b[0].as_u64(), b[1].as_u64()) {
            h.record_n(u, c);
        }
    }
    h
}

fn load_threads(load: Load, stop: Arc<AtomicBool>, dir: &Path) -> Vec<std::thread::JoinHandle<()>> {
    let cores = std::thread::available_parallelism().map_or(2, |n| n.get());
    match load {
        Load::None => Vec::new(),
        Load::Cpu => (0..cores)
            .map(|i| {
                let stop = stop.clone();
                std::thread::spawn(move || {
                    let mut x = 1.0f64 + i as f64;
                    while !stop.load(Ordering::Relaxed) {
                        for _ in 0..10_000 {
                            x = (x * 1.000_001).sqrt() + 1.0;
                        }
                        std::hint::black_box(x);
                    }
                })
            })
            .collect(),
        Load::Io => {
            let path = dir.join("io-load.bin");
            vec![std::thread::spawn(move || {
                use std::io::{Seek, Write};
                let Ok(mut f) = std::fs::File::create(&path) else {
                    return;
                };
                let block = vec![0xA5u8; 1 << 20];
                let mut written = 0u64;
                while !stop.load(Ordering::Relaxed) {
                    if f.write_all(&block).is_err() || f.sync_data().is_err() {
                        break;
                    }
                    written += block.len() as u64;
                    if written >= 64 << 20 {
                        let _ = f.set_len(0);
                        let _ = f.rewind();
                        written = 0;
                    }
                }
                let _ = std::fs::remove_file(&path);
            })]
        }
    }
}

/// Runs the measurement; returns the series and the counters of each member.
pub fn measure(o: &LatencyOptions) -> Result<(Vec<Series>, Value)> {
    if !(o.duration_s.is_finite() && o.duration_s > 0.0) {
        bail!(
            "--duration {}: must be a positive number of seconds",
            o.duration_s
        );
    }
    std::fs::create_dir_all(&o.out).with_context(|| format!("creating {}", o.out.display()))?;
    let mut lf = match &o.launch {
        Some(p) => LaunchFile::load(p)?,
        None => default_launch()?,
    };
    if o.logger {
        let mut logger = cb_runtime::launch::MemberSpec::new("logger", "cb-logger")
            .map_err(anyhow::Error::msg)?;
        logger.set_arg("--out", o.out.join("log.mcap").display().to_string());
        logger.optional = true;
        lf.add_member(logger).map_err(anyhow::Error::msg)?;
    }
    let group = format!("{}{}", lf.group, std::process::id());
    let sup = Supervisor::new(
        lf,
        RunOptions {
            group: Some(group.clone()),
            mode: Some(Mode::Realtime),
            duration_s: Some(o.duration_s),
            out: Some(o.out.clone()),
            monitor: Some(cb_locomotion::monitor::factory()),
            ..Default::default()
        },
    )?;
    let stop = Arc::new(AtomicBool::new(false));
    let loads = load_threads(o.load, stop.clone(), &o.out);
    // The baseline runs alongside the group, for the same time, at the same priority.
    let prio = o.priority;
    let secs = o.duration_s;
    let baseline = std::thread::spawn(move || baseline_loop(prio, secs));
    // `cb topic echo` attached from outside the group, as a user runs it from another
    // terminal: it waits for the topic to appear.
    let echo = if o.echo {
        let exe = std::env::current_exe().context("locating the cb binary")?;
        Some(
            std::process::Command::new(exe)
                .args(["topic", "echo", "--group", &group, "sensor", "--output"])
                .arg(o.out.join("echo.jsonl"))
                .stdout(std::process::Stdio::null())
                .spawn()
                .context("starting cb topic echo")?,
        )
    } else {
        None
    };
    let summary = sup.run().context("the realtime run");
    if let Some(mut child) = echo {
        // SAFETY: kill(2) on the pid of a child this function started and has not reaped.
        unsafe {
            libc::kill(child.id() as i32, libc::SIGTERM);
        }
        let _ = child.wait();
    }
    let summary = summary?;
    let base = baseline
        .join()
        .map_err(|_| anyhow::anyhow!("the baseline thread panicked"))?;
    stop.store(true, Ordering::Relaxed);
    for t in loads {
        let _ = t.join();
    }
    let udp = crate::bench_ipc::udp_rtt(o.udp_samples).context("UDP loopback baseline")?;
    let read = |m: &str| -> Result<Value> {
        let p = cb_runtime::report::report_path(&o.out, m);
        let txt = std::fs::read_to_string(&p)
            .with_context(|| format!("{} wrote no latency report ({})", m, p.display()))?;
        Ok(serde_json::from_str(&txt)?)
    };
    let sim = read("sim")?;
    let servo = read("servo")?;
    let h = |v: &Value, k: &str| histogram_from_report(&v["histograms"][k]);
    let series = vec![
        Series {
            name: "tick_to_cmd",
            what: "sensor state published → its command received by the sim",
            hist: h(&sim, "tick_to_cmd"),
        },
        Series {
            name: "servo_wakeup",
            what: "servo wake-up latency (actual − intended)",
            hist: h(&servo, "wakeup"),
        },
        Series {
            name: "servo_jitter",
            what: "servo period jitter |interval − 1 ms|",
            hist: h(&servo, "jitter"),
        },
        Series {
            name: "servo_compute",
            what: "servo compute per cycle (input to command)",
            hist: h(&servo, "compute"),
        },
        Series {
            name: "sim_wakeup",
            what: "sim wake-up latency",
            hist: h(&sim, "wakeup"),
        },
        Series {
            name: "sim_compute",
            what: "sim compute per cycle (physics step)",
            hist: h(&sim, "compute"),
        },
        Series {
            name: "ipc_sensor",
            what: "one-way IPC: sensor published → received by the servo",
            hist: h(&servo, "sensor_ipc"),
        },
        Series {
            name: "ipc_command",
            what: "one-way IPC: command published → received by the sim",
            hist: h(&sim, "command_ipc"),
        },
        Series {
            name: "baseline_wakeup",
            what: "plain clock_nanosleep loop, same priority, same run",
            hist: base.wakeup,
        },
        Series {
            name: "baseline_jitter",
            what: "plain loop period jitter",
            hist: base.jitter,
        },
        Series {
            name: "udp_rtt",
            what: "UDP loopback round trip, 520 bytes",
            hist: udp,
        },
    ];
    let counters = json!({
        "sim": sim["counters"],
        "servo": servo["counters"],
        "baseline": {"overruns": base.overruns, "realtime": base.fifo},
        "group_status": summary["status"],
        "logger": summary["members"]["logger"]["exit"],
    });
    Ok((series, counters))
}

/// Thresholds for the pass/fail line.
#[derive(Debug, Clone, Default)]
pub struct Thresholds {
    /// Most servo deadlines that may be missed (overruns).
    pub max_miss: Option<u64>,
    /// Largest tick-to-command p99.9, µs.
    pub p999_us: Option<f64>,
    /// Largest tick-to-command p99, µs.
    pub p99_us: Option<f64>,
}

fn find<'a>(series: &'a [Series], name: &str) -> &'a Histogram {
    &series
        .iter()
        .find(|s| s.name == name)
        .expect("every series is measured")
        .hist
}

/// The figures as one JSON object (`<series>_us_p50/p99/p999/max`, ratios, counters).
pub fn figures(series: &[Series], counters: &Value, o: &LatencyOptions) -> Value {
    let mut parts: Vec<Value> = series
        .iter()
        .map(|s| stats::keys(s.name, &s.hist))
        .collect();
    let p99 = |n: &str| find(series, n).percentile(99.0) as f64 / 1e3;
    let base = p99("baseline_wakeup").max(1e-3);
    parts.push(json!({
        "servo_wakeup_ratio_p99": p99("servo_wakeup") / base,
        "tick_to_cmd_above_baseline_us_p99": p99("tick_to_cmd") - base,
        "servo_overruns": counters["servo"]["overruns"],
        "sim_overruns": counters["sim"]["overruns"],
        "late_commands": counters["sim"]["late_commands"],
        "command_waits": counters["sim"]["command_waits"],
        "sim_steps": counters["sim"]["realtime_steps"],
        "sim_skipped_periods": counters["sim"]["skipped_periods"],
        "sensor_timeouts": counters["servo"]["sensor_timeouts"],
        "lost_sensor": counters["servo"]["missed_sensor"],
        "lost_commands": counters["sim"]["missed_commands"],
        "out_of_order": counters["servo"]["out_of_order_sensor"].as_u64().unwrap_or(0)
            + counters["sim"]["out_of_order_commands"].as_u64().unwrap_or(0),
        "ticks": counters["sim"]["ticks"],
        "servo_realtime": counters["servo"]["realtime"],
        "baseline_realtime": counters["baseline"]["realtime"],
        "baseline_overruns": counters["baseline"]["overruns"],
        "duration_s": o.duration_s,
        "load": format!("{:?}", o.load).to_lowercase(),
        "logger": o.logger,
        "logger_exit": counters["logger"],
    }));
    stats::merge(&parts)
}

/// Checks `v` against `t`: the reasons it fails (empty: pass).
pub fn verdict(v: &Value, t: &Thresholds) -> Vec<String> {
    let mut why = Vec::new();
    if let Some(m) = t.max_miss {
        let n = v["servo_overruns"].as_u64().unwrap_or(u64::MAX);
        if n > m {
            why.push(format!("servo overruns {n} > --max-miss {m}"));
        }
    }
    if let Some(x) = t.p999_us {
        let p = v["tick_to_cmd_us_p999"].as_f64().unwrap_or(f64::INFINITY);
        if p > x {
            why.push(format!("tick-to-command p99.9 {p:.1} µs > --p999-us {x}"));
        }
    }
    if let Some(x) = t.p99_us {
        let p = v["tick_to_cmd_us_p99"].as_f64().unwrap_or(f64::INFINITY);
        if p > x {
            why.push(format!("tick-to-command p99 {p:.1} µs > --p99-us {x}"));
        }
    }
    why
}

/// `latency.csv`: series, bucket upper edge (ns), count.
pub fn write_csv(path: &Path, series: &[Series]) -> Result<()> {
    let mut out = String::from("series,upper_ns,count\n");
    for s in series {
        for (u, c) in s.hist.buckets() {
            out.push_str(&format!("{},{u},{c}\n", s.name));
        }
    }
    std::fs::write(path, out).with_context(|| format!("writing {}", path.display()))
}

/// The series `cb latency` plots.
pub const PLOTTED: [&str; 6] = [
    "tick_to_cmd",
    "servo_wakeup",
    "baseline_wakeup",
    "ipc_sensor",
    "servo_compute",
    "udp_rtt",
];

/// `latency.png`: for each series named in `shown` (at most 6), the fraction of samples above
/// x (log-log).
pub fn write_plot(path: &Path, series: &[Series], shown: &[&str]) -> Result<()> {
    use plotters::prelude::*;
    let text = cb_group::plots::init_font();
    let root = BitMapBackend::new(path, (900, 560)).into_drawing_area();
    root.fill(&WHITE)?;
    let colors = [RED, BLUE, BLACK, GREEN, MAGENTA, CYAN];
    let max_us = series
        .iter()
        .filter(|s| shown.contains(&s.name))
        .map(|s| s.hist.max() as f64 / 1e3)
        .fold(10.0, f64::max);
    let mut b = ChartBuilder::on(&root);
    b.margin(15)
        .x_label_area_size(if text { 40 } else { 5 })
        .y_label_area_size(if text { 70 } else { 5 });
    if text {
        b.caption("latency: fraction of samples above x", ("sans-serif", 20));
    }
    let mut chart = b.build_cartesian_2d(
        (0.1f64..max_us * 1.5).log_scale(),
        (1e-6f64..1.0).log_scale(),
    )?;
    let mut mesh = chart.configure_mesh();
    if text {
        mesh.x_desc("µs").y_desc("P(latency > x)");
    } else {
        mesh.x_labels(0).y_labels(0);
    }
    mesh.draw()?;
    for (name, color) in shown.iter().zip(colors) {
        let Some(s) = series.iter().find(|s| s.name == *name) else {
            continue;
        };
        let total = s.hist.count().max(1) as f64;
        let mut above = total;
        let mut pts = Vec::new();
        for (u, c) in s.hist.buckets() {
            above -= c as f64;
            let frac = above / total;
            if frac > 0.0 {
                pts.push(((u as f64 / 1e3).max(0.1), frac));
            }
        }
        let a = chart.draw_series(LineSeries::new(pts, color.stroke_width(2)))?;
        if text {
            a.label(*name).legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
            });
        }
    }
    if text {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;
    }
    root.present()?;
    Ok(())
}

/// `cb latency`.
pub fn run(o: LatencyOptions, t: Thresholds, as_json: bool) -> Result<()> {
    let (series, counters) = measure(&o)?;
    let v = figures(&series, &counters, &o);
    write_csv(&o.out.join("latency.csv"), &series)?;
    write_plot(&o.out.join("latency.png"), &series, &PLOTTED)?;
    std::fs::write(o.out.join("latency.json"), serde_json::to_vec_pretty(&v)?)?;
    let why = verdict(&v, &t);
    if as_json {
        println!("{}", serde_json::to_string(&v)?);
    } else {
        println!(
            "cb latency: {} s realtime, load {}, logger {}; SCHED_FIFO servo {} baseline {}",
            o.duration_s,
            v["load"].as_str().unwrap_or("?"),
            o.logger,
            v["servo_realtime"],
            v["baseline_realtime"]
        );
        println!("{}", stats::header());
        for s in &series {
            println!("{}   {}", stats::row(s.name, &s.hist), s.what);
        }
        println!(
            "servo wake-up p99 / baseline p99: {:.2}x; tick-to-command p99 − baseline wake-up p99: {:.1} µs",
            v["servo_wakeup_ratio_p99"].as_f64().unwrap_or(f64::NAN),
            v["tick_to_cmd_above_baseline_us_p99"].as_f64().unwrap_or(f64::NAN)
        );
        println!(
            "ticks {}, servo overruns {}, sim overruns {}, late commands {}, sensor timeouts {}, lost {} + {}, out of order {}",
            v["ticks"], v["servo_overruns"], v["sim_overruns"], v["late_commands"], v["sensor_timeouts"], v["lost_sensor"], v["lost_commands"], v["out_of_order"]
        );
        println!(
            "histograms: {}  plot: {}",
            o.out.join("latency.csv").display(),
            o.out.join("latency.png").display()
        );
    }
    if why.is_empty() {
        eprintln!("PASS");
        Ok(())
    } else {
        eprintln!("FAIL: {}", why.join("; "));
        bail!("latency thresholds not met")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// The tool's percentiles (histogram → report JSON → rebuilt histogram) match a known
    /// distribution: exponential with mean 50 µs has p50 = 50 ln 2, p99 = 50 ln 100.
    #[test]
    fn percentiles_match_a_known_distribution_through_the_report_path() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut h = Histogram::new();
        let n = 1_000_000;
        for _ in 0..n {
            let u: f64 = rng.gen_range(1e-12..1.0);
            h.record((-u.ln() * 50_000.0) as u64);
        }
        let back = histogram_from_report(&cb_runtime::report::histogram_json(&h));
        assert_eq!(back.count(), n);
        for (p, want_ns) in [
            (50.0, 50_000.0 * 2f64.ln()),
            (99.0, 50_000.0 * 100f64.ln()),
            (99.9, 50_000.0 * 1000f64.ln()),
        ] {
            let got = back.percentile(p) as f64;
            let rel = (got - want_ns) / want_ns;
            assert!(
                rel.abs() < 0.05,
                "p{p}: {got} ns vs {want_ns} ns ({rel:+.3})"
            );
            assert_eq!(
                back.percentile(p),
                h.percentile(p),
                "rebuilding changes nothing"
            );
        }
    }

    #[test]
    fn the_verdict_names_each_threshold_missed() {
        let v =
            json!({"servo_overruns": 2, "tick_to_cmd_us_p999": 250.0, "tick_to_cmd_us_p99": 90.0});
        let t = Thresholds {
            max_miss: Some(0),
            p999_us: Some(200.0),
            p99_us: Some(100.0),
        };
        let why = verdict(&v, &t);
        assert_eq!(why.len(), 2, "{why:?}");
        assert!(why[0].contains("overruns 2"));
        assert!(why[1].contains("p99.9"));
        assert!(verdict(&v, &Thresholds::default()).is_empty());
    }
}
