//! The disturbed experiments' outputs: KDR, random and the constant under the same pushes.

use super::*;

/// A disturbed experiment (walking or stepping under pushes): KDR against random against the
/// constant baseline, through the same explorations, resets and pushes. Writes
/// `disturbed.csv` (a row per run) and `disturbed_learning_curves.png`; returns the summary
/// keys, Welch's p of KDR against random and against the constant among them.
pub(super) fn write_disturbed(
    task: LearnTask,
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
    let walking = task == LearnTask::Walking;
    let mut csv = String::from(if walking {
        "arm,run,final_return,falls_final_trials,falls_all_trials,walk_speed_mps_10_30s,walk_fell_30s\n"
    } else {
        "arm,run,final_return,falls_final_trials,falls_all_trials\n"
    });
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
            if walking {
                csv.push_str(&format!(
                    "{name},{},{f},{fl},{all},{},{}\n",
                    r.run, r.walk_speed_10_30, r.walk_fell
                ));
            } else {
                csv.push_str(&format!("{name},{},{f},{fl},{all}\n", r.run));
            }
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
        if walking {
            keys[format!("disturbed_speed_mps_10_30s_{name}_mean")] = json!(sm);
            keys[format!("disturbed_speed_mps_10_30s_{name}_std")] = json!(ss);
            keys[format!("disturbed_walk_falls_30s_{name}")] =
                json!(runs.iter().filter(|r| r.walk_fell).count());
        }
        finals_of.insert(*name, finals);
        let (pts, band) = curve(runs, trials, |r| &r.returns);
        series.push(Series {
            name: match *name {
                "kdr" => "KDR feature",
                "random" => "random feature",
                _ if walking => "constant A_walk",
                _ => "constant A_step",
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
    if let (Some(a), Some(c)) = (finals_of.get("kdr"), finals_of.get("constant")) {
        keys["disturbed_p_value_kdr_vs_constant"] = json!(crate::stats::welch_p(a, c));
    }
    if let Some(c) = constants.first().and_then(|r| r.constant_deg) {
        keys["disturbed_constant_deg"] = json!(c);
    }
    std::fs::write(out.join("disturbed.csv"), csv)?;
    line_plot(
        &out.join("disturbed_learning_curves.png"),
        &format!(
            "disturbed {}: learning curves under random pushes (mean ± std over runs)",
            if walking { "walking" } else { "stepping" }
        ),
        "trial",
        "return",
        &series,
        None,
    )?;
    Ok(keys)
}
