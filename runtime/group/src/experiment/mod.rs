//! `cb experiment stepping|walking`: the paper's learning experiments (Figs. 3–9).
//!
//! Each run is the task's launch file ([`STEPPING_LAUNCH`], [`WALKING_LAUNCH`], embedded) in
//! the in-process runner: the group's own nodes with the group's own seeds. Run r of
//! `--seed S` is the group run of seed S + r, so run 0 of `cb experiment stepping --runs 1
//! --features kdr --trials T --seed S` writes the same `sections.csv` and
//! `learning_curve.csv` (into `runs/kdr-0/`) as `cb launch assets/launch/stepping.toml
//! --trials T --seed S`. The experiment sets two things of its own over the file: the servo's
//! parameters (the task's built-in ones, or `--params`) and the learner's feature kind and
//! settings (`--features`, `--learner`).
//!
//! Each run index explores once: at its learning start the group is forked
//! ([`InProcessGroup::fork`]) and every feature kind learns on from the same exploration.
//! The before/after evaluations are small in-process groups of their own (the sim, the servo
//! and a fixed policy). Runs go in parallel on `--jobs` threads.

use crate::members::{self, GroupRun};
use crate::plots::{line_plot, Series};
use crate::stats::{corr, mean_std, slope};
use anyhow::{anyhow, bail, Context, Result};
use cb_learner::learner::Transition;
use cb_learner::{
    policy_command, FeatureKind, LearnTask, Learner, LearnerConfig, LearnerNode, LearnerRun,
};
use cb_locomotion::seed::{self, Stream};
use cb_runtime::inprocess::{InProcessGroup, RunEnd};
use cb_runtime::launch::LaunchFile;
use cb_runtime::node::{Activity, Bus, Node, NodeError, Ports, StepContext};
use cb_runtime::{MemberEnv, Mode};
use cb_servo::ServoParams;
use cb_shm_types::{
    sensor_flags, PolicyCommand, SectionSample, SensorState, N_JOINTS, STATE_DIM, STATE_NAMES,
};
use cb_sim::{Model, Pushes, Sim, SimConfig, DEFAULT_URDF};
use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use plotters::style::RGBColor;
use serde_json::json;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

mod disturbed;
mod evaluation;
mod gait;
mod index;
mod learning;
mod merge;
mod outputs;
mod progress;
mod run;
mod shard;
mod sweep;
mod torso_gain;

use disturbed::*;
use evaluation::*;
pub use gait::*;
pub use learning::*;
pub use merge::*;
use outputs::*;
pub use progress::*;
pub use run::*;
pub use shard::*;
pub use sweep::*;
pub use torso_gain::*;

/// The stepping experiment's group: the main job's launch file.
pub const STEPPING_LAUNCH: &str = include_str!("../../../../assets/launch/stepping.toml");

/// The walking experiment's group.
pub const WALKING_LAUNCH: &str = include_str!("../../../../assets/launch/walking-learning.toml");

/// Sections of the before/after evaluations (Figs. 5, 8).
const EVAL_SECTIONS: usize = 20;

/// Longest before/after evaluation, s of robot time (chosen here: 20 sections take ~30 s).
const EVAL_LIMIT_S: f64 = 120.0;

const BLUE: RGBColor = RGBColor(31, 119, 180);

const RED: RGBColor = RGBColor(214, 39, 40);

/// The task's built-in servo parameters.
pub fn default_params(task: LearnTask) -> ServoParams {
    match task {
        LearnTask::Stepping => ServoParams::stepping(),
        LearnTask::Walking => ServoParams::walking(),
    }
}

/// What every run of an experiment shares.
#[derive(Debug, Clone)]
pub struct Setup {
    /// The task.
    pub task: LearnTask,
    /// The servo's parameters.
    pub params: ServoParams,
    /// Learner settings over the task's defaults (TOML text).
    pub overrides: Option<String>,
    /// Learning trials per run.
    pub trials: usize,
    /// The first run's group seed.
    pub seed: u64,
    /// Output folder; each run's files go to `runs/<kind>-<r>/` in it.
    pub out: PathBuf,
    /// The group's launch file.
    pub launch: LaunchFile,
    /// Pushes on the torso after every reset, in the learning runs and the evaluations
    /// (`--disturbance pushes`); `None`: undisturbed.
    pub pushes: Option<Pushes>,
}

