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

/// What one learning run produced. Serialisable (a shard's `shard.json`), the section samples
/// as the hex of their bytes, so a merge rebuilds it bit for bit.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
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
    #[serde(with = "sections_hex")]
    pub before: Vec<SectionSample>,
    /// Evaluation sections with the learned (greedy) policy.
    #[serde(with = "sections_hex")]
    pub after: Vec<SectionSample>,
    /// (t, x) over the first 20 s of the learned policy (walking).
    pub walk_trace: Vec<(f64, f64)>,
    /// The learned policy fell within [`SWEEP_WALK_S`] of its start (walking).
    pub walk_fell: bool,
    /// Speed of the learned policy over 10–30 s from its start ([`SWEEP_WINDOW_S`]), m/s
    /// (walking; a fall counts the distance before it).
    #[serde(default)]
    pub walk_speed_10_30: f64,
    /// Whether each learning trial ended in a fall.
    #[serde(default)]
    pub falls: Vec<bool>,
    /// The constant baseline's amplitude, degrees, where this run held one instead of
    /// learning ([`Arm::Constant`]).
    #[serde(default)]
    pub constant_deg: Option<f64>,
    /// The learned walk's pose at its start and at every third step (Fig. 9; walking).
    #[serde(default)]
    pub walk_snapshots: Vec<Snapshot>,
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

/// Section samples as the hex of their bytes (`cb_shm_types::describe`): exact, and the
/// payload's layout test guards the format.
mod sections_hex {
    use cb_shm_types::describe::{as_bytes, from_bytes};
    use cb_shm_types::SectionSample;
    use serde::{de::Error, Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &[SectionSample], s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(v.iter().map(|x| {
            as_bytes(x)
                .iter()
                .map(|b| format!("{b:02x}"))
                .collect::<String>()
        }))
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<SectionSample>, D::Error> {
        let hex: Vec<String> = Vec::deserialize(d)?;
        hex.iter()
            .map(|h| {
                let bytes: Option<Vec<u8>> = (0..h.len())
                    .step_by(2)
                    .map(|i| h.get(i..i + 2).and_then(|p| u8::from_str_radix(p, 16).ok()))
                    .collect();
                bytes
                    .and_then(|b| from_bytes::<SectionSample>(&b))
                    .ok_or_else(|| {
                        D::Error::custom("a section sample of the wrong size or not hex")
                    })
            })
            .collect()
    }
}

/// A shard's record (`shard.json`): what it ran and what came out, for `cb experiment merge`.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Shard {
    /// Everything the runs depend on (task, feature kinds, trials, seed, servo parameters,
    /// learner settings, launch file): shards merge only when it is the same.
    pub setup: String,
    /// The task.
    pub task: LearnTask,
    /// Feature kinds, in the order a whole run gives them.
    pub kinds: Vec<FeatureKind>,
    /// Learning trials per run.
    pub trials: usize,
    /// Run indices held, `from..to`.
    pub runs: (usize, usize),
    /// Wall time, s.
    pub wall_s: f64,
    /// Every learning run, in a whole run's order (kind, then run index; the constant
    /// baseline's last).
    pub results: Vec<RunResult>,
    /// Walking: the constant sweep from the resets of these runs.
    #[serde(default)]
    pub sweep: Vec<SweepRow>,
    /// The pushes of a disturbed experiment.
    #[serde(default)]
    pub pushes: Option<Pushes>,
}

/// The file of a shard in its output folder.
pub const SHARD_FILE: &str = "shard.json";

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

/// Sections of an evaluation, its (t, x) trace, whether it ended in a fall, and the Fig. 9
/// snapshots.
type Evaluation = (Vec<SectionSample>, Vec<(f64, f64)>, bool, Vec<Snapshot>);

/// A foot carrying more than this is on the ground, N (chosen here: ~5 % of the model's
/// 95 kg weight; a swing foot carries 0).
const TOUCHDOWN_N: f64 = 50.0;
/// Fig. 9 shows the robot at every this many steps (chosen here: every third step, as the
/// paper's Fig. 9 spaces its snapshots).
pub const SNAPSHOT_EVERY_STEPS: u64 = 3;

/// The robot's pose at one moment of a walk, for Fig. 9's snapshot strip.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Snapshot {
    /// Robot time since the reset, s.
    pub time_s: f64,
    /// Base position, m.
    pub base_pos: [f64; 3],
    /// Base roll, pitch, yaw, rad.
    pub base_rpy: [f64; 3],
    /// Joint angles, rad.
    pub joint_pos: [f64; N_JOINTS],
}

/// A foot off the ground for less than this did not take a step (its load flickers as it
/// rolls), s (chosen here: a tenth of the model's ~1 s step cycle).
const SWING_MIN_S: f64 = 0.1;

/// Steps: each foot's touchdowns after a swing.
#[derive(Debug, Clone, Copy, Default)]
struct Steps {
    /// When each foot last left the ground (its load fell below [`TOUCHDOWN_N`]), s; `None`
    /// while it is on it.
    lifted: [Option<f64>; 2],
}

impl Steps {
    /// Feet that touched down at `time_s` with loads `force` (N): a foot whose load rose past
    /// [`TOUCHDOWN_N`] after at least [`SWING_MIN_S`] off the ground.
    fn touchdowns(&mut self, time_s: f64, force: [f64; 2]) -> u64 {
        let mut n = 0;
        for (lifted, f) in self.lifted.iter_mut().zip(force) {
            match (*lifted, f > TOUCHDOWN_N) {
                (None, false) => *lifted = Some(time_s),
                (Some(t0), true) => {
                    n += u64::from(time_s - t0 >= SWING_MIN_S);
                    *lifted = None;
                }
                _ => {}
            }
        }
        n
    }
}

impl Snapshot {
    fn of(s: &SensorState) -> Self {
        Self {
            time_s: s.time_s,
            base_pos: s.base_pos,
            base_rpy: s.base_rpy,
            joint_pos: s.joint_pos,
        }
    }

    /// As a sensor state (the pose fields; the rest zero), for the kinematics.
    pub fn state(&self) -> SensorState {
        let mut s = SensorState::default();
        s.time_s = self.time_s;
        s.base_pos = self.base_pos;
        s.base_rpy = self.base_rpy;
        s.joint_pos = self.joint_pos;
        s
    }
}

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

/// What answers an evaluation's sections.
#[derive(Debug, Clone)]
enum Policy {
    /// Nobody: the servo keeps its nominal amplitude and is not waited for.
    Nominal,
    /// A learner's greedy amplitude (a constant baseline's: its constant).
    Greedy(Box<Learner>),
    /// This amplitude, degrees, at every section (the constant sweep).
    Constant(f64),
}

/// The fixed policy of an evaluation: answers each section with the greedy amplitude of a
/// learner (or, with none, leaves the servo on its nominal amplitude and is not waited for),
/// records the sections and ends the evaluation after `sections` of them or at a fall.
struct PolicyNode {
    task: LearnTask,
    policy: Policy,
    sections: usize,
    seen: Vec<SectionSample>,
    fell: bool,
}

