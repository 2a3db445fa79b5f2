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
use anyhow::{anyhow, bail, Context, Result};
use cb_learner::learner::Transition;
use cb_learner::{
    policy_command, FeatureKind, LearnTask, Learner, LearnerConfig, LearnerNode, LearnerRun,
};
use cb_runtime::inprocess::{InProcessGroup, RunEnd};
use cb_runtime::launch::LaunchFile;
use cb_runtime::node::{Activity, Bus, Node, NodeError, Ports, StepContext};
use cb_runtime::seed::{self, Stream};
use cb_servo::{ServoNode, ServoParams};
use cb_shm_types::{
    sensor_flags, PolicyCommand, SectionSample, SensorState, STATE_DIM, STATE_NAMES,
};
use cb_sim::{Sim, SimNode};
use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use plotters::style::RGBColor;
use serde_json::json;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

/// The stepping experiment's group: the main job's launch file.
pub const STEPPING_LAUNCH: &str = include_str!("../../../assets/launch/stepping.toml");
/// The walking experiment's group.
pub const WALKING_LAUNCH: &str = include_str!("../../../assets/launch/walking-learning.toml");

/// Sections of the before/after evaluations (Figs. 5, 8).
const EVAL_SECTIONS: usize = 20;
/// Longest before/after evaluation, s of robot time (chosen here: 20 sections take ~30 s).
const EVAL_LIMIT_S: f64 = 120.0;

const BLUE: RGBColor = RGBColor(31, 119, 180);
const RED: RGBColor = RGBColor(214, 39, 40);

/// What one learning run produced.
#[derive(Debug, Clone)]
pub struct RunResult {
    /// Features used.
    pub features: FeatureKind,
    /// Run index.
    pub run: usize,
    /// Return of each learning trial.
    pub returns: Vec<f64>,
    /// Mean commanded amplitude of each learning trial, degrees.
    pub mean_u: Vec<f64>,
    /// The policy's σ at the end of each learning trial, degrees.
    pub sigma: Vec<f64>,
    /// The exploration data, each transition with its feature x = Bᵀx^f(k) (empty where
    /// no projection was fitted).
    pub explored: Vec<(Transition, Vec<f64>)>,
    /// The fitted B, column-major [`STATE_DIM`] × d, acting on the standardised x^f (each
    /// loading per exploration standard deviation of its state component).
    pub projection: Vec<f64>,
    /// Evaluation sections with the initial (nominal) policy.
    pub before: Vec<SectionSample>,
    /// Evaluation sections with the learned (greedy) policy.
    pub after: Vec<SectionSample>,
    /// (t, x) over the first 20 s of the learned policy (walking).
    pub walk_trace: Vec<(f64, f64)>,
    /// The learned policy fell within those 20 s (walking).
    pub walk_fell: bool,
    /// Speed over the first 20 s of the nominal policy from the same start, m/s (walking).
    pub walk_speed_nominal: f64,
    /// Trials ended because the gait stalled (no section for the servo's timeout).
    pub timeouts: u64,
    /// Cross-validated R² of y(k+1) from the exploration data (None where it failed).
    pub predictability: Option<cb_learner::learner::Predictability>,
    /// The learned policy over the exploration's states: (ψ_roll(k), μ(x(k))) in degrees,
    /// μ the final policy mean (the greedy amplitude) at each transition's feature; empty
    /// where learning never started.
    pub policy: Vec<(f64, f64)>,
}

impl RunResult {
    /// (feature, ψ_roll) of the exploration data, for 1-D features only (empty otherwise).
    pub fn feature_vs_roll(&self) -> Vec<(f64, f64)> {
        self.explored
            .iter()
            .filter_map(|(t, x)| match x[..] {
                [f] => Some((f, t.psi_roll)),
                _ => None,
            })
            .collect()
    }
}

/// The task's built-in servo parameters.
pub fn default_params(task: LearnTask) -> ServoParams {
    match task {
        LearnTask::Stepping => ServoParams::stepping(),
        LearnTask::Walking => ServoParams::walking(),
    }
}

/// Sections of an evaluation, its (t, x) trace, and whether it ended in a fall.
type Evaluation = (Vec<SectionSample>, Vec<(f64, f64)>, bool);

/// Length of the walking-speed evaluation (Fig. 9: "average walking speed … for initial 20
/// seconds"), s from the reset: 4 s of stepping in place and the 6 s ramp-in of A_walk are
/// inside it (walk_start_s, walk_ramp_s of the walking parameters).
const WALK_EVAL_S: f64 = 20.0;

/// Ticks between two points of an evaluation's (t, x) trace (chosen here: 10 Hz).
const TRACE_EVERY_TICKS: u64 = 100;

/// How a figure reads a section: (column name, value, axis label, figure, file stem).
type SectionView = (
    &'static str,
    fn(&SectionSample) -> f64,
    &'static str,
    &'static str,
    &'static str,
);

