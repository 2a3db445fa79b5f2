//! `index.md` of `cb experiment all`: every figure, with the paper's claim and ours, and
//! every experiment past the paper with its question, its table and its answer.

use serde_json::Value;

/// The `summary.json` of each experiment of `cb experiment all`.
pub(super) struct Summaries {
    pub stepping: Value,
    pub walking: Value,
    pub walking_pushes: Value,
    pub walking_pushes_fall_margin: Value,
    pub stepping_pushes: Value,
}

/// A number as the index prints it: an integer plainly, else three decimals; "–" if absent.
fn n(v: &Value) -> String {
    match v.as_f64() {
        Some(x) if x.fract() == 0.0 && x.abs() < 1e6 => format!("{x:.0}"),
        Some(x) => format!("{x:.3}"),
        None => "–".to_string(),
    }
}

/// `KEY_mean ± KEY_std` of `v`.
fn pm(v: &Value, k: &str) -> String {
    format!(
        "{} ± {}",
        n(&v[format!("{k}_mean")]),
        n(&v[format!("{k}_std")])
    )
}

/// The significance level the answers use (chosen here, the usual 5 %).
const ALPHA: f64 = 0.05;

/// The answer to "is KDR ahead of `other` on the final return?" in a disturbed summary:
/// ahead or behind, and whether Welch's p (`p_key`) is below [`ALPHA`].
fn kdr_against(v: &Value, other: &str, p_key: &str) -> String {
    let k = v["disturbed_final_return_kdr_mean"].as_f64();
    let o = v[format!("disturbed_final_return_{other}_mean")].as_f64();
    let (Some(k), Some(o)) = (k, o) else {
        return format!("KDR against {other}: not in the summary");
    };
    let how = if k > o {
        "ahead of"
    } else if k < o {
        "behind"
    } else {
        "level with"
    };
    let by = if k == o {
        String::new()
    } else {
        format!(" by {:.3}", (k - o).abs())
    };
    let test = match v[p_key].as_f64() {
        Some(p) if p < ALPHA => format!("p = {p:.3}, significant at 5 %"),
        Some(p) => format!("p = {p:.3}, not significant at 5 %"),
        // Welch's test needs two runs an arm.
        None => "no p-value".to_string(),
    };
    format!("KDR is {how} {other}{by} ({test})")
}

/// A disturbed experiment's section: its question, the table of its three arms, its answer.
fn disturbed_section(
    s: &mut String,
    title: &str,
    dir: &str,
    question: &str,
    v: &Value,
    speed: bool,
) {
    s.push_str(&format!("\n## {title}\n\n**Question.** {question}\n\n"));
    s.push_str(&format!(
        "Figures: [{dir}/disturbed_learning_curves.png]({dir}/disturbed_learning_curves.png), \
         [{dir}/constant_sweep.png]({dir}/constant_sweep.png); per-run rows in \
         `{dir}/disturbed.csv`.\n\n"
    ));
    s.push_str(&format!(
        "| {} runs each | final return (last {} trials) | falls in the last trials, all runs | falls, all trials |{}\n|---|---|---|---|{}\n",
        n(&v["runs_kdr"]),
        n(&v["disturbed_final_trials"]),
        if speed { " speed 10–30 s, m/s |" } else { "" },
        if speed { "---|" } else { "" },
    ));
    for (arm, name) in [
        ("kdr", "KDR".to_string()),
        ("random", "random".to_string()),
        (
            "constant",
            format!("constant {}°", n(&v["disturbed_constant_deg"])),
        ),
    ] {
        s.push_str(&format!(
            "| {name} | {} | {} | {} |{}\n",
            pm(v, &format!("disturbed_final_return_{arm}")),
            n(&v[format!("disturbed_falls_{arm}")]),
            n(&v[format!("disturbed_falls_all_trials_{arm}")]),
            if speed {
                format!(" {} |", pm(v, &format!("disturbed_speed_mps_10_30s_{arm}")))
            } else {
                String::new()
            },
        ));
    }
    let fk = v["disturbed_falls_kdr"].as_f64();
    let fewer = |o: &str| match (fk, v[format!("disturbed_falls_{o}")].as_f64()) {
        (Some(k), Some(x)) if k < x => {
            format!("KDR fell less than {o} in the last trials ({k:.0} against {x:.0})")
        }
        (Some(k), Some(x)) => {
            format!("KDR did not fall less than {o} in the last trials ({k:.0} against {x:.0})")
        }
        _ => format!("falls against {o}: not in the summary"),
    };
    s.push_str(&format!(
        "\n**Answer.** {}; {}. {}; {}.\n",
        kdr_against(v, "random", "disturbed_p_value_kdr_vs_random"),
        kdr_against(v, "constant", "disturbed_p_value_kdr_vs_constant"),
        fewer("random"),
        fewer("constant"),
    ));
}

