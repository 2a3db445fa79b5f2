//! The constant sweep: every constant amplitude from the learners' resets, the baseline a learner has to beat (`--sweep-constant`).

use super::*;

/// Robot time of each walk of the constant sweep, s (chosen here: 30 s, so that 10–30 s is past
/// the 4 s of stepping in place and the 6 s ramp of A_walk).
pub const SWEEP_WALK_S: f64 = 30.0;

/// The window of the sweep's steady speed, s from the reset.
pub const SWEEP_WINDOW_S: (f64, f64) = (10.0, 30.0);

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
    /// Stepping: the return of each start's [`EVAL_SECTIONS`] sections, counted as a
    /// learning trial's (eqs. 10–11, −1 at a fall); the speeds are then empty.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub returns: Vec<f64>,
}

impl SweepRow {
    /// The starts this amplitude was held from.
    pub fn starts(&self) -> usize {
        self.fell.len().max(self.speed_10_30.len())
    }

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

    /// Stepping's sweep: A_step over its range, −3° to 3° in 0.5° steps.
    pub fn stepping() -> Self {
        Self {
            min_deg: -3.0,
            step_deg: 0.5,
            max_deg: 3.0,
        }
    }

    /// The amplitudes, degrees, lowest first; refused unless `min ≤ max`, the step is
    /// positive and there are at most 1 000 of them.
    pub fn amplitudes(&self) -> Result<Vec<f64>> {
        let Self {
            min_deg,
            step_deg,
            max_deg,
        } = *self;
        let ok = [min_deg, step_deg, max_deg].iter().all(|v| v.is_finite())
            && min_deg <= max_deg
            && step_deg > 0.0;
        if !ok {
            anyhow::bail!("the constant sweep needs min ≤ max and a positive step (got {min_deg}:{step_deg}:{max_deg}°)");
        }
        // A hair of tolerance so that 15 + 12·0.25 reaches 18.
        let n = ((max_deg - min_deg) / step_deg + 1e-9).floor() as usize + 1;
        if n > 1000 {
            anyhow::bail!("the constant sweep would walk {n} amplitudes; at most 1000");
        }
        Ok((0..n).map(|i| min_deg + i as f64 * step_deg).collect())
    }
}