/// The fixed policy of an evaluation: answers each section with the greedy amplitude of a
/// learner (or, with none, leaves the servo on its nominal amplitude and is not waited for),
/// records the sections and ends the evaluation after `sections` of them or at a fall.
struct PolicyNode {
    task: LearnTask,
    greedy: Option<Learner>,
    sections: usize,
    seen: Vec<SectionSample>,
    fell: bool,
}

impl Node for PolicyNode {
    fn ports(&self) -> Ports {
        let p = Ports::new().input::<SectionSample>(64);
        if self.greedy.is_some() {
            p.output::<PolicyCommand>()
        } else {
            p
        }
    }

    fn step(&mut self, _cx: &StepContext, bus: &mut dyn Bus) -> Result<Activity, NodeError> {
        let Some(sec) = bus.receive::<SectionSample>()? else {
            return Ok(Activity::Idle);
        };
        self.seen.push(sec);
        self.fell |= sec.fallen != 0;
        if sec.fallen != 0 || self.seen.len() >= self.sections {
            return Ok(Activity::Done);
        }
        if let Some(l) = &self.greedy {
            // A section without a feature (none fitted) keeps the nominal amplitude.
            let u = l.greedy(&sec).unwrap_or(match self.task {
                LearnTask::Stepping => 0.0,
                LearnTask::Walking => l.cfg.ac.u_init,
            });
            bus.publish(
                policy_command(self.task, u, sec.section_index),
                sec.header.tick,
            )?;
        }
        Ok(Activity::Active)
    }

    cb_runtime::node_downcast!();
}

/// Records (t, x) of the base every [`TRACE_EVERY_TICKS`]; with `stop_at_fall`, ends the
/// evaluation at a fall.
struct TraceNode {
    stop_at_fall: bool,
    trace: Vec<(f64, f64)>,
    fell: bool,
}

impl Node for TraceNode {
    fn ports(&self) -> Ports {
        Ports::new().input::<SensorState>(64)
    }

    fn step(&mut self, _cx: &StepContext, bus: &mut dyn Bus) -> Result<Activity, NodeError> {
        let Some(s) = bus.receive::<SensorState>()? else {
            return Ok(Activity::Idle);
        };
        if s.header.tick.is_multiple_of(TRACE_EVERY_TICKS) {
            self.trace.push((s.time_s, s.base_pos[0]));
        }
        if s.flags & sensor_flags::FALLEN != 0 {
            self.fell = true;
            if self.stop_at_fall {
                return Ok(Activity::Done);
            }
        }
        Ok(Activity::Active)
    }

    cb_runtime::node_downcast!();
}

/// Runs `sections` sections (or `seconds` of robot time) from a reset seeded `seed`, with the
/// greedy policy of `greedy` choosing the amplitude at each section (None: nominal), as a
/// group of the sim, the servo and the policy. Returns the sections, the (t, x) trace and
/// whether the robot fell (the trace ends at the fall).
fn evaluate(
    task: LearnTask,
    params: &ServoParams,
    seed: u64,
    sections: usize,
    seconds: f64,
    greedy: Option<Learner>,
) -> Result<Evaluation> {
    let mut sim = Sim::default_robot()?;
    sim.reset(cb_learner::node::RESET_PERTURBATION, seed)?;
    let mut g = InProcessGroup::new();
    g.add("sim", Box::new(SimNode::new(sim, Some(seconds))), true)?;
    g.add("servo", Box::new(ServoNode::new(params.clone(), 0)), false)?;
    g.add(
        "policy",
        Box::new(PolicyNode {
            task,
            greedy,
            sections,
            seen: Vec::new(),
            fell: false,
        }),
        true,
    )?;
    g.add(
        "trace",
        Box::new(TraceNode {
            stop_at_fall: sections == usize::MAX,
            trace: Vec::new(),
            fell: false,
        }),
        true,
    )?;
    g.run()?;
    let p = g
        .node_mut::<PolicyNode>("policy")
        .ok_or_else(|| anyhow!("evaluation: no policy"))?;
    let (secs, pfell) = (std::mem::take(&mut p.seen), p.fell);
    let t = g
        .node_mut::<TraceNode>("trace")
        .ok_or_else(|| anyhow!("evaluation: no trace"))?;
    let fell = pfell || (t.stop_at_fall && t.fell);
    Ok((secs, std::mem::take(&mut t.trace), fell))
}

/// The reset seed of the before/after evaluations of the group seeded `seed`: the nominal and
/// the learned policy start from the same state (Figs. 5, 8, 9).
fn eval_seed(seed: u64) -> u64 {
    seed::derive(seed, Stream::Evaluation, 0)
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
}

/// The launch file of `task`'s group: the one at `path`, or the built-in one.
pub fn task_launch(task: LearnTask, path: Option<&Path>) -> Result<LaunchFile> {
    if let Some(p) = path {
        return Ok(LaunchFile::load(p)?);
    }
    let (text, name) = match task {
        LearnTask::Stepping => (STEPPING_LAUNCH, "assets/launch/stepping.toml"),
        LearnTask::Walking => (WALKING_LAUNCH, "assets/launch/walking-learning.toml"),
    };
    Ok(LaunchFile::parse(text, Path::new(name))?)
}