impl Node for PolicyNode {
    fn ports(&self) -> Ports {
        let p = Ports::new().input::<SectionSample>(64);
        match self.policy {
            Policy::Nominal => p,
            _ => p.output::<PolicyCommand>(),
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
        let u = match &self.policy {
            Policy::Nominal => return Ok(Activity::Active),
            Policy::Constant(u) => *u,
            // A section without a feature (none fitted) keeps the nominal amplitude.
            Policy::Greedy(l) => l.greedy(&sec).unwrap_or(match self.task {
                LearnTask::Stepping => 0.0,
                LearnTask::Walking => l.cfg.ac.u_init,
            }),
        };
        bus.publish(
            policy_command(self.task, u, sec.section_index),
            sec.header.tick,
        )?;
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
    /// The first state, then one every [`SNAPSHOT_EVERY_STEPS`] touchdowns.
    snapshots: Vec<Snapshot>,
    steps: Steps,
    touchdowns: u64,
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
        if self.snapshots.is_empty() {
            self.snapshots.push(Snapshot::of(&s));
        }
        for _ in 0..self.steps.touchdowns(s.time_s, s.foot_force) {
            self.touchdowns += 1;
            if self.touchdowns.is_multiple_of(SNAPSHOT_EVERY_STEPS) {
                self.snapshots.push(Snapshot::of(&s));
            }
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

/// Runs `sections` sections (or `seconds` of robot time) from a reset seeded `seed`, with
/// `policy` choosing the amplitude at each section, as a group of the sim (pushed by
/// `pushes`, drawn from the same seed), the servo and the policy. Returns the sections, the
/// (t, x) trace and whether the robot fell (the trace ends at the fall).
fn evaluate(
    task: LearnTask,
    params: &ServoParams,
    pushes: Option<Pushes>,
    seed: u64,
    sections: usize,
    seconds: f64,
    policy: Policy,
) -> Result<Evaluation> {
    let mut cfg = SimConfig::default();
    if let Some(p) = pushes {
        cfg = cfg.with_pushes(p);
    }
    let mut sim = Sim::new(Model::parse(DEFAULT_URDF, "cb_biped.urdf")?, cfg)?;
    sim.reset(cb_learner::node::RESET_PERTURBATION, seed)?;
    let mut g = InProcessGroup::new();
    let mut env = MemberEnv::new("evaluation", "sim", Mode::Lockstep);
    env.duration_s = Some(seconds);
    g.add("sim", Box::new(cb_sim::member::node(sim, &env)), true)?;
    g.add(
        "servo",
        Box::new(cb_servo::member::node(params.clone(), 0)),
        false,
    )?;
    g.add(
        "policy",
        Box::new(PolicyNode {
            task,
            policy,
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
            snapshots: Vec::new(),
            steps: Steps::default(),
            touchdowns: 0,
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
    Ok((
        secs,
        std::mem::take(&mut t.trace),
        fell,
        std::mem::take(&mut t.snapshots),
    ))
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
    let (before, _, _, _) = evaluate(
        task,
        &setup.params,
        setup.pushes,
        eval_seed(seed),
        EVAL_SECTIONS,
        EVAL_LIMIT_S,
        Policy::Nominal,
    )?;
    let walk_speed_nominal = if task == LearnTask::Walking {
        let (_, nominal, _, _) = evaluate(
            task,
            &setup.params,
            setup.pushes,
            eval_seed(seed),
            usize::MAX,
            WALK_EVAL_S,
            Policy::Nominal,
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

/// The learning part of run `r`: from the end of its exploration `explored`, `arm` (a
/// learner, or the constant baseline) through the setup's trials, then the learned policy's
/// evaluations.
pub fn learn(
    setup: &Setup,
    explored: &Explored,
    arm: Arm,
    r: usize,
    bar: &ProgressBar,
) -> Result<RunResult> {
    let mut g = explored
        .group
        .lock()
        .map_err(|_| anyhow!("run {r}: a learner of the same exploration failed"))?
        .fork()?;
    let dir = setup.run_dir(arm, r);
    let node = g
        .find_mut::<LearnerNode>()
        .ok_or_else(|| anyhow!("run {r}: no learner"))?;
    // The constant baseline keeps the exploration's features (it uses none).
    let features = match arm {
        Arm::Learner(k) => k,
        Arm::Constant(_) => node.learner().cfg.features,
    };
    node.switch_features(features, Some(dir))?;
    if let Arm::Constant(u) = arm {
        node.hold_constant(u);
    }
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
    let (after, _, _, _) = evaluate(
        task,
        &setup.params,
        setup.pushes,
        eval_seed(seed),
        EVAL_SECTIONS,
        EVAL_LIMIT_S,
        Policy::Greedy(Box::new(learner.clone())),
    )?;
    // Walking: 30 s from the same start, for the speed over 10–30 s; the first 20 s of it
    // are Fig. 9's walk (the paper's measure).
    let (walk_trace, walk_fell, walk_snapshots, walk_speed_10_30) = if task == LearnTask::Walking {
        let (_, trace, fell, mut snapshots) = evaluate(
            task,
            &setup.params,
            setup.pushes,
            eval_seed(seed),
            usize::MAX,
            SWEEP_WALK_S,
            Policy::Greedy(Box::new(learner.clone())),
        )?;
        let steady = window_speed(&trace);
        snapshots.retain(|p| p.time_s <= WALK_EVAL_S + 1e-9);
        let first: Vec<(f64, f64)> = trace
            .iter()
            .copied()
            .filter(|(t, _)| *t <= WALK_EVAL_S + 1e-9)
            .collect();
        (first, fell, snapshots, steady)
    } else {
        (Vec::new(), false, Vec::new(), 0.0)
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
        walk_speed_10_30,
        falls: node.falls().to_vec(),
        constant_deg: match arm {
            Arm::Constant(u) => Some(u),
            Arm::Learner(_) => None,
        },
        walk_snapshots,
        walk_speed_nominal: explored.walk_speed_nominal,
        policy,
    })
}

/// Robot time of each walk of the constant sweep, s (chosen here: 30 s, so that 10–30 s is past
/// the 4 s of stepping in place and the 6 s ramp of A_walk).
pub const SWEEP_WALK_S: f64 = 30.0;
/// The window of the sweep's steady speed, s from the reset.
pub const SWEEP_WINDOW_S: (f64, f64) = (10.0, 30.0);

/// The base's forward position at `t` (s) along a (t, x) trace, the last one before it when
/// the walk ended earlier (a fall: the distance covered before it counts).
fn x_at(trace: &[(f64, f64)], t: f64) -> f64 {
    trace
        .iter()
        .take_while(|(ti, _)| *ti <= t + 1e-9)
        .last()
        .map_or(0.0, |(_, x)| *x)
}

/// Speed over [`SWEEP_WINDOW_S`] of a (t, x) trace, m/s (a walk that fell counts the distance
/// it covered before the fall).
fn window_speed(trace: &[(f64, f64)]) -> f64 {
    let (w0, w1) = SWEEP_WINDOW_S;
    (x_at(trace, w1) - x_at(trace, w0)) / (w1 - w0)
}

/// One amplitude of the constant sweep, over its walks.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SweepRow {
    /// The constant A_walk, degrees.
    pub amplitude_deg: f64,
    /// Speed over 10–30 s of each walk, m/s.
    pub speed_10_30: Vec<f64>,
    /// Speed over the first 20 s of each walk (the paper's measure), m/s.
    pub speed_first_20: Vec<f64>,
    /// Walks that fell.
    pub falls: usize,
    /// Whether each walk fell, in the order of `speed_10_30` (empty in shards written before
    /// it was kept).
    #[serde(default)]
    pub fell: Vec<bool>,
}

impl SweepRow {
    /// The mean speed over 10–30 s of the walks that did not fall, m/s: how fast the gait is
    /// at this amplitude when it stays up (`None` if every walk fell or the falls were not
    /// kept per walk).
    pub fn standing_speed_10_30(&self) -> Option<f64> {
        let up: Vec<f64> = self
            .speed_10_30
            .iter()
            .zip(&self.fell)
            .filter(|(_, &f)| !f)
            .map(|(v, _)| *v)
            .collect();
        (self.fell.len() == self.speed_10_30.len() && !up.is_empty()).then(|| mean_std(&up).0)
    }
}

/// The constant amplitudes a sweep walks, degrees: `min_deg` to `max_deg` in steps of
/// `step_deg`. The experiments' sweep is 0–20° in 1° steps ([`SweepGrid::default`]); a finer
/// grid about the best constant (`cb experiment walking --sweep-constant --sweep-min-deg 15
/// --sweep-step-deg 0.25 --sweep-max-deg 18`) says whether an amplitude between the whole
/// degrees walks faster without falling.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SweepGrid {
    /// The lowest amplitude, degrees.
    pub min_deg: f64,
    /// The spacing, degrees (> 0).
    pub step_deg: f64,
    /// The highest amplitude, degrees (walked if it lies on the grid).
    pub max_deg: f64,
}

impl Default for SweepGrid {
    fn default() -> Self {
        Self {
            min_deg: 0.0,
            step_deg: 1.0,
            max_deg: f64::from(SWEEP_MAX_DEG),
        }
    }
}

impl SweepGrid {
    /// 0° to `max_deg` in 1° steps.
    pub fn up_to(max_deg: u32) -> Self {
        Self {
            max_deg: f64::from(max_deg),
            ..Self::default()
        }
    }

    /// The amplitudes, degrees, lowest first; refused unless `0 ≤ min ≤ max`, the step is
    /// positive and there are at most 1 000 of them.
    pub fn amplitudes(&self) -> Result<Vec<f64>> {
        let Self {
            min_deg,
            step_deg,
            max_deg,
        } = *self;
        let ok = [min_deg, step_deg, max_deg].iter().all(|v| v.is_finite())
            && 0.0 <= min_deg
            && min_deg <= max_deg
            && step_deg > 0.0;
        if !ok {
            anyhow::bail!("the constant sweep needs 0 ≤ min ≤ max and a positive step (got {min_deg}:{step_deg}:{max_deg}°)");
        }
        // A hair of tolerance so that 15 + 12·0.25 reaches 18.
        let n = ((max_deg - min_deg) / step_deg + 1e-9).floor() as usize + 1;
        if n > 1000 {
            anyhow::bail!("the constant sweep would walk {n} amplitudes; at most 1000");
        }
        Ok((0..n).map(|i| min_deg + i as f64 * step_deg).collect())
    }
}

/// The constant sweep's walks: every constant amplitude of `grid` (the servo's A_walk range
/// widened to its top), each walked for [`SWEEP_WALK_S`] from the resets of the learners'
/// evaluations of runs `runs` (group seeds `seed + r`, the same perturbed starts as their
/// Fig. 9 walks), pushed by `pushes` if given.
pub fn sweep_rows(
    params: &ServoParams,
    pushes: Option<Pushes>,
    seed: u64,
    runs: std::ops::Range<usize>,
    jobs: usize,
    grid: SweepGrid,
) -> Result<Vec<SweepRow>> {
    let amplitudes = grid.amplitudes()?;
    // The servo clamps a policy's A_walk to its range (0–16° for walking): widened here to the
    // sweep's top, or the amplitudes above it would all walk as its top.
    let params = &sweep_params(params, grid.max_deg);
    let cases: Vec<(usize, usize)> = (0..amplitudes.len())
        .flat_map(|a| runs.clone().map(move |r| (a, r)))
        .collect();
    let bar = ProgressBar::with_draw_target(Some(cases.len() as u64), ProgressDrawTarget::stderr());
    let walks = par_map(
        &cases,
        jobs,
        |&(a, r)| format!("constant {}° from the reset of run {r}", amplitudes[a]),
        |&(a, r)| {
            let (_, trace, fell, _) = evaluate(
                LearnTask::Walking,
                params,
                pushes,
                eval_seed(seed.wrapping_add(r as u64)),
                usize::MAX,
                SWEEP_WALK_S,
                Policy::Constant(amplitudes[a]),
            )?;
            bar.inc(1);
            Ok((
                window_speed(&trace),
                x_at(&trace, WALK_EVAL_S) / WALK_EVAL_S,
                fell,
            ))
        },
    )?;
    bar.finish_and_clear();
    Ok((0..amplitudes.len())
        .map(|a| {
            let of_a: Vec<&(f64, f64, bool)> = cases
                .iter()
                .zip(&walks)
                .filter(|((ca, _), _)| *ca == a)
                .map(|(_, w)| w)
                .collect();
            SweepRow {
                amplitude_deg: amplitudes[a],
                speed_10_30: of_a.iter().map(|w| w.0).collect(),
                speed_first_20: of_a.iter().map(|w| w.1).collect(),
                falls: of_a.iter().filter(|w| w.2).count(),
                fell: of_a.iter().map(|w| w.2).collect(),
            }
        })
        .collect())
}

/// The servo parameters of a sweep up to `max_deg`: A_walk's range widened to it.
fn sweep_params(params: &ServoParams, max_deg: f64) -> ServoParams {
    let mut params = params.clone();
    params.a_walk_range_deg[1] = params.a_walk_range_deg[1].max(max_deg);
    params
}

/// The best constant amplitude of a sweep: the fastest over 10–30 s of those that never fell.
fn best_constant(rows: &[SweepRow]) -> Option<&SweepRow> {
    rows.iter().filter(|r| r.falls == 0).max_by(|a, b| {
        mean_std(&a.speed_10_30)
            .0
            .total_cmp(&mean_std(&b.speed_10_30).0)
    })
}

/// Writes a sweep's `constant_sweep.csv` and `constant_sweep.png` into `out`; returns its
/// summary keys (`best_constant_deg`, `best_constant_speed_mps_10_30s`, ...).
fn write_sweep(rows: &[SweepRow], out: &Path, pushed: bool) -> Result<serde_json::Value> {
    let mut csv = String::from(
        "amplitude_deg,speed_mps_10_30s_mean,speed_mps_10_30s_std,speed_mps_first_20s_mean,falls,walks,speed_mps_10_30s_standing_mean\n",
    );
    for r in rows {
        let (m, sd) = mean_std(&r.speed_10_30);
        let (m20, _) = mean_std(&r.speed_first_20);
        let up = r
            .standing_speed_10_30()
            .map_or(String::new(), |v| v.to_string());
        csv.push_str(&format!(
            "{},{m},{sd},{m20},{},{},{up}\n",
            r.amplitude_deg,
            r.falls,
            r.speed_10_30.len()
        ));
    }
    std::fs::write(out.join("constant_sweep.csv"), csv)?;
    let best = best_constant(rows);
    let walks = rows.first().map_or(0, |r| r.speed_10_30.len());
    let pts = |f: fn(&SweepRow) -> &Vec<f64>| -> Vec<(f64, f64)> {
        rows.iter()
            .map(|r| (r.amplitude_deg, mean_std(f(r)).0))
            .collect()
    };
    let band: Vec<f64> = rows.iter().map(|r| mean_std(&r.speed_10_30).1).collect();
    line_plot(
        &out.join("constant_sweep.png"),
        &format!(
            "constant A_walk, {walks} perturbed starts each{}: speed, and falls; best never falling: {}",
            if pushed { ", pushed" } else { "" },
            best.map_or("none".to_string(), |b| format!("{}°", b.amplitude_deg))
        ),
        "A_walk (deg)",
        "speed (m/s)",
        &[
            Series {
                name: "10–30 s, mean ± std",
                points: pts(|r| &r.speed_10_30),
                band: Some(band),
                color: BLUE,
                scatter: false,
            },
            Series {
                name: "first 20 s (the paper's), mean",
                points: pts(|r| &r.speed_first_20),
                band: None,
                color: RGBColor(150, 150, 150),
                scatter: false,
            },
            Series {
                name: "an amplitude with a fall",
                points: rows
                    .iter()
                    .filter(|r| r.falls > 0)
                    .map(|r| (r.amplitude_deg, mean_std(&r.speed_10_30).0))
                    .collect(),
                band: None,
                color: RGBColor(200, 30, 30),
                scatter: true,
            },
        ],
        None,
    )?;
    Ok(json!({
        "sweep_amplitudes_deg": rows.iter().map(|r| r.amplitude_deg).collect::<Vec<_>>(),
        "sweep_walks_per_amplitude": walks,
        "sweep_walk_s": SWEEP_WALK_S,
        "sweep_speed_window_s": [SWEEP_WINDOW_S.0, SWEEP_WINDOW_S.1],
        "sweep_speed_mps_10_30s": rows.iter().map(|r| mean_std(&r.speed_10_30).0).collect::<Vec<_>>(),
        "sweep_speed_mps_first_20s": rows.iter().map(|r| mean_std(&r.speed_first_20).0).collect::<Vec<_>>(),
        "sweep_falls": rows.iter().map(|r| r.falls).collect::<Vec<_>>(),
        "sweep_speed_mps_10_30s_standing": rows.iter().map(SweepRow::standing_speed_10_30).collect::<Vec<_>>(),
        "best_constant_deg": best.map(|b| b.amplitude_deg),
        "best_constant_speed_mps_10_30s": best.map(|b| mean_std(&b.speed_10_30).0),
        "best_constant_speed_mps_first_20s": best.map(|b| mean_std(&b.speed_first_20).0),
    }))
}

/// `cb experiment walking --sweep-constant`: the constant sweep alone ([`sweep_rows`] over
/// runs `0..runs`). Writes `constant_sweep.csv`, `constant_sweep.png` and `summary.json` into
/// `out`: the best amplitude that never fell is the baseline a learned walk must beat.
pub fn sweep_constant(
    params: &ServoParams,
    pushes: Option<Pushes>,
    seed: u64,
    runs: usize,
    jobs: usize,
    grid: SweepGrid,
    out: &Path,
) -> Result<Vec<SweepRow>> {
    let t0 = Instant::now();
    grid.amplitudes()?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let rows = sweep_rows(params, pushes, seed, 0..runs, jobs, grid)?;
    let mut summary = json!({
        "task": "walking",
        "sweep": "constant A_walk",
        "sweep_grid_deg": [grid.min_deg, grid.step_deg, grid.max_deg],
        "servo_a_walk_range_deg": sweep_params(params, grid.max_deg).a_walk_range_deg,
        "pushes": pushes.map(pushes_json),
        "seed": seed,
    });
    merge_keys(&mut summary, write_sweep(&rows, out, pushes.is_some())?);
    summary["wall_s"] = json!(t0.elapsed().as_secs_f64());
    write_summary(out, &summary)?;
    Ok(rows)
}

/// The pushes as the summary records them.
fn pushes_json(p: Pushes) -> serde_json::Value {
    json!({
        "first_s": p.first_s,
        "interval_s": p.interval_s,
        "impulse_ns": p.impulse_ns,
        "duration_s": p.duration_s,
        "direction": "uniform over the horizontal plane",
        "drawn_from": "each reset's seed",
    })
}

/// Puts the keys of the object `more` into the object `into`.
fn merge_keys(into: &mut serde_json::Value, more: serde_json::Value) {
    if let (Some(a), serde_json::Value::Object(b)) = (into.as_object_mut(), more) {
        a.extend(b);
    }
}

/// Writes `summary.json` into `out` and prints it, and where it went.
fn write_summary(out: &Path, summary: &serde_json::Value) -> Result<()> {
    std::fs::write(
        out.join("summary.json"),
        serde_json::to_vec_pretty(summary)?,
    )?;
    println!("{}", serde_json::to_string_pretty(summary)?);
    println!("wrote {}", out.display());
    Ok(())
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

/// Curves of mean ± std over `runs` of the per-trial series `pick` (the returns, or the
/// mean amplitudes).
fn curve(
    runs: &[&RunResult],
    trials: usize,
    pick: fn(&RunResult) -> &[f64],
) -> (Vec<(f64, f64)>, Vec<f64>) {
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
    let k = final_window(r.returns.len());
    let tail = &r.returns[r.returns.len().saturating_sub(k)..];
    tail.iter().sum::<f64>() / tail.len().max(1) as f64
}

/// The trials a final return averages over, of `n`: the last 10% (at least 3, at most `n`).
fn final_window(n: usize) -> usize {
    (n / 10).max(3).min(n.max(1))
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

/// Top of the constant sweep that a walking experiment runs, degrees (chosen here: 0–20°,
/// past 16°, the best constant that never falls: docs/EXPERIMENTS.md).
pub const SWEEP_MAX_DEG: u32 = 20;

/// `cb experiment TASK`: every run of the feature kinds asked for (and in a disturbed
/// experiment the constant baseline), walking's constant sweep, then the figures and
/// `summary.json` in `out`.
pub fn run(args: ExperimentArgs) -> Result<()> {
    let ExperimentArgs {
        task,
        features,
        runs,
        slice,
        trials,
        jobs,
        seed,
        params,
        learner,
        launch,
        pushes,
        constant_deg,
        sweep_max_deg,
        out,
    } = args;
    let task = task.as_str();
    let features = features.as_str();
    let t0 = Instant::now();
    let task = match task {
        "stepping" => LearnTask::Stepping,
        "walking" => LearnTask::Walking,
        t => bail!("unknown experiment `{t}` (stepping or walking)"),
    };
    let trials = trials.unwrap_or_else(|| default_trials(task));
    let launch_file = task_launch(task, launch.as_deref())?;
    let servo_params = task_params(task, params.as_deref(), launch.as_deref())?;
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
    // A shard runs the indices from..to with the seeds they get in a whole run.
    let (from, to) = slice.unwrap_or((0, runs));
    if from >= to {
        bail!("--runs-from {from} --runs-to {to}: an empty slice of runs");
    }
    if pushes.is_some() && task != LearnTask::Walking {
        bail!("--disturbance pushes: a walking experiment only");
    }
    if let Some(p) = pushes {
        p.validate()?;
    }
    let mut arms: Vec<Arm> = kinds.iter().map(|k| Arm::Learner(*k)).collect();
    if pushes.is_some() {
        arms.push(Arm::Constant(constant_deg));
    }
    let setup_key = format!(
        "task={task:?} kinds={kinds:?} trials={trials} seed={seed} params={servo_params:?} learner={overrides:?} launch={launch_file:?} pushes={pushes:?} arms={arms:?} sweep_max_deg={sweep_max_deg}"
    );
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let setup = Setup {
        task,
        params: servo_params,
        overrides,
        trials,
        seed,
        out: out.clone(),
        launch: launch_file,
        pushes,
    };
    // The launch file and the settings are checked before any run starts.
    setup.group(0, kinds[0]).map_err(|e| anyhow!("{e:#}"))?;
    let mp = MultiProgress::with_draw_target(ProgressDrawTarget::stderr());
    let style = ProgressStyle::with_template("{prefix:>14} [{bar:30}] {pos}/{len} {msg}")
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> ");
    let bars: std::sync::Arc<Mutex<Vec<ProgressBar>>> = Default::default();
    let bar = |prefix: String| {
        let b = mp.add(ProgressBar::new(1));
        b.set_style(style.clone());
        b.set_prefix(prefix);
        if let Ok(mut v) = bars.lock() {
            v.push(b.clone());
        }
        b
    };
    let n_runs = to - from;
    let reporter = ProgressLines::start(bars.clone(), n_runs * arms.len(), n_runs, trials);
    // Each run index explores once; its learners of every feature kind go on from there.
    let run_ids: Vec<usize> = (from..to).collect();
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
    for &a in &arms {
        for r in from..to {
            learners.push((a, r));
        }
    }
    let results = par_map(
        &learners,
        jobs,
        |(a, r)| format!("{} run {r}", a.name()),
        |&(a, r)| {
            let b = bar(format!("{} run {r}", a.name()));
            learn(&setup, &explored[r - from], a, r, &b)
        },
    )?;
    reporter.stop();
    // Walking: every constant amplitude from the same starts, the baseline to beat.
    let sweep = if task == LearnTask::Walking {
        sweep_rows(
            &setup.params,
            pushes,
            seed,
            from..to,
            jobs,
            SweepGrid::up_to(sweep_max_deg),
        )?
    } else {
        Vec::new()
    };
    let wall_s = t0.elapsed().as_secs_f64();
    let shard = Shard {
        setup: setup_key,
        task,
        kinds,
        trials,
        runs: (from, to),
        wall_s,
        results,
        sweep,
        pushes,
    };
    std::fs::write(out.join(SHARD_FILE), serde_json::to_vec(&shard)?)?;
    write_outputs(&shard, &out)
}

/// The experiments `cb experiment all` runs, each into its own folder of `--out`: (folder,
/// task, disturbed).
pub const ALL_EXPERIMENTS: [(&str, &str, bool); 3] = [
    ("stepping", "stepping", false),
    ("walking", "walking", false),
    ("walking-pushes", "walking", true),
];

/// `cb experiment all --out DIR`: the stepping experiment, the walking experiment (with its
/// constant sweep) and the disturbed walking experiment, each into its folder of `DIR`, then
/// `DIR/index.md`: every figure beside the paper's, with the numbers that go with it, and
/// `DIR/summary.json` with each experiment's wall time.
pub fn all(args: ExperimentArgs) -> Result<()> {
    if args.slice.is_some() || args.params.is_some() || args.launch.is_some() {
        bail!("cb experiment all takes no --runs-from/--runs-to, --params or --launch (each experiment uses its task's own)");
    }
    let t0 = Instant::now();
    let out = args.out.clone();
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let mut walls = serde_json::Map::new();
    for (dir, task, disturbed) in ALL_EXPERIMENTS {
        let t = Instant::now();
        eprintln!(
            "[experiment all] {dir}: cb experiment {task}{}",
            if disturbed {
                " --disturbance pushes"
            } else {
                ""
            }
        );
        run(ExperimentArgs {
            task: task.into(),
            out: out.join(dir),
            pushes: disturbed.then(|| args.pushes.unwrap_or_else(Pushes::walking)),
            ..args.clone()
        })
        .with_context(|| format!("cb experiment all: {dir}"))?;
        walls.insert(dir.into(), json!(t.elapsed().as_secs_f64()));
    }
    let wall_s = t0.elapsed().as_secs_f64();
    let read = |dir: &str| -> Result<serde_json::Value> {
        let p = out.join(dir).join("summary.json");
        Ok(serde_json::from_slice(
            &std::fs::read(&p).with_context(|| format!("reading {}", p.display()))?,
        )?)
    };
    let (st, wk, ds) = (read("stepping")?, read("walking")?, read("walking-pushes")?);
    std::fs::write(
        out.join("index.md"),
        index_md(&st, &wk, &ds, wall_s, args.jobs),
    )?;
    write_summary(
        &out,
        &json!({
            "experiments": ALL_EXPERIMENTS.iter().map(|e| e.0).collect::<Vec<_>>(),
            "wall_s": wall_s,
            "wall_s_each": walls,
            "jobs": args.jobs,
            "runs": args.runs,
            "seed": args.seed,
        }),
    )
}

/// `index.md` of `cb experiment all`: each of the paper's figures beside ours.
fn index_md(
    st: &serde_json::Value,
    wk: &serde_json::Value,
    ds: &serde_json::Value,
    wall_s: f64,
    jobs: usize,
) -> String {
    let n = |v: &serde_json::Value| match v.as_f64() {
        Some(x) if x.fract() == 0.0 && x.abs() < 1e6 => format!("{x:.0}"),
        Some(x) => format!("{x:.3}"),
        None => "–".to_string(),
    };
    let pm = |v: &serde_json::Value, k: &str| {
        format!(
            "{} ± {}",
            n(&v[format!("{k}_mean")]),
            n(&v[format!("{k}_std")])
        )
    };
    let mut s = String::from("# The paper's figures, reproduced\n\n");
    s.push_str(&format!(
        "Written by `cb experiment all` in {:.0} s ({:.1} min) with `--jobs {jobs}`. Each folder \
         holds its experiment's CSVs, PNGs and `summary.json`; docs/EXPERIMENTS.md discusses \
         them.\n\n",
        wall_s,
        wall_s / 60.0
    ));
    s.push_str("| paper | the paper's claim | ours | our numbers |\n|---|---|---|---|\n");
    let rows: Vec<(String, &str, String, String)> = vec![
        (
            "Fig. 3".into(),
            "stepping learns on the KDR feature; on a random feature it does not, with large variance",
            "[stepping/learning_curves.png](stepping/learning_curves.png)".into(),
            format!(
                "final return KDR {} ± {}, random {} ± {}",
                n(&st["final_return_kdr_mean"]),
                n(&st["final_return_kdr_std"]),
                n(&st["final_return_random_mean"]),
                n(&st["final_return_random_std"])
            ),
        ),
        (
            "Fig. 4".into(),
            "the 1-D KDR feature correlates with the COM roll angle (r = 0.93)",
            "[stepping/feature_vs_roll.png](stepping/feature_vs_roll.png)".into(),
            format!("mean |r| over runs {}", n(&st["kdr_feature_corr_roll"])),
        ),
        (
            "Fig. 5".into(),
            "the learned policy holds ψ_roll at the section near its 2° target",
            "[stepping/section_psi_roll.png](stepping/section_psi_roll.png)".into(),
            format!(
                "mean ψ_roll at the section {}° before, {}° after",
                n(&st["section_psi_roll_before_mean"]),
                n(&st["section_psi_roll_after_mean"])
            ),
        ),
        (
            "Fig. 6".into(),
            "a snapshot of the acquired stepping",
            "not drawn (the walk's strip is Fig. 9)".into(),
            "–".into(),
        ),
        (
            "Fig. 7".into(),
            "walking learns on either feature; only KDR keeps improving",
            "[walking/learning_curves.png](walking/learning_curves.png)".into(),
            format!(
                "final return KDR {} ± {}, random {} ± {}",
                n(&wk["final_return_kdr_mean"]),
                n(&wk["final_return_kdr_std"]),
                n(&wk["final_return_random_mean"]),
                n(&wk["final_return_random_std"])
            ),
        ),
        (
            "Fig. 8".into(),
            "the learned walk pitches forward faster at the section",
            "[walking/section_dpsi_pitch.png](walking/section_dpsi_pitch.png)".into(),
            format!(
                "mean dψ_pitch/dt {} rad/s before, {} after",
                n(&wk["section_dpsi_pitch_before_mean"]),
                n(&wk["section_dpsi_pitch_after_mean"])
            ),
        ),
        (
            "Fig. 9".into(),
            "the learned walk, a snapshot every third step, 0.16 m/s over the first 20 s",
            "[walking/fig9_walk.png](walking/fig9_walk.png), [walking/walk_first_20s.png](walking/walk_first_20s.png)".into(),
            format!(
                "{} m/s over the first 20 s (KDR, mean over runs); {} m/s over 10–30 s",
                n(&wk["walk_speed_mps_first_20s"]),
                n(&wk["walk_speed_mps_10_30s_kdr"])
            ),
        ),
        (
            "–".into(),
            "(beyond the paper) every constant A_walk from the same starts",
            "[walking/constant_sweep.png](walking/constant_sweep.png)".into(),
            format!(
                "best never falling {}° at {} m/s over 10–30 s; learned KDR {}, random {}",
                n(&wk["best_constant_deg"]),
                n(&wk["best_constant_speed_mps_10_30s"]),
                n(&wk["walk_speed_mps_10_30s_kdr"]),
                n(&wk["walk_speed_mps_10_30s_random"])
            ),
        ),
        (
            "–".into(),
            "(beyond the paper) walking under random pushes: KDR, random, constant",
            "[walking-pushes/disturbed_learning_curves.png](walking-pushes/disturbed_learning_curves.png), [walking-pushes/constant_sweep.png](walking-pushes/constant_sweep.png)".into(),
            format!(
                "final return KDR {}, random {}, constant {}; falls in the final trials {} / {} / {}; speed 10–30 s {} / {} / {} m/s; Welch p (KDR vs random) {}",
                pm(ds, "disturbed_final_return_kdr"),
                pm(ds, "disturbed_final_return_random"),
                pm(ds, "disturbed_final_return_constant"),
                ds["disturbed_falls_kdr"],
                ds["disturbed_falls_random"],
                ds["disturbed_falls_constant"],
                pm(ds, "disturbed_speed_mps_10_30s_kdr"),
                pm(ds, "disturbed_speed_mps_10_30s_random"),
                pm(ds, "disturbed_speed_mps_10_30s_constant"),
                n(&ds["disturbed_p_value_kdr_vs_random"])
            ),
        ),
    ];
    for (fig, claim, ours, nums) in rows {
        s.push_str(&format!("| {fig} | {claim} | {ours} | {nums} |\n"));
    }
    s
}

/// `cb experiment merge DIR... --out DIR`: the shards' runs (each folder written by `cb
/// experiment ... --runs-from A --runs-to B`) as one experiment: the same `summary.json`, CSVs
/// and figures a single run of all their indices writes, byte for byte but for `wall_s` (here
/// the shards' sum), and their `runs/` folders. Shards of different setups, or holding a run
/// twice, are refused.
pub fn merge(shards: &[PathBuf], out: &Path) -> Result<()> {
    if shards.is_empty() {
        bail!("cb experiment merge: name the shards' folders");
    }
    let mut all: Vec<Shard> = Vec::new();
    for d in shards {
        let p = d.join(SHARD_FILE);
        let txt = std::fs::read(&p).with_context(|| format!("reading {}", p.display()))?;
        let s: Shard =
            serde_json::from_slice(&txt).with_context(|| format!("reading {}", p.display()))?;
        if let Some(first) = all.first() {
            if first.setup != s.setup {
                bail!(
                    "{} is a shard of another experiment than {} (task, features, trials, seed, parameters or launch file differ)",
                    d.display(),
                    shards[0].display()
                );
            }
        }
        all.push(s);
    }
    all.sort_by_key(|s| s.runs);
    let first = &all[0];
    let (task, trials, kinds) = (first.task, first.trials, first.kinds.clone());
    let mut results: Vec<RunResult> = all.iter().flat_map(|s| s.results.clone()).collect();
    // A whole run's order: each feature kind's runs, then the constant baseline's.
    let order = |r: &RunResult| {
        let arm = match r.constant_deg {
            Some(_) => kinds.len(),
            None => kinds
                .iter()
                .position(|k| *k == r.features)
                .unwrap_or(kinds.len()),
        };
        (arm, r.run)
    };
    results.sort_by_key(order);
    if let Some(w) = results.windows(2).find(|w| order(&w[0]) == order(&w[1])) {
        bail!("run {} of {:?} is in two shards", w[0].run, w[0].features);
    }
    // The sweep's walks, amplitude by amplitude, in run order.
    let mut sweep = first.sweep.clone();
    for s in &all[1..] {
        if s.sweep.len() != sweep.len() {
            bail!("the shards' constant sweeps cover different amplitudes");
        }
        for (a, b) in sweep.iter_mut().zip(&s.sweep) {
            a.speed_10_30.extend(&b.speed_10_30);
            a.speed_first_20.extend(&b.speed_first_20);
            a.falls += b.falls;
            a.fell.extend(&b.fell);
        }
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    for d in shards {
        copy_dir(&d.join("runs"), &out.join("runs"))?;
    }
    let wall_s = all.iter().map(|s| s.wall_s).sum();
    let runs = (
        all.iter().map(|s| s.runs.0).min().unwrap_or(0),
        all.iter().map(|s| s.runs.1).max().unwrap_or(0),
    );
    let merged = Shard {
        setup: first.setup.clone(),
        task,
        kinds,
        trials,
        runs,
        wall_s,
        results,
        sweep,
        pushes: first.pushes,
    };
    std::fs::write(out.join(SHARD_FILE), serde_json::to_vec(&merged)?)?;
    write_outputs(&merged, out)?;
    println!(
        "merged {} shards ({} runs) into {}",
        shards.len(),
        merged.results.len(),
        out.display()
    );
    Ok(())
}

/// Copies the files under `from` into `to`, folders included (nothing when `from` is absent).
fn copy_dir(from: &Path, to: &Path) -> Result<()> {
    if !from.is_dir() {
        return Ok(());
    }
    std::fs::create_dir_all(to)?;
    for e in std::fs::read_dir(from)? {
        let e = e?;
        let dst = to.join(e.file_name());
        if e.file_type()?.is_dir() {
            copy_dir(&e.path(), &dst)?;
        } else {
            std::fs::copy(e.path(), &dst)
                .with_context(|| format!("copying {}", e.path().display()))?;
        }
    }
    Ok(())
}

/// How often `cb experiment` prints a progress line when stderr is not a terminal, s (chosen
/// here: a batch job's log shows life without filling up).
pub const PROGRESS_LINE_S: u64 = 10;

/// A progress line every [`PROGRESS_LINE_S`] on stderr when it is not a terminal (where the
/// bars are not drawn): runs explored and trials learned so far, the rate, the time left.
struct ProgressLines {
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl ProgressLines {
    fn start(
        bars: std::sync::Arc<Mutex<Vec<ProgressBar>>>,
        learners: usize,
        runs: usize,
        trials: usize,
    ) -> Self {
        use std::io::IsTerminal;
        use std::sync::atomic::{AtomicBool, Ordering};
        let stop = std::sync::Arc::new(AtomicBool::new(false));
        let thread = (!std::io::stderr().is_terminal()).then(|| {
            let stop = stop.clone();
            std::thread::spawn(move || {
                let t0 = std::time::Instant::now();
                let mut next = PROGRESS_LINE_S;
                while !stop.load(Ordering::Relaxed) {
                    std::thread::sleep(std::time::Duration::from_millis(200));
                    let el = t0.elapsed().as_secs();
                    if el < next {
                        continue;
                    }
                    next = el + PROGRESS_LINE_S;
                    let Ok(v) = bars.lock() else { return };
                    let explore = |b: &&ProgressBar| b.prefix().starts_with("explore");
                    let mut per_run = 0;
                    let (mut xs, mut xd, mut ts, mut td) = (0u64, 0usize, 0u64, 0usize);
                    for b in v.iter() {
                        let (pos, len) = (b.position(), b.length().unwrap_or(0));
                        let finished = len > 1 && pos >= len;
                        if explore(&b) {
                            per_run = per_run.max(len);
                            xs += pos;
                            xd += usize::from(finished);
                        } else {
                            ts += pos;
                            td += usize::from(finished);
                        }
                    }
                    // Time left by the share of the work done: a learning trial costs about
                    // ten exploration samples' sections (chosen here).
                    let done = xs as f64 + 10.0 * ts as f64;
                    let total = (runs as u64 * per_run) as f64 + 10.0 * (learners * trials) as f64;
                    let left = if done > 0.0 {
                        format!(", ~{:.0} s left", el as f64 * (total - done).max(0.0) / done)
                    } else {
                        String::new()
                    };
                    eprintln!(
                        "[experiment] {el} s: explored {xd}/{runs} runs ({xs} samples), learned {td}/{learners} runs ({ts} trials){left}"
                    );
                }
            })
        });
        Self { stop, thread }
    }

    fn stop(mut self) {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The figures, CSVs and `summary.json` of an experiment's (or a merge's) runs, into `out`.
fn write_outputs(shard: &Shard, out: &Path) -> Result<()> {
    let (task, trials, wall_s) = (shard.task, shard.trials, shard.wall_s);
    // The learners' runs; the constant baseline's go to the disturbed-walking outputs.
    let (constants, learners): (Vec<RunResult>, Vec<RunResult>) = shard
        .results
        .iter()
        .cloned()
        .partition(|r| r.constant_deg.is_some());
    let results = &learners[..];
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
                let runs: Vec<&RunResult> = results.iter().filter(|r| r.features == kind).collect();
                let (pts, band) = curve(&runs, trials, pick);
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
        // After the ramp: the speed over 10–30 s, to set against the constant sweep's.
        for (kind, key) in [(FeatureKind::Kdr, "kdr"), (FeatureKind::Random, "random")] {
            let v: Vec<f64> = results
                .iter()
                .filter(|r| r.features == kind)
                .map(|r| r.walk_speed_10_30)
                .collect();
            if !v.is_empty() {
                let (m, sd) = mean_std(&v);
                summary[format!("walk_speed_mps_10_30s_{key}")] = json!(m);
                summary[format!("walk_speed_mps_10_30s_{key}_std")] = json!(sd);
                summary[format!("walk_speed_mps_10_30s_{key}_runs")] = json!(v);
                summary[format!("walk_falls_30s_{key}")] = json!(results
                    .iter()
                    .filter(|r| r.features == kind && r.walk_fell)
                    .count());
            }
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
        // Fig. 9: the learned walk as a strip of snapshots, with their poses beside it.
        let mut c = String::from("time_s,base_x,base_y,base_z,roll,pitch,yaw");
        for n in cb_shm_types::JOINT_NAMES {
            c.push_str(&format!(",{n}"));
        }
        c.push('\n');
        for p in &show.walk_snapshots {
            c.push_str(&format!("{}", p.time_s));
            for v in p.base_pos.iter().chain(&p.base_rpy).chain(&p.joint_pos) {
                c.push_str(&format!(",{v}"));
            }
            c.push('\n');
        }
        std::fs::write(out.join("fig9_walk.csv"), c)?;
        let states: Vec<SensorState> = show.walk_snapshots.iter().map(Snapshot::state).collect();
        if !states.is_empty() {
            crate::plots::walk_strip(
                &out.join("fig9_walk.png"),
                &format!(
                    "Fig. 9: the learned walk ({:?} run {}), every {SNAPSHOT_EVERY_STEPS} steps over {:.0} s; dashed: the start",
                    show.features,
                    show.run,
                    show.walk_snapshots.last().map_or(0.0, |p| p.time_s)
                )
                .to_lowercase(),
                cb_logger::DEFAULT_URDF,
                &states,
            )?;
        }
        if !shard.sweep.is_empty() {
            merge_keys(
                &mut summary,
                write_sweep(&shard.sweep, out, shard.pushes.is_some())?,
            );
        }
    }
    if let Some(p) = shard.pushes {
        summary["pushes"] = pushes_json(p);
        merge_keys(
            &mut summary,
            write_disturbed(results, &constants, trials, out)?,
        );
    }
    write_summary(out, &summary)
}

/// Disturbed walking: KDR against random against the constant baseline, through the same
/// explorations, resets and pushes. Writes `disturbed.csv` (a row per run) and
/// `disturbed_learning_curves.png`; returns the summary keys.
fn write_disturbed(
    learners: &[RunResult],
    constants: &[RunResult],
    trials: usize,
    out: &Path,
) -> Result<serde_json::Value> {
    let arms: [(&str, Vec<&RunResult>); 3] = [
        (
            "kdr",
            learners
                .iter()
                .filter(|r| r.features == FeatureKind::Kdr)
                .collect(),
        ),
        (
            "random",
            learners
                .iter()
                .filter(|r| r.features == FeatureKind::Random)
                .collect(),
        ),
        ("constant", constants.iter().collect()),
    ];
    let mut csv = String::from(
        "arm,run,final_return,falls_final_trials,falls_all_trials,walk_speed_mps_10_30s,walk_fell_30s\n",
    );
    let mut keys = json!({});
    let mut finals_of = std::collections::BTreeMap::new();
    let mut series = Vec::new();
    for ((name, runs), color) in arms.iter().zip([BLUE, RED, RGBColor(90, 90, 90)]) {
        let mut finals = Vec::new();
        let (mut falls, mut speeds, mut falls_all) = (Vec::new(), Vec::new(), 0usize);
        for r in runs {
            let f = final_return(r);
            let k = final_window(r.returns.len());
            let fl = r.falls[r.falls.len().saturating_sub(k)..]
                .iter()
                .filter(|x| **x)
                .count();
            let all = r.falls.iter().filter(|x| **x).count();
            csv.push_str(&format!(
                "{name},{},{f},{fl},{all},{},{}\n",
                r.run, r.walk_speed_10_30, r.walk_fell
            ));
            finals.push(f);
            falls.push(fl as f64);
            speeds.push(r.walk_speed_10_30);
            falls_all += all;
        }
        if runs.is_empty() {
            continue;
        }
        let (fm, fs) = mean_std(&finals);
        let (sm, ss) = mean_std(&speeds);
        let (lm, ls) = mean_std(&falls);
        keys[format!("disturbed_final_return_{name}_mean")] = json!(fm);
        keys[format!("disturbed_final_return_{name}_std")] = json!(fs);
        keys[format!("disturbed_falls_{name}")] = json!(falls.iter().sum::<f64>() as usize);
        keys[format!("disturbed_falls_{name}_per_run_mean")] = json!(lm);
        keys[format!("disturbed_falls_{name}_per_run_std")] = json!(ls);
        keys[format!("disturbed_falls_all_trials_{name}")] = json!(falls_all);
        keys[format!("disturbed_speed_mps_10_30s_{name}_mean")] = json!(sm);
        keys[format!("disturbed_speed_mps_10_30s_{name}_std")] = json!(ss);
        keys[format!("disturbed_walk_falls_30s_{name}")] =
            json!(runs.iter().filter(|r| r.walk_fell).count());
        finals_of.insert(*name, finals);
        let (pts, band) = curve(runs, trials, |r| &r.returns);
        series.push(Series {
            name: match *name {
                "kdr" => "KDR feature",
                "random" => "random feature",
                _ => "constant A_walk",
            },
            points: pts,
            band: Some(band),
            color,
            scatter: false,
        });
    }
    keys["disturbed_final_trials"] = json!(final_window(trials));
    if let (Some(a), Some(b)) = (finals_of.get("kdr"), finals_of.get("random")) {
        keys["disturbed_p_value_kdr_vs_random"] = json!(crate::stats::welch_p(a, b));
    }
    if let Some(c) = constants.first().and_then(|r| r.constant_deg) {
        keys["disturbed_constant_deg"] = json!(c);
    }
    std::fs::write(out.join("disturbed.csv"), csv)?;
    line_plot(
        &out.join("disturbed_learning_curves.png"),
        "disturbed walking: learning curves under random pushes (mean ± std over runs)",
        "trial",
        "return",
        &series,
        None,
    )?;
    Ok(keys)
}

#[cfg(test)]
mod tests {

    #[test]
    fn a_sweep_grid_lists_its_amplitudes_and_refuses_an_empty_or_endless_one() {
        assert_eq!(
            SweepGrid::up_to(2).amplitudes().unwrap(),
            vec![0.0, 1.0, 2.0]
        );
        let fine = SweepGrid {
            min_deg: 15.0,
            step_deg: 0.25,
            max_deg: 18.0,
        };
        let a = fine.amplitudes().unwrap();
        assert_eq!(a.len(), 13);
        assert_eq!((a[0], a[2], a[12]), (15.0, 15.5, 18.0));
        assert_eq!(SweepGrid::default().amplitudes().unwrap().len(), 21);
        // The standing speed leaves out the walks that fell, and is none when all did.
        let row = SweepRow {
            amplitude_deg: 17.0,
            speed_10_30: vec![0.31, 0.05, 0.29],
            speed_first_20: vec![0.2; 3],
            falls: 1,
            fell: vec![false, true, false],
        };
        assert!((row.standing_speed_10_30().unwrap() - 0.30).abs() < 1e-12);
        let all_fell = SweepRow {
            fell: vec![true; 3],
            ..row.clone()
        };
        assert_eq!(all_fell.standing_speed_10_30(), None);
        let old_shard = SweepRow {
            fell: Vec::new(),
            ..row
        };
        assert_eq!(old_shard.standing_speed_10_30(), None);
        for bad in [
            SweepGrid {
                step_deg: 0.0,
                ..fine
            },
            SweepGrid {
                min_deg: 19.0,
                ..fine
            },
            SweepGrid {
                min_deg: -1.0,
                ..fine
            },
            SweepGrid {
                step_deg: f64::NAN,
                ..fine
            },
            SweepGrid {
                step_deg: 1e-4,
                ..fine
            },
        ] {
            assert!(bad.amplitudes().is_err(), "{bad:?}");
        }
    }

    #[test]
    fn the_constant_sweep_walks_each_amplitude_from_the_same_starts_and_names_the_best() {
        let dir = std::env::temp_dir().join(format!("cb-sweep-{}", std::process::id()));
        let rows = sweep_constant(
            &default_params(LearnTask::Walking),
            None,
            1,
            1,
            2,
            SweepGrid::up_to(1),
            &dir,
        )
        .unwrap();
        assert_eq!(rows.len(), 2);
        // A wider step walks faster (0.037 against 0.056 m/s measured), and neither falls.
        assert!(rows[1].speed_10_30[0] > rows[0].speed_10_30[0], "{rows:?}");
        assert_eq!(rows[0].falls + rows[1].falls, 0);
        assert_eq!(rows[1].fell, vec![false]);
        assert_eq!(rows[1].standing_speed_10_30(), Some(rows[1].speed_10_30[0]));
        let s: serde_json::Value =
            serde_json::from_slice(&std::fs::read(dir.join("summary.json")).unwrap()).unwrap();
        assert_eq!(s["best_constant_deg"], 1.0);
        let csv = std::fs::read_to_string(dir.join("constant_sweep.csv")).unwrap();
        assert_eq!(csv.lines().count(), 3);
        assert!(dir.join("constant_sweep.png").exists());
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_step_is_a_foot_taking_load_and_fig9_draws_the_model_at_each_snapshot() {
        let mut feet = Steps::default();
        // Standing; the right foot flickers off for 20 ms (no step), then swings 0.4 s and
        // lands; the left swings and lands: two steps.
        let loads = [
            (0.0, [400.0, 400.0]),
            (0.10, [0.0, 800.0]),
            (0.12, [400.0, 400.0]),
            (0.20, [0.0, 800.0]),
            (0.60, [300.0, 500.0]),
            (0.70, [800.0, 0.0]),
            (1.10, [400.0, 400.0]),
        ];
        let steps: u64 = loads.iter().map(|(t, f)| feet.touchdowns(*t, *f)).sum();
        assert_eq!(steps, 2);
        let mut a = Snapshot::default();
        a.base_pos = [0.0, 0.0, 0.86];
        let mut b = a;
        b.base_pos[0] = 0.4;
        b.joint_pos[2] = 0.5;
        let dir = std::env::temp_dir().join(format!("cb-fig9-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("fig9.png");
        crate::plots::walk_strip(&p, "test", cb_logger::DEFAULT_URDF, &[a.state(), b.state()])
            .unwrap();
        assert!(std::fs::metadata(&p).unwrap().len() > 1000);
        let _ = std::fs::remove_dir_all(&dir);
    }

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
