//! `cb launch`, `cb status`, `cb stop`.

use anyhow::{bail, Context, Result};
use cb_runtime::ipc::GroupContext;
use cb_runtime::supervisor::{self, pid_alive, RunOptions};
use cb_runtime::Mode;
use cb_shm_types::{decode_name, LoopStats};
use serde_json::{json, Value};
use std::path::PathBuf;

/// What `cb launch` was asked.
pub struct LaunchArgs {
    pub file: PathBuf,
    pub duration: Option<f64>,
    pub mode: Option<Mode>,
    pub group: Option<String>,
    pub out: Option<PathBuf>,
    pub quiet: bool,
    pub seed: Option<u64>,
    pub trials: Option<u64>,
    pub in_process: bool,
}

pub fn launch(a: LaunchArgs) -> Result<()> {
    let LaunchArgs {
        file,
        duration,
        mode,
        group,
        out,
        quiet,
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
            prefix: None,
            print_sections: !quiet,
            seed,
            trials,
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
    if summary["status"] != "ok" {
        bail!("the run failed: {}", summary["error"]);
    }
    Ok(())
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

fn loop_stats_of(group: &str, prefix: &str) -> Vec<LoopStats> {
    let Ok(ctx) = GroupContext::new(group, &format!("status{}", std::process::id()), prefix) else {
        return Vec::new();
    };
    let Ok(mut sub) = ctx.subscriber::<LoopStats>(256) else {
        return Vec::new();
    };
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

pub fn status(group: Option<String>, as_json: bool) -> Result<()> {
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
        let prefix = state["prefix"].as_str().unwrap_or_default().to_string();
        let stats = loop_stats_of(&g, &prefix);
        let mut members = Vec::new();
        for m in state["members"].as_array().cloned().unwrap_or_default() {
            let name = m["name"].as_str().unwrap_or_default().to_string();
            let pid = m["pid"].as_i64().unwrap_or(0) as i32;
            let last = stats.iter().rev().find(|s| decode_name(&s.member) == name);
            members.push(json!({
                "name": name, "pid": pid, "alive": pid_alive(pid), "restarts": m["restarts"],
                "cycles": last.map(|s| s.cycles), "overruns": last.map(|s| s.overruns),
                "wakeup_us_p99": last.map(|s| s.wakeup_ns[1] as f64 / 1e3),
                "compute_us_p99": last.map(|s| s.compute_ns[1] as f64 / 1e3),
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
                "  {:<10} {:>8} {:>6} {:>8} {:>10} {:>9} {:>12} {:>12}",
                "member",
                "pid",
                "alive",
                "restarts",
                "cycles",
                "overruns",
                "wake p99 µs",
                "comp p99 µs"
            );
            let num = |v: &Value| v.as_u64().map_or("-".to_string(), |x| x.to_string());
            for m in &members {
                println!(
                    "  {:<10} {:>8} {:>6} {:>8} {:>10} {:>9} {:>12} {:>12}",
                    m["name"].as_str().unwrap_or(""),
                    num(&m["pid"]),
                    if m["alive"] == true { "yes" } else { "NO" },
                    num(&m["restarts"]),
                    num(&m["cycles"]),
                    num(&m["overruns"]),
                    m["wakeup_us_p99"]
                        .as_f64()
                        .map_or("-".into(), |x| format!("{x:.1}")),
                    m["compute_us_p99"]
                        .as_f64()
                        .map_or("-".into(), |x| format!("{x:.1}")),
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

pub fn stop(group: &str) -> Result<()> {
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
