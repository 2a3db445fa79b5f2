//! The supervisor: starts a group in dependency order, watches it, restarts by policy, stops
//! it, cleans up, and writes the run's `summary.json`.
//!
//! It is a soft process: it never sits in a member's data path. It polls every member with
//! `waitpid(WNOHANG)` every [`POLL_NS`], so a dead member is reported within that time (well
//! inside 100 ms), and reads heartbeats and loop statistics from the group's topics.
//!
//! **Watchdog.** A member whose heartbeat stays away longer than its `stall_ms`
//! ([`MemberSpec::stall_ms`](crate::launch::MemberSpec::stall_ms)) is *stalled*: an event,
//! `stalled: true` in the state file (`cb status`), and its stall count and longest stall in
//! `summary.json`. A member with `restart = "on-failure"` is then killed and restarted; a group
//! with `on_stall = "stop"` stops. A run in which a hard member stalled ends `degraded`, not
//! `ok`. **Restarts** back off exponentially: [`RESTART_BACKOFF_NS`] doubled per restart, at
//! most [`RESTART_BACKOFF_MAX_NS`].

use crate::clock::{monotonic_ns, sleep_ns};
use crate::ipc::{default_prefix, group_config, GroupContext, IpcError, Subscriber};
use crate::launch::{LaunchError, LaunchFile, MemberClass, Mode, OnStall, RestartPolicy};
use crate::monitor::{RunMonitor, RunProgress};
use crate::node::Node as _;
use crate::process::{self, same_process};
use crate::signals;
use crate::state_dir::{self as private_dir, StateDirError};
use cb_shm_types::{decode_name, Heartbeat, LoopStats};
use iceoryx2::prelude::*;
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};

/// How often the supervisor polls its members, ns (10 ms; chosen here).
pub const POLL_NS: u64 = 10_000_000;
/// How long members get to exit after SIGTERM before SIGKILL, ns.
pub const STOP_GRACE_NS: u64 = 5_000_000_000;
/// Wait before a member's first restart, ns; doubled at each further restart (chosen here: a
/// crash loop costs the machine little, a single crash little time).
pub const RESTART_BACKOFF_NS: u64 = 100_000_000;
/// Longest wait before a restart, ns (chosen here).
pub const RESTART_BACKOFF_MAX_NS: u64 = 5_000_000_000;

/// The wait before restart number `n` (1-based), ns.
pub fn restart_backoff_ns(n: u32) -> u64 {
    RESTART_BACKOFF_NS
        .saturating_mul(1u64 << n.saturating_sub(1).min(32))
        .min(RESTART_BACKOFF_MAX_NS)
}

/// Errors of the supervisor.
#[derive(Debug, thiserror::Error)]
pub enum SupervisorError {
    /// The launch file is bad.
    #[error(transparent)]
    Launch(#[from] LaunchError),
    /// Shared memory could not be set up.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// A member could not be spawned.
    #[error("cannot start member `{member}` ({binary}): {source}")]
    Spawn {
        /// Member.
        member: String,
        /// Binary path.
        binary: PathBuf,
        /// OS error.
        source: std::io::Error,
    },
    /// A member exited or stayed silent before its first heartbeat.
    #[error("member `{member}` did not come up: {reason}")]
    Startup {
        /// Member.
        member: String,
        /// Why.
        reason: String,
    },
    /// The state directory is not private to this user.
    #[error(transparent)]
    StateDir(#[from] StateDirError),
    /// The group is already running under another supervisor.
    #[error("group `{group}` is already running (supervisor pid {pid}); `cb stop --group {group}` first")]
    AlreadyRunning {
        /// Group.
        group: String,
        /// Its supervisor.
        pid: i32,
    },
    /// The run folder or state file could not be written.
    #[error("{path}: {source}")]
    Io {
        /// Path.
        path: PathBuf,
        /// OS error.
        source: std::io::Error,
    },
}

/// Called about once a second while the group runs, with where it stands and the wall time
/// since it came up, s (`cb launch` draws a progress bar or prints a line from it).
#[derive(Clone)]
pub struct ProgressHook(pub std::sync::Arc<ProgressFn>);

/// What a [`ProgressHook`] calls: where the run stands, and the wall time since it came up, s.
pub type ProgressFn = dyn Fn(&RunProgress, f64) + Send + Sync;

impl std::fmt::Debug for ProgressHook {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("ProgressHook")
    }
}

/// How often the [`ProgressHook`] is called, ns (chosen here).
pub const PROGRESS_EVERY_NS: u64 = 1_000_000_000;

/// Overrides given on the command line.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Group name instead of the file's.
    pub group: Option<String>,
    /// Mode instead of the file's.
    pub mode: Option<Mode>,
    /// Run length, s of robot time, instead of the file's.
    pub duration_s: Option<f64>,
    /// Run folder (gets `summary.json`).
    pub out: Option<PathBuf>,
    /// iceoryx2 prefix instead of `cb_<group>_`.
    pub prefix: Option<String>,
    /// Print one line per Poincaré section.
    pub print_sections: bool,
    /// The group seed (`CB_SEED`); `None`: the members' default.
    pub seed: Option<u64>,
    /// Learning trials (`CB_TRIALS`), over the learner's own.
    pub trials: Option<u64>,
    /// Told where the run stands about once a second.
    pub progress: Option<ProgressHook>,
}

