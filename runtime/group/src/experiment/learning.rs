//! A run's exploration and its learning: the exploration shared by every feature kind of a run index, then each arm's learning trials and evaluation.

use super::*;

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

pub(super) fn learner_of(g: &InProcessGroup) -> Option<&LearnerNode> {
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
    // Stepping: the state at each section is Fig. 6's.
    let (after, _, _, step_snapshots) = evaluate(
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
        step_snapshots,
        walk_speed_nominal: explored.walk_speed_nominal,
        policy,
    })
}
