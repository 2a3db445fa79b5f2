//! What a caller tells a supervised run beyond its launch file, and the events it records.

use super::monitor::{Monitor, MonitorFactory};
use crate::launch::Mode;
use std::path::PathBuf;

/// Called about once a second while the group runs, with the run's monitor and the wall time
/// since the group came up, s (`cb launch` draws a progress bar or prints a line from it, from
/// what its monitor knows). Not called for a run without a monitor.
#[derive(Clone)]
pub struct ProgressHook(pub std::sync::Arc<ProgressFn>);

/// What a [`ProgressHook`] calls: the run's monitor, and the wall time since the group came
/// up, s.
pub type ProgressFn = dyn Fn(&dyn Monitor, f64) + Send + Sync;

impl std::fmt::Debug for ProgressHook {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("ProgressHook")
    }
}

/// How often the [`ProgressHook`] is called, ns (chosen here).
pub const PROGRESS_EVERY_NS: u64 = 1_000_000_000;

/// Overrides given on the command line, and what the application adds to the run.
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
    /// Verbose: members' starts are printed, members get `CB_VERBOSE=1`, and the monitor is
    /// asked for its own lines.
    pub verbose: bool,
    /// The group seed (`CB_SEED`); `None`: the members' default.
    pub seed: Option<u64>,
    /// More environment for every member, set by the application (its own settings).
    pub env: Vec<(String, String)>,
    /// The application's run monitor ([`super::monitor`]); `None`: no monitor, and a launch
    /// file that names one is refused.
    pub monitor: Option<MonitorFactory>,
    /// Told where the run stands about once a second.
    pub progress: Option<ProgressHook>,
}

/// One life-cycle event, for the summary.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Event {
    /// `CLOCK_MONOTONIC`, ns.
    pub stamp_ns: u64,
    /// Member (or `group`, or a subject of the run monitor's).
    pub member: String,
    /// What happened ("started", "died", "restarting", "restarted", "exited", "stalled",
    /// "killed", "recovered", "refused"; for `group`, "up", "stopping", "continuing"; and
    /// what the run monitor raises).
    pub what: String,
    /// Details (exit status).
    pub detail: String,
}
