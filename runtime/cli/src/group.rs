//! `cb launch`, `cb status`, `cb stop`.

use anyhow::{bail, Context, Result};
use cb_runtime::ipc::GroupContext;
use cb_runtime::supervisor::{self, pid_alive, RunOptions};
use cb_runtime::Mode;
use cb_shm_types::{decode_name, LoopStats};
use serde_json::{json, Value};
use std::path::PathBuf;

/// `cb launch`'s arguments.
#[derive(clap::Args)]
pub struct LaunchArgs {
    /// The launch file (TOML).
    pub file: PathBuf,
    /// Run length, s of robot time (lockstep: simulated seconds).
    #[arg(long)]
    pub duration: Option<f64>,
    /// `realtime` or `lockstep`, instead of the file's.
    #[arg(long)]
    pub mode: Option<cb_runtime::Mode>,
    /// Group name, instead of the file's.
    #[arg(long)]
    pub group: Option<String>,
    /// Run folder: gets summary.json (and whatever the members write).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// No progress bar or progress lines.
    #[arg(long)]
    pub quiet: bool,
    /// Also print a line per Poincaré section.
    #[arg(long)]
    pub verbose: bool,
    /// The group seed every member derives its seeds from [default: 1].
    #[arg(long)]
    pub seed: Option<u64>,
    /// Learning trials, over the learner's own `--trials`.
    #[arg(long)]
    pub trials: Option<u64>,
    /// Run every member in this process, in lockstep, in start order (the same numerics
    /// as the multi-process lockstep group).
    #[arg(long)]
    pub in_process: bool,
}