/// `index.md` of `cb experiment all`: each of the paper's figures beside ours, then the
/// experiments past the paper.
pub(super) fn index_md(all: &Summaries, wall_s: f64, jobs: usize) -> String {
    let (st, wk) = (&all.stepping, &all.walking);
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
    ];
    for (fig, claim, ours, nums) in rows {
        s.push_str(&format!("| {fig} | {claim} | {ours} | {nums} |\n"));
    }
    s.push_str(
        "\n# Past the paper\n\nEach experiment below runs KDR, random and a constant \
        amplitude on the same explorations, resets and pushes; p is Welch's t-test of the final \
        returns. docs/EXPERIMENTS.md discusses them.\n",
    );
    disturbed_section(
        &mut s,
        "Walking under random pushes (KDR on dψ_pitch/dt, the paper's target)",
        "walking-pushes",
        "under pushes at any phase of the gait, does a learner on a feature of the state beat a random feature and the constant A_walk of 16° (the undisturbed sweep's best)?",
        &all.walking_pushes,
        true,
    );
    disturbed_section(
        &mut s,
        "Walking under random pushes, KDR fitted to the fall margin",
        "walking-pushes-fall-margin",
        "with KDR fitted to how close the next two sections come to a fall (`kdr_target = \"fall_margin\"`), does the KDR learner beat random and the constant?",
        &all.walking_pushes_fall_margin,
        true,
    );
    disturbed_section(
        &mut s,
        "Stepping under lateral pushes",
        "stepping-pushes",
        "with the roll at the section spread by lateral pushes, does a policy that reads ψ_roll beat random and the best constant A_step of the pushed sweep?",
        &all.stepping_pushes,
        false,
    );
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn the_answer_follows_the_numbers() {
        let v = json!({
            "disturbed_final_return_kdr_mean": 0.5,
            "disturbed_final_return_random_mean": 0.2,
            "disturbed_final_return_constant_mean": 0.6,
            "disturbed_p_value_kdr_vs_random": 0.01,
            "disturbed_p_value_kdr_vs_constant": 0.3,
            "disturbed_falls_kdr": 1,
            "disturbed_falls_random": 4,
            "disturbed_falls_constant": 1,
        });
        let a = kdr_against(&v, "random", "disturbed_p_value_kdr_vs_random");
        assert!(a.starts_with("KDR is ahead of random by 0.300"), "{a}");
        assert!(
            a.ends_with("significant at 5 %)") && !a.contains("not"),
            "{a}"
        );
        let c = kdr_against(&v, "constant", "disturbed_p_value_kdr_vs_constant");
        assert!(c.starts_with("KDR is behind constant by 0.100"), "{c}");
        assert!(c.contains("not significant"), "{c}");
        let mut s = String::new();
        disturbed_section(&mut s, "T", "d", "Q?", &v, false);
        assert!(
            s.contains("KDR fell less than random in the last trials (1 against 4)"),
            "{s}"
        );
        assert!(s.contains("KDR did not fall less than constant"), "{s}");
        // One run an arm: no p-value, and the answer says so.
        let mut one = v.clone();
        one["disturbed_p_value_kdr_vs_random"] = serde_json::Value::Null;
        let a = kdr_against(&one, "random", "disturbed_p_value_kdr_vs_random");
        assert!(a.ends_with("(no p-value)"), "{a}");
        // A summary without the keys says so rather than guessing.
        let none = kdr_against(&json!({}), "random", "p");
        assert!(none.contains("not in the summary"), "{none}");
    }
}