/// One life-cycle event, for the summary.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Event {
    /// `CLOCK_MONOTONIC`, ns.
    pub stamp_ns: u64,
    /// Member.
    pub member: String,
    /// What happened ("started", "died", "restarted", "exited", "stalled", "recovered"; for
    /// the member `robot`, "fell").
    pub what: String,
    /// Details (exit status).
    pub detail: String,
}

struct Member {
    idx: usize,
    binary: PathBuf,
    child: Option<Child>,
    pid: i32,
    /// The start time of `pid` (`/proc/<pid>/stat`), recorded beside it in the state file so
    /// that `cb stop` signals only this process and never a later holder of the pid.
    pid_start: Option<u64>,
    restarts: u32,
    exit: Option<ExitStatus>,
    last_stats: Option<LoopStats>,
    first_beat: bool,
    /// When its last heartbeat arrived, `CLOCK_MONOTONIC` ns.
    last_beat_ns: u64,
    /// Since when it is stalled (its last heartbeat), if it is.
    stalled_since: Option<u64>,
    /// Stalls so far.
    stalls: u32,
    /// Longest stall so far (ended or ongoing), ns.
    longest_stall_ns: u64,
    /// When a restart is due, after its back-off.
    restart_at: Option<u64>,
}

pub use crate::state_dir::state_dir;

/// The state file of `group`, in [`state_dir`].
pub fn state_file(group: &str) -> PathBuf {
    state_dir().join(state_file_name(group))
}

/// The name of `group`'s state file.
fn state_file_name(group: &str) -> String {
    format!("{group}.json")
}

pub use crate::process::pid_alive;

/// Describes an exit status: "exit code 0" or "signal 9 (SIGKILL)".
pub fn describe_exit(st: &ExitStatus) -> String {
    if let Some(c) = st.code() {
        format!("exit code {c}")
    } else if let Some(s) = st.signal() {
        let name = match s {
            libc::SIGKILL => "SIGKILL",
            libc::SIGTERM => "SIGTERM",
            libc::SIGINT => "SIGINT",
            libc::SIGSEGV => "SIGSEGV",
            libc::SIGABRT => "SIGABRT",
            _ => "",
        };
        format!("signal {s} ({name})")
    } else {
        "unknown".into()
    }
}

/// Removes the iceoryx2 resources of dead nodes under `prefix`; returns how many it removed.
pub fn remove_stale_resources(prefix: &str) -> Result<usize, IpcError> {
    let config = group_config(prefix)?;
    let mut dead = Vec::new();
    let _ = Node::<ipc::Service>::list(&config, |state| {
        if let NodeState::Dead(view) = state {
            dead.push(view);
        }
        CallbackProgression::Continue
    });
    let mut n = 0;
    for view in dead {
        if view.try_remove_stale_resources().is_ok() {
            n += 1;
        }
    }
    Ok(n)
}

/// Removes the group's iceoryx2 domain segment once no node of `prefix` is alive, so a clean
/// stop leaves nothing in /dev/shm. Returns whether it removed it.
pub fn remove_domain_if_unused(prefix: &str) -> bool {
    let Ok(config) = group_config(prefix) else {
        return false;
    };
    let mut alive = 0;
    let _ = Node::<ipc::Service>::list(&config, |state| {
        if matches!(state, NodeState::Alive(_)) {
            alive += 1;
        }
        CallbackProgression::Continue
    });
    // SAFETY: no node of this (group-private) domain is alive, which is the function's
    // precondition; a process that joins the domain concurrently recreates the segment.
    alive == 0
        && unsafe { iceoryx2::testing::remove_global_mgmt_segment::<ipc::Service>(&config) }
            .unwrap_or(false)
}

/// Files of `prefix` left in /dev/shm (a clean stop leaves none).
pub fn shm_leftovers(prefix: &str) -> Vec<PathBuf> {
    std::fs::read_dir("/dev/shm")
        .map(|rd| {
            rd.filter_map(|e| e.ok())
                .filter(|e| e.file_name().to_string_lossy().starts_with(prefix))
                .map(|e| e.path())
                .collect()
        })
        .unwrap_or_default()
}

/// A group under supervision.
pub struct Supervisor {
    launch: LaunchFile,
    group: String,
    mode: Mode,
    prefix: String,
    opts: RunOptions,
    duration_s: Option<f64>,
    members: Vec<Member>,
    events: Vec<Event>,
    /// Falls of the run monitor already turned into `fell` events.
    falls_reported: usize,
    start_ns: u64,
    /// Why the run failed without an error of the supervisor's own (a stall with
    /// `on_stall = "stop"`).
    failure: Option<String>,
    /// The run's secret, where a member's arguments name `{run_key}` ([`crate::run_key`]).
    run_key: Option<PathBuf>,
}