/// What chooses the amplitude in a run after the shared exploration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Arm {
    /// A learner on this kind of feature.
    Learner(FeatureKind),
    /// The constant baseline: this amplitude, degrees, through the very same trials
    /// ([`Learner::hold_constant`]).
    Constant(f64),
}

impl Arm {
    /// As the run folders and CSVs name it: "kdr", "random" or "constant".
    pub fn name(&self) -> &'static str {
        match self {
            Arm::Learner(k) => kind_name(*k),
            Arm::Constant(_) => "constant",
        }
    }
}

/// The launch file of `task`'s group: the one at `path`, or the built-in one.
pub fn task_launch(task: LearnTask, path: Option<&Path>) -> Result<LaunchFile> {
    if let Some(p) = path {
        return Ok(LaunchFile::load(p)?);
    }
    // The built-in file's own place in the source tree: the relative paths in it resolve
    // against its folder there, from whatever folder the experiment runs in.
    let (text, name) = match task {
        LearnTask::Stepping => (
            STEPPING_LAUNCH,
            concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/../../assets/launch/stepping.toml"
            ),
        ),
        LearnTask::Walking => (
            WALKING_LAUNCH,
            concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/../../assets/launch/walking-learning.toml"
            ),
        ),
    };
    Ok(LaunchFile::parse(text, Path::new(name))?)
}

impl Setup {
    /// The group seed of run `r`.
    pub fn run_seed(&self, r: usize) -> u64 {
        self.seed.wrapping_add(r as u64)
    }

    /// The run folder of run `r` of `arm`.
    pub fn run_dir(&self, arm: Arm, r: usize) -> PathBuf {
        self.out.join("runs").join(format!("{}-{r}", arm.name()))
    }

    /// Run `r`'s group on `kind`, built from the task's launch file with the experiment's
    /// servo parameters and learner settings.
    pub fn group(&self, r: usize, kind: FeatureKind) -> Result<InProcessGroup> {
        let launch = &self.launch;
        let run = GroupRun {
            seed: Some(self.run_seed(r)),
            trials: Some(self.trials as u64),
            out: Some(self.run_dir(Arm::Learner(kind), r)),
            duration_s: None,
            verbose: false,
            monitor: false,
        };
        let (mut g, _) = members::build_group(launch, &run)?;
        let servo = members::member_running(launch, "cb-servo")
            .ok_or_else(|| anyhow!("the task's launch file has no servo"))?;
        let lm = members::member_running(launch, "cb-learner")
            .ok_or_else(|| anyhow!("the task's launch file has no learner"))?;
        g.replace(
            &servo.name.0,
            Box::new(cb_servo::member::node(self.params.clone(), 0)),
        )?;
        if let Some(p) = self.pushes {
            let spec = members::member_running(launch, "cb-sim")
                .ok_or_else(|| anyhow!("the task's launch file has no sim"))?;
            let env = members::member_env(launch, spec, &run, launch.duration_s);
            let a = cb_sim::member::resolved(&members::sim_args(spec)?, &env);
            let sim = Sim::load(
                a.model.as_deref(),
                a.iterations,
                Some(p),
                a.perturbation,
                a.seed,
            )?;
            g.replace(&spec.name.0, Box::new(cb_sim::member::node(sim, &env)))?;
        }
        let mut args = members::learner_args(lm)?;
        args.features = kind_name(kind).into();
        let cfg = args
            .config(run.group_seed(), self.overrides.as_deref())
            .map_err(|e| anyhow!("learner settings: {e}"))?;
        // No checkpoint: an experiment starts every run afresh, whatever its folder holds.
        let node = cb_learner::member::node(
            Learner::new(cfg),
            LearnerRun {
                group_seed: run.group_seed(),
                trials: self.trials as u64,
                perturbation: args.perturbation,
                out: run.out.clone(),
                checkpoint: None,
                resume: false,
                verbose: false,
            },
        )
        .map_err(|e| anyhow!("{e}"))?;
        g.replace(&lm.name.0, Box::new(node))?;
        Ok(g)
    }
}

