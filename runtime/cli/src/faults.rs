//! `cb faults`: the fault table of docs/RELIABILITY.md, measured on real groups.
//!
//! Each case starts the main job's members (a short stepping group with logger, learner, sim
//! and servo; or, for the robot's side, with the emulated robot and the hardware bridge in
//! place of the sim) as a real `cb launch`, waits until it is up, applies one fault to one
//! member or to the supervisor (SIGKILL, SIGSTOP for 2 s then SIGCONT, or SIGTERM), watches,
//! stops the group, and reads what it left behind: the supervisor's events and summary, the
//! logger's file, the processes still alive, and /dev/shm. An undisturbed run of the same
//! setup, mode and seed gives the falls to compare with.

use anyhow::{bail, Context, Result};
use cb_runtime::clock::monotonic_ns;
use cb_runtime::supervisor::{self, pid_alive, shm_leftovers};
use cb_runtime::{LaunchFile, Mode};
use serde::Serialize;
use serde_json::Value;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

/// `cb faults`'s arguments.
#[derive(clap::Args)]
pub struct FaultsArgs {
    /// Run folders of the cases and the tables.
    #[arg(long, default_value = "runs/faults")]
    pub out: PathBuf,
    /// Modes: `realtime`, `lockstep` or `both`.
    #[arg(long, default_value = "both")]
    pub mode: String,
    /// Only these targets (members or `supervisor`), comma-separated.
    #[arg(long, value_delimiter = ',')]
    pub only: Option<Vec<String>>,
    /// The rows as one JSON array on stdout.
    #[arg(long)]
    pub json: bool,
}

/// `cb faults`.
pub fn main(a: FaultsArgs) -> Result<()> {
    run(FaultArgs {
        out: a.out,
        modes: match a.mode.as_str() {
            "both" => vec![Mode::Realtime, Mode::Lockstep],
            m => vec![m.parse().map_err(anyhow::Error::msg)?],
        },
        only: a.only,
        json: a.json,
    })
}

/// How long a group runs before the fault, s (chosen here: past the start-up of every member
/// and the gait's ramp-in).
pub const WARMUP_S: f64 = 1.5;
/// How long a SIGSTOP lasts, s (chosen here: 2 s, far past every stall limit).
pub const STOP_S: f64 = 2.0;
/// How long the group is watched after the fault (after the SIGCONT), s (chosen here).
pub const OBSERVE_S: f64 = 2.0;
/// How long after the member is back a fall still counts as the fault's, s of wall time
/// (chosen here: the gait a fault threw off falls within a step or two of its return; 1 s is
/// 1 s of robot time in realtime and 5–15 s in lockstep).
pub const FALL_GRACE_S: f64 = 1.0;

/// One fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Fault {
    /// `kill -9`.
    #[serde(rename = "SIGKILL")]
    Kill,
    /// `kill -STOP`, then `kill -CONT` after [`STOP_S`].
    #[serde(rename = "SIGSTOP 2 s")]
    Stop,
    /// `kill -TERM`.
    #[serde(rename = "SIGTERM")]
    Term,
}

impl Fault {
    fn label(self) -> &'static str {
        match self {
            Fault::Kill => "SIGKILL",
            Fault::Stop => "SIGSTOP 2 s",
            Fault::Term => "SIGTERM",
        }
    }
}

/// Which group a case runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Setup {
    /// logger, learner, sim, servo: the main job.
    Sim,
    /// logger, learner, robot-emu, hw-bridge, servo: the robot's side.
    Hw,
}