impl Supervisor {
    /// Prepares a run of `launch` with `opts`; checks every binary exists. Starts nothing.
    pub fn new(launch: LaunchFile, opts: RunOptions) -> Result<Self, SupervisorError> {
        let binaries = launch.resolve_binaries()?;
        let group = opts.group.clone().unwrap_or_else(|| launch.group.clone());
        let mode = opts.mode.unwrap_or(launch.mode);
        let prefix = opts
            .prefix
            .clone()
            .unwrap_or_else(|| default_prefix(&group));
        let duration_s = opts.duration_s.or(launch.duration_s);
        let members = binaries
            .into_iter()
            .enumerate()
            .map(|(idx, binary)| Member {
                idx,
                binary,
                child: None,
                pid: 0,
                pid_start: None,
                restarts: 0,
                exit: None,
                last_stats: None,
                first_beat: false,
                last_beat_ns: 0,
                stalled_since: None,
                stalls: 0,
                longest_stall_ns: 0,
                restart_at: None,
            })
            .collect();
        Ok(Self {
            launch,
            group,
            mode,
            prefix,
            opts,
            duration_s,
            members,
            events: Vec::new(),
            falls_reported: 0,
            start_ns: monotonic_ns(),
            failure: None,
            run_key: None,
        })
    }

    /// The group name in force.
    pub fn group(&self) -> &str {
        &self.group
    }

    /// A `fell` event (member `robot`) for each fall the monitor saw since the last call, so
    /// the summary's timeline says when the robot fell beside what happened to the members.
    fn record_falls(&mut self, monitor: &RunMonitor) {
        let ticks = monitor.fall_ticks();
        while self.falls_reported < ticks.len() {
            let tick = ticks[self.falls_reported];
            self.falls_reported += 1;
            let n = self.falls_reported;
            self.event(
                "robot",
                "fell",
                format!(
                    "fall {n} at tick {tick} ({:.3} s of robot time)",
                    tick as f64 * 1e-3
                ),
            );
        }
    }

    fn event(&mut self, member: &str, what: &str, detail: String) {
        let e = Event {
            stamp_ns: monotonic_ns(),
            member: member.into(),
            what: what.into(),
            detail,
        };
        // One line per life-cycle event: the user sees deaths as they happen. On stderr, so a
        // tool whose stdout is JSON (`cb bench sim --json`) can run groups. A member's start
        // only with --verbose: the launch header names the members, `cb status` their pids.
        if (e.what != "started" && e.what != "fell") || self.opts.print_sections {
            eprintln!("[cb] {} {}: {} {}", self.group, e.member, e.what, e.detail);
        }
        self.events.push(e);
    }

    fn spawn(&mut self, i: usize) -> Result<(), SupervisorError> {
        let spec = self.launch.members[self.members[i].idx].clone();
        let mut cmd = Command::new(&self.members[i].binary);
        cmd.args(crate::run_key::substitute(
            &spec.args,
            self.run_key.as_deref(),
        ))
        .env("CB_GROUP", &self.group)
        .env("CB_MEMBER", &spec.name.0)
        .env("CB_MODE", self.mode.to_string())
        .env(
            "CB_VERBOSE",
            if self.opts.print_sections { "1" } else { "0" },
        )
        .env("CB_IOX_PREFIX", &self.prefix)
        .env("CB_LAUNCH", &self.launch.path)
        .env("CB_RESTART", self.members[i].restarts.to_string())
        .stdin(Stdio::null());
        if let Some(d) = self.duration_s {
            cmd.env("CB_DURATION_S", d.to_string());
        }
        if let Some(p) = spec.rt_priority {
            cmd.env("CB_RT_PRIORITY", p.0.to_string());
        }
        if let Some(c) = spec.cpu {
            cmd.env("CB_CPU", c.to_string());
        }
        if let Some(o) = &self.opts.out {
            cmd.env("CB_OUT", o);
        }
        if let Some(seed) = self.opts.seed {
            cmd.env("CB_SEED", seed.to_string());
        }
        if let Some(t) = self.opts.trials {
            cmd.env("CB_TRIALS", t.to_string());
        }
        cmd.envs(&spec.env);
        let child = cmd.spawn().map_err(|source| SupervisorError::Spawn {
            member: spec.name.0.clone(),
            binary: self.members[i].binary.clone(),
            source,
        })?;
        let m = &mut self.members[i];
        m.pid = child.id() as i32;
        m.pid_start = process::start_time(m.pid);
        m.child = Some(child);
        m.exit = None;
        m.first_beat = false;
        m.stalled_since = None;
        m.restart_at = None;
        let pid = m.pid;
        self.event(&spec.name.0, "started", format!("pid {pid}"));
        Ok(())
    }

    fn name(&self, i: usize) -> String {
        self.launch.members[self.members[i].idx].name.0.clone()
    }