impl Setup {
    /// The group seed of run `r`.
    pub fn run_seed(&self, r: usize) -> u64 {
        self.seed.wrapping_add(r as u64)
    }

    /// The run folder of run `r` of `kind`.
    pub fn run_dir(&self, kind: FeatureKind, r: usize) -> PathBuf {
        self.out
            .join("runs")
            .join(format!("{}-{r}", kind_name(kind)))
    }

    /// Run `r`'s group on `kind`, built from the task's launch file with the experiment's
    /// servo parameters and learner settings.
    pub fn group(&self, r: usize, kind: FeatureKind) -> Result<InProcessGroup> {
        let launch = &self.launch;
        let run = GroupRun {
            seed: Some(self.run_seed(r)),
            trials: Some(self.trials as u64),
            out: Some(self.run_dir(kind, r)),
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
            Box::new(ServoNode::new(self.params.clone(), 0)),
        )?;
        let mut args = members::learner_args(lm)?;
        args.features = kind_name(kind).into();
        let cfg = args
            .config(run.group_seed(), self.overrides.as_deref())
            .map_err(|e| anyhow!("learner settings: {e}"))?;
        // No checkpoint: an experiment starts every run afresh, whatever its folder holds.
        let node = LearnerNode::new(
            Learner::new(cfg),
            LearnerRun {
                group_seed: run.group_seed(),
                trials: self.trials as u64,
                perturbation: args.perturbation,
                out: run.out.clone(),
                checkpoint: None,
                verbose: false,
            },
        )
        .map_err(|e| anyhow!("{e}"))?;
        g.replace(&lm.name.0, Box::new(node))?;
        Ok(g)
    }
}

/// A run at the end of its exploration, just before the reset that starts its learning
/// trials: what a learning run on any feature kind continues from ([`InProcessGroup::fork`]).
/// Nothing in it depends on the feature kind but the learner's fitted features, which
/// [`LearnerNode::switch_features`] replaces, so every kind learns from the very same
/// exploration (and the same nominal evaluations).
pub struct Explored {
    /// The group at its learning start.
    group: Mutex<InProcessGroup>,
    /// The run's group seed.
    seed: u64,
    /// Evaluation sections with the initial (nominal) policy.
    before: Vec<SectionSample>,
    /// Speed over the first 20 s of the nominal policy, m/s (walking; 0 for stepping).
    walk_speed_nominal: f64,
}

fn learner_of(g: &InProcessGroup) -> Option<&LearnerNode> {
    g.find::<LearnerNode>()
}

/// The exploration of run `r`: its group on `features` until the learner has its samples and
/// has fitted its features; then the nominal policy's evaluations.
pub fn explore(
    setup: &Setup,
    r: usize,
    features: FeatureKind,
    bar: &ProgressBar,
) -> Result<Explored> {
    let mut g = setup.group(r, features)?;
    let n = learner_of(&g).map_or(0, |l| l.learner().cfg.n_explore);
    bar.set_length(n as u64);
    let end = g.run_until(|g| {
        learner_of(g).is_some_and(|l| {
            bar.set_position(l.learner().explored.len() as u64);
            l.learner().at_learning_start()
        })
    })?;
    if end != RunEnd::Stopped {
        bail!("run {r}: the exploration ended before learning started ({end:?})");
    }
    let seed = setup.run_seed(r);
    let task = setup.task;
    let (before, _, _) = evaluate(
        task,
        &setup.params,
        eval_seed(seed),
        EVAL_SECTIONS,
        EVAL_LIMIT_S,
        None,
    )?;
    let walk_speed_nominal = if task == LearnTask::Walking {
        let (_, nominal, _) = evaluate(
            task,
            &setup.params,
            eval_seed(seed),
            usize::MAX,
            WALK_EVAL_S,
            None,
        )?;
        walk_speed(&nominal)
    } else {
        0.0
    };
    bar.finish_and_clear();
    Ok(Explored {
        group: Mutex::new(g),
        seed,
        before,
        walk_speed_nominal,
    })
}