/// The constant sweep's walks: every constant amplitude of `grid` (the servo's amplitude range
/// widened to it), each held from the resets of the learners' evaluations of runs `runs`
/// (group seeds `seed + r`, the same perturbed starts as their Fig. 9 walks), pushed by
/// `pushes` if given: walking for [`SWEEP_WALK_S`], stepping for [`EVAL_SECTIONS`] sections,
/// scored with the learner settings `overrides` (TOML over the task's defaults) put over them.
#[allow(clippy::too_many_arguments)]
pub fn sweep_rows(
    task: LearnTask,
    params: &ServoParams,
    overrides: Option<&str>,
    pushes: Option<Pushes>,
    seed: u64,
    runs: std::ops::Range<usize>,
    jobs: usize,
    grid: SweepGrid,
) -> Result<Vec<SweepRow>> {
    let amplitudes = grid.amplitudes()?;
    // The servo clamps a policy's A_walk to its range (0–16° for walking): widened here to the
    // sweep's top, or the amplitudes above it would all walk as its top.
    let params = &sweep_params(task, params, grid);
    if task == LearnTask::Walking && grid.min_deg < 0.0 {
        anyhow::bail!(
            "a walking sweep starts at 0° or above (got {}°)",
            grid.min_deg
        );
    }
    let mut cfg = cb_learner::LearnerConfig::new(task, FeatureKind::Random, 0);
    if let Some(o) = overrides {
        cfg = cfg.with_overrides(o)?;
    }
    let scorer = cb_learner::Learner::new(cfg);
    let cases: Vec<(usize, usize)> = (0..amplitudes.len())
        .flat_map(|a| runs.clone().map(move |r| (a, r)))
        .collect();
    let bar = ProgressBar::with_draw_target(Some(cases.len() as u64), ProgressDrawTarget::stderr());
    let walks = par_map(
        &cases,
        jobs,
        |&(a, r)| format!("constant {}° from the reset of run {r}", amplitudes[a]),
        |&(a, r)| {
            let seed = eval_seed(seed.wrapping_add(r as u64));
            let u = Policy::Constant(amplitudes[a]);
            let walk = if task == LearnTask::Stepping {
                let (sections, _, fell, _) =
                    evaluate(task, params, pushes, seed, EVAL_SECTIONS, EVAL_LIMIT_S, u)?;
                // A trial's return: every section's reward but the first's (it belongs to no
                // action) unless it is a fall, −1 at a fall.
                let ret = sections
                    .iter()
                    .enumerate()
                    .filter(|(i, s)| *i > 0 || s.fallen != 0)
                    .map(|(_, s)| scorer.reward(s))
                    .sum();
                (0.0, 0.0, fell, Some(ret))
            } else {
                let (_, trace, fell, _) =
                    evaluate(task, params, pushes, seed, usize::MAX, SWEEP_WALK_S, u)?;
                (
                    window_speed(&trace),
                    x_at(&trace, WALK_EVAL_S) / WALK_EVAL_S,
                    fell,
                    None,
                )
            };
            bar.inc(1);
            Ok(walk)
        },
    )?;
    bar.finish_and_clear();
    Ok((0..amplitudes.len())
        .map(|a| {
            let of_a: Vec<&(f64, f64, bool, Option<f64>)> = cases
                .iter()
                .zip(&walks)
                .filter(|((ca, _), _)| *ca == a)
                .map(|(_, w)| w)
                .collect();
            // Stepping's holds have a return instead of speeds.
            let walks = || of_a.iter().filter(|w| w.3.is_none());
            SweepRow {
                amplitude_deg: amplitudes[a],
                speed_10_30: walks().map(|w| w.0).collect(),
                speed_first_20: walks().map(|w| w.1).collect(),
                falls: of_a.iter().filter(|w| w.2).count(),
                fell: of_a.iter().map(|w| w.2).collect(),
                returns: of_a.iter().filter_map(|w| w.3).collect(),
            }
        })
        .collect())
}

/// The servo parameters of a `task` sweep over `grid`: walking's A_walk range widened to
/// its top, stepping's A_step range to the whole grid.
pub(super) fn sweep_params(task: LearnTask, params: &ServoParams, grid: SweepGrid) -> ServoParams {
    let mut params = params.clone();
    match task {
        LearnTask::Walking => {
            params.a_walk_range_deg[1] = params.a_walk_range_deg[1].max(grid.max_deg);
        }
        LearnTask::Stepping => {
            let [lo, hi] = params.a_step_range_deg;
            params.a_step_range_deg = [lo.min(grid.min_deg), hi.max(grid.max_deg)];
        }
    }
    params
}

/// The best constant amplitude of a sweep: walking's fastest over 10–30 s of those that never
/// fell; stepping's of the highest mean return (its falls counted in it).
pub(super) fn best_constant(rows: &[SweepRow]) -> Option<&SweepRow> {
    if rows.iter().any(|r| !r.returns.is_empty()) {
        return rows
            .iter()
            .max_by(|a, b| mean_std(&a.returns).0.total_cmp(&mean_std(&b.returns).0));
    }
    rows.iter().filter(|r| r.falls == 0).max_by(|a, b| {
        mean_std(&a.speed_10_30)
            .0
            .total_cmp(&mean_std(&b.speed_10_30).0)
    })
}

/// Writes a sweep's `constant_sweep.csv` and `constant_sweep.png` into `out`; returns its
/// summary keys (`best_constant_deg`, `best_constant_speed_mps_10_30s`, ...).
pub(super) fn write_sweep(
    rows: &[SweepRow],
    out: &Path,
    pushed: bool,
) -> Result<serde_json::Value> {
    if rows.iter().any(|r| !r.returns.is_empty()) {
        return write_stepping_sweep(rows, out, pushed);
    }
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
            with_a_fall(rows, |r| &r.speed_10_30),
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

/// The amplitudes of `rows` with a fall, at the mean of what `of` picks: red points.
fn with_a_fall(rows: &[SweepRow], of: fn(&SweepRow) -> &Vec<f64>) -> Series<'static> {
    Series {
        name: "an amplitude with a fall",
        points: rows
            .iter()
            .filter(|r| r.falls > 0)
            .map(|r| (r.amplitude_deg, mean_std(of(r)).0))
            .collect(),
        band: None,
        color: RGBColor(200, 30, 30),
        scatter: true,
    }
}