    fn drain_health(
        &mut self,
        health: &mut Subscriber<Heartbeat>,
        stats: &mut Subscriber<LoopStats>,
    ) {
        let now = monotonic_ns();
        while let Ok(Some(hb)) = health.receive() {
            let name = decode_name(&hb.member);
            for i in 0..self.members.len() {
                if self.name(i) == name && hb.pid as i32 == self.members[i].pid {
                    self.members[i].first_beat = true;
                    self.members[i].last_beat_ns = now;
                    if let Some(since) = self.members[i].stalled_since.take() {
                        let ns = now.saturating_sub(since);
                        let m = &mut self.members[i];
                        m.longest_stall_ns = m.longest_stall_ns.max(ns);
                        self.event(
                            &name,
                            "recovered",
                            format!("heartbeat back after {:.0} ms", ns as f64 * 1e-6),
                        );
                        self.write_state();
                    }
                }
            }
        }
        while let Ok(Some(s)) = stats.receive() {
            let name = decode_name(&s.member);
            for i in 0..self.members.len() {
                if self.name(i) == name {
                    self.members[i].last_stats = Some(s);
                }
            }
        }
    }

    fn write_state(&self) {
        let members: Vec<Value> = (0..self.members.len())
            .map(|i| {
                json!({
                    "name": self.name(i),
                    "pid": self.members[i].pid,
                    "pid_start": self.members[i].pid_start,
                    "restarts": self.members[i].restarts,
                    "running": self.members[i].child.is_some(),
                    "stalled": self.members[i].stalled_since.is_some(),
                    "restart_pending": self.members[i].restart_at.is_some(),
                    "class": self.launch.members[self.members[i].idx].class(),
                    "stall_ms": self.launch.members[self.members[i].idx].stall_ms(),
                })
            })
            .collect();
        let v = json!({
            "group": self.group,
            "mode": self.mode.to_string(),
            "prefix": self.prefix,
            "supervisor_pid": std::process::id(),
            "supervisor_start": process::start_time(std::process::id() as i32),
            "launch_file": self.launch.path.display().to_string(),
            "members": members,
        });
        // The directory was made private by `run`; a write that fails leaves the last state.
        let _ = private_dir::write_file(
            &state_dir(),
            &state_file_name(&self.group),
            &serde_json::to_vec_pretty(&v).unwrap_or_default(),
        );
    }

    /// Runs the group to its end: the clock master's clean exit, the duration (realtime, or no
    /// clock master), SIGINT/SIGTERM, or a member failing beyond its restart policy. Always
    /// stops every member and cleans up before it returns the summary.
    pub fn run(mut self) -> Result<Value, SupervisorError> {
        signals::install();
        let dir = state_dir();
        private_dir::ensure_private(&dir)?;
        if let Ok(v) = load_state(&self.group) {
            let pid = v["supervisor_pid"].as_i64().unwrap_or(0) as i32;
            // A pid now held by another process is a stale file, not a running group.
            if pid != std::process::id() as i32
                && pid_alive(pid)
                && same_process(pid, v["supervisor_start"].as_u64())
            {
                return Err(SupervisorError::AlreadyRunning {
                    group: self.group.clone(),
                    pid,
                });
            }
        }
        if let Some(out) = &self.opts.out {
            std::fs::create_dir_all(out).map_err(|source| SupervisorError::Io {
                path: out.clone(),
                source,
            })?;
        }
        let stale = remove_stale_resources(&self.prefix)?;
        if stale > 0 {
            eprintln!(
                "[cb] {}: removed the resources of {stale} dead node(s)",
                self.group
            );
        }
        if crate::run_key::wanted(self.launch.members.iter().flat_map(|m| m.args.iter())) {
            let p = crate::run_key::create(&dir, &self.group).map_err(|source| {
                SupervisorError::Io {
                    path: dir.join(format!("{}.run-key", self.group)),
                    source,
                }
            })?;
            self.run_key = Some(p);
        }
        self.start_ns = monotonic_ns();
        let result = self.run_inner();
        // Whatever happened, stop everyone, then clean.
        self.stop_all();
        let _ = std::fs::remove_file(state_file(&self.group));
        if let Some(p) = self.run_key.take() {
            let _ = std::fs::remove_file(p);
        }
        let (result, monitor_json) = match result {
            Ok(m) => (Ok(()), m),
            Err(e) => (Err(e), Value::Null),
        };
        let _ = remove_stale_resources(&self.prefix);
        remove_domain_if_unused(&self.prefix);
        let error = result
            .as_ref()
            .err()
            .map(|e| e.to_string())
            .or_else(|| self.failure.clone());
        let alarms = self.collect_alarms();
        let summary = self.summary(monitor_json, error, alarms);
        if let Some(out) = &self.opts.out {
            let p = out.join("summary.json");
            std::fs::write(&p, serde_json::to_vec_pretty(&summary).unwrap_or_default()).map_err(
                |source| SupervisorError::Io {
                    path: p.clone(),
                    source,
                },
            )?;
        }
        result.map(|_| summary)
    }

