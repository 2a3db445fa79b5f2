//! `cb bench learner`: the section → policy latency of a learner member, the Rust rule
//! (`cb-learner --rule`) as the baseline and its Python twin (`python3 -m cb.rule`), in one
//! run.
//!
//! Each learner runs as the only member of a realtime group started by `cb launch` (from
//! `assets/launch/stepping-python.toml`, its learner kept). This process stands in the servo's
//! place: it publishes section samples at `--rate-hz` on the group's `section` topic, and
//! times each from its publication to the arrival of the policy command that answers it
//! (matched by tick; a reset the learner asks for moves the samples' reset count on, as the
//! sim would). Both stamps are `CLOCK_MONOTONIC` on this machine. Writes `bench-learner.csv`
//! (every sample) and `bench-learner.json` into `--out`.

use crate::stats;
use anyhow::{bail, Context, Result};
use cb_runtime::{GroupContext, Histogram, LaunchFile, Mode};
use cb_shm_types::{PolicyCommand, SectionSample};
use serde_json::json;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// How long one section waits for its answer before it counts as lost (chosen here: far
/// above either learner's answer, below the 5 ms between samples at the default rate).
const ANSWER_TIMEOUT: Duration = Duration::from_millis(4);

/// `cb bench learner`'s arguments.
#[derive(clap::Args)]
pub struct LearnerBenchArgs {
    /// Sections timed per learner.
    #[arg(long, default_value_t = 2000)]
    pub sections: usize,
    /// Sections per second.
    #[arg(long, default_value_t = 200.0)]
    pub rate_hz: f64,
    /// The folder holding the Python package `cb` (put on the member's PYTHONPATH).
    #[arg(long, default_value = "python")]
    pub python_path: PathBuf,
    /// Folder for bench-learner.csv and bench-learner.json (default: a temp folder).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// One JSON object on stdout.
    #[arg(long)]
    pub json: bool,
}

/// One learner's timings.
struct Timed {
    hist: Histogram,
    samples: Vec<u64>,
    lost: u64,
}

/// The launch file of a one-member realtime group `group` around the shipped Python
/// learner: as it is (`python`), or its Rust twin.
fn learner_group(group: &str, python: bool, python_path: &Path) -> Result<LaunchFile> {
    let mut lf = crate::assets::shipped_launch("stepping-python.toml")?;
    lf.group = group.into();
    lf.mode = Mode::Realtime;
    lf.duration_s = None;
    for m in ["logger", "sim", "servo"] {
        lf.remove_member(m);
    }
    let l = lf
        .member_mut("learner")
        .context("stepping-python.toml has a learner")?;
    l.set_arg("--trials", "0");
    l.clock_master = false;
    l.restart = cb_runtime::launch::RestartPolicy::Never;
    l.env
        .insert("PYTHONPATH".into(), python_path.display().to_string());
    if !python {
        l.binary = "cb-learner".into();
        l.args.drain(..2);
    }
    Ok(lf)
}

fn time_one(name: &str, python: bool, a: &LearnerBenchArgs, dir: &Path) -> Result<Timed> {
    let group = format!("benchl{}{name}", std::process::id());
    let mut lf = learner_group(&group, python, &std::path::absolute(&a.python_path)?)?;
    let path = dir.join(format!("{name}.toml"));
    lf.write(&path)?;
    let exe = std::env::current_exe().context("locating the cb binary")?;
    let mut child = std::process::Command::new(exe)
        .args(["launch", &path.display().to_string(), "--quiet"])
        .env("CB_STATE_DIR", dir.join("state"))
        .stdout(std::process::Stdio::null())
        .spawn()
        .context("starting cb launch")?;
    let r = drive(&group, a);
    // SAFETY: a plain SIGTERM to our own child, the group's supervisor.
    unsafe {
        libc::kill(child.id() as i32, libc::SIGTERM);
    }
    let _ = child.wait();
    r.with_context(|| format!("the {name} learner"))
}

