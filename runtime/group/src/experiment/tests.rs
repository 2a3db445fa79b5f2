//! Unit tests of the experiment's pieces.

use super::*;

#[test]
fn a_sweep_grid_lists_its_amplitudes_and_refuses_an_empty_or_endless_one() {
    assert_eq!(
        SweepGrid::up_to(2).amplitudes().unwrap(),
        vec![0.0, 1.0, 2.0]
    );
    let fine = SweepGrid {
        min_deg: 15.0,
        step_deg: 0.25,
        max_deg: 18.0,
    };
    let a = fine.amplitudes().unwrap();
    assert_eq!(a.len(), 13);
    assert_eq!((a[0], a[2], a[12]), (15.0, 15.5, 18.0));
    assert_eq!(SweepGrid::default().amplitudes().unwrap().len(), 21);
    // Stepping's A_step runs below 0: −3° to 3° in 0.5° steps.
    let step = SweepGrid::stepping().amplitudes().unwrap();
    assert_eq!(
        (step.len(), step[0], step[6], step[12]),
        (13, -3.0, 0.0, 3.0)
    );
    // The standing speed leaves out the walks that fell, and is none when all did.
    let row = SweepRow {
        amplitude_deg: 17.0,
        speed_10_30: vec![0.31, 0.05, 0.29],
        speed_first_20: vec![0.2; 3],
        falls: 1,
        fell: vec![false, true, false],
        returns: Vec::new(),
    };
    assert!((row.standing_speed_10_30().unwrap() - 0.30).abs() < 1e-12);
    let all_fell = SweepRow {
        fell: vec![true; 3],
        ..row.clone()
    };
    assert_eq!(all_fell.standing_speed_10_30(), None);
    let old_shard = SweepRow {
        fell: Vec::new(),
        ..row
    };
    assert_eq!(old_shard.standing_speed_10_30(), None);
    for bad in [
        SweepGrid {
            step_deg: 0.0,
            ..fine
        },
        SweepGrid {
            min_deg: 19.0,
            ..fine
        },
        SweepGrid {
            step_deg: f64::NAN,
            ..fine
        },
        SweepGrid {
            step_deg: 1e-4,
            ..fine
        },
    ] {
        assert!(bad.amplitudes().is_err(), "{bad:?}");
    }
}

#[test]
fn the_constant_sweep_walks_each_amplitude_from_the_same_starts_and_names_the_best() {
    let dir = std::env::temp_dir().join(format!("cb-sweep-{}", std::process::id()));
    let rows = sweep_constant(
        LearnTask::Walking,
        &default_params(LearnTask::Walking),
        None,
        None,
        1,
        1,
        2,
        SweepGrid::up_to(1),
        &dir,
    )
    .unwrap();
    assert_eq!(rows.len(), 2);
    // A wider step walks faster (0.037 against 0.056 m/s measured), and neither falls.
    assert!(rows[1].speed_10_30[0] > rows[0].speed_10_30[0], "{rows:?}");
    assert_eq!(rows[0].falls + rows[1].falls, 0);
    assert_eq!(rows[1].fell, vec![false]);
    assert_eq!(rows[1].standing_speed_10_30(), Some(rows[1].speed_10_30[0]));
    let s: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(s["best_constant_deg"], 1.0);
    let csv = std::fs::read_to_string(dir.join("constant_sweep.csv")).unwrap();
    assert_eq!(csv.lines().count(), 3);
    assert!(dir.join("constant_sweep.png").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_step_is_a_foot_taking_load_and_fig9_draws_the_model_at_each_snapshot() {
    let mut feet = Steps::default();
    // Standing; the right foot flickers off for 20 ms (no step), then swings 0.4 s and
    // lands; the left swings and lands: two steps.
    let loads = [
        (0.0, [400.0, 400.0]),
        (0.10, [0.0, 800.0]),
        (0.12, [400.0, 400.0]),
        (0.20, [0.0, 800.0]),
        (0.60, [300.0, 500.0]),
        (0.70, [800.0, 0.0]),
        (1.10, [400.0, 400.0]),
    ];
    let steps: u64 = loads.iter().map(|(t, f)| feet.touchdowns(*t, *f)).sum();
    assert_eq!(steps, 2);
    let mut a = Snapshot::default();
    a.base_pos = [0.0, 0.0, 0.86];
    let mut b = a;
    b.base_pos[0] = 0.4;
    b.joint_pos[2] = 0.5;
    let dir = std::env::temp_dir().join(format!("cb-fig9-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join("fig9.png");
    crate::plots::walk_strip(&p, "test", cb_logger::DEFAULT_URDF, &[a.state(), b.state()]).unwrap();
    assert!(std::fs::metadata(&p).unwrap().len() > 1000);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_policy_slope_is_the_least_squares_fit_of_its_points() {
    // y = −0.3·x + 1 with symmetric noise of ±0.1 about it: the fit recovers −0.3.
    let v: Vec<(f64, f64)> = (0..40)
        .map(|k| {
            let x = 2.0 + 0.15 * k as f64;
            (x, -0.3 * x + 1.0 + if k % 2 == 0 { 0.1 } else { -0.1 })
        })
        .collect();
    assert!((slope(&v) + 0.3).abs() < 0.01, "{}", slope(&v));
    // A policy that ignores the state has slope 0; so does a single state.
    let flat: Vec<(f64, f64)> = (0..10).map(|k| (k as f64, -1.2)).collect();
    assert_eq!(slope(&flat), 0.0);
    assert_eq!(slope(&[(4.0, -1.0), (4.0, -2.0)]), 0.0);
}

#[test]
fn a_walk_that_falls_counts_its_distance_over_the_whole_20_s() {
    let upright: Vec<(f64, f64)> = (0..200)
        .map(|k| (k as f64 * 0.1, k as f64 * 0.01))
        .collect();
    assert!((walk_speed(&upright) - 1.99 / 20.0).abs() < 1e-12);
    // Fell at 12 s, 1.5 m out: 1.5 m over 20 s, not over 12 s.
    let fell = vec![(0.0, 0.0), (6.0, 0.6), (12.0, 1.5)];
    assert!((walk_speed(&fell) - 0.075).abs() < 1e-12);
    assert_eq!(walk_speed(&[]), 0.0);
}

#[test]
fn a_stepping_evaluation_keeps_the_state_at_each_section_for_fig6() {
    let (sections, _, _, snaps) = evaluate(
        LearnTask::Stepping,
        &default_params(LearnTask::Stepping),
        None,
        eval_seed(1),
        6,
        EVAL_LIMIT_S,
        Policy::Nominal,
    )
    .unwrap();
    assert_eq!(sections.len(), 6);
    // One per section but the last, which ends the evaluation before the trace is stepped.
    assert_eq!(snaps.len(), 5, "one snapshot per section");
    // Each at its section's robot time (the state the section was taken at, or the tick before).
    for (sec, snap) in sections.iter().zip(&snaps) {
        let t = sec.header.tick as f64 * 1e-3;
        assert!((snap.time_s - t).abs() <= 1.5e-3, "{} vs {t}", snap.time_s);
    }
    let dir = std::env::temp_dir().join(format!("cb-fig6-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join("fig6.png");
    let states: Vec<SensorState> = snaps.iter().map(Snapshot::state).collect();
    crate::plots::step_strip(&p, "test", cb_logger::DEFAULT_URDF, &states).unwrap();
    assert!(std::fs::metadata(&p).unwrap().len() > 1000);
    let _ = std::fs::remove_dir_all(&dir);
}