    fn run_inner(&mut self) -> Result<Value, SupervisorError> {
        let ctx = GroupContext::new(&self.group, "supervisor", &self.prefix)?;
        let mut health = ctx.subscriber::<Heartbeat>(256)?;
        let mut stats = ctx.subscriber::<LoopStats>(256)?;
        let mut monitor = RunMonitor::new(self.opts.print_sections);
        let mut monitor_bus = crate::node::IoxBus::open(&ctx, &monitor.ports()).map_err(|e| {
            SupervisorError::Startup {
                member: "supervisor".into(),
                reason: format!("the run monitor's ports: {e}"),
            }
        })?;
        let order = self
            .launch
            .start_order()
            .ok_or_else(|| SupervisorError::Startup {
                member: "-".into(),
                reason: "dependency cycle".into(),
            })?;
        let timeout_ns = (self.launch.startup_timeout_s * 1e9) as u64;
        for &i in &order {
            self.spawn(i)?;
            self.write_state();
            if !self.launch.members[i].heartbeat {
                continue;
            }
            let t0 = monotonic_ns();
            loop {
                self.drain_health(&mut health, &mut stats);
                monitor.poll(&mut monitor_bus);
                if self.members[i].first_beat {
                    break;
                }
                if let Some(child) = self.members[i].child.as_mut() {
                    if let Ok(Some(st)) = child.try_wait() {
                        if self.launch.members[i].optional {
                            // An optional member (a logger) that cannot start is reported;
                            // the group starts without it.
                            let name = self.name(i);
                            self.members[i].child = None;
                            self.members[i].exit = Some(st);
                            self.event(&name, "died", describe_exit(&st));
                            self.event(
                                "group",
                                "continuing",
                                format!(
                                    "optional member `{name}` failed to start; the group goes on"
                                ),
                            );
                            break;
                        }
                        return Err(SupervisorError::Startup {
                            member: self.name(i),
                            reason: format!(
                                "exited before its first heartbeat: {}",
                                describe_exit(&st)
                            ),
                        });
                    }
                }
                if signals::terminate_requested() {
                    return Ok(monitor.to_json(&monitor_bus));
                }
                if monotonic_ns() - t0 > timeout_ns {
                    return Err(SupervisorError::Startup {
                        member: self.name(i),
                        reason: format!("no heartbeat within {} s", self.launch.startup_timeout_s),
                    });
                }
                sleep_ns(1_000_000);
            }
        }
        self.event(
            "group",
            "up",
            format!("{} members, mode {}", self.members.len(), self.mode),
        );
        let has_master = self.launch.members.iter().any(|m| m.clock_master);
        let wall_limit_ns = self.duration_s.and_then(|d| {
            (self.mode == Mode::Realtime || !has_master).then_some((d * 1e9) as u64 + 2_000_000_000)
        });
        let run_t0 = monotonic_ns();
        let mut next_progress = run_t0 + PROGRESS_EVERY_NS;
        loop {
            // The round's time is taken before the beats are drained, so a pause of the
            // supervisor itself (SIGSTOP, a preempted core) between draining and judging
            // cannot make a member that beat meanwhile look silent.
            let round_ns = monotonic_ns();
            self.drain_health(&mut health, &mut stats);
            monitor.poll(&mut monitor_bus);
            self.record_falls(&monitor);
            if let Some(hook) = &self.opts.progress {
                let now = monotonic_ns();
                if now >= next_progress {
                    next_progress = now + PROGRESS_EVERY_NS;
                    (hook.0)(&monitor.progress(), (now - run_t0) as f64 * 1e-9);
                }
            }
            if signals::terminate_requested() {
                self.event(
                    "group",
                    "stopping",
                    format!("signal {}", signals::last_signal()),
                );
                break;
            }
            if let Some(lim) = wall_limit_ns {
                if monotonic_ns() - run_t0 > lim {
                    self.event("group", "stopping", "duration reached".into());
                    break;
                }
            }
            let mut end = self.watch_stalls(round_ns);
            self.restart_due()?;
            for i in 0..self.members.len() {
                let Some(child) = self.members[i].child.as_mut() else {
                    continue;
                };
                let Ok(Some(st)) = child.try_wait() else {
                    continue;
                };
                self.members[i].child = None;
                self.members[i].exit = Some(st);
                let spec = self.launch.members[self.members[i].idx].clone();
                let failed = !st.success();
                let name = spec.name.0.clone();
                if !failed {
                    self.event(&name, "exited", describe_exit(&st));
                    if spec.clock_master {
                        end = true;
                    } else if !spec.optional {
                        // A member the group needs left on its own (a SIGTERM from outside):
                        // the robot cannot go on without it, so the group goes to its safe
                        // state rather than run on short of a member.
                        self.event(
                            "group",
                            "stopping",
                            format!("member `{name}` exited; the group cannot go on without it"),
                        );
                        end = true;
                    }
                    continue;
                }
                self.event(&name, "died", describe_exit(&st));
                if let Some(since) = self.members[i].stalled_since.take() {
                    let m = &mut self.members[i];
                    m.longest_stall_ns = m.longest_stall_ns.max(monotonic_ns() - since);
                }
                if spec.restart == RestartPolicy::OnFailure
                    && self.members[i].restarts < spec.restart_limit
                {
                    // The dead node's shared-memory resources go now, so peers that watch for
                    // a publisher see it is gone while the restart waits out its back-off.
                    let _ = remove_stale_resources(&self.prefix);
                    self.members[i].restarts += 1;
                    let n = self.members[i].restarts;
                    let wait = restart_backoff_ns(n);
                    self.members[i].restart_at = Some(monotonic_ns() + wait);
                    self.event(
                        &name,
                        "restarting",
                        format!("{n}/{} in {:.0} ms", spec.restart_limit, wait as f64 * 1e-6),
                    );
                } else if spec.optional {
                    // Its ports go, so peers that watch for a publisher (the servo waiting for
                    // the learner in lockstep) see it is gone.
                    let _ = remove_stale_resources(&self.prefix);
                    self.event(
                        "group",
                        "continuing",
                        format!("optional member `{name}` failed; the group goes on"),
                    );
                } else {
                    self.event("group", "stopping", format!("member `{name}` failed"));
                    self.failure.get_or_insert(format!(
                        "member `{name}` failed ({}) and is not restarted by its policy",
                        describe_exit(&st)
                    ));
                    end = true;
                }
                self.write_state();
            }
            if end {
                break;
            }
            sleep_ns(POLL_NS.min(2_000_000));
        }
        // Final drain: the last statistics the members published.
        sleep_ns(20_000_000);
        self.drain_health(&mut health, &mut stats);
        monitor.poll(&mut monitor_bus);
        self.record_falls(&monitor);
        Ok(monitor.to_json(&monitor_bus))
    }