/// The learning part of run `r`: from the end of its exploration `explored`, on `features`,
/// the setup's trials, then the learned policy's evaluations.
pub fn learn(
    setup: &Setup,
    explored: &Explored,
    features: FeatureKind,
    r: usize,
    bar: &ProgressBar,
) -> Result<RunResult> {
    let mut g = explored
        .group
        .lock()
        .map_err(|_| anyhow!("run {r}: a learner of the same exploration failed"))?
        .fork()?;
    let dir = setup.run_dir(features, r);
    g.find_mut::<LearnerNode>()
        .ok_or_else(|| anyhow!("run {r}: no learner"))?
        .switch_features(features, Some(dir))?;
    bar.set_length(setup.trials as u64);
    let end = g.run_until(|g| {
        if let Some(l) = learner_of(g) {
            let n = l.learner().returns.len();
            if n as u64 != bar.position() {
                bar.set_position(n as u64);
                if let Some(ret) = l.learner().returns.last() {
                    bar.set_message(format!("return {ret:+.4}"));
                }
            }
        }
        false
    })?;
    if !matches!(end, RunEnd::Finished(_)) {
        bail!("run {r}: the learning run ended before its trials ({end:?})");
    }
    g.finish()?;
    let node = learner_of(&g).ok_or_else(|| anyhow!("run {r}: no learner"))?;
    let learner = node.learner().clone();
    let projection = learner
        .projection
        .as_ref()
        .map(|p| p.b.clone())
        .unwrap_or_default();
    let explored_data: Vec<(Transition, Vec<f64>)> = learner
        .explored
        .iter()
        .map(|t| {
            let x = learner.projection.as_ref().map(|p| p.feature(&t.xf));
            (t.clone(), x.unwrap_or_default())
        })
        .collect();
    // Learning starts only after the projection is fitted, so every x is there.
    let policy = match learner.ac.as_ref() {
        Some(ac) => explored_data
            .iter()
            .map(|(t, x)| (t.psi_roll.to_degrees(), ac.mean(x)))
            .collect(),
        None => Vec::new(),
    };
    let (task, seed) = (setup.task, explored.seed);
    let (after, _, _) = evaluate(
        task,
        &setup.params,
        eval_seed(seed),
        EVAL_SECTIONS,
        EVAL_LIMIT_S,
        Some(learner.clone()),
    )?;
    let (walk_trace, walk_fell) = if task == LearnTask::Walking {
        let (_, trace, fell) = evaluate(
            task,
            &setup.params,
            eval_seed(seed),
            usize::MAX,
            WALK_EVAL_S,
            Some(learner.clone()),
        )?;
        (trace, fell)
    } else {
        (Vec::new(), false)
    };
    bar.finish_with_message(format!(
        "done, final return {:+.4}",
        learner.returns.last().copied().unwrap_or(0.0)
    ));
    Ok(RunResult {
        features,
        run: r,
        mean_u: node.mean_u().to_vec(),
        sigma: node.sigma().to_vec(),
        timeouts: node.stalls(),
        predictability: node.predictability(),
        returns: learner.returns,
        explored: explored_data,
        projection,
        before: explored.before.clone(),
        after,
        walk_trace,
        walk_fell,
        walk_speed_nominal: explored.walk_speed_nominal,
        policy,
    })
}

/// `f` over `items` on `jobs` threads, in the items' order; every failure is reported, each
/// under the name `name` gives its item.
fn par_map<T: Sync, R: Send>(
    items: &[T],
    jobs: usize,
    name: impl Fn(&T) -> String + Sync,
    f: impl Fn(&T) -> Result<R> + Sync,
) -> Result<Vec<R>> {
    let next = std::sync::atomic::AtomicUsize::new(0);
    let results = std::sync::Mutex::new(Vec::new());
    let errors = std::sync::Mutex::new(Vec::new());
    std::thread::scope(|sc| {
        for _ in 0..jobs.max(1) {
            sc.spawn(|| loop {
                let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                let Some(item) = items.get(i) else { break };
                match f(item) {
                    Ok(r) => {
                        if let Ok(mut v) = results.lock() {
                            v.push((i, r));
                        }
                    }
                    Err(e) => {
                        if let Ok(mut v) = errors.lock() {
                            v.push(format!("{}: {e:#}", name(item)));
                        }
                    }
                }
            });
        }
    });
    let errors = errors.into_inner().unwrap_or_default();
    if !errors.is_empty() {
        bail!("{} run(s) failed:\n{}", errors.len(), errors.join("\n"));
    }
    let mut results = results.into_inner().unwrap_or_default();
    results.sort_by_key(|(i, _)| *i);
    Ok(results.into_iter().map(|(_, r)| r).collect())
}

/// The `n` state components with the largest |loading| in a 1-D projection, as
/// "name +0.62" (loading per exploration standard deviation), largest first.
fn top_states(b: &[f64], n: usize) -> Vec<String> {
    let mut idx: Vec<usize> = (0..b.len().min(STATE_DIM)).collect();
    idx.sort_by(|&i, &j| b[j].abs().total_cmp(&b[i].abs()));
    idx.iter()
        .take(n)
        .map(|&i| format!("{} {:+.2}", STATE_NAMES[i], b[i]))
        .collect()
}

/// Mean speed over the first [`WALK_EVAL_S`] of a (t, x) trace, m/s: the distance at its end
/// over the whole span, so a walk that falls counts only what it covered before the fall.
fn walk_speed(trace: &[(f64, f64)]) -> f64 {
    trace.last().map_or(0.0, |(_, x)| x / WALK_EVAL_S)
}

fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    if n == 0.0 {
        return (0.0, 0.0);
    }
    let m = v.iter().sum::<f64>() / n;
    let s = if n > 1.0 {
        (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
    } else {
        0.0
    };
    (m, s)
}

fn corr(v: &[(f64, f64)]) -> f64 {
    let a = nalgebra::DVector::from_iterator(v.len(), v.iter().map(|p| p.0));
    let b = nalgebra::DVector::from_iterator(v.len(), v.iter().map(|p| p.1));
    cb_kdr::correlation(&a, &b)
}

