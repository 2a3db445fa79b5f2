//! The constant sweep over the torso gain (`cb experiment walking --sweep-constant
//! --torso-gains G,…`): every constant A_walk of the grid at each constant factor 2^G on the
//! servo's torso balance gains, from the learners' resets. The baseline of the torso gain as
//! a second action (`LearnerConfig::torso_gain`), past the paper's controller.

use super::*;

/// `cb experiment walking --sweep-constant --torso-gains G,…`: [`sweep_rows`] of the grid at
/// each gain, log₂ `G` of the factor on `params.torso_feedback`. Writes `torso_gain_sweep.csv`
/// (one row per gain and amplitude), `torso_gain_sweep.png` (falls against A_walk, one line
/// per gain) and `summary.json` into `out`.
#[allow(clippy::too_many_arguments)]
pub fn sweep_torso_gain(
    params: &ServoParams,
    overrides: Option<&str>,
    pushes: Option<Pushes>,
    seed: u64,
    runs: usize,
    jobs: usize,
    grid: SweepGrid,
    gains_log2: &[f64],
    out: &Path,
) -> Result<()> {
    let t0 = Instant::now();
    if gains_log2.is_empty() || gains_log2.iter().any(|g| !g.is_finite()) {
        bail!("--torso-gains takes finite log₂ factors, e.g. -1,0,1");
    }
    grid.amplitudes()?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let mut csv = String::from(
        "torso_gain_log2,torso_gain_factor,amplitude_deg,speed_mps_10_30s_mean,speed_mps_10_30s_std,falls,walks\n",
    );
    let mut lines = Vec::new();
    let mut best = Vec::new();
    for &g in gains_log2 {
        let mut p = params.clone();
        let k = g.exp2();
        p.torso_feedback = [k * params.torso_feedback[0], k * params.torso_feedback[1]];
        eprintln!("[torso gain sweep] factor 2^{g} = {k:.3}");
        let rows = sweep_rows(
            LearnTask::Walking,
            &p,
            overrides,
            pushes,
            seed,
            0..runs,
            jobs,
            grid,
        )?;
        for r in &rows {
            let (m, sd) = mean_std(&r.speed_10_30);
            csv.push_str(&format!(
                "{g},{k},{},{m},{sd},{},{}\n",
                r.amplitude_deg,
                r.falls,
                r.speed_10_30.len()
            ));
        }
        let b = best_constant(&rows);
        best.push(json!({
            "torso_gain_log2": g,
            "falls": rows.iter().map(|r| r.falls).collect::<Vec<_>>(),
            "best_never_falling_deg": b.map(|b| b.amplitude_deg),
            "best_never_falling_speed_mps_10_30s": b.map(|b| mean_std(&b.speed_10_30).0),
        }));
        lines.push((
            format!("factor 2^{g}"),
            rows.iter()
                .map(|r| (r.amplitude_deg, r.falls as f64))
                .collect::<Vec<_>>(),
        ));
    }
    std::fs::write(out.join("torso_gain_sweep.csv"), csv)?;
    let palette = [
        BLUE,
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RED,
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(127, 127, 127),
    ];
    let series: Vec<Series> = lines
        .iter()
        .enumerate()
        .map(|(i, (name, pts))| Series {
            name,
            points: pts.clone(),
            band: None,
            color: palette[i % palette.len()],
            scatter: false,
        })
        .collect();
    line_plot(
        &out.join("torso_gain_sweep.png"),
        &format!(
            "constant A_walk at constant torso gains, {runs} starts each{}: falls",
            if pushes.is_some() { ", pushed" } else { "" }
        ),
        "A_walk (deg)",
        &format!("falls of {runs}"),
        &series,
        None,
    )?;
    write_summary(
        out,
        &json!({
            "task": "walking",
            "sweep": "constant A_walk at constant torso gains",
            "sweep_grid_deg": [grid.min_deg, grid.step_deg, grid.max_deg],
            "servo_torso_feedback": params.torso_feedback,
            "gains": best,
            "pushes": pushes.map(pushes_json),
            "seed": seed,
            "walks_per_point": runs,
            "wall_s": t0.elapsed().as_secs_f64(),
        }),
    )
}