    /// The watchdog's round: marks members whose heartbeat is overdue as stalled and applies
    /// the policies. `now` is the round's time, taken before its heartbeats were drained
    /// (a beat drained after it counts as silence 0). Returns whether the group must stop
    /// (`on_stall = "stop"`).
    fn watch_stalls(&mut self, now: u64) -> bool {
        let mut stop = false;
        for i in 0..self.members.len() {
            let spec = &self.launch.members[self.members[i].idx];
            let m = &self.members[i];
            if m.child.is_none() || !m.first_beat || !spec.heartbeat || m.stalled_since.is_some() {
                continue;
            }
            let limit_ns = spec.stall_ms() * 1_000_000;
            let silent_ns = now.saturating_sub(m.last_beat_ns);
            if silent_ns <= limit_ns {
                continue;
            }
            let (name, restart, limit) = (spec.name.0.clone(), spec.restart, spec.restart_limit);
            let stall_ms = spec.stall_ms();
            let m = &mut self.members[i];
            m.stalled_since = Some(m.last_beat_ns);
            m.stalls += 1;
            let pid = m.pid;
            let restarts = m.restarts;
            self.event(
                &name,
                "stalled",
                format!(
                    "no heartbeat for {:.0} ms (stall_ms {stall_ms})",
                    silent_ns as f64 * 1e-6
                ),
            );
            if restart == RestartPolicy::OnFailure && restarts < limit {
                // SAFETY: plain kill of our own child; its death is handled (and it is
                // restarted) by the next round of the supervisor's loop.
                unsafe { libc::kill(pid, libc::SIGKILL) };
                self.event(&name, "killed", "stalled; restarted by its policy".into());
            } else if self.launch.on_stall == OnStall::Stop {
                self.event("group", "stopping", format!("member `{name}` stalled"));
                self.failure = Some(format!(
                    "member `{name}` stalled (no heartbeat for {stall_ms} ms; on_stall = \"stop\")"
                ));
                stop = true;
            }
            self.write_state();
        }
        stop
    }

    /// Starts the members whose restart back-off has passed.
    fn restart_due(&mut self) -> Result<(), SupervisorError> {
        let now = monotonic_ns();
        for i in 0..self.members.len() {
            if self.members[i].restart_at.is_some_and(|t| now >= t) {
                let _ = remove_stale_resources(&self.prefix);
                self.spawn(i)?;
                let spec = &self.launch.members[self.members[i].idx];
                let (name, limit) = (spec.name.0.clone(), spec.restart_limit);
                let n = self.members[i].restarts;
                self.event(&name, "restarted", format!("{n}/{limit}"));
                self.write_state();
            }
        }
        Ok(())
    }

    fn stop_all(&mut self) {
        // Reverse start order: consumers first, the clock master last.
        let order = self.launch.start_order().unwrap_or_default();
        for &i in order.iter().rev() {
            if let Some(child) = self.members[i].child.as_ref() {
                // SAFETY: plain kills on our own child. SIGCONT lets a stopped member act on
                // the SIGTERM (go to its safe state) rather than wait for the SIGKILL.
                unsafe {
                    libc::kill(child.id() as i32, libc::SIGTERM);
                    libc::kill(child.id() as i32, libc::SIGCONT);
                }
            }
        }
        let t0 = monotonic_ns();
        loop {
            let mut running = 0;
            for i in 0..self.members.len() {
                if let Some(child) = self.members[i].child.as_mut() {
                    match child.try_wait() {
                        Ok(Some(st)) => {
                            self.members[i].exit = Some(st);
                            self.members[i].child = None;
                        }
                        _ => running += 1,
                    }
                }
            }
            if running == 0 {
                break;
            }
            if monotonic_ns() - t0 > STOP_GRACE_NS {
                for i in 0..self.members.len() {
                    if let Some(mut child) = self.members[i].child.take() {
                        let _ = child.kill();
                        self.members[i].exit = child.wait().ok();
                        let name = self.name(i);
                        self.event(&name, "killed", "did not stop within 5 s of SIGTERM".into());
                    }
                }
                break;
            }
            sleep_ns(2_000_000);
        }
    }

