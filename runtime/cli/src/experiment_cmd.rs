//! `cb experiment`: the paper's learning experiments and those past it, in one process, as
//! shards, or as a Slurm job array (the work is `cb_group::experiment`'s and `cb_group::slurm`'s;
//! this file checks the arguments and dispatches).

use anyhow::Result;
use std::path::PathBuf;

/// `cb experiment`'s arguments.
#[derive(clap::Args)]
pub struct ExperimentArgs {
    /// `stepping` or `walking`; `all` (stepping, walking with its constant sweep, walking
    /// disturbed by pushes on the dψ_pitch/dt and on the fall-margin feature, and stepping
    /// under lateral pushes, with an index.md of every figure and every experiment past the
    /// paper); or `merge` followed by the shards' folders.
    pub task: String,
    /// With `merge`: the shards' output folders.
    pub shards: Vec<PathBuf>,
    /// `kdr`, `random` or `both`.
    #[arg(long, default_value = "both")]
    pub features: String,
    /// Runs per feature kind.
    #[arg(long, default_value_t = 10)]
    pub runs: usize,
    /// A shard: run indices from this one (with the seeds they get in a whole run)...
    #[arg(long, requires = "runs_to")]
    pub runs_from: Option<usize>,
    /// ...up to, not including, this one (`cb experiment merge` joins the shards).
    #[arg(long, requires = "runs_from")]
    pub runs_to: Option<usize>,
    /// Learning trials per run [default: the task's, 40 stepping, 120 walking: where the
    /// KDR learner plateaus, docs/EXPERIMENTS.md].
    #[arg(long)]
    pub trials: Option<usize>,
    /// Parallel runs.
    #[arg(long, default_value_t = 2)]
    pub jobs: usize,
    /// Seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Servo parameter file (TOML, as `cb-servo --params`) instead of the task's built-in
    /// parameters (e.g. to study another gain or amplitude).
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Learner settings to put over the task's defaults (TOML, any subset of
    /// `cb_learner::LearnerConfig`, e.g. `reward_scale = 500` or `[ac]` `alpha_actor = 0.3`).
    #[arg(long)]
    pub learner: Option<PathBuf>,
    /// The group's launch file, instead of the task's built-in one
    /// (assets/launch/stepping.toml, walking-learning.toml); its servo parameters apply
    /// unless `--params` is given.
    #[arg(long)]
    pub launch: Option<PathBuf>,
    /// Instead of learning, hold every constant amplitude from the learners' evaluation
    /// resets (`--runs` of them): walking's A_walk from 0 to 20° in 1° steps, 30 s each;
    /// stepping's A_step from −3° to 3° in 0.5° steps, 20 sections each (`--sweep-min-deg`,
    /// `--sweep-step-deg`, `--sweep-max-deg`). The baseline a learner must beat.
    #[arg(long)]
    pub sweep_constant: bool,
    /// `pushes` pushes the torso at random times after every reset, in the explorations, the
    /// learning runs and the evaluations (walking: `cb_physics::Pushes::walking`, any
    /// direction; stepping: `Pushes::stepping`, to the side), and runs the constant baseline
    /// and the pushed constant sweep beside the learners; `none` leaves the robot
    /// undisturbed.
    #[arg(long, default_value = "none", value_parser = ["none", "pushes"])]
    pub disturbance: String,
    /// With `--disturbance pushes`: each push's impulse drawn from LO..HI N·s
    /// [default: walking 3,8; stepping `cb_physics::STEPPING_IMPULSE_NS`].
    #[arg(long, value_name = "LO,HI", value_delimiter = ',')]
    pub push_impulse: Option<Vec<f64>>,
    /// With `--disturbance pushes`: the constant baseline's amplitude, degrees [default:
    /// walking 16, the best never-falling constant of the undisturbed sweep; stepping the best
    /// of the pushed sweep, `cb_group::experiment::STEPPING_DISTURBED_CONSTANT_DEG`].
    #[arg(long, allow_negative_numbers = true)]
    pub constant_deg: Option<f64>,
    /// The constant sweep's top amplitude, degrees: walking's experiment and any
    /// `--sweep-constant` [default: walking 20, stepping 3]. A stepping experiment's pushed
    /// sweep always holds −3° to 3° in 0.5° steps, A_step's range.
    #[arg(long)]
    pub sweep_max_deg: Option<u32>,
    /// With `--sweep-constant`: the sweep's lowest amplitude, degrees [default: walking 0,
    /// stepping −3].
    #[arg(long, requires = "sweep_constant", allow_negative_numbers = true)]
    pub sweep_min_deg: Option<f64>,
    /// With `--sweep-constant`: the sweep's spacing, degrees (e.g. 0.25 about the best
    /// constant) [default: walking 1, stepping 0.5].
    #[arg(long, requires = "sweep_constant")]
    pub sweep_step_deg: Option<f64>,
    /// With `--sweep-constant` (walking): the sweep at each of these constant torso gains, log₂
    /// of the factor on the servo's `torso_feedback` (e.g. `-1,-0.5,0,0.5,1`), into
    /// `torso_gain_sweep.csv`/`.png`: the baseline of the torso gain as a second action.
    #[arg(
        long,
        requires = "sweep_constant",
        value_delimiter = ',',
        allow_negative_numbers = true
    )]
    pub torso_gains: Option<Vec<f64>>,
    /// Run the experiment as a Slurm job array, one shard per array task, and a merge job
    /// after them (`sbatch`; prints the job ids; docs/SCALING.md). The `cb` binary and
    /// `--out` must be on a file system every node sees.
    #[arg(long)]
    pub slurm: bool,
    /// With `--slurm`: the partition of both jobs.
    #[arg(long, requires = "slurm")]
    pub partition: Option<String>,
    /// With `--slurm`: at most this many array tasks at once.
    #[arg(long, requires = "slurm")]
    pub array_parallelism: Option<usize>,
    /// With `--slurm`: runs each array task holds.
    #[arg(long, default_value_t = 1, requires = "slurm")]
    pub runs_per_shard: usize,
    /// `--slurm`, but only write OUT/slurm/shards.sbatch and merge.sbatch: submit nothing.
    #[arg(long)]
    pub slurm_script_only: bool,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
}