fn drive(group: &str, a: &LearnerBenchArgs) -> Result<Timed> {
    // The group's domain, once its supervisor has written the state file.
    let t0 = Instant::now();
    let domain = loop {
        match crate::attach::running(group) {
            Ok((_, d)) => break d,
            Err(e) if t0.elapsed() > Duration::from_secs(30) => return Err(e),
            Err(_) => std::thread::sleep(Duration::from_millis(20)),
        }
    };
    let ctx = GroupContext::new(group, "bench", &domain)?;
    let mut sections = ctx.publisher::<SectionSample>()?;
    let mut answers = ctx.subscriber::<PolicyCommand>(256)?;
    let t0 = Instant::now();
    while answers.publishers() == 0 {
        if t0.elapsed() > Duration::from_secs(30) {
            bail!("no policy publisher within 30 s: the learner did not come up");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    // Warm-up: the learner's subscriber connects on its first poll after ours exists.
    std::thread::sleep(Duration::from_millis(300));
    let period = Duration::from_secs_f64(1.0 / a.rate_hz);
    let mut out = Timed {
        hist: Histogram::new(),
        samples: Vec::with_capacity(a.sections),
        lost: 0,
    };
    let mut reset_count = 0u32;
    let mut next = Instant::now();
    for k in 0..a.sections as u64 {
        next += period;
        let mut s = SectionSample::default();
        s.section_index = k;
        s.reset_count = reset_count;
        s.psi_roll = 0.1;
        let tick = 1000 + k;
        let sent = sections.publish(s, tick)?;
        let wait_start = Instant::now();
        loop {
            if let Some(p) = answers.receive()? {
                // A reset asked for, in time or late, starts the next trial as the sim's
                // would: the learner skips the sections of the trial it ended until then.
                if p.request_reset != 0 {
                    reset_count += 1;
                }
                if p.header.tick == tick {
                    // From the section's stamp to the answer's arrival here: what a servo
                    // waits.
                    let arrived = cb_runtime::clock::monotonic_ns().saturating_sub(sent);
                    out.hist.record(arrived);
                    out.samples.push(arrived);
                    break;
                }
                continue;
            }
            if wait_start.elapsed() > ANSWER_TIMEOUT {
                out.lost += 1;
                break;
            }
            std::hint::spin_loop();
        }
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        }
    }
    Ok(out)
}

/// `cb bench learner`.
pub fn run(a: LearnerBenchArgs) -> Result<()> {
    if !(a.rate_hz.is_finite() && a.rate_hz > 0.0 && a.rate_hz <= 1000.0) {
        bail!("--rate-hz {}: 0 to 1000 sections per second", a.rate_hz);
    }
    let dir = match &a.out {
        Some(d) => d.clone(),
        None => std::env::temp_dir().join(format!("cb-bench-learner-{}", std::process::id())),
    };
    std::fs::create_dir_all(&dir)?;
    let rust = time_one("rust", false, &a, &dir)?;
    let python = time_one("python", true, &a, &dir)?;
    let mut csv = String::from("learner,sample,latency_ns\n");
    for (name, t) in [("rust", &rust), ("python", &python)] {
        for (i, v) in t.samples.iter().enumerate() {
            csv.push_str(&format!("{name},{i},{v}\n"));
        }
    }
    std::fs::write(dir.join("bench-learner.csv"), csv)?;
    let (ur, up) = (stats::us(&rust.hist), stats::us(&python.hist));
    let ratio = |i: usize| up[i] / ur[i].max(1e-9);
    let v = stats::merge(&[
        stats::keys("rust", &rust.hist),
        stats::keys("python", &python.hist),
        json!({
            "sections": a.sections,
            "rate_hz": a.rate_hz,
            "rust_lost": rust.lost,
            "python_lost": python.lost,
            "ratio_p50": ratio(0),
            "ratio_p99": ratio(1),
            "out": dir.display().to_string(),
        }),
    ]);
    std::fs::write(
        dir.join("bench-learner.json"),
        serde_json::to_string_pretty(&v)?,
    )?;
    if a.json {
        println!("{v}");
        return Ok(());
    }
    println!(
        "section → policy latency, {} sections at {} Hz per learner, realtime group",
        a.sections, a.rate_hz
    );
    println!("{}", stats::header());
    println!(
        "{}",
        stats::row("rust rule (cb-learner --rule)", &rust.hist)
    );
    println!(
        "{}",
        stats::row("python rule (python3 -m cb.rule)", &python.hist)
    );
    println!(
        "python / rust: p50 {:.2}x, p99 {:.2}x; lost (no answer in {} ms): rust {}, python {}",
        ratio(0),
        ratio(1),
        ANSWER_TIMEOUT.as_millis(),
        rust.lost,
        python.lost
    );
    println!("files: {}", dir.display());
    Ok(())
}