    /// Each member's alarms (non-zero counters of [`crate::node::Node::alarms`], from its
    /// report in the run folder), each member with one an event. A run with an alarm ends
    /// `degraded`.
    fn collect_alarms(&mut self) -> Value {
        let Some(out) = self.opts.out.clone() else {
            return Value::Null;
        };
        let mut all = serde_json::Map::new();
        for i in 0..self.members.len() {
            let name = self.name(i);
            let Ok(text) = std::fs::read(crate::report::report_path(&out, &name)) else {
                continue;
            };
            let Ok(v) = serde_json::from_slice::<Value>(&text) else {
                continue;
            };
            let Some(Value::Object(a)) = v.get("alarms") else {
                continue;
            };
            let raised: Vec<String> = a
                .iter()
                .filter(|(_, n)| n.as_u64().unwrap_or(0) > 0)
                .map(|(k, n)| format!("{k} {n}"))
                .collect();
            if !raised.is_empty() {
                self.event(&name, "refused", raised.join(", "));
                all.insert(name, Value::Object(a.clone()));
            }
        }
        Value::Object(all)
    }

    fn summary(&self, monitor: Value, error: Option<String>, alarms: Value) -> Value {
        let mut members = BTreeMap::new();
        for i in 0..self.members.len() {
            let m = &self.members[i];
            let stats = m.last_stats.map(|s| {
                json!({
                    "cycles": s.cycles,
                    "overruns": s.overruns,
                    "period_ns": s.period_ns,
                    "wakeup_ns_p50": s.wakeup_ns[0], "wakeup_ns_p99": s.wakeup_ns[1],
                    "wakeup_ns_p999": s.wakeup_ns[2], "wakeup_ns_max": s.wakeup_ns[3],
                    "compute_ns_p50": s.compute_ns[0], "compute_ns_p99": s.compute_ns[1],
                    "compute_ns_p999": s.compute_ns[2], "compute_ns_max": s.compute_ns[3],
                    "missed_samples": s.missed_samples,
                    "realtime": s.realtime == 1,
                    "memory_locked": s.memory_locked == 1,
                    "refused": s.refused,
                })
            });
            let spec = &self.launch.members[m.idx];
            let longest = m
                .stalled_since
                .map_or(0, |s| monotonic_ns().saturating_sub(s))
                .max(m.longest_stall_ns);
            members.insert(
                self.name(i),
                json!({
                    "pid": m.pid,
                    "exit": m.exit.as_ref().map(describe_exit),
                    "exit_code": m.exit.as_ref().and_then(|s| s.code()),
                    "restarts": m.restarts,
                    "class": spec.class(),
                    "stall_ms": spec.stall_ms(),
                    "stalls": m.stalls,
                    "longest_stall_ms": longest as f64 * 1e-6,
                    "loop_stats": stats,
                }),
            );
        }
        let servo_overruns = self
            .members
            .iter()
            .enumerate()
            .find(|(i, _)| self.name(*i) == "servo")
            .and_then(|(_, m)| m.last_stats.map(|s| s.overruns));
        let stalled: Vec<String> = (0..self.members.len())
            .filter(|&i| self.members[i].stalls > 0)
            .map(|i| self.name(i))
            .collect();
        let hard_stalled = (0..self.members.len()).any(|i| {
            self.members[i].stalls > 0
                && self.launch.members[self.members[i].idx].class() == MemberClass::Hard
        });
        let alarmed = alarms.as_object().is_some_and(|a| !a.is_empty());
        let status = match (&error, hard_stalled || alarmed) {
            (Some(_), _) => "failed",
            (None, true) => "degraded",
            (None, false) => "ok",
        };
        let mut v = json!({
            "group": self.group,
            "mode": self.mode.to_string(),
            "launch_file": self.launch.path.display().to_string(),
            "status": status,
            "stalled": stalled,
            "alarms": alarms,
            "error": error,
            "wall_s": (monotonic_ns() - self.start_ns) as f64 * 1e-9,
            "members": members,
            "events": self.events,
            "servo_overruns": servo_overruns,
            "shm_leftovers": shm_leftovers(&self.prefix).iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
        });
        if let (Value::Object(dst), Value::Object(src)) = (&mut v, monitor) {
            for (k, val) in src {
                dst.insert(k, val);
            }
        }
        v
    }
}