/// The servo parameters of an experiment of `task`: the file `params`, else the servo's of the
/// launch file `launch`, else the task's built-in ones.
pub fn task_params(
    task: LearnTask,
    params: Option<&Path>,
    launch: Option<&Path>,
) -> Result<ServoParams> {
    Ok(match (params, launch) {
        (Some(p), _) => {
            ServoParams::load(p).with_context(|| format!("servo parameters {}", p.display()))?
        }
        // A launch file given: its servo's parameters, as `cb launch` would use them.
        (None, Some(l)) => members::servo_params(&task_launch(task, Some(l))?)?,
        // The built-in launch file's servo reads assets/params/<task>.toml, whose values are
        // the task's built-in parameters: the experiment runs from any folder.
        (None, None) => default_params(task),
    })
}

/// The feature kind as the CSVs and progress bars name it: "kdr" or "random".
fn kind_name(kind: FeatureKind) -> &'static str {
    match kind {
        FeatureKind::Kdr => "kdr",
        FeatureKind::Random => "random",
    }
}

/// Learning trials per run when `--trials` is not given: where the KDR learner's mean curve
/// plateaus on this model (docs/EXPERIMENTS.md; the random baseline gets the same count).
pub fn default_trials(task: LearnTask) -> usize {
    match task {
        LearnTask::Stepping => 40,
        LearnTask::Walking => 120,
    }
}

/// How `cb experiment TASK` runs: the command line's settings.
#[derive(Debug, Clone)]
pub struct ExperimentArgs {
    /// `stepping` or `walking`.
    pub task: String,
    /// `kdr`, `random` or `both`.
    pub features: String,
    /// Runs per feature kind.
    pub runs: usize,
    /// A shard: the run indices `from..to` of the `runs`.
    pub slice: Option<(usize, usize)>,
    /// Learning trials per run (`None`: [`default_trials`]).
    pub trials: Option<usize>,
    /// Parallel runs.
    pub jobs: usize,
    /// The first run's group seed.
    pub seed: u64,
    /// Servo parameter file.
    pub params: Option<PathBuf>,
    /// Learner settings over the task's defaults (TOML file).
    pub learner: Option<PathBuf>,
    /// The group's launch file.
    pub launch: Option<PathBuf>,
    /// Walking: pushes on the torso (`--disturbance pushes`), and the constant baseline
    /// beside the learners at `constant_deg`.
    pub pushes: Option<Pushes>,
    /// The constant baseline's amplitude in a disturbed experiment, degrees.
    pub constant_deg: f64,
    /// Walking: the constant sweep's top amplitude, degrees ([`SWEEP_MAX_DEG`]).
    pub sweep_max_deg: u32,
    /// Output folder.
    pub out: PathBuf,
}

/// The constant baseline's amplitude in `cb experiment walking --disturbance pushes`, degrees:
/// the best never-falling constant of the undisturbed sweep (`cb experiment walking
/// --sweep-constant`, docs/EXPERIMENTS.md; measured there, set here).
pub const DISTURBED_CONSTANT_DEG: f64 = 16.0;

/// The constant baseline's A_step in `cb experiment stepping --disturbance pushes`, degrees:
/// the best of the pushed constant sweep (`cb experiment stepping --sweep-constant
/// --disturbance pushes`, 10 starts: −2° stands through all 10 with a return of −0.0018;
/// docs/EXPERIMENTS.md; measured there, set here).
pub const STEPPING_DISTURBED_CONSTANT_DEG: f64 = -2.0;

/// Top of the constant sweep that a walking experiment runs, degrees (chosen here: 0–20°,
/// past 16°, the best constant that never falls: docs/EXPERIMENTS.md).
pub const SWEEP_MAX_DEG: u32 = 20;

#[cfg(test)]
mod tests;