/// [`write_sweep`] of stepping: the return and the falls of each constant A_step.
fn write_stepping_sweep(rows: &[SweepRow], out: &Path, pushed: bool) -> Result<serde_json::Value> {
    let mut csv = String::from("amplitude_deg,return_mean,return_std,falls,starts\n");
    for r in rows {
        let (m, sd) = mean_std(&r.returns);
        csv.push_str(&format!(
            "{},{m},{sd},{},{}\n",
            r.amplitude_deg,
            r.falls,
            r.starts()
        ));
    }
    std::fs::write(out.join("constant_sweep.csv"), csv)?;
    let best = best_constant(rows);
    let starts = rows.first().map_or(0, SweepRow::starts);
    line_plot(
        &out.join("constant_sweep.png"),
        &format!(
            "constant A_step, {starts} perturbed starts each{}: return of {EVAL_SECTIONS} sections; best: {}",
            if pushed { ", pushed" } else { "" },
            best.map_or("none".to_string(), |b| format!("{}°", b.amplitude_deg))
        ),
        "A_step (deg)",
        "return",
        &[
            Series {
                name: "return, mean ± std",
                points: rows
                    .iter()
                    .map(|r| (r.amplitude_deg, mean_std(&r.returns).0))
                    .collect(),
                band: Some(rows.iter().map(|r| mean_std(&r.returns).1).collect()),
                color: BLUE,
                scatter: false,
            },
            with_a_fall(rows, |r| &r.returns),
        ],
        None,
    )?;
    Ok(json!({
        "sweep_amplitudes_deg": rows.iter().map(|r| r.amplitude_deg).collect::<Vec<_>>(),
        "sweep_starts_per_amplitude": starts,
        "sweep_sections": EVAL_SECTIONS,
        "sweep_return_mean": rows.iter().map(|r| mean_std(&r.returns).0).collect::<Vec<_>>(),
        "sweep_return_std": rows.iter().map(|r| mean_std(&r.returns).1).collect::<Vec<_>>(),
        "sweep_falls": rows.iter().map(|r| r.falls).collect::<Vec<_>>(),
        "best_constant_deg": best.map(|b| b.amplitude_deg),
        "best_constant_return": best.map(|b| mean_std(&b.returns).0),
        "best_constant_falls": best.map(|b| b.falls),
    }))
}

/// `cb experiment walking --sweep-constant`: the constant sweep alone ([`sweep_rows`] over
/// runs `0..runs`). Writes `constant_sweep.csv`, `constant_sweep.png` and `summary.json` into
/// `out`: the best amplitude that never fell is the baseline a learned walk must beat.
#[allow(clippy::too_many_arguments)]
pub fn sweep_constant(
    task: LearnTask,
    params: &ServoParams,
    overrides: Option<&str>,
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
    let rows = sweep_rows(task, params, overrides, pushes, seed, 0..runs, jobs, grid)?;
    let swept = sweep_params(task, params, grid);
    let mut summary = if task == LearnTask::Stepping {
        json!({
            "task": "stepping",
            "sweep": "constant A_step",
            "sweep_grid_deg": [grid.min_deg, grid.step_deg, grid.max_deg],
            "servo_a_step_range_deg": swept.a_step_range_deg,
        })
    } else {
        json!({
            "task": "walking",
            "sweep": "constant A_walk",
            "sweep_grid_deg": [grid.min_deg, grid.step_deg, grid.max_deg],
            "servo_a_walk_range_deg": swept.a_walk_range_deg,
        })
    };
    merge_keys(
        &mut summary,
        json!({
            "pushes": pushes.map(pushes_json),
            "seed": seed,
        }),
    );
    merge_keys(&mut summary, write_sweep(&rows, out, pushes.is_some())?);
    summary["wall_s"] = json!(t0.elapsed().as_secs_f64());
    write_summary(out, &summary)?;
    Ok(rows)
}