impl Setup {
    /// The members a fault is applied to in this setup (the others are covered by `Sim`).
    fn targets(self) -> &'static [&'static str] {
        match self {
            Setup::Sim => &["sim", "servo", "learner", "logger", "supervisor"],
            Setup::Hw => &["robot-emu", "hw-bridge"],
        }
    }

    /// The case's group: the shipped main job (`assets/launch/stepping.toml`) or its robot
    /// side (`stepping-hw.toml`, on free UDP ports), as group `group`, with the logger's
    /// stall limit of the main job. Its relative paths resolve against the shipped file's
    /// folder in the source tree `cb` was built from.
    fn launch_file(self, group: &str) -> Result<LaunchFile> {
        let mut lf = crate::assets::shipped_launch(match self {
            Setup::Sim => "stepping.toml",
            Setup::Hw => "stepping-hw.toml",
        })?;
        lf.group = group.into();
        if let Some(logger) = lf.member_mut("logger") {
            logger.stall_ms = Some(1000);
        }
        if self == Setup::Hw {
            let (robot, bridge) = crate::bench_hw::free_ports().unwrap_or((47_001, 47_002));
            let (robot, bridge) = (format!("127.0.0.1:{robot}"), format!("127.0.0.1:{bridge}"));
            let emu = lf
                .member_mut("robot-emu")
                .context("stepping-hw.toml has no robot-emu")?;
            emu.set_arg("--listen", robot.clone());
            emu.set_arg("--bridge", bridge.clone());
            let hw = lf
                .member_mut("hw-bridge")
                .context("stepping-hw.toml has no hw-bridge")?;
            hw.set_arg("--listen", bridge);
            hw.set_arg("--robot", robot);
        }
        Ok(lf)
    }
}

/// What one case measured.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// The group.
    pub setup: Setup,
    /// Timing mode.
    pub mode: String,
    /// Member (or `supervisor`) the fault hit; `-` for the undisturbed run.
    pub target: String,
    /// The fault; `none` for the undisturbed run.
    pub fault: String,
    /// Fault to the supervisor's report of it (died, exited, stalled), ms; for the supervisor:
    /// fault to the last member gone.
    pub detection_ms: Option<f64>,
    /// Fault (SIGSTOP: its SIGCONT) to the member being back (restarted, heartbeat back), ms.
    pub recovery_ms: Option<f64>,
    /// How the run ended: the supervisor's reason for stopping, or `cb stop`.
    pub ended: String,
    /// The summary's status (`-` where no summary was written).
    pub status: String,
    /// Falls in the run, from the supervisor's monitor.
    pub falls: Option<u64>,
    /// Falls the fault caused: those from the fault until the member was back (restarted,
    /// heartbeat back, or its SIGCONT), or to the run's end where it did not come back, and
    /// [`FALL_GRACE_S`] more; from the summary's `fell` events. The other falls are the run's
    /// own: a learner's exploration trials may end in falls.
    pub fault_falls: Option<u64>,
    /// Falls in the undisturbed run of the same setup and mode.
    pub baseline_falls: Option<u64>,
    /// Whether the logger's file ended properly.
    pub log_finished: Option<bool>,
    /// Messages in the log (after `cb log recover` where it was unfinished).
    pub log_messages: Option<u64>,
    /// Samples the logger recorded as lost (its queues overflowed).
    pub log_lost: Option<u64>,
    /// Members still running 1 s after the supervisor is gone.
    pub orphans: usize,
    /// Files of the group in /dev/shm after the stop.
    pub shm_left: usize,
    /// Wall time of the case, s.
    pub wall_s: f64,
}

/// `cb faults`' options.
#[derive(Debug, Clone)]
pub struct FaultArgs {
    /// Where the cases' run folders and the tables go.
    pub out: PathBuf,
    /// Modes to run.
    pub modes: Vec<Mode>,
    /// Only these targets (members or `supervisor`).
    pub only: Option<Vec<String>>,
    /// Print the rows as JSON.
    pub json: bool,
}

fn sleep_s(s: f64) {
    std::thread::sleep(Duration::from_secs_f64(s));
}

fn signal(pid: i32, sig: i32) {
    if pid > 0 {
        // SAFETY: kill only sends a signal, to a process of the group this case started.
        unsafe { libc::kill(pid, sig) };
    }
}

/// Member pids from the supervisor's state file.
fn state_pids(group: &str) -> Vec<(String, i32)> {
    supervisor::read_state(group)
        .and_then(|v| v["members"].as_array().cloned())
        .unwrap_or_default()
        .iter()
        .map(|m| {
            (
                m["name"].as_str().unwrap_or_default().to_string(),
                m["pid"].as_i64().unwrap_or(0) as i32,
            )
        })
        .collect()
}

struct Case {
    setup: Setup,
    mode: Mode,
    target: Option<&'static str>,
    fault: Option<Fault>,
}

/// A case's group while it runs: the `cb launch` process, its names and every member pid seen.
struct CaseRun {
    sup: Child,
    group: String,
    out: PathBuf,
    seen: BTreeSet<i32>,
    /// The group's domain, from its state file once it was up.
    domain: Option<cb_runtime::Domain>,
}

