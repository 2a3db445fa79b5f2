//! What an experiment writes from its results: the summary's figures, the CSVs and the PNGs of every paper figure.

use super::*;

/// The `n` state components with the largest |loading| in a 1-D projection, as
/// "name +0.62" (loading per exploration standard deviation), largest first.
pub(super) fn top_states(b: &[f64], n: usize) -> Vec<String> {
    let mut idx: Vec<usize> = (0..b.len().min(STATE_DIM)).collect();
    idx.sort_by(|&i, &j| b[j].abs().total_cmp(&b[i].abs()));
    idx.iter()
        .take(n)
        .map(|&i| format!("{} {:+.2}", STATE_NAMES[i], b[i]))
        .collect()
}

/// Curves of mean ± std over `runs` of the per-trial series `pick` (the returns, or the
/// mean amplitudes).
pub(super) fn curve(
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
pub(super) fn final_return(r: &RunResult) -> f64 {
    let k = final_window(r.returns.len());
    let tail = &r.returns[r.returns.len().saturating_sub(k)..];
    tail.iter().sum::<f64>() / tail.len().max(1) as f64
}

/// The trials a final return averages over, of `n`: the last 10% (at least 3, at most `n`).
pub(super) fn final_window(n: usize) -> usize {
    (n / 10).max(3).min(n.max(1))
}

/// The figures, CSVs and `summary.json` of an experiment's (or a merge's) runs, into `out`.
pub(super) fn write_outputs(shard: &Shard, out: &Path) -> Result<()> {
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
        write_fig6(show, out)?;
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
        let title = format!(
            "Fig. 9: the learned walk ({:?} run {}), every {SNAPSHOT_EVERY_STEPS} steps over {:.0} s; dashed: the start",
            show.features,
            show.run,
            show.walk_snapshots.last().map_or(0.0, |p| p.time_s)
        );
        write_strip(
            out,
            "fig9_walk",
            &title,
            &show.walk_snapshots,
            crate::plots::walk_strip,
        )?;
    }
    if !shard.sweep.is_empty() {
        merge_keys(
            &mut summary,
            write_sweep(&shard.sweep, out, shard.pushes.is_some())?,
        );
    }
    if let Some(p) = shard.pushes {
        summary["pushes"] = pushes_json(p);
        merge_keys(
            &mut summary,
            write_disturbed(task, results, &constants, trials, out)?,
        );
    }
    write_summary(out, &summary)
}

/// Fig. 6, the learned stepping: the pose at each of the last [`FIG6_SECTIONS`] sections of
/// the shown run's evaluation, as `fig6_step.csv` (one row per snapshot) and a frontal strip
/// `fig6_step.png`.
fn write_fig6(show: &RunResult, out: &Path) -> Result<()> {
    let snaps = &show.step_snapshots[show.step_snapshots.len().saturating_sub(FIG6_SECTIONS)..];
    if snaps.is_empty() {
        return Ok(());
    }
    let title = format!(
        "Fig. 6: the learned stepping ({:?} run {}), the pose at each section, {:.1}–{:.1} s; seen from the front",
        show.features,
        show.run,
        snaps[0].time_s,
        snaps[snaps.len() - 1].time_s
    );
    write_strip(out, "fig6_step", &title, snaps, crate::plots::step_strip)
}

/// A strip figure of snapshots: `STEM.csv` (their poses) and, when there are any, `STEM.png`
/// drawn by `draw` with `title` (lower-cased) from the model's URDF.
fn write_strip(
    out: &Path,
    stem: &str,
    title: &str,
    snaps: &[Snapshot],
    draw: fn(&Path, &str, &str, &[SensorState]) -> Result<()>,
) -> Result<()> {
    write_snapshots(&out.join(format!("{stem}.csv")), snaps)?;
    let states: Vec<SensorState> = snaps.iter().map(Snapshot::state).collect();
    if states.is_empty() {
        return Ok(());
    }
    draw(
        &out.join(format!("{stem}.png")),
        &title.to_lowercase(),
        cb_logger::DEFAULT_URDF,
        &states,
    )
}

/// Snapshots as CSV: robot time, base pose and joint angles (rad, m), one row each.
fn write_snapshots(path: &Path, snaps: &[Snapshot]) -> Result<()> {
    let mut c = String::from("time_s,base_x,base_y,base_z,roll,pitch,yaw");
    for n in cb_shm_types::JOINT_NAMES {
        c.push_str(&format!(",{n}"));
    }
    c.push('\n');
    for p in snaps {
        c.push_str(&format!("{}", p.time_s));
        for v in p.base_pos.iter().chain(&p.base_rpy).chain(&p.joint_pos) {
            c.push_str(&format!(",{v}"));
        }
        c.push('\n');
    }
    Ok(std::fs::write(path, c)?)
}
