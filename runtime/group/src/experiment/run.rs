//! `cb experiment stepping|walking` and `cb experiment all`: the runs of a shard on the cores, the shard file, the summary.

use super::*;

/// The pushes as the summary records them.
pub(super) fn pushes_json(p: Pushes) -> serde_json::Value {
    json!({
        "first_s": p.first_s,
        "interval_s": p.interval_s,
        "impulse_ns": p.impulse_ns,
        "duration_s": p.duration_s,
        "direction": match p.heading {
            cb_sim::PushHeading::Any => "uniform over the horizontal plane".to_string(),
            cb_sim::PushHeading::Lateral { spread_deg } =>
                format!("to either side, within ±{spread_deg}° of the lateral axis"),
        },
        "drawn_from": "each reset's seed",
    })
}

/// Puts the keys of the object `more` into the object `into`.
pub(super) fn merge_keys(into: &mut serde_json::Value, more: serde_json::Value) {
    if let (Some(a), serde_json::Value::Object(b)) = (into.as_object_mut(), more) {
        a.extend(b);
    }
}

/// Writes `summary.json` into `out` and prints it, and where it went.
pub(super) fn write_summary(out: &Path, summary: &serde_json::Value) -> Result<()> {
    std::fs::write(
        out.join("summary.json"),
        serde_json::to_vec_pretty(summary)?,
    )?;
    println!("{}", serde_json::to_string_pretty(summary)?);
    println!("wrote {}", out.display());
    Ok(())
}

