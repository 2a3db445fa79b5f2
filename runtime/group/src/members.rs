//! Which node each binary of a launch file stands for, and a launch file run in one process.
//!
//! A member's node is built by its crate's one constructor, through the crate's entry in
//! [`NODES`] (the same function its process's `main.rs` calls), from its `args` parsed exactly
//! as the process parses them; so a launch file means the same in one process as in many.
//! Members that have no entry (the MCAP logger, the hardware bridge, the robot emulator) are
//! refused, or left out with a note where the launch file marks them `optional`.

use cb_learner::LearnerArgs;
use cb_locomotion::node_kind::{self, NodeKind};
use cb_locomotion::{GroupSettings, RunMonitor};
use cb_runtime::inprocess::{GroupError, InProcessGroup, RunEnd};
use cb_runtime::launch::{LaunchError, LaunchFile, MemberSpec};
use cb_runtime::node::Node;
use cb_runtime::supervisor::Monitor;
use cb_runtime::{MemberEnv, Mode};
use cb_sim::SimArgs;
use serde_json::{json, Map, Value};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Errors of an in-process group.
#[derive(Debug, thiserror::Error)]
pub enum MembersError {
    /// The launch file is bad.
    #[error(transparent)]
    Launch(#[from] LaunchError),
    /// A member's arguments are bad.
    #[error("member `{member}`: {detail}")]
    Args {
        /// The member.
        member: String,
        /// What is wrong.
        detail: String,
    },
    /// A member has no node that runs in one process.
    #[error("member `{member}`: `{binary}` has no in-process node (in-process runs know cb-sim, cb-servo and cb-learner)")]
    NoNode {
        /// The member.
        member: String,
        /// Its binary.
        binary: String,
    },
    /// The launch file's `after` keys form a cycle.
    #[error("the members' `after` keys form a cycle")]
    Cycle,
    /// The group failed while it ran.
    #[error(transparent)]
    Group(#[from] GroupError),
    /// A file of the run could not be written.
    #[error("writing {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
}

/// What every member of an in-process run is told (what `cb launch` passes a member process
/// in its environment).
#[derive(Debug, Clone, Default)]
pub struct GroupRun {
    /// The group seed ([`cb_runtime::seed`]); `None`: the default.
    pub seed: Option<u64>,
    /// Learning trials over the learner's own `--trials`.
    pub trials: Option<u64>,
    /// Run folder.
    pub out: Option<PathBuf>,
    /// Run length, s of robot time, over the file's.
    pub duration_s: Option<f64>,
    /// Members print their progress lines (the learner's trials).
    pub verbose: bool,
    /// Add a run monitor (falls, sections, speed for `summary.json`; it prints each fall).
    pub monitor: bool,
}

impl GroupRun {
    /// The group seed in force.
    pub fn group_seed(&self) -> u64 {
        self.seed.unwrap_or(cb_runtime::seed::DEFAULT_GROUP_SEED)
    }
}

/// The node table: the nodes that run in one process, one entry per process crate.
pub const NODES: &[NodeKind] = &[cb_sim::NODE, cb_servo::NODE, cb_learner::NODE];

/// The learner arguments of member `spec` (a `cb-learner`), parsed as the process parses them.
pub fn learner_args(spec: &MemberSpec) -> Result<LearnerArgs, MembersError> {
    cb_learner::member::parse_args(&spec.args).map_err(|e| args_err(spec, e))
}

/// The sim arguments of member `spec` (a `cb-sim`), parsed as the process parses them.
pub fn sim_args(spec: &MemberSpec) -> Result<SimArgs, MembersError> {
    cb_sim::member::parse_args(&spec.args).map_err(|e| args_err(spec, e))
}

/// The first member of `launch` that runs `binary` (by file name, wherever it lies).
pub fn member_running<'a>(launch: &'a LaunchFile, binary: &str) -> Option<&'a MemberSpec> {
    launch.members.iter().find(|m| binary_name(m) == binary)
}

/// The servo parameters of the first `cb-servo` member of `launch` (its `--params` resolved
/// against the launch file's folder).
pub fn servo_params(launch: &LaunchFile) -> Result<cb_servo::ServoParams, MembersError> {
    let spec = member_running(launch, "cb-servo").ok_or_else(|| MembersError::Args {
        member: "-".into(),
        detail: "the launch file has no cb-servo member".into(),
    })?;
    let a = cb_servo::member::parse_args(&spec.args).map_err(|e| args_err(spec, e))?;
    let env = member_env(launch, spec, &GroupRun::default(), None);
    cb_servo::member::resolved(&a, &env)
        .params()
        .map_err(|e| args_err(spec, e))
}

/// The binary's file name, without a directory.
fn binary_name(spec: &MemberSpec) -> &str {
    Path::new(&spec.binary)
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or(&spec.binary)
}

fn args_err(spec: &MemberSpec, e: impl std::fmt::Display) -> MembersError {
    MembersError::Args {
        member: spec.name.0.clone(),
        detail: e.to_string(),
    }
}

