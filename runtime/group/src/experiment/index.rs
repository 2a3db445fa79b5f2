//! `index.md` of `cb experiment all`: every figure, with the paper's claim and ours.

/// `index.md` of `cb experiment all`: each of the paper's figures beside ours.
pub(super) fn index_md(
    st: &serde_json::Value,
    wk: &serde_json::Value,
    ds: &serde_json::Value,
    sp: &serde_json::Value,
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
            "[stepping/fig6_step.png](stepping/fig6_step.png)".into(),
            format!("the pose at each of the last {} sections of the first KDR run's evaluation, from the front", crate::experiment::FIG6_SECTIONS),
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
        (
            "–".into(),
            "(beyond the paper) stepping under lateral pushes: does a policy that reads ψ_roll beat random and the best constant A_step?",
            "[stepping-pushes/disturbed_learning_curves.png](stepping-pushes/disturbed_learning_curves.png), [stepping-pushes/constant_sweep.png](stepping-pushes/constant_sweep.png)".into(),
            format!(
                "final return KDR {}, random {}, constant {}° {}; falls in the final trials {} / {} / {}; Welch p KDR vs random {}, vs constant {}",
                pm(sp, "disturbed_final_return_kdr"),
                pm(sp, "disturbed_final_return_random"),
                n(&sp["disturbed_constant_deg"]),
                pm(sp, "disturbed_final_return_constant"),
                sp["disturbed_falls_kdr"],
                sp["disturbed_falls_random"],
                sp["disturbed_falls_constant"],
                n(&sp["disturbed_p_value_kdr_vs_random"]),
                n(&sp["disturbed_p_value_kdr_vs_constant"])
            ),
        ),
    ];
    for (fig, claim, ours, nums) in rows {
        s.push_str(&format!("| {fig} | {claim} | {ours} | {nums} |\n"));
    }
    s
}
