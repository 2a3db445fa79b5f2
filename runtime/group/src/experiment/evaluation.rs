//! The before/after evaluations: a learned (or constant) policy walked or stepped from the evaluation resets, in one process, with a trace of the states.

use super::*;

/// Sections of an evaluation, its (t, x) trace, whether it ended in a fall, and its
/// snapshots: walking's every few steps (Fig. 9), stepping's at each section (Fig. 6).
pub(super) type Evaluation = (Vec<SectionSample>, Vec<(f64, f64)>, bool, Vec<Snapshot>);

/// Length of the walking-speed evaluation (Fig. 9: "average walking speed … for initial 20
/// seconds"), s from the reset: 4 s of stepping in place and the 6 s ramp-in of A_walk are
/// inside it (walk_start_s, walk_ramp_s of the walking parameters).
pub(super) const WALK_EVAL_S: f64 = 20.0;

/// Ticks between two points of an evaluation's (t, x) trace (chosen here: 10 Hz).
pub(super) const TRACE_EVERY_TICKS: u64 = 100;

/// How a figure reads a section: (column name, value, axis label, figure, file stem).
pub(super) type SectionView = (
    &'static str,
    fn(&SectionSample) -> f64,
    &'static str,
    &'static str,
    &'static str,
);

/// What answers an evaluation's sections.
#[derive(Debug, Clone)]
pub(super) enum Policy {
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
pub(super) struct PolicyNode {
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
        let mut cmd = policy_command(self.task, u, sec.section_index);
        if let Policy::Greedy(l) = &self.policy {
            cmd.torso_gain_log2 = l.greedy_torso_gain(&sec);
        }
        bus.publish(cmd, sec.header.tick)?;
        Ok(Activity::Active)
    }

    cb_runtime::node_downcast!();
}

/// Records (t, x) of the base every [`TRACE_EVERY_TICKS`]; with `stop_at_fall`, ends the
/// evaluation at a fall.
pub(super) struct TraceNode {
    stop_at_fall: bool,
    trace: Vec<(f64, f64)>,
    fell: bool,
    /// Walking: the first state, then one every [`SNAPSHOT_EVERY_STEPS`] touchdowns;
    /// stepping (`at_sections`): the state at each section (Fig. 6).
    snapshots: Vec<Snapshot>,
    /// Snapshot at each section instead of every few touchdowns.
    at_sections: bool,
    /// The newest state (the one a section that arrives next was taken at or just after).
    last: Option<SensorState>,
    steps: Steps,
    touchdowns: u64,
}

impl Node for TraceNode {
    fn ports(&self) -> Ports {
        let ports = Ports::new().input::<SensorState>(64);
        if self.at_sections {
            ports.input::<SectionSample>(64)
        } else {
            ports
        }
    }

    fn step(&mut self, _cx: &StepContext, bus: &mut dyn Bus) -> Result<Activity, NodeError> {
        let state = bus.receive::<SensorState>()?;
        let mut activity = Activity::Idle;
        if let Some(s) = state {
            activity = Activity::Active;
            if s.header.tick.is_multiple_of(TRACE_EVERY_TICKS) {
                self.trace.push((s.time_s, s.base_pos[0]));
            }
            if self.at_sections {
                self.last = Some(s);
            } else {
                if self.snapshots.is_empty() {
                    self.snapshots.push(Snapshot::of(&s));
                }
                for _ in 0..self.steps.touchdowns(s.time_s, s.foot_force) {
                    self.touchdowns += 1;
                    if self.touchdowns.is_multiple_of(SNAPSHOT_EVERY_STEPS) {
                        self.snapshots.push(Snapshot::of(&s));
                    }
                }
            }
            if s.flags & sensor_flags::FALLEN != 0 {
                self.fell = true;
                if self.stop_at_fall {
                    return Ok(Activity::Done);
                }
            }
        }
        if self.at_sections {
            while bus.receive::<SectionSample>()?.is_some() {
                if let Some(s) = &self.last {
                    self.snapshots.push(Snapshot::of(s));
                }
                activity = Activity::Active;
            }
        }
        Ok(activity)
    }

    cb_runtime::node_downcast!();
}

/// Runs `sections` sections (or `seconds` of robot time) from a reset seeded `seed`, with
/// `policy` choosing the amplitude at each section, as a group of the sim (pushed by
/// `pushes`, drawn from the same seed), the servo and the policy. Returns the sections, the
/// (t, x) trace and whether the robot fell (the trace ends at the fall).
pub(super) fn evaluate(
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
            at_sections: task == LearnTask::Stepping,
            last: None,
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
pub(super) fn eval_seed(seed: u64) -> u64 {
    seed::derive(seed, Stream::Evaluation, 0)
}