/// What member `spec` of `launch` is told in a run described by `run`, in one process
/// (lockstep, never restarted): what a member process reads from its environment, its paths
/// resolving against the launch file's folder.
pub fn member_env(
    launch: &LaunchFile,
    spec: &MemberSpec,
    run: &GroupRun,
    duration_s: Option<f64>,
) -> MemberEnv {
    let mut env = MemberEnv::new(&launch.group, &spec.name.0, Mode::Lockstep);
    env.base_dir = launch.base_dir();
    env.duration_s = duration_s;
    env.out = run.out.clone();
    env.seed = run.group_seed();
    env
}

/// The group's settings of a run described by `run`, in one process.
pub fn group_settings(run: &GroupRun) -> GroupSettings {
    GroupSettings {
        trials: run.trials,
        trial_lines: run.verbose,
    }
}

/// The node that member `spec` of `launch` stands for in a run described by `run`
/// (duration: `duration_s` of robot time), built by its crate's entry in [`NODES`]. `None` for
/// an optional member without one.
pub fn member_node(
    launch: &LaunchFile,
    spec: &MemberSpec,
    run: &GroupRun,
    duration_s: Option<f64>,
) -> Result<Option<Box<dyn Node>>, MembersError> {
    let binary = binary_name(spec);
    let Some(kind) = node_kind::find(NODES, binary) else {
        if spec.optional {
            return Ok(None);
        }
        return Err(MembersError::NoNode {
            member: spec.name.0.clone(),
            binary: binary.into(),
        });
    };
    let env = member_env(launch, spec, run, duration_s);
    let node =
        (kind.build)(&spec.args, &env, &group_settings(run)).map_err(|e| args_err(spec, e))?;
    Ok(Some(node))
}

/// The group of `launch` in one process, its members in start order (and, if `run` asks for
/// one, a run monitor last, for the summary). Returns the group and the optional members left out.
pub fn build_group(
    launch: &LaunchFile,
    run: &GroupRun,
) -> Result<(InProcessGroup, Vec<String>), MembersError> {
    let duration = run.duration_s.or(launch.duration_s);
    let mut group = InProcessGroup::new();
    let mut left_out = Vec::new();
    for i in launch.start_order().ok_or(MembersError::Cycle)? {
        let spec = &launch.members[i];
        match member_node(launch, spec, run, duration)? {
            Some(node) => group.add(&spec.name.0, node, spec.clock_master)?,
            None => left_out.push(spec.name.0.clone()),
        }
    }
    if run.monitor {
        group.add(MONITOR, Box::new(RunMonitor::new(false)), false)?;
    }
    Ok((group, left_out))
}

/// The member name of the run monitor of an in-process group.
pub const MONITOR: &str = "monitor";

/// `cb launch FILE --in-process`: every member of the launch file at `path` in this process,
/// in lockstep; writes `summary.json` into the run folder and returns it.
pub fn launch_in_process(path: &Path, run: &GroupRun) -> Result<Value, MembersError> {
    let launch = LaunchFile::load(path)?;
    let t0 = Instant::now();
    let (mut group, left_out) = build_group(&launch, run)?;
    for m in &left_out {
        eprintln!("[cb] member `{m}` has no in-process node and is optional: left out");
    }
    let end = group.run()?;
    let lines = group.finish()?;
    for (m, l) in &lines {
        eprintln!("[{m}] {l}");
    }
    let wall_s = t0.elapsed().as_secs_f64();
    let status = match &end {
        RunEnd::Stalled => "stalled",
        _ => "ok",
    };
    let mut summary = json!({
        "group": launch.group,
        "mode": "lockstep",
        "runner": "in-process",
        "status": status,
        "ended_by": match &end {
            RunEnd::Finished(m) => json!(m),
            _ => Value::Null,
        },
        "seed": run.group_seed(),
        "members": group.member_names().iter().filter(|m| **m != MONITOR).collect::<Vec<_>>(),
        "left_out": left_out,
        "wall_s": wall_s,
    });
    if let (Some(mon), Some(obj)) = (
        group.node_mut::<RunMonitor>(MONITOR),
        summary.as_object_mut(),
    ) {
        let empty = cb_runtime::inprocess::ReplayBus::empty();
        obj.extend(mon.summary(&empty, &Map::new()));
    }
    if let Some(o) = &run.out {
        cb_runtime::state_dir::ensure_run_folder(o).map_err(|e| MembersError::Io {
            path: o.display().to_string(),
            source: std::io::Error::other(e.to_string()),
        })?;
        let p = o.join("summary.json");
        let txt = serde_json::to_string_pretty(&summary).unwrap_or_default();
        cb_runtime::state_dir::write_file(o, "summary.json", txt.as_bytes()).map_err(|source| {
            MembersError::Io {
                path: p.display().to_string(),
                source,
            }
        })?;
    }
    if end == RunEnd::Stalled {
        summary["error"] = json!("the group stalled: a whole round without any member acting");
    }
    Ok(summary)
}