/// The feature kind as the CSVs and progress bars name it: "kdr" or "random".
fn kind_name(kind: FeatureKind) -> &'static str {
    match kind {
        FeatureKind::Kdr => "kdr",
        FeatureKind::Random => "random",
    }
}

/// Least-squares slope dy/dx of the points `v` (0 where x does not vary).
fn slope(v: &[(f64, f64)]) -> f64 {
    let n = v.len().max(1) as f64;
    let (mx, my) = v
        .iter()
        .fold((0.0, 0.0), |(a, b), p| (a + p.0 / n, b + p.1 / n));
    let sxy: f64 = v.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let sxx: f64 = v.iter().map(|p| (p.0 - mx).powi(2)).sum();
    if sxx > 0.0 {
        sxy / sxx
    } else {
        0.0
    }
}

/// Curves of mean ± std over runs for one feature kind, of the per-trial series `pick` (the
/// returns, or the mean amplitudes).
fn curve(
    results: &[RunResult],
    kind: FeatureKind,
    trials: usize,
    pick: fn(&RunResult) -> &[f64],
) -> (Vec<(f64, f64)>, Vec<f64>) {
    let runs: Vec<&RunResult> = results.iter().filter(|r| r.features == kind).collect();
    let mut pts = Vec::new();
    let mut band = Vec::new();
    for t in 0..trials {
        let v: Vec<f64> = runs
            .iter()
            .filter_map(|r| pick(r).get(t).copied())
            .collect();
        let (m, s) = mean_std(&v);
        pts.push(((t + 1) as f64, m));
        band.push(s);
    }
    (pts, band)
}

/// Final return of a run: the mean over its last 10% of trials (at least 3).
fn final_return(r: &RunResult) -> f64 {
    let k = (r.returns.len() / 10).max(3).min(r.returns.len().max(1));
    let tail = &r.returns[r.returns.len().saturating_sub(k)..];
    tail.iter().sum::<f64>() / tail.len().max(1) as f64
}

/// Learning trials per run when `--trials` is not given: where the KDR learner's mean curve
/// plateaus on this model (docs/LEARNING.md; the random baseline gets the same count).
pub fn default_trials(task: LearnTask) -> usize {
    match task {
        LearnTask::Stepping => 40,
        LearnTask::Walking => 120,
    }
}

#[allow(clippy::too_many_arguments)]
/// `cb experiment TASK`: every run of `kinds`, then the figures and `summary.json` in
/// `setup.out`.
pub fn run(
    task: &str,
    features: &str,
    runs: usize,
    trials: Option<usize>,
    jobs: usize,
    seed: u64,
    params: Option<PathBuf>,
    learner: Option<PathBuf>,
    launch: Option<PathBuf>,
    out: PathBuf,
) -> Result<()> {
    let t0 = Instant::now();
    let task = match task {
        "stepping" => LearnTask::Stepping,
        "walking" => LearnTask::Walking,
        t => bail!("unknown experiment `{t}` (stepping or walking)"),
    };
    let trials = trials.unwrap_or_else(|| default_trials(task));
    let launch_file = task_launch(task, launch.as_deref())?;
    let servo_params = match (&params, &launch) {
        (Some(p), _) => {
            ServoParams::load(p).with_context(|| format!("servo parameters {}", p.display()))?
        }
        // A launch file given: its servo's parameters, as `cb launch` would use them.
        (None, Some(_)) => members::servo_params(&launch_file)?,
        // The built-in launch file's servo reads assets/params/<task>.toml, whose values are
        // the task's built-in parameters: the experiment runs from any folder.
        (None, None) => default_params(task),
    };
    let overrides = match &learner {
        Some(p) => {
            let txt = std::fs::read_to_string(p)
                .with_context(|| format!("learner settings {}", p.display()))?;
            // Refuse a bad file before any run starts.
            LearnerConfig::new(task, FeatureKind::Kdr, seed)
                .with_overrides(&txt)
                .with_context(|| format!("learner settings {}", p.display()))?;
            Some(txt)
        }
        None => None,
    };
    let kinds: Vec<FeatureKind> = match features {
        "kdr" => vec![FeatureKind::Kdr],
        "random" => vec![FeatureKind::Random],
        "both" => vec![FeatureKind::Kdr, FeatureKind::Random],
        f => bail!("--features {f}: kdr, random or both"),
    };
    if runs == 0 || trials == 0 {
        bail!("--runs and --trials must be at least 1");
    }
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let setup = Setup {
        task,
        params: servo_params,
        overrides,
        trials,
        seed,
        out: out.clone(),
        launch: launch_file,
    };
    // The launch file and the settings are checked before any run starts.
    setup.group(0, kinds[0]).map_err(|e| anyhow!("{e:#}"))?;
    let mp = MultiProgress::with_draw_target(ProgressDrawTarget::stderr());
    let style = ProgressStyle::with_template("{prefix:>14} [{bar:30}] {pos}/{len} {msg}")
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> ");
    let bar = |prefix: String| {
        let b = mp.add(ProgressBar::new(1));
        b.set_style(style.clone());
        b.set_prefix(prefix);
        b
    };
    // Each run index explores once; its learners of every feature kind go on from there.
    let run_ids: Vec<usize> = (0..runs).collect();
    let explored = par_map(
        &run_ids,
        jobs,
        |r| format!("exploration of run {r}"),
        |&r| {
            let b = bar(format!("explore run {r}"));
            explore(&setup, r, kinds[0], &b)
        },
    )?;
    let mut learners = Vec::new();
    for &k in &kinds {
        for r in 0..runs {
            learners.push((k, r));
        }
    }
    let results = par_map(
        &learners,
        jobs,
        |(k, r)| format!("{k:?} run {r}"),
        |&(k, r)| {
            let b = bar(format!("{} run {r}", kind_name(k)));
            learn(&setup, &explored[r], k, r, &b)
        },
    )?;
    write_outputs(task, &results, trials, &out, t0.elapsed().as_secs_f64())
}

