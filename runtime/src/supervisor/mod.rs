//! The supervisor: starts a group in dependency order, watches it, restarts by policy, stops
//! it, cleans up, and writes the run's `summary.json`.
//!
//! It is a soft process: it never sits in a member's data path. It polls every member with
//! `waitpid(WNOHANG)` every [`POLL_NS`], so a dead member is reported within that time (well
//! inside 100 ms), and reads heartbeats and loop statistics from the group's topics.
//!
//! * [`run`](Supervisor::run): start, the rounds, the stop (`run.rs`);
//! * the watchdog (`watchdog.rs`): a member whose heartbeat stays away longer than its
//!   `stall_ms` ([`MemberSpec::stall_ms`](crate::launch::MemberSpec::stall_ms)) is *stalled*:
//!   an event, `stalled: true` in the state file (`cb status`), and its stall count and
//!   longest stall in `summary.json`; a run in which a hard member stalled ends `degraded`;
//! * restarts ([`restart`]): a member with `restart = "on-failure"` that fails or stalls is
//!   restarted after an exponential back-off; a group with `on_stall = "stop"` stops;
//! * the state file ([`state`]), the stop ([`stop`]), the summary (`summary.rs`), the
//!   group's shared memory ([`shm`]);
//! * the extension point ([`monitor`]): the application's run monitor, whose events join the
//!   timeline and whose fields join `summary.json`.

mod member;
pub mod monitor;
mod options;
pub mod restart;
mod run;
pub mod shm;
pub mod state;
pub mod stop;
mod summary;
mod watchdog;

pub use member::{describe_exit, pid_alive};
pub use monitor::{Monitor, MonitorEvent, MonitorFactory, MonitorRequest};
pub use options::{Event, ProgressFn, ProgressHook, RunOptions, PROGRESS_EVERY_NS};
pub use restart::{restart_backoff_ns, RESTART_BACKOFF_MAX_NS, RESTART_BACKOFF_NS};
pub use shm::{remove_domain_if_unused, remove_stale_resources, shm_leftovers};
pub use state::{read_state, running_groups, state_dir, state_file};
pub use stop::{stop_group, StopReport, STOP_GRACE_NS};

use crate::clock::monotonic_ns;
use crate::domain::{Domain, DomainError};
use crate::ipc::IpcError;
use crate::launch::{LaunchError, LaunchFile, Mode};
use crate::state_dir::StateDirError;
use member::Member;
use serde_json::Value;
use std::path::{Path, PathBuf};

/// How often the supervisor polls its members, ns (10 ms; chosen here).
pub const POLL_NS: u64 = 10_000_000;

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
    /// The run monitor could not be built (an unknown name in the launch file, its ports).
    #[error("run monitor: {0}")]
    Monitor(String),
    /// The state directory is not private to this user.
    #[error(transparent)]
    StateDir(#[from] StateDirError),
    /// The group's iceoryx2 domain is not this user's alone.
    #[error("the group's shared memory: {0}")]
    Domain(#[from] DomainError),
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

/// A group under supervision.
pub struct Supervisor {
    launch: LaunchFile,
    group: String,
    mode: Mode,
    /// The run's iceoryx2 domain, made when the run starts ([`crate::domain`]).
    domain: Option<Domain>,
    opts: RunOptions,
    duration_s: Option<f64>,
    members: Vec<Member>,
    events: Vec<Event>,
    start_ns: u64,
    /// Why the run failed without an error of the supervisor's own (a stall with
    /// `on_stall = "stop"`).
    failure: Option<String>,
    /// The run's secret, where a member's arguments name `{run_key}` ([`crate::run_key`]).
    run_key: Option<PathBuf>,
    /// A file of another user's found in the group's domain while it ran (the run ends
    /// `degraded`).
    intrusion: Option<String>,
}

impl Supervisor {
    /// Prepares a run of `launch` with `opts`; checks every binary exists. Starts nothing.
    pub fn new(launch: LaunchFile, opts: RunOptions) -> Result<Self, SupervisorError> {
        let binaries = launch.resolve_binaries()?;
        let group = opts.group.clone().unwrap_or_else(|| launch.group.clone());
        let mode = opts.mode.unwrap_or(launch.mode);
        let duration_s = opts.duration_s.or(launch.duration_s);
        let members = binaries
            .into_iter()
            .enumerate()
            .map(|(idx, binary)| Member::new(idx, binary))
            .collect();
        Ok(Self {
            launch,
            group,
            mode,
            domain: None,
            opts,
            duration_s,
            members,
            events: Vec::new(),
            start_ns: monotonic_ns(),
            failure: None,
            run_key: None,
            intrusion: None,
        })
    }

    /// The group name in force.
    pub fn group(&self) -> &str {
        &self.group
    }

    /// Records a life-cycle event and prints it.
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
        if e.what != "started" || self.opts.verbose {
            eprintln!("[cb] {} {}: {} {}", self.group, e.member, e.what, e.detail);
        }
        self.events.push(e);
    }

    /// Records an event the run monitor raised; printed only with `--verbose` (the monitor's
    /// application prints what it wants seen).
    fn monitor_event(&mut self, e: monitor::MonitorEvent) {
        if self.opts.verbose {
            eprintln!("[cb] {} {}: {} {}", self.group, e.subject, e.what, e.detail);
        }
        self.events.push(Event {
            stamp_ns: monotonic_ns(),
            member: e.subject,
            what: e.what,
            detail: e.detail,
        });
    }
}

/// Loads `path` and runs it with `opts` (the body of `cb launch`).
pub fn launch(path: &Path, opts: RunOptions) -> Result<Value, SupervisorError> {
    let lf = LaunchFile::load(path)?;
    Supervisor::new(lf, opts)?.run()
}