/// Sends SIGTERM to the supervisor of `group` and waits up to `timeout_ns` for it to go.
/// Returns its pid. Signals nothing whose pid is no longer the process the state file
/// recorded.
pub fn stop_group(group: &str, timeout_ns: u64) -> Result<StopReport, String> {
    let v = load_state(group)?;
    let p = state_file(group);
    let pid = v["supervisor_pid"].as_i64().unwrap_or(0) as i32;
    if !pid_alive(pid) {
        return Ok(stop_orphans(group, &v, pid));
    }
    if !same_process(pid, v["supervisor_start"].as_u64()) {
        return Err(format!(
            "{}: pid {pid} is not the supervisor this file recorded (its start time differs, \
             or the file has none): not signalled; remove the file if the group is gone",
            p.display()
        ));
    }
    // SAFETY: plain kill.
    unsafe { libc::kill(pid, libc::SIGTERM) };
    let t0 = monotonic_ns();
    while pid_alive(pid) && monotonic_ns() - t0 < timeout_ns {
        sleep_ns(10_000_000);
    }
    if pid_alive(pid) {
        Err(format!("supervisor {pid} still running after SIGTERM"))
    } else {
        Ok(StopReport {
            supervisor_pid: pid,
            supervisor_was_gone: false,
            orphans_stopped: 0,
            shm_left: 0,
        })
    }
}

/// What [`stop_group`] did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StopReport {
    /// The group's supervisor.
    pub supervisor_pid: i32,
    /// It had died before the stop (killed, crashed): the stop cleaned up after it.
    pub supervisor_was_gone: bool,
    /// Members still running without it, stopped by their recorded pids.
    pub orphans_stopped: usize,
    /// Files of the group left in /dev/shm afterwards.
    pub shm_left: usize,
}

/// Grace before an orphaned member that ignores SIGTERM gets SIGKILL, ns (chosen here: its
/// runner stops within a period; 1 s covers a learner finishing its fit).
const ORPHAN_GRACE_NS: u64 = 1_000_000_000;

/// The stop of a group whose supervisor is gone: its members still alive are stopped by their
/// recorded pids (SIGTERM, then SIGKILL after [`ORPHAN_GRACE_NS`]), the group's shared memory
/// of dead nodes and its domain segment are removed, and so is its state file.
fn stop_orphans(group: &str, state: &Value, supervisor_pid: i32) -> StopReport {
    let pids: Vec<i32> = state["members"]
        .as_array()
        .map(|m| {
            m.iter()
                .filter_map(|m| Some((m["pid"].as_i64()? as i32, m["pid_start"].as_u64())))
                // Only the processes the group recorded: a recycled pid is left alone.
                .filter(|&(p, start)| p > 0 && pid_alive(p) && same_process(p, start))
                .map(|(p, _)| p)
                .collect()
        })
        .unwrap_or_default();
    for &p in &pids {
        // SAFETY: plain kill of a pid the group recorded.
        unsafe { libc::kill(p, libc::SIGTERM) };
    }
    let t0 = monotonic_ns();
    while pids.iter().any(|p| pid_alive(*p)) && monotonic_ns() - t0 < ORPHAN_GRACE_NS {
        sleep_ns(10_000_000);
    }
    for &p in pids.iter().filter(|p| pid_alive(**p)) {
        // SAFETY: as above.
        unsafe { libc::kill(p, libc::SIGKILL) };
    }
    // Orphans are reaped by init; their nodes count as dead once reaped.
    let t0 = monotonic_ns();
    while pids.iter().any(|p| pid_alive(*p)) && monotonic_ns() - t0 < ORPHAN_GRACE_NS {
        sleep_ns(10_000_000);
    }
    let prefix = state["prefix"]
        .as_str()
        .map_or_else(|| crate::ipc::default_prefix(group), String::from);
    let _ = remove_stale_resources(&prefix);
    let _ = remove_domain_if_unused(&prefix);
    let _ = std::fs::remove_file(state_file(group));
    StopReport {
        supervisor_pid,
        supervisor_was_gone: true,
        orphans_stopped: pids.len(),
        shm_left: shm_leftovers(&prefix).len(),
    }
}

/// `group`'s state file, parsed: read from a state directory private to this user, without
/// following a link; the error says which of these failed.
fn load_state(group: &str) -> Result<Value, String> {
    let dir = state_dir();
    private_dir::check_private(&dir).map_err(|e| e.to_string())?;
    let p = state_file(group);
    let txt = private_dir::read_file(&dir, &state_file_name(group))
        .map_err(|_| format!("group `{group}` is not running (no {})", p.display()))?;
    serde_json::from_str(&txt).map_err(|e| format!("{}: {e}", p.display()))
}

/// Reads the state file of `group` (for `cb status`); `None` also when the state directory
/// is not private to this user.
pub fn read_state(group: &str) -> Option<Value> {
    load_state(group).ok()
}

/// Every group with a state file.
pub fn running_groups() -> Vec<String> {
    let dir = state_dir();
    if private_dir::check_private(&dir).is_err() {
        return Vec::new();
    }
    let mut v: Vec<String> = std::fs::read_dir(&dir)
        .map(|rd| {
            rd.filter_map(|e| e.ok())
                .filter_map(|e| {
                    let n = e.file_name().to_string_lossy().into_owned();
                    n.strip_suffix(".json")
                        .filter(|s| !s.starts_with('.'))
                        .map(String::from)
                })
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

/// Loads `path` and runs it with `opts` (the body of `cb launch`).
pub fn launch(path: &Path, opts: RunOptions) -> Result<Value, SupervisorError> {
    let lf = LaunchFile::load(path)?;
    Supervisor::new(lf, opts)?.run()
}