fn write_outputs(
    task: LearnTask,
    results: &[RunResult],
    trials: usize,
    out: &Path,
    wall_s: f64,
) -> Result<()> {
    // Learning curves (Figs. 3, 7).
    let mut csv = String::from("features,run,trial,return,mean_u_deg,sigma_deg\n");
    for r in results {
        for (t, v) in r.returns.iter().enumerate() {
            let u = r.mean_u.get(t).copied().unwrap_or(f64::NAN);
            let sd = r.sigma.get(t).copied().unwrap_or(f64::NAN);
            csv.push_str(
                &format!("{:?},{},{},{},{},{}\n", r.features, r.run, t + 1, v, u, sd)
                    .to_lowercase(),
            );
        }
    }
    std::fs::write(out.join("learning_curves.csv"), csv)?;
    // The projections: which state components each run's feature weighs.
    let mut csv = String::from("features,run,component,state,loading\n");
    for r in results {
        for (k, b) in r.projection.iter().enumerate() {
            let (c, i) = (k / STATE_DIM, k % STATE_DIM);
            csv.push_str(&format!(
                "{},{},{},{},{b}\n",
                kind_name(r.features),
                r.run,
                c,
                STATE_NAMES[i]
            ));
        }
    }
    std::fs::write(out.join("projection.csv"), csv)?;
    // The exploration data: where in its trial each transition lies, what it did and what
    // came of it, the feature the run fitted on it, and the whole state x^f(k) (one column per
    // `STATE_NAMES` entry, rad and rad/s), so the fit can be redone elsewhere.
    let mut csv = format!(
        "features,run,section,u_deg,psi_roll_deg,y_next,feature,{}\n",
        STATE_NAMES.join(",")
    );
    for r in results {
        for (t, x) in &r.explored {
            let x: Vec<String> = x.iter().map(f64::to_string).collect();
            let xf: Vec<String> = t.xf.iter().map(f64::to_string).collect();
            csv.push_str(&format!(
                "{},{},{},{},{},{},{},{}\n",
                kind_name(r.features),
                r.run,
                t.section,
                t.u,
                t.psi_roll.to_degrees(),
                t.y,
                x.join(" "),
                xf.join(",")
            ));
        }
    }
    std::fs::write(out.join("exploration.csv"), csv)?;
    let per_kind = |pick: fn(&RunResult) -> &[f64]| {
        let mut series = Vec::new();
        for (kind, name, color) in [
            (FeatureKind::Kdr, "KDR feature", BLUE),
            (FeatureKind::Random, "random feature", RED),
        ] {
            if results.iter().any(|r| r.features == kind) {
                let (pts, band) = curve(results, kind, trials, pick);
                series.push(Series {
                    name,
                    points: pts,
                    band: Some(band),
                    color,
                    scatter: false,
                });
            }
        }
        series
    };
    let series = per_kind(|r| &r.returns);
    let fig = if task == LearnTask::Stepping {
        "Fig. 3"
    } else {
        "Fig. 7"
    };
    line_plot(
        &out.join("learning_curves.png"),
        &format!("{fig}: learning curves (mean ± std over runs)"),
        "trial",
        "return",
        &series,
        None,
    )?;
    line_plot(
        &out.join("amplitude.png"),
        &format!(
            "mean commanded {} per trial (mean ± std over runs)",
            if task == LearnTask::Stepping {
                "A_step"
            } else {
                "A_walk"
            }
        ),
        "trial",
        "amplitude (deg)",
        &per_kind(|r| &r.mean_u),
        None,
    )?;

    let finals = |k| -> Vec<f64> {
        results
            .iter()
            .filter(|r| r.features == k)
            .map(final_return)
            .collect()
    };
    let (km, ks) = mean_std(&finals(FeatureKind::Kdr));
    let (rm, rs) = mean_std(&finals(FeatureKind::Random));
    let mut summary = json!({
        "task": format!("{task:?}").to_lowercase(),
        "runs_kdr": results.iter().filter(|r| r.features == FeatureKind::Kdr).count(),
        "runs_random": results.iter().filter(|r| r.features == FeatureKind::Random).count(),
        "trials": trials,
        "final_return_kdr_mean": km,
        "final_return_kdr_std": ks,
        "final_return_random_mean": rm,
        "final_return_random_std": rs,
        "abandoned_trials": results.iter().map(|r| r.timeouts).sum::<u64>(),
        "wall_s": wall_s,
    });
    // Is the next target predictable, and from what? Mean cross-validated R² over the runs.
    let r2 = |kind: Option<FeatureKind>, pick: fn(&cb_learner::learner::Predictability) -> f64| {
        let v: Vec<f64> = results
            .iter()
            .filter(|r| kind.is_none_or(|k| r.features == k))
            .filter_map(|r| r.predictability.as_ref().map(pick))
            .collect();
        if v.is_empty() {
            None
        } else {
            Some(mean_std(&v).0)
        }
    };
    summary["cv_r2_next_target"] = json!({
        "u": r2(None, |p| p.u),
        "u_psi_roll": r2(None, |p| p.u_psi_roll),
        "u_state": r2(None, |p| p.u_state),
        "u_feature_kdr": r2(Some(FeatureKind::Kdr), |p| p.u_feature),
        "u_feature_random": r2(Some(FeatureKind::Random), |p| p.u_feature),
    });

    // The first KDR run (or the first run) illustrates the per-run figures.
    let Some(show) = results
        .iter()
        .find(|r| r.features == FeatureKind::Kdr)
        .or(results.first())
    else {
        bail!("no results");
    };
    if task == LearnTask::Stepping {
        let corrs: Vec<f64> = results
            .iter()
            .filter(|r| r.features == FeatureKind::Kdr)
            .map(RunResult::feature_vs_roll)
            .filter(|v| !v.is_empty())
            .map(|v| corr(&v).abs())
            .collect();
        let (cm, _) = mean_std(&corrs);
        summary["kdr_feature_corr_roll"] = json!(if corrs.is_empty() { None } else { Some(cm) });
        summary["kdr_feature_corr_roll_runs"] = json!(corrs);
        summary["kdr_feature_top_states"] = json!(results
            .iter()
            .filter(|r| r.features == FeatureKind::Kdr && r.projection.len() == STATE_DIM)
            .map(|r| top_states(&r.projection, 3))
            .collect::<Vec<_>>());
        // The learned policies over the exploration's states: does the amplitude depend on
        // the roll angle?
        let mut c = String::from("features,run,psi_roll_deg,mu_deg\n");
        for r in results {
            let kind = kind_name(r.features);
            for (p, m) in &r.policy {
                c.push_str(&format!("{kind},{},{p},{m}\n", r.run));
            }
        }
        std::fs::write(out.join("policy.csv"), c)?;
        // How strongly each learned policy's amplitude follows the roll angle, deg per deg.
        for (kind, key) in [
            (FeatureKind::Kdr, "policy_roll_slope_kdr_runs"),
            (FeatureKind::Random, "policy_roll_slope_random_runs"),
        ] {
            let slopes: Vec<f64> = results
                .iter()
                .filter(|r| r.features == kind && !r.policy.is_empty())
                .map(|r| slope(&r.policy))
                .collect();
            summary[key] = json!(slopes);
        }
        let series: Vec<Series> = [
            (FeatureKind::Kdr, "KDR feature, all runs", BLUE),
            (FeatureKind::Random, "random feature, all runs", RED),
        ]
        .into_iter()
        .map(|(kind, name, color)| Series {
            name,
            points: results
                .iter()
                .filter(|r| r.features == kind)
                .flat_map(|r| r.policy.iter().copied())
                .collect(),
            band: None,
            color,
            scatter: true,
        })
        .filter(|s| !s.points.is_empty())
        .collect();
        if !series.is_empty() {
            line_plot(
                &out.join("policy.png"),
                "learned policy mean over the exploration states",
                "ψ_roll(k) (deg)",
                "μ = A_step (deg)",
                &series,
                None,
            )?;
        }
        let show_fr = show.feature_vs_roll();
        if !show_fr.is_empty() {
            let mut c = String::from("feature,psi_roll_deg\n");
            for (f, p) in &show_fr {
                c.push_str(&format!("{f},{}\n", p.to_degrees()));
            }
            std::fs::write(out.join("feature_vs_roll.csv"), c)?;
            let pts: Vec<(f64, f64)> = show_fr.iter().map(|(f, p)| (*f, p.to_degrees())).collect();
            line_plot(
                &out.join("feature_vs_roll.png"),
                &format!("Fig. 4: KDR feature vs ψ_roll (r = {:.2})", corr(&show_fr)),
                "feature x = Bᵀx^f",
                "ψ_roll (deg)",
                &[Series {
                    name: "exploration samples",
                    points: pts,
                    band: None,
                    color: BLUE,
                    scatter: true,
                }],
                None,
            )?;
        }
    }
    let (what, f, unit, fig, name): SectionView = match task {
        LearnTask::Stepping => (
            "psi_roll",
            |s| s.psi_roll.to_degrees(),
            "ψ_roll (deg)",
            "Fig. 5",
            "section_psi_roll",
        ),
        LearnTask::Walking => (
            "dpsi_pitch",
            |s| s.psi_pitch_rate,
            "dψ_pitch/dt (rad/s)",
            "Fig. 8",
            "section_dpsi_pitch",
        ),
    };
    let mut c = format!("policy,section,{what}\n");
    for (p, secs) in [("initial", &show.before), ("learned", &show.after)] {
        for s in secs.iter() {
            c.push_str(&format!("{p},{},{}\n", s.section_index, f(s)));
        }
    }
    std::fs::write(out.join(format!("{name}.csv")), c)?;
    let to_pts = |v: &[SectionSample]| {
        v.iter()
            .enumerate()
            .map(|(i, s)| (i as f64, f(s)))
            .collect::<Vec<_>>()
    };
    line_plot(
        &out.join(format!("{name}.png")),
        &format!("{fig}: {unit} at the Poincaré section, before and after learning"),
        "section",
        unit,
        &[
            Series {
                name: "initial policy",
                points: to_pts(&show.before),
                band: None,
                color: RED,
                scatter: false,
            },
            Series {
                name: "learned policy",
                points: to_pts(&show.after),
                band: None,
                color: BLUE,
                scatter: false,
            },
        ],
        if task == LearnTask::Stepping {
            Some((2.0, "ψ_d"))
        } else {
            None
        },
    )?;
    let (bm, _) = mean_std(&show.before.iter().map(f).collect::<Vec<_>>());
    let (am, _) = mean_std(&show.after.iter().map(f).collect::<Vec<_>>());
    summary[format!("section_{what}_before_mean")] = json!(bm);
    summary[format!("section_{what}_after_mean")] = json!(am);
    if task == LearnTask::Walking {
        let kdr: Vec<&RunResult> = results
            .iter()
            .filter(|r| r.features == FeatureKind::Kdr)
            .collect();
        let speeds: Vec<f64> = kdr.iter().map(|r| walk_speed(&r.walk_trace)).collect();
        let (sm, _) = mean_std(&speeds);
        summary["walk_speed_mps_first_20s"] = json!(sm);
        summary["walk_speed_mps_first_20s_runs"] = json!(speeds);
        summary["walk_speed_falls"] = json!(kdr.iter().filter(|r| r.walk_fell).count());
        let nominal: Vec<f64> = kdr.iter().map(|r| r.walk_speed_nominal).collect();
        summary["walk_speed_mps_first_20s_nominal"] = json!(mean_std(&nominal).0);
        let random: Vec<f64> = results
            .iter()
            .filter(|r| r.features == FeatureKind::Random)
            .map(|r| walk_speed(&r.walk_trace))
            .collect();
        if !random.is_empty() {
            summary["walk_speed_mps_first_20s_random"] = json!(mean_std(&random).0);
        }
        let mut c = String::from("t,x\n");
        for (t, x) in &show.walk_trace {
            c.push_str(&format!("{t},{x}\n"));
        }
        std::fs::write(out.join("walk_first_20s.csv"), c)?;
        line_plot(
            &out.join("walk_first_20s.png"),
            &format!(
                "Fig. 9: learned walk, forward position over the first 20 s ({:.3} m/s)",
                walk_speed(&show.walk_trace)
            ),
            "t (s)",
            "x (m)",
            &[Series {
                name: "base x",
                points: show.walk_trace.clone(),
                band: None,
                color: BLUE,
                scatter: false,
            }],
            None,
        )?;
    }
    std::fs::write(
        out.join("summary.json"),
        serde_json::to_vec_pretty(&summary)?,
    )?;
    println!("{}", serde_json::to_string_pretty(&summary)?);
    println!("wrote {}", out.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_policy_slope_is_the_least_squares_fit_of_its_points() {
        // y = −0.3·x + 1 with symmetric noise of ±0.1 about it: the fit recovers −0.3.
        let v: Vec<(f64, f64)> = (0..40)
            .map(|k| {
                let x = 2.0 + 0.15 * k as f64;
                (x, -0.3 * x + 1.0 + if k % 2 == 0 { 0.1 } else { -0.1 })
            })
            .collect();
        assert!((slope(&v) + 0.3).abs() < 0.01, "{}", slope(&v));
        // A policy that ignores the state has slope 0; so does a single state.
        let flat: Vec<(f64, f64)> = (0..10).map(|k| (k as f64, -1.2)).collect();
        assert_eq!(slope(&flat), 0.0);
        assert_eq!(slope(&[(4.0, -1.0), (4.0, -2.0)]), 0.0);
    }

    #[test]
    fn a_walk_that_falls_counts_its_distance_over_the_whole_20_s() {
        let upright: Vec<(f64, f64)> = (0..200)
            .map(|k| (k as f64 * 0.1, k as f64 * 0.01))
            .collect();
        assert!((walk_speed(&upright) - 1.99 / 20.0).abs() < 1e-12);
        // Fell at 12 s, 1.5 m out: 1.5 m over 20 s, not over 12 s.
        let fell = vec![(0.0, 0.0), (6.0, 0.6), (12.0, 1.5)];
        assert!((walk_speed(&fell) - 0.075).abs() < 1e-12);
        assert_eq!(walk_speed(&[]), 0.0);
    }
}