/// `cb experiment`.
pub fn main(a: ExperimentArgs) -> Result<()> {
    use cb_group::experiment as ex;
    if a.task == "merge" {
        return ex::merge(&a.shards, &a.out);
    }
    if !a.shards.is_empty() {
        anyhow::bail!(
            "cb experiment {}: unexpected folders {:?} (only `merge` takes them)",
            a.task,
            a.shards
        );
    }
    let pushes = pushes(&a)?;
    let stepping = a.task == "stepping";
    if a.sweep_constant {
        let task = match a.task.as_str() {
            "walking" => cb_learner::LearnTask::Walking,
            "stepping" => cb_learner::LearnTask::Stepping,
            t => anyhow::bail!("--sweep-constant: a walking or stepping experiment (got `{t}`)"),
        };
        let params = ex::task_params(task, a.params.as_deref(), a.launch.as_deref())?;
        let base = if stepping {
            ex::SweepGrid::stepping()
        } else {
            ex::SweepGrid::default()
        };
        let grid = ex::SweepGrid {
            min_deg: a.sweep_min_deg.unwrap_or(base.min_deg),
            step_deg: a.sweep_step_deg.unwrap_or(base.step_deg),
            max_deg: a.sweep_max_deg.map_or(base.max_deg, f64::from),
        };
        let overrides = match &a.learner {
            Some(p) => Some(
                std::fs::read_to_string(p)
                    .map_err(|e| anyhow::anyhow!("learner settings {}: {e}", p.display()))?,
            ),
            None => None,
        };
        if let Some(gains) = &a.torso_gains {
            if stepping {
                anyhow::bail!("--torso-gains: a walking sweep (stepping has no torso balance)");
            }
            return ex::sweep_torso_gain(
                &params,
                overrides.as_deref(),
                pushes,
                a.seed,
                a.runs,
                a.jobs,
                grid,
                gains,
                &a.out,
            );
        }
        return ex::sweep_constant(
            task,
            &params,
            overrides.as_deref(),
            pushes,
            a.seed,
            a.runs,
            a.jobs,
            grid,
            &a.out,
        )
        .map(|_| ());
    }
    let slurm = (a.slurm || a.slurm_script_only).then(|| cb_group::slurm::SlurmArgs {
        partition: a.partition.clone(),
        array_parallelism: a.array_parallelism,
        runs_per_shard: a.runs_per_shard,
        script_only: a.slurm_script_only,
    });
    let all = a.task == "all";
    let args = ex::ExperimentArgs {
        task: a.task,
        features: a.features,
        runs: a.runs,
        slice: a.runs_from.zip(a.runs_to),
        trials: a.trials,
        jobs: a.jobs,
        seed: a.seed,
        params: a.params,
        learner: a.learner,
        launch: a.launch,
        pushes,
        constant_deg: a.constant_deg.unwrap_or(if stepping {
            ex::STEPPING_DISTURBED_CONSTANT_DEG
        } else {
            ex::DISTURBED_CONSTANT_DEG
        }),
        sweep_max_deg: a.sweep_max_deg.unwrap_or(ex::SWEEP_MAX_DEG),
        out: a.out,
    };
    match slurm {
        Some(s) => submit(&args, &s),
        None if all => ex::all(args),
        None => ex::run(args),
    }
}

/// The pushes `--disturbance` and `--push-impulse` ask for, checked.
fn pushes(a: &ExperimentArgs) -> Result<Option<cb_sim::Pushes>> {
    let base = if a.task == "stepping" {
        cb_sim::Pushes::stepping()
    } else {
        cb_sim::Pushes::walking()
    };
    let pushes = match (a.disturbance.as_str(), a.push_impulse.as_deref()) {
        ("pushes", Some(&[lo, hi])) => Some(base.with_impulse(lo, hi)),
        ("pushes", Some(_)) => anyhow::bail!("--push-impulse takes two numbers, LO,HI"),
        ("pushes", None) => Some(base),
        (_, Some(_)) => anyhow::bail!("--push-impulse goes with --disturbance pushes"),
        _ => None,
    };
    if a.constant_deg.is_some() && pushes.is_none() {
        anyhow::bail!("--constant-deg goes with --disturbance pushes");
    }
    if let Some(p) = pushes {
        p.validate()?;
    }
    Ok(pushes)
}

/// `--slurm`: the job array of shards and the merge job, written (and submitted).
fn submit(
    args: &cb_group::experiment::ExperimentArgs,
    s: &cb_group::slurm::SlurmArgs,
) -> Result<()> {
    let exe = std::env::current_exe().map_err(|e| anyhow::anyhow!("finding the cb binary: {e}"))?;
    let jobs = cb_group::slurm::submit(args, s, &exe)?;
    println!(
        "wrote {} and {} ({} array tasks)",
        jobs.shards_script.display(),
        jobs.merge_script.display(),
        jobs.tasks
    );
    if let Some((array, merge)) = jobs.ids {
        println!(
            "submitted: shards as job {array}, the merge as job {merge} (after every shard succeeds)"
        );
        // For scripts: the two ids alone on the last line.
        println!("{array} {merge}");
    }
    Ok(())
}