/// When the fault struck and ended, `CLOCK_MONOTONIC` ns.
struct Struck {
    fault_ns: u64,
    /// The SIGCONT of a SIGSTOP (else the fault's time).
    resume_ns: u64,
    /// A killed supervisor: how long until its members were all gone, ms.
    members_gone_ms: Option<f64>,
}

/// How the group ended: by our `cb stop` or on its own, what of it outlived the supervisor.
struct Stopped {
    by_us: bool,
    orphans: usize,
    shm_left: usize,
}

/// Case `idx`: its group up, the fault, the stop, and the row judged from its run folder.
fn run_case(exe: &Path, dir: &Path, idx: usize, case: &Case) -> Result<Row> {
    let t_case = monotonic_ns();
    let mut run = start_case(exe, dir, idx, case)?;
    sleep_s(WARMUP_S);
    let struck = strike(&mut run, case);
    let stopped = stop_case(&mut run)?;
    Ok(judge(case, &run, &struck, &stopped, t_case))
}

/// Writes the case's launch file, starts `cb launch` on it and waits until every member is up.
fn start_case(exe: &Path, dir: &Path, idx: usize, case: &Case) -> Result<CaseRun> {
    let group = format!("flt{}x{idx}", std::process::id());
    let tag = match (case.target, case.fault) {
        (Some(t), Some(f)) => {
            format!("{idx:02}-{:?}-{}-{t}-{:?}", case.setup, case.mode, f).to_lowercase()
        }
        _ => format!("{idx:02}-{:?}-{}-baseline", case.setup, case.mode).to_lowercase(),
    };
    let out = dir.join(&tag);
    std::fs::create_dir_all(&out).with_context(|| out.display().to_string())?;
    let lf = out.join("group.toml");
    case.setup.launch_file(&group)?.write(&lf)?;
    let mut sup: Child = Command::new(exe)
        .args(["launch"])
        .arg(&lf)
        .args(["--mode", &case.mode.to_string(), "--quiet", "--out"])
        .arg(&out)
        .stdout(Stdio::from(std::fs::File::create(out.join("stdout.txt"))?))
        .stderr(Stdio::from(std::fs::File::create(out.join("stderr.txt"))?))
        .spawn()
        .context("starting cb launch")?;
    let n_members = match case.setup {
        Setup::Sim => 4,
        Setup::Hw => 5,
    };
    // Up: every member started and alive.
    let t0 = monotonic_ns();
    let mut seen: BTreeSet<i32> = BTreeSet::new();
    loop {
        let pids = state_pids(&group);
        if pids.len() == n_members && pids.iter().all(|(_, p)| pid_alive(*p)) {
            seen.extend(pids.iter().map(|(_, p)| *p));
            break;
        }
        if let Ok(Some(st)) = sup.try_wait() {
            bail!(
                "{tag}: the group ended before it was up ({st}); see {}",
                out.join("stderr.txt").display()
            );
        }
        if monotonic_ns() - t0 > 30_000_000_000 {
            let _ = supervisor::stop_group(&group, 10_000_000_000);
            let _ = sup.wait();
            bail!("{tag}: the group did not come up within 30 s");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let domain = supervisor::read_state(&group)
        .as_ref()
        .and_then(cb_runtime::Domain::from_state);
    Ok(CaseRun {
        sup,
        group,
        out,
        seen,
        domain,
    })
}

/// Records every member pid of the group for `s` seconds.
fn watch(run: &mut CaseRun, s: f64) {
    let t = monotonic_ns();
    while ((monotonic_ns() - t) as f64) < s * 1e9 {
        run.seen
            .extend(state_pids(&run.group).iter().map(|(_, p)| *p));
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The case's fault on its target, then the observation after it.
fn strike(run: &mut CaseRun, case: &Case) -> Struck {
    let target_pid = match case.target {
        Some("supervisor") => run.sup.id() as i32,
        Some(t) => state_pids(&run.group)
            .iter()
            .find(|(n, _)| n == t)
            .map_or(0, |(_, p)| *p),
        None => 0,
    };
    let fault_ns = monotonic_ns();
    let mut resume_ns = fault_ns;
    let mut members_gone_ms = None;
    match case.fault {
        Some(Fault::Kill) => signal(target_pid, libc::SIGKILL),
        Some(Fault::Term) => signal(target_pid, libc::SIGTERM),
        Some(Fault::Stop) => {
            signal(target_pid, libc::SIGSTOP);
            watch(run, STOP_S);
            // Before the signal: the member may beat again, and be seen to, before `kill`
            // returns here.
            resume_ns = monotonic_ns();
            signal(target_pid, libc::SIGCONT);
        }
        None => {}
    }
    if case.target == Some("supervisor") && case.fault == Some(Fault::Kill) {
        // Nobody reaps the supervisor but us; its members must stop on their own.
        let _ = run.sup.wait();
        let t = monotonic_ns();
        while monotonic_ns() - t < 2_000_000_000 {
            if !run.seen.iter().any(|p| pid_alive(*p)) {
                members_gone_ms = Some((monotonic_ns() - fault_ns) as f64 * 1e-6);
                break;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    } else {
        watch(run, OBSERVE_S);
    }
    Struck {
        fault_ns,
        resume_ns,
        members_gone_ms,
    }
}

/// The stop: `cb stop` where the supervisor is still there, else the clean-up after it; then
/// what of the group is left.
fn stop_case(run: &mut CaseRun) -> Result<Stopped> {
    let by_us = run.sup.try_wait()?.is_none();
    if by_us {
        supervisor::stop_group(&run.group, 20_000_000_000).map_err(anyhow::Error::msg)?;
        run.sup.wait()?;
    } else {
        let _ = run.sup.wait();
    }
    // One second after the supervisor is gone, nothing of the group may run.
    let t = monotonic_ns();
    while run.seen.iter().any(|p| pid_alive(*p)) && monotonic_ns() - t < 1_000_000_000 {
        std::thread::sleep(Duration::from_millis(10));
    }
    let orphans = run.seen.iter().filter(|p| pid_alive(**p)).count();
    let domain = supervisor::read_state(&run.group)
        .as_ref()
        .and_then(cb_runtime::Domain::from_state)
        .or_else(|| run.domain.clone());
    if supervisor::read_state(&run.group).is_some() {
        // The supervisor died without cleaning up: what `cb stop` does then.
        let _ = supervisor::stop_group(&run.group, 5_000_000_000);
    }
    Ok(Stopped {
        by_us,
        orphans,
        shm_left: domain.as_ref().map_or(0, |d| shm_leftovers(d).len()),
    })
}

/// The case's row, from its summary's timeline and its log.
fn judge(case: &Case, run: &CaseRun, struck: &Struck, stopped: &Stopped, t_case: u64) -> Row {
    let out = &run.out;
    let Struck {
        fault_ns,
        resume_ns,
        members_gone_ms,
    } = *struck;
    let summary: Option<Value> = std::fs::read(out.join("summary.json"))
        .ok()
        .and_then(|b| serde_json::from_slice(&b).ok());
    let events: Vec<Value> = summary
        .as_ref()
        .and_then(|s| s["events"].as_array().cloned())
        .unwrap_or_default();
    // The target's first event of one of `what` at or after `from`, ns.
    let stamp_after = |what: &[&str], from: u64| {
        events
            .iter()
            .filter(|e| case.target.is_some_and(|t| e["member"] == t))
            .filter(|e| what.iter().any(|w| e["what"] == *w))
            .filter_map(|e| e["stamp_ns"].as_u64())
            .find(|s| *s >= from)
    };
    let ms_since = |from: u64| move |s: u64| (s - from) as f64 * 1e-6;
    let detection_ms = if case.target == Some("supervisor") {
        members_gone_ms
    } else {
        stamp_after(&["died", "exited", "stalled"], fault_ns).map(ms_since(fault_ns))
    };
    // The member back: restarted, or (SIGSTOP) beating again after its SIGCONT.
    let (back_from, back_ns) = match case.fault {
        Some(Fault::Stop) => (resume_ns, stamp_after(&["recovered"], resume_ns)),
        _ => (fault_ns, stamp_after(&["restarted"], fault_ns)),
    };
    let recovery_ms = back_ns.map(ms_since(back_from));
    let fault_falls = case.fault.map(|f| {
        // Not back: to the SIGCONT for a SIGSTOP, to the run's end for a death.
        let back = back_ns.unwrap_or(match f {
            Fault::Stop => resume_ns,
            Fault::Kill | Fault::Term => u64::MAX,
        });
        let until = back.saturating_add((FALL_GRACE_S * 1e9) as u64);
        events
            .iter()
            .filter(|e| e["member"] == "robot" && e["what"] == "fell")
            .filter_map(|e| e["stamp_ns"].as_u64())
            .filter(|s| (fault_ns..=until).contains(s))
            .count() as u64
    });
    let ended = events
        .iter()
        .find(|e| e["member"] == "group" && e["what"] == "stopping")
        .and_then(|e| e["detail"].as_str())
        .map(|d| {
            if d.starts_with("signal") && stopped.by_us {
                "cb stop".to_string()
            } else {
                d.to_string()
            }
        })
        .or_else(|| {
            // No "stopping": a clock master's clean exit ended the run.
            events
                .iter()
                .find(|e| e["what"] == "exited")
                .and_then(|e| e["member"].as_str())
                .map(|m| format!("`{m}` exited (a clock master)"))
        })
        .unwrap_or_else(|| {
            if summary.is_none() {
                "supervisor gone; members stopped themselves".into()
            } else {
                "-".into()
            }
        });
    let (log_finished, log_messages, log_lost) = log_state(out);
    Row {
        setup: case.setup,
        mode: case.mode.to_string(),
        target: case.target.unwrap_or("-").to_string(),
        fault: case.fault.map_or("none", Fault::label).to_string(),
        detection_ms,
        recovery_ms,
        ended,
        status: summary
            .as_ref()
            .and_then(|s| s["status"].as_str().map(String::from))
            .unwrap_or_else(|| "-".into()),
        falls: summary.as_ref().and_then(|s| s["falls"].as_u64()),
        fault_falls: summary.as_ref().and(fault_falls),
        baseline_falls: None,
        log_finished,
        log_messages,
        log_lost,
        orphans: stopped.orphans,
        shm_left: stopped.shm_left,
        wall_s: (monotonic_ns() - t_case) as f64 * 1e-9,
    }
}

/// The case's log: finished, its messages and losses (an unfinished one recovered first).
fn log_state(out: &Path) -> (Option<bool>, Option<u64>, Option<u64>) {
    let log = out.join("log.mcap");
    match cb_logger::info(&log) {
        Ok(i) if i.finished => (Some(true), Some(i.messages), Some(i.missed)),
        Ok(i) => {
            let rec = out.join("log.recovered.mcap");
            let _ = std::fs::remove_file(&rec);
            let kept = cb_logger::recover(&log, &rec)
                .ok()
                .and_then(|_| cb_logger::info(&rec).ok());
            (
                Some(false),
                kept.as_ref().map(|k| k.messages),
                Some(kept.map_or(i.missed, |k| k.missed)),
            )
        }
        Err(_) => (None, None, None),
    }
}

fn opt<T: std::fmt::Display>(v: &Option<T>) -> String {
    v.as_ref().map_or("-".into(), |x| x.to_string())
}

fn ms(v: Option<f64>) -> String {
    v.map_or("-".into(), |x| format!("{x:.0}"))
}

/// The rows as a Markdown table.
pub fn markdown(rows: &[Row]) -> String {
    let mut s = String::from(
        "| setup | mode | target | fault | detected, ms | back, ms | run ended by | status | falls: the fault's, all (undisturbed) | log finished | log messages | log lost | orphans | /dev/shm after stop |\n|---|---|---|---|---:|---:|---|---|---|---|---:|---:|---:|---:|\n",
    );
    for r in rows {
        s.push_str(&format!(
            "| {:?} | {} | {} | {} | {} | {} | {} | {} | {}, {} ({}) | {} | {} | {} | {} | {} |\n",
            r.setup,
            r.mode,
            r.target,
            r.fault,
            ms(r.detection_ms),
            ms(r.recovery_ms),
            r.ended,
            r.status,
            opt(&r.fault_falls),
            opt(&r.falls),
            opt(&r.baseline_falls),
            r.log_finished
                .map_or("-", |f| if f { "yes" } else { "no (recovered)" }),
            opt(&r.log_messages),
            opt(&r.log_lost),
            r.orphans,
            r.shm_left,
        ));
    }
    s
}

/// Runs the table (see the module docs) and writes `faults.json`, `faults.csv` and
/// `faults.md` into `args.out`.
pub fn run(args: FaultArgs) -> Result<()> {
    let exe = std::env::current_exe().context("finding the cb binary")?;
    std::fs::create_dir_all(&args.out).with_context(|| args.out.display().to_string())?;
    let mut cases = Vec::new();
    for &mode in &args.modes {
        for setup in [Setup::Sim, Setup::Hw] {
            let targets: Vec<&'static str> = setup
                .targets()
                .iter()
                .copied()
                .filter(|t| args.only.as_ref().is_none_or(|o| o.iter().any(|x| x == t)))
                .collect();
            if targets.is_empty() {
                continue;
            }
            cases.push(Case {
                setup,
                mode,
                target: None,
                fault: None,
            });
            for t in targets {
                for f in [Fault::Kill, Fault::Stop, Fault::Term] {
                    cases.push(Case {
                        setup,
                        mode,
                        target: Some(t),
                        fault: Some(f),
                    });
                }
            }
        }
    }
    let t0 = monotonic_ns();
    let mut rows: Vec<Row> = Vec::new();
    for (i, c) in cases.iter().enumerate() {
        let mut r = run_case(&exe, &args.out, i, c)?;
        r.baseline_falls = rows
            .iter()
            .find(|b| b.setup == r.setup && b.mode == r.mode && b.fault == "none")
            .and_then(|b| b.falls)
            .or(if c.fault.is_none() { r.falls } else { None });
        let done = i + 1;
        let per = (monotonic_ns() - t0) as f64 * 1e-9 / done as f64;
        eprintln!(
            "[faults] {done}/{} {:?} {} {} {}: detected {} ms, back {} ms, {}, falls {} (the fault's {}), orphans {}, shm {} ({:.0} s left)",
            cases.len(),
            r.setup,
            r.mode,
            r.target,
            r.fault,
            ms(r.detection_ms),
            ms(r.recovery_ms),
            r.ended,
            opt(&r.falls),
            opt(&r.fault_falls),
            r.orphans,
            r.shm_left,
            per * (cases.len() - done) as f64
        );
        rows.push(r);
    }
    std::fs::write(
        args.out.join("faults.json"),
        serde_json::to_vec_pretty(&rows)?,
    )?;
    let mut w = csv::Writer::from_path(args.out.join("faults.csv"))?;
    for r in &rows {
        w.serialize(CsvRow::from(r))?;
    }
    w.flush()?;
    let md = markdown(&rows);
    std::fs::write(args.out.join("faults.md"), &md)?;
    if args.json {
        println!("{}", serde_json::to_string(&rows)?);
    } else {
        print!("{md}");
        println!(
            "{} cases in {:.0} s; tables in {}",
            rows.len(),
            (monotonic_ns() - t0) as f64 * 1e-9,
            args.out.display()
        );
    }
    Ok(())
}

/// A [`Row`] flattened for `faults.csv`.
#[derive(Serialize)]
struct CsvRow {
    setup: String,
    mode: String,
    target: String,
    fault: String,
    detection_ms: Option<f64>,
    recovery_ms: Option<f64>,
    ended: String,
    status: String,
    falls: Option<u64>,
    fault_falls: Option<u64>,
    baseline_falls: Option<u64>,
    log_finished: Option<bool>,
    log_messages: Option<u64>,
    log_lost: Option<u64>,
    orphans: usize,
    shm_left: usize,
    wall_s: f64,
}

impl From<&Row> for CsvRow {
    fn from(r: &Row) -> Self {
        Self {
            setup: format!("{:?}", r.setup).to_lowercase(),
            mode: r.mode.clone(),
            target: r.target.clone(),
            fault: r.fault.clone(),
            detection_ms: r.detection_ms,
            recovery_ms: r.recovery_ms,
            ended: r.ended.clone(),
            status: r.status.clone(),
            falls: r.falls,
            fault_falls: r.fault_falls,
            baseline_falls: r.baseline_falls,
            log_finished: r.log_finished,
            log_messages: r.log_messages,
            log_lost: r.log_lost,
            orphans: r.orphans,
            shm_left: r.shm_left,
            wall_s: r.wall_s,
        }
    }
}