/// `f` over `items` on `jobs` threads, in the items' order; every failure is reported, each
/// under the name `name` gives its item.
pub(super) fn par_map<T: Sync, R: Send>(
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
                .with_file(&txt, &p.display().to_string())?;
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
    // A folder another user made first (links planted in it) is refused.
    cb_runtime::state_dir::ensure_run_folder(&out)?;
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
    // Every constant amplitude from the same starts, the baseline to beat: walking's always,
    // stepping's under pushes.
    let grid = match (task, pushes) {
        (LearnTask::Walking, _) => Some(SweepGrid::up_to(sweep_max_deg)),
        (LearnTask::Stepping, Some(_)) => Some(SweepGrid::stepping()),
        (LearnTask::Stepping, None) => None,
    };
    let sweep = match grid {
        Some(grid) => sweep_rows(
            task,
            &setup.params,
            setup.overrides.as_deref(),
            pushes,
            seed,
            from..to,
            jobs,
            grid,
        )?,
        None => Vec::new(),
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

/// One experiment of `cb experiment all`.
#[derive(Debug, Clone, Copy)]
pub struct AllExperiment {
    /// Its folder in `--out`.
    pub dir: &'static str,
    /// `stepping` or `walking`.
    pub task: &'static str,
    /// Pushed (`--disturbance pushes`).
    pub disturbed: bool,
    /// Learner settings over the task's defaults (TOML), written to `DIR/<dir>/learner.toml`
    /// and passed as `--learner`; `None`: the task's defaults.
    pub learner: Option<&'static str>,
}

/// The learner settings of the fall-aware walking experiment: KDR fitted to the torso's
/// smallest tilt margin over the next two sections (docs/DECISIONS.md).
pub const FALL_MARGIN_LEARNER: &str = "kdr_target = \"fall_margin\"\n";

/// The experiments `cb experiment all` runs, in this order, each into its own folder of
/// `--out`.
pub const ALL_EXPERIMENTS: [AllExperiment; 5] = [
    AllExperiment {
        dir: "stepping",
        task: "stepping",
        disturbed: false,
        learner: None,
    },
    AllExperiment {
        dir: "walking",
        task: "walking",
        disturbed: false,
        learner: None,
    },
    AllExperiment {
        dir: "walking-pushes",
        task: "walking",
        disturbed: true,
        learner: None,
    },
    AllExperiment {
        dir: "walking-pushes-fall-margin",
        task: "walking",
        disturbed: true,
        learner: Some(FALL_MARGIN_LEARNER),
    },
    AllExperiment {
        dir: "stepping-pushes",
        task: "stepping",
        disturbed: true,
        learner: None,
    },
];

/// `cb experiment all --out DIR`: the stepping experiment, the walking experiment (with its
/// constant sweep), the disturbed walking on the dψ_pitch/dt and on the fall-margin feature,
/// and the pushed stepping experiment, each into its folder of `DIR`, then `DIR/index.md`:
/// every figure beside the paper's and every experiment past it with its question, table and
/// answer, and `DIR/summary.json` with each experiment's wall time. A `--push-impulse`
/// applies to the disturbed walking; pushed stepping has its own pushes (`Pushes::stepping`)
/// and constant.
pub fn all(args: ExperimentArgs) -> Result<()> {
    if args.slice.is_some() || args.params.is_some() || args.launch.is_some() {
        bail!("cb experiment all takes no --runs-from/--runs-to, --params or --launch (each experiment uses its task's own)");
    }
    if args.learner.is_some() {
        bail!("cb experiment all takes no --learner (each experiment uses its own settings)");
    }
    let t0 = Instant::now();
    let out = args.out.clone();
    // A folder another user made first (links planted in it) is refused.
    cb_runtime::state_dir::ensure_run_folder(&out)?;
    let mut walls = serde_json::Map::new();
    for e in ALL_EXPERIMENTS {
        let t = Instant::now();
        let dir = out.join(e.dir);
        let learner = match e.learner {
            Some(toml) => {
                std::fs::create_dir_all(&dir)
                    .with_context(|| format!("creating {}", dir.display()))?;
                let p = dir.join("learner.toml");
                std::fs::write(&p, toml).with_context(|| format!("writing {}", p.display()))?;
                Some(p)
            }
            None => None,
        };
        eprintln!(
            "[experiment all] {}: cb experiment {}{}{}",
            e.dir,
            e.task,
            if e.disturbed {
                " --disturbance pushes"
            } else {
                ""
            },
            match &learner {
                Some(p) => format!(" --learner {}", p.display()),
                None => String::new(),
            }
        );
        let stepping = e.task == "stepping";
        run(ExperimentArgs {
            task: e.task.into(),
            out: dir,
            learner,
            pushes: e.disturbed.then(|| match (stepping, args.pushes) {
                (true, _) => Pushes::stepping(),
                (false, p) => p.unwrap_or_else(Pushes::walking),
            }),
            constant_deg: if stepping {
                STEPPING_DISTURBED_CONSTANT_DEG
            } else {
                args.constant_deg
            },
            ..args.clone()
        })
        .with_context(|| format!("cb experiment all: {}", e.dir))?;
        walls.insert(e.dir.into(), json!(t.elapsed().as_secs_f64()));
    }
    let wall_s = t0.elapsed().as_secs_f64();
    let read = |dir: &str| -> Result<serde_json::Value> {
        let p = out.join(dir).join("summary.json");
        Ok(serde_json::from_slice(
            &std::fs::read(&p).with_context(|| format!("reading {}", p.display()))?,
        )?)
    };
    let summaries = index::Summaries {
        stepping: read("stepping")?,
        walking: read("walking")?,
        walking_pushes: read("walking-pushes")?,
        walking_pushes_fall_margin: read("walking-pushes-fall-margin")?,
        stepping_pushes: read("stepping-pushes")?,
    };
    std::fs::write(
        out.join("index.md"),
        index::index_md(&summaries, wall_s, args.jobs),
    )?;
    write_summary(
        &out,
        &json!({
            "experiments": ALL_EXPERIMENTS.iter().map(|e| e.dir).collect::<Vec<_>>(),
            "wall_s": wall_s,
            "wall_s_each": walls,
            "jobs": args.jobs,
            "runs": args.runs,
            "seed": args.seed,
        }),
    )
}