/// `cb status`'s arguments.
#[derive(clap::Args)]
pub struct StatusArgs {
    /// Only this group.
    #[arg(long)]
    pub group: Option<String>,
    /// One JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// `cb stop`'s arguments.
#[derive(clap::Args)]
pub struct StopArgs {
    /// The group.
    #[arg(long, default_value = "default")]
    pub group: String,
}

pub fn launch(a: LaunchArgs) -> Result<()> {
    let LaunchArgs {
        file,
        duration,
        mode,
        group,
        out,
        quiet,
        verbose,
        seed,
        trials,
        in_process,
    } = a;
    if let Some(d) = duration {
        if !(d.is_finite() && d > 0.0) {
            bail!("--duration {d}: must be a positive number of seconds");
        }
    }
    if trials == Some(0) {
        bail!("--trials must be at least 1");
    }
    let lf = cb_runtime::LaunchFile::load(&file)?;
    let total_trials = trials.or_else(|| learner_trials(&lf));
    println!(
        "cb launch {}: group `{}`, {}{}, members {}; seed {}{}{}",
        file.display(),
        group.as_deref().unwrap_or(&lf.group),
        mode.unwrap_or(lf.mode),
        if in_process { ", in one process" } else { "" },
        lf.members
            .iter()
            .map(|m| m.name.0.as_str())
            .collect::<Vec<_>>()
            .join(", "),
        seed.unwrap_or(cb_runtime::seed::DEFAULT_GROUP_SEED),
        total_trials.map_or(String::new(), |t| format!("; {t} learning trials")),
        out.as_ref()
            .map_or(String::new(), |o| format!("; run folder {}", o.display())),
    );
    let summary = if in_process {
        if mode == Some(Mode::Realtime) {
            bail!("--in-process runs in lockstep only: leave out --mode realtime");
        }
        let run = cb_group::members::GroupRun {
            seed,
            trials,
            out: out.clone(),
            duration_s: duration,
            verbose: true,
            monitor: true,
        };
        cb_group::members::launch_in_process(&file, &run)
            .with_context(|| format!("launching {} in this process", file.display()))?
    } else {
        let opts = RunOptions {
            group,
            mode,
            duration_s: duration,
            out: out.clone(),
            verbose,
            seed,
            env: cb_locomotion::GroupSettings {
                trials,
                trial_lines: true,
            }
            .to_env(),
            monitor: Some(cb_locomotion::monitor::factory()),
            progress: (!quiet).then(|| progress_hook(total_trials, duration.or(lf.duration_s))),
        };
        supervisor::launch(&file, opts).with_context(|| format!("launching {}", file.display()))?
    };
    print_summary(&summary);
    if let Some(o) = out {
        println!("summary: {}", o.join("summary.json").display());
        // The members wrote CSVs; the pictures are drawn here, once the run is over.
        match cb_group::plots::run_folder(&o) {
            Ok(files) => {
                for f in files {
                    println!("plot: {}", f.display());
                }
            }
            Err(e) => eprintln!("[cb] plots of {} not drawn: {e:#}", o.display()),
        }
        if o.join("log.mcap").is_file() {
            println!("log: {}  (cb log info {0})", o.join("log.mcap").display());
        }
    }
    match summary["status"].as_str() {
        Some("ok") => {}
        Some("degraded") => {
            let mut why = Vec::new();
            if summary["stalled"].as_array().is_some_and(|a| !a.is_empty()) {
                why.push(format!("hard member(s) stalled: {}", summary["stalled"]));
            }
            if let Some(a) = summary["alarms"].as_object().filter(|a| !a.is_empty()) {
                why.push(format!(
                    "refused (forged or stale packets, connections without a session): {}",
                    Value::Object(a.clone())
                ));
            }
            bail!("the run is degraded: {}", why.join("; "))
        }
        _ => bail!("the run failed: {}", summary["error"]),
    }
    Ok(())
}

/// The learner member's `--trials N`, if the launch file has one.
fn learner_trials(lf: &cb_runtime::LaunchFile) -> Option<u64> {
    lf.members
        .iter()
        .filter(|m| m.binary.ends_with("cb-learner"))
        .find_map(|m| {
            let i = m.args.iter().position(|a| a == "--trials")?;
            m.args.get(i + 1)?.parse().ok().filter(|t| *t > 0)
        })
}

/// How often a progress line is printed when stderr is not a terminal, s (chosen here).
const PROGRESS_LINE_S: f64 = 10.0;

/// The progress of a run: a bar on a terminal (trials done of `trials`, or robot time of
/// `duration_s`), else a line every [`PROGRESS_LINE_S`] (what is done, the rate, time left).
fn progress_hook(trials: Option<u64>, duration_s: Option<f64>) -> supervisor::ProgressHook {
    use std::io::IsTerminal;
    use std::sync::{Arc, Mutex};
    let terminal = std::io::stderr().is_terminal();
    let bar = terminal.then(|| {
        let len = trials.or(duration_s.map(|d| d as u64)).unwrap_or(0);
        let b = indicatif::ProgressBar::new(len);
        b.set_style(
            indicatif::ProgressStyle::with_template("{elapsed:>4} [{bar:30}] {pos}/{len} {msg}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
                .progress_chars("=> "),
        );
        b
    });
    // (wall time of the last line; wall time and trials when the first trial was seen)
    let state = Mutex::new((0.0f64, None::<(f64, u64)>));
    supervisor::ProgressHook(Arc::new(move |m: &dyn supervisor::Monitor, wall_s: f64| {
        let Some(p) = m
            .as_any()
            .downcast_ref::<cb_locomotion::RunMonitor>()
            .map(|m| m.progress())
        else {
            return;
        };
        let Ok(mut st) = state.lock() else {
            return;
        };
        let rate = if wall_s > 0.0 {
            p.robot_s / wall_s
        } else {
            0.0
        };
        // Done: trials when the run learns (time left from the trials' own pace, the
        // exploration before them left out), robot time otherwise.
        let (done, left) = match trials {
            Some(t) => {
                if p.trials > 0 && st.1.is_none() {
                    st.1 = Some((wall_s, p.trials));
                }
                let left = st.1.and_then(|(w0, n0)| {
                    let n = p.trials.saturating_sub(n0);
                    (n > 0).then(|| (wall_s - w0) / n as f64 * t.saturating_sub(p.trials) as f64)
                });
                let done = if p.trials == 0 {
                    "exploring".to_string()
                } else {
                    format!("trial {}/{t}", p.trials)
                };
                (done, left)
            }
            None => {
                let left = duration_s
                    .filter(|_| rate > 0.0)
                    .map(|d| (d - p.robot_s).max(0.0) / rate);
                let done = match duration_s {
                    Some(d) => format!("{:.0}/{d:.0} s of robot time", p.robot_s),
                    None => format!("{:.0} s of robot time", p.robot_s),
                };
                (done, left)
            }
        };
        let msg = format!(
            "robot time {:.0} s ({rate:.1}x real time), {} falls{}",
            p.robot_s,
            p.falls,
            left.map_or(String::new(), |l| format!(", ~{l:.0} s left"))
        );
        if let Some(b) = &bar {
            b.set_position(trials.map_or(p.robot_s as u64, |_| p.trials));
            b.set_message(msg);
            return;
        }
        if wall_s - st.0 >= PROGRESS_LINE_S {
            st.0 = wall_s;
            eprintln!("[cb] {wall_s:.0} s: {done}, {msg}");
        }
    }))
}

fn print_summary(s: &Value) {
    println!(
        "run of group `{}` ({}): {}",
        s["group"].as_str().unwrap_or("?"),
        s["mode"].as_str().unwrap_or("?"),
        s["status"]
    );
    if let Some(m) = s["members"].as_object() {
        for (name, v) in m {
            println!(
                "  {name:<10} {:<22} restarts {}  overruns {}",
                v["exit"].as_str().unwrap_or("running"),
                v["restarts"],
                v["loop_stats"]["overruns"]
            );
        }
    }
    if s["sections"].as_u64().unwrap_or(0) > 0 || s["sim_seconds"].as_f64().unwrap_or(0.0) > 0.0 {
        println!(
            "  robot time {:.2} s, falls {}, sections {}, avg forward speed {:.3} m/s, psi_roll {:.2} ± {:.2} deg",
            s["sim_seconds"].as_f64().unwrap_or(0.0),
            s["falls"],
            s["sections"],
            s["avg_forward_speed_mps"].as_f64().unwrap_or(0.0),
            s["psi_roll_deg_mean"].as_f64().unwrap_or(0.0),
            s["psi_roll_deg_std"].as_f64().unwrap_or(0.0),
        );
    }
}

fn loop_stats_of(group: &str, domain: &cb_runtime::Domain) -> Vec<LoopStats> {
    let deadline = crate::attach::open_deadline(group);
    let Ok(ctx) = GroupContext::new(group, &format!("status{}", std::process::id()), domain) else {
        return Vec::new();
    };
    let Ok(mut sub) = ctx.subscriber::<LoopStats>(256) else {
        return Vec::new();
    };
    deadline.disarm();
    // Members publish loop statistics about once a second; history hands over the latest
    // ones when a publisher next sends, so listen for a little over a second.
    let mut v = Vec::new();
    let t0 = std::time::Instant::now();
    while t0.elapsed() < std::time::Duration::from_millis(1200) {
        while let Ok(Some(s)) = sub.receive() {
            v.push(s);
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    v
}

pub fn status(a: StatusArgs) -> Result<()> {
    let (group, as_json) = (a.group, a.json);
    if let Some(g) = &group {
        cb_runtime::launch::check_group_name(g)?;
    }
    let groups = match group {
        Some(g) => vec![g],
        None => supervisor::running_groups(),
    };
    let mut out = Vec::new();
    for g in groups {
        let Some(state) = supervisor::read_state(&g) else {
            if as_json {
                out.push(json!({"group": g, "running": false}));
            } else {
                println!("group `{g}`: not running");
            }
            continue;
        };
        let sup = state["supervisor_pid"].as_i64().unwrap_or(0) as i32;
        let stats = cb_runtime::Domain::from_state(&state)
            .map(|d| loop_stats_of(&g, &d))
            .unwrap_or_default();
        let mut members = Vec::new();
        for m in state["members"].as_array().cloned().unwrap_or_default() {
            let name = m["name"].as_str().unwrap_or_default().to_string();
            let pid = m["pid"].as_i64().unwrap_or(0) as i32;
            let last = stats.iter().rev().find(|s| decode_name(&s.member) == name);
            let alive = pid_alive(pid);
            // What the supervisor last saw: stalled (heartbeat overdue), waiting out a restart's
            // back-off, dead, or running.
            let state_word = if m["stalled"] == true && alive {
                "stalled"
            } else if m["restart_pending"] == true {
                "restarting"
            } else if alive {
                "running"
            } else {
                "dead"
            };
            members.push(json!({
                "name": name, "pid": pid, "alive": alive, "state": state_word,
                "stalled": m["stalled"] == true && alive, "restarts": m["restarts"],
                "cycles": last.map(|s| s.cycles), "overruns": last.map(|s| s.overruns),
                "wakeup_us_p99": last.map(|s| s.wakeup_ns[1] as f64 / 1e3),
                "compute_us_p99": last.map(|s| s.compute_ns[1] as f64 / 1e3),
                "refused": last.map(|s| s.refused),
            }));
        }
        let v = json!({"group": g, "running": pid_alive(sup), "supervisor_pid": sup, "mode": state["mode"], "members": members});
        if !as_json {
            println!(
                "group `{g}` ({}) supervisor pid {sup} {}",
                state["mode"].as_str().unwrap_or("?"),
                if pid_alive(sup) { "alive" } else { "DEAD" }
            );
            println!(
                "  {:<10} {:>8} {:>10} {:>8} {:>10} {:>9} {:>12} {:>12} {:>8}",
                "member",
                "pid",
                "state",
                "restarts",
                "cycles",
                "overruns",
                "wake p99 µs",
                "comp p99 µs",
                "refused"
            );
            let num = |v: &Value| v.as_u64().map_or("-".to_string(), |x| x.to_string());
            for m in &members {
                println!(
                    "  {:<10} {:>8} {:>10} {:>8} {:>10} {:>9} {:>12} {:>12} {:>8}",
                    m["name"].as_str().unwrap_or(""),
                    num(&m["pid"]),
                    m["state"].as_str().unwrap_or("?"),
                    num(&m["restarts"]),
                    num(&m["cycles"]),
                    num(&m["overruns"]),
                    m["wakeup_us_p99"]
                        .as_f64()
                        .map_or("-".into(), |x| format!("{x:.1}")),
                    m["compute_us_p99"]
                        .as_f64()
                        .map_or("-".into(), |x| format!("{x:.1}")),
                    num(&m["refused"]),
                );
            }
        }
        out.push(v);
    }
    if as_json {
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else if out.is_empty() {
        println!("no group is running");
    }
    Ok(())
}

pub fn stop(a: &StopArgs) -> Result<()> {
    let group = a.group.as_str();
    let r = supervisor::stop_group(group, 15_000_000_000).map_err(anyhow::Error::msg)?;
    if r.supervisor_was_gone {
        println!(
            "group `{group}`: its supervisor (pid {}) was gone; stopped {} member(s) left running, {} file(s) of the group left in /dev/shm",
            r.supervisor_pid, r.orphans_stopped, r.shm_left
        );
    } else {
        println!(
            "group `{group}` stopped (supervisor pid {})",
            r.supervisor_pid
        );
    }
    Ok(())
}
