//! The learner on synthetic section samples: rewards, trials, checkpoint and resume.

use cb_learner::{FeatureKind, LearnTask, Learner, LearnerConfig};
use cb_shm_types::SectionSample;

/// A synthetic stepping "plant": ψ_roll(k+1) = 7.4° + 1.8·u(k)° + small state noise; x^f has
/// ψ_roll in component 0 and deterministic wiggles elsewhere.
fn section(k: u64, psi_deg: f64, fallen: bool) -> SectionSample {
    let mut s = SectionSample::default();
    s.section_index = k;
    s.psi_roll = psi_deg.to_radians();
    for i in 0..26 {
        s.xf[i] = ((k as f64) * 0.37 + i as f64).sin() * 0.01 * (i + 1) as f64;
    }
    s.xf[0] = s.psi_roll;
    s.fallen = u32::from(fallen);
    s
}

fn drive(l: &mut Learner, steps: usize, start: u64) -> Vec<(f64, bool)> {
    let mut out = Vec::new();
    let mut u = 0.0;
    for k in start..start + steps as u64 {
        let psi = 7.4 + 1.8 * u + ((k as f64) * 1.3).sin() * 0.2;
        let fallen = u > 2.5;
        let d = l.on_section(&section(k, psi, fallen)).unwrap();
        u = if d.reset { 0.0 } else { d.u_deg };
        out.push((d.u_deg, d.reset));
    }
    out
}

#[test]
fn rewards_follow_eqs_10_and_11_and_a_fall_is_minus_one() {
    let l = Learner::new(LearnerConfig::new(LearnTask::Stepping, FeatureKind::Kdr, 1));
    let r = l.reward(&section(0, 2.0, false));
    assert!(r.abs() < 1e-15, "ψ = ψ_d gives zero reward");
    let r = l.reward(&section(0, 7.0, false));
    assert!((r + 0.1 * 5f64.to_radians().powi(2)).abs() < 1e-15);
    assert_eq!(l.reward(&section(0, 7.0, true)), -1.0);
    let w = Learner::new(LearnerConfig::new(LearnTask::Walking, FeatureKind::Kdr, 1));
    let mut s = section(0, 0.0, false);
    s.psi_pitch_rate = 0.3;
    assert!((w.reward(&s) - 0.03).abs() < 1e-15);
}

#[test]
fn it_explores_fits_features_then_learns_in_trials() {
    let mut cfg = LearnerConfig::new(LearnTask::Stepping, FeatureKind::Kdr, 2);
    cfg.n_explore = 60;
    cfg.sections_per_trial = 10;
    let mut l = Learner::new(cfg);
    drive(&mut l, 400, 0);
    assert!(l.projection.is_some(), "no features after exploration");
    assert!(l.returns.len() >= 20, "{} trials", l.returns.len());
    let p = l.projection.as_ref().unwrap();
    let norm: f64 = p.b.iter().map(|v| v * v).sum();
    assert!((norm - 1.0).abs() < 1e-9, "B is not unit length: {norm}");
}

#[test]
fn a_checkpoint_restores_and_continues_identically() {
    let mut cfg = LearnerConfig::new(LearnTask::Stepping, FeatureKind::Random, 3);
    cfg.n_explore = 40;
    cfg.sections_per_trial = 8;
    let mut a = Learner::new(cfg);
    // Run to a trial boundary.
    let mut k = 0;
    loop {
        let out = drive(&mut a, 1, k);
        k += 1;
        if out[0].1 && a.returns.len() >= 3 {
            break;
        }
    }
    let dir = std::env::temp_dir().join(format!("cb-learner-ckpt-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("l.json");
    a.save(&path).unwrap();
    let mut b = Learner::load(&path).unwrap();
    let ca = drive(&mut a, 60, k);
    let cb = drive(&mut b, 60, k);
    assert_eq!(ca, cb, "the restored learner diverged");
    assert_eq!(a.returns, b.returns);
    let _ = std::fs::remove_dir_all(&dir);
    // A corrupt checkpoint is an error, not a panic.
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(&path, b"{not json").unwrap();
    assert!(Learner::load(&path).is_err());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn predictability_credits_the_state_column_the_next_target_depends_on() {
    use cb_learner::learner::Transition;
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let mut l = Learner::new(LearnerConfig::new(LearnTask::Stepping, FeatureKind::Kdr, 1));
    // y(k+1) = sin(2·x₀) + 0.3·u: the state's column 0 carries most of it, ψ_roll(k) none.
    for _ in 0..200 {
        let xf: Vec<f64> = (0..cb_shm_types::STATE_DIM)
            .map(|_| rng.gen_range(-1.0..1.0))
            .collect();
        let u: f64 = rng.gen_range(-3.0..3.0);
        l.explored.push(Transition {
            y: (2.0 * xf[0]).sin() + 0.3 * u,
            xf,
            u,
            psi_roll: rng.gen_range(-0.1..0.1),
            section: 1,
            reward: None,
            torso_gain_log2: None,
        });
    }
    let p = l.predictability().unwrap();
    eprintln!("{p:?}");
    assert!(p.u < 0.5, "{p:?}");
    assert!(p.u_psi_roll < 0.5, "{p:?}");
    assert!(p.u_feature > 0.8, "KDR's 1-D feature should find x0: {p:?}");
    assert!(
        p.u_feature > p.u_state,
        "26-D kernel regression on 160 rows is worse: {p:?}"
    );
}

#[test]
fn the_shipped_learner_settings_load_over_the_walking_defaults() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../assets/learner/walking-long-trials.toml");
    let base = LearnerConfig::new(LearnTask::Walking, FeatureKind::Kdr, 1);
    let c = base
        .with_overrides(&std::fs::read_to_string(path).unwrap())
        .unwrap();
    assert_eq!(c.sections_per_trial, 30);
    assert_eq!(c.ac.u_range, [0.0, 20.0]);
    assert_eq!(c.ac.actor_delta_clip, Some(5.0));
    assert!(c.ac.bound_mean);
    // Nothing else moves: the probe differs from the defaults in these four settings only.
    let mut back = c;
    back.sections_per_trial = base.sections_per_trial;
    back.ac.u_range = base.ac.u_range;
    back.ac.actor_delta_clip = base.ac.actor_delta_clip;
    back.ac.bound_mean = base.ac.bound_mean;
    assert_eq!(back, base);
    // The offset probe's file: the long trials and the bounded actor, the range to 21° and a
    // fall's training reward −3; nothing else.
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../assets/learner/walking-offset1.toml");
    let mut c = base
        .with_overrides(&std::fs::read_to_string(path).unwrap())
        .unwrap();
    assert_eq!(c.sections_per_trial, 30);
    assert_eq!(c.ac.u_range, [0.0, 21.0]);
    assert_eq!(c.fall_reward, -3.0);
    assert!(c.ac.bound_mean);
    c.sections_per_trial = base.sections_per_trial;
    c.ac.u_range = base.ac.u_range;
    c.fall_reward = base.fall_reward;
    c.ac.actor_delta_clip = base.ac.actor_delta_clip;
    c.ac.bound_mean = base.ac.bound_mean;
    assert_eq!(c, base);
}

#[test]
fn overrides_change_only_the_named_settings_and_refuse_bad_ones() {
    let base = LearnerConfig::new(LearnTask::Walking, FeatureKind::Kdr, 4);
    let c = base
        .with_overrides(
            "reward_scale = 50.0\n[ac]\nalpha_actor = 0.25\nu_range = [1.0, 12.0]\nactor_delta_clip = 2.0\n",
        )
        .unwrap();
    assert_eq!(c.reward_scale, 50.0);
    assert_eq!(c.ac.alpha_actor, 0.25);
    assert_eq!(c.ac.u_range, [1.0, 12.0]);
    // Walking's default is no clip; the override sets one.
    assert_eq!(
        (base.ac.actor_delta_clip, c.ac.actor_delta_clip),
        (None, Some(2.0))
    );
    // Everything else as it was.
    let mut back = c.clone();
    back.reward_scale = base.reward_scale;
    back.ac.alpha_actor = base.ac.alpha_actor;
    back.ac.u_range = base.ac.u_range;
    back.ac.actor_delta_clip = base.ac.actor_delta_clip;
    assert_eq!(back, base);
    assert_eq!(base.with_overrides("").unwrap(), base);
    // KDR conditions on the action unless told otherwise; the paper's form is one key away.
    assert!(base.kdr_with_action);
    let plain = base.with_overrides("kdr_with_action = false").unwrap();
    assert!(!plain.kdr_with_action);
    assert_eq!(
        LearnerConfig {
            kdr_with_action: true,
            ..plain
        },
        base
    );
    for (bad, says) in [
        (
            "rewrd_scale = 1.0",
            "<settings>:1: `rewrd_scale`: unknown setting",
        ),
        (
            "[ac]\nalpha = 1.0",
            "<settings>:2: `ac.alpha`: unknown setting",
        ),
        ("reward_scale = \"big\"", "learner settings"),
        ("reward_scale = -1.0", "finite and positive"),
        ("[ac]\nu_range = [5.0, 1.0]", "u_range"),
        ("[ac]\nu_init = 30.0", "u_init inside"),
        ("[ac]\nsigma_init = 9.0", "sigma_init inside"),
        ("[ac]\ngamma = 1.5", "<settings>:2: `ac.gamma`: gamma"),
        ("reward_scale = nan", "learner settings"),
        ("explore_sd_deg = -1.0", "explore_sd_deg"),
        ("[ac]\nactor_delta_clip = 0.0", "actor_delta_clip"),
        ("kdr_eps = 0.0", "kdr_eps"),
        ("explore_skip_sections = 19", "explore_skip_sections"),
        ("fall_reward = 2.0", "fall_reward"),
        ("fall_reward = inf", "learner settings"),
        ("this is = = not toml", "learner settings"),
    ] {
        let e = base.with_overrides(bad).unwrap_err().to_string();
        assert!(e.contains(says), "{bad:?} gave {e:?}");
    }
}

#[test]
fn a_fall_penalty_changes_what_the_learner_learns_from_not_the_return_it_reports() {
    // The same learner twice, the paper's fall reward (−1) and −20, through the same
    // exploration and one learning trial of three standing sections and a fall.
    let run = |fall_reward: f64| {
        let mut cfg = LearnerConfig::new(LearnTask::Stepping, FeatureKind::Random, 7);
        cfg.n_explore = 40;
        cfg.fall_reward = fall_reward;
        cfg.validate().unwrap();
        let mut l = Learner::new(cfg);
        let mut k = 0;
        while l.ac.is_none() {
            drive(&mut l, 1, k);
            k += 1;
        }
        let d: Vec<_> = [false, false, false, true]
            .into_iter()
            .enumerate()
            .map(|(i, fallen)| l.on_section(&section(k + i as u64, 3.0, fallen)).unwrap())
            .collect();
        (d, l)
    };
    let (paper, a) = run(-1.0);
    let (harsh, b) = run(-20.0);
    assert_eq!(
        LearnerConfig::new(LearnTask::Stepping, FeatureKind::Kdr, 1).fall_reward,
        -1.0
    );
    // Identical up to the fall; there the TD error is lower by exactly 19 scaled rewards.
    for (p, h) in paper.iter().zip(&harsh).take(3) {
        assert_eq!((p.td_error, p.u_deg), (h.td_error, h.u_deg));
    }
    let gap = paper[3].td_error - harsh[3].td_error;
    let want = 19.0 * a.cfg.reward_scale;
    assert!((gap - want).abs() < 1e-9 * want, "{gap} against {want}");
    // The critic learned from it ...
    assert_ne!(
        a.ac.as_ref().unwrap().critic.weights,
        b.ac.as_ref().unwrap().critic.weights
    );
    // ... but both report the fall as the paper's −1: the same reward, the same return.
    assert_eq!((paper[3].reward, harsh[3].reward), (-1.0, -1.0));
    assert_eq!(a.returns, b.returns);
    assert_eq!(paper[3].trial_return, harsh[3].trial_return);
}

#[test]
fn exploration_samples_skip_each_trials_start_up_sections() {
    // Section index within its trial of every exploration sample, with `skip` start-up
    // sections left out.
    let sections = |skip: usize| {
        let mut cfg = LearnerConfig::new(LearnTask::Stepping, FeatureKind::Random, 6);
        cfg.n_explore = 40;
        cfg.sections_per_trial = 8;
        cfg.explore_skip_sections = skip;
        cfg.validate().unwrap();
        let mut l = Learner::new(cfg);
        let mut k = 0;
        while l.ac.is_none() {
            drive(&mut l, 1, k);
            k += 1;
        }
        assert_eq!(l.explored.len(), 40);
        l.explored.iter().map(|t| t.section).collect::<Vec<_>>()
    };
    let all = sections(0);
    assert_eq!(all.iter().min(), Some(&1), "{all:?}");
    let settled = sections(3);
    assert!(settled.iter().all(|&s| (4..8).contains(&s)), "{settled:?}");
    // Each trial of 8 sections gives transitions from sections 4–7 only: 4 a trial.
    assert_eq!(settled.iter().filter(|&&s| s == 4).count(), 10);
    assert_eq!(
        LearnerConfig::new(LearnTask::Stepping, FeatureKind::Kdr, 1).explore_skip_sections,
        3
    );
}

#[test]
fn the_critic_starts_at_the_value_of_the_exploration_rewards() {
    let mut cfg = LearnerConfig::new(LearnTask::Stepping, FeatureKind::Random, 5);
    cfg.n_explore = 40;
    let scale = cfg.reward_scale;
    let gamma = cfg.ac.gamma;
    let mut l = Learner::new(cfg);
    // Drive to the end of the exploration phase only.
    let mut k = 0;
    while l.ac.is_none() {
        drive(&mut l, 1, k);
        k += 1;
    }
    let r_mean = l
        .explored
        .iter()
        .map(|t| -0.1 * (2f64.to_radians() - t.y).powi(2))
        .sum::<f64>()
        / l.explored.len() as f64;
    assert!(r_mean < -1e-4, "the synthetic plant rewards {r_mean}");
    let want = scale * r_mean / (1.0 - gamma);
    let ac = l.ac.as_ref().unwrap();
    assert!(ac
        .critic
        .weights
        .iter()
        .all(|w| (w - want).abs() < 1e-9 * want.abs()));
    assert!((ac.value(&[0.3]) - want).abs() < 1e-9 * want.abs());
}

#[test]
fn exploration_draws_about_the_initial_amplitude_or_over_the_whole_range() {
    let amplitudes = |sd: f64| {
        let mut cfg = LearnerConfig::new(LearnTask::Stepping, FeatureKind::Random, 6);
        cfg.n_explore = 400;
        cfg.explore_sd_deg = sd;
        let mut l = Learner::new(cfg);
        let d = drive(&mut l, 300, 0);
        let u: Vec<f64> = d
            .iter()
            .filter(|(_, reset)| !reset)
            .map(|(u, _)| *u)
            .collect();
        let n = u.len() as f64;
        let mean = u.iter().sum::<f64>() / n;
        let sd = (u.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt();
        let span = u.iter().fold(0f64, |m, v| m.max(v.abs()));
        (mean, sd, span, n)
    };
    // A Gaussian draw, N(u_init = 0°, 0.5°) (the stepping default is 0.25°).
    let (mean, sd, span, n) = amplitudes(0.5);
    assert!(n > 250.0, "{n} exploration answers");
    assert!(
        mean.abs() < 0.1 && (0.4..0.6).contains(&sd),
        "mean {mean}, sd {sd}"
    );
    assert!(span < 3.0, "{span}");
    // 0: uniform over the action range ±3° (sd 3/√3 ≈ 1.73), reaching near both ends.
    let (mean, sd, span, _) = amplitudes(0.0);
    assert!(
        mean.abs() < 0.3 && (1.5..1.95).contains(&sd),
        "mean {mean}, sd {sd}"
    );
    assert!(span > 2.8 && span <= 3.0, "{span}");
}

#[test]
fn switching_features_at_the_learning_start_equals_a_run_on_those_features() {
    let cfg = |kind| {
        let mut c = LearnerConfig::new(LearnTask::Stepping, kind, 4);
        c.n_explore = 40;
        c.sections_per_trial = 8;
        c
    };
    let mut a = Learner::new(cfg(FeatureKind::Kdr));
    let mut b = Learner::new(cfg(FeatureKind::Random));
    // Both explore on the same plant; the exploration does not depend on the kind.
    let (mut k, mut u) = (0u64, 0.0);
    while !a.at_learning_start() {
        let psi = 7.4 + 1.8 * u + ((k as f64) * 1.3).sin() * 0.2;
        let da = a.on_section(&section(k, psi, false)).unwrap();
        let db = b.on_section(&section(k, psi, false)).unwrap();
        assert_eq!(
            da.u_deg, db.u_deg,
            "the exploration depends on the feature kind"
        );
        assert!(
            !a.at_learning_start() || da.reset,
            "learning starts with a reset"
        );
        u = if da.reset { 0.0 } else { da.u_deg };
        k += 1;
        assert!(k < 1000, "the exploration never ended");
    }
    assert!(b.at_learning_start());
    assert_ne!(
        a.projection, b.projection,
        "KDR and random fitted the same B"
    );
    a.switch_features(FeatureKind::Random).unwrap();
    assert_eq!(a.cfg.features, FeatureKind::Random);
    assert_eq!(
        serde_json::to_string(&a).unwrap(),
        serde_json::to_string(&b).unwrap(),
        "the switched learner differs from one that ran on random features"
    );
    let ca = drive(&mut a, 50, k);
    let cb = drive(&mut b, 50, k);
    assert_eq!(ca, cb, "the switched learner diverged");
    // Once learning has begun, the kind is fixed.
    assert!(!a.at_learning_start());
    let e = a.switch_features(FeatureKind::Kdr).unwrap_err();
    assert!(e.to_string().contains("only between"), "{e}");
    assert_eq!(a.cfg.features, FeatureKind::Random);
}

#[test]
fn the_constant_baseline_holds_its_amplitude_and_counts_returns_as_a_learner_does() {
    let mut cfg = LearnerConfig::new(LearnTask::Stepping, FeatureKind::Kdr, 4);
    cfg.n_explore = 60;
    cfg.sections_per_trial = 10;
    let mut l = Learner::new(cfg);
    // Explore until the learning start, as `cb experiment` forks there.
    let mut k = 0;
    while !l.at_learning_start() {
        drive(&mut l, 1, k);
        k += 1;
    }
    let mut learner = l.clone();
    l.hold_constant(1.5);
    let ac_before = serde_json::to_string(&l.ac).unwrap();
    // A plant whose roll follows the amplitude: the baseline's returns are eq. 10 of 1.5°.
    let psi = 7.4 + 1.8 * 1.5;
    for j in 0..30 {
        let d = l.on_section(&section(k + j, psi, false)).unwrap();
        assert_eq!(d.u_deg, 1.5, "section {j}");
        assert_eq!(d.sigma, 0.0);
    }
    assert_eq!(l.returns.len(), 3, "three trials of ten sections");
    // Sections 2–10 of a trial count (the first has no action behind it).
    let r = -0.1 * (2f64.to_radians() - psi.to_radians()).powi(2);
    for ret in &l.returns {
        assert!((ret - 9.0 * r).abs() < 1e-12, "{ret} against {}", 9.0 * r);
    }
    assert_eq!(
        serde_json::to_string(&l.ac).unwrap(),
        ac_before,
        "it learned"
    );
    assert_eq!(l.greedy(&section(0, 0.0, false)), Some(1.5));
    // A learner from the same start does not hold the amplitude.
    learner.on_section(&section(k, psi, false)).unwrap();
    let d = learner.on_section(&section(k + 1, psi, false)).unwrap();
    assert_ne!(d.u_deg, 1.5);
    // A fall ends the baseline's trial with −1 counted.
    let d = l.on_section(&section(k + 30, psi, true)).unwrap();
    assert!(d.reset);
    assert_eq!(l.returns.last().copied(), Some(-1.0));
}

#[test]
fn the_fall_margin_target_is_the_smallest_tilt_margin_of_the_next_two_sections_and_keeps_falls() {
    use cb_learner::learner::{KdrTarget, FALL_TILT_RAD};
    let mut cfg = LearnerConfig::new(LearnTask::Walking, FeatureKind::Kdr, 3)
        .with_overrides("kdr_target = \"fall_margin\"\nexplore_skip_sections = 0")
        .unwrap();
    assert_eq!(cfg.kdr_target, KdrTarget::FallMargin);
    cfg.n_explore = 1000;
    let mut l = Learner::new(cfg);
    // One trial: sections tilted 0.1, 0.3, 0.2 rad (roll, pitch or both), then a fall.
    let section = |k: u64, roll: f64, pitch: f64, fallen: bool| {
        let mut s = cb_shm_types::SectionSample::default();
        s.section_index = k;
        s.xf[0] = roll;
        s.xf[1] = pitch;
        s.fallen = u32::from(fallen);
        s
    };
    let tilts = [(0.1, 0.0), (0.0, -0.3), (0.2, 0.1), (0.0, 0.0)];
    for (k, (r, p)) in tilts.iter().enumerate() {
        l.on_section(&section(k as u64, *r, *p, k == 3)).unwrap();
    }
    let ys: Vec<f64> = l.explored.iter().map(|t| t.y).collect();
    // A sample per section with a successor: the smallest margin over its next two.
    let m = |t: f64| FALL_TILT_RAD - t;
    assert_eq!(ys.len(), 3, "{ys:?}");
    assert!((ys[0] - m(0.3)).abs() < 1e-12, "{ys:?}");
    // The sample before the fall and the one into it both end at 0.
    assert_eq!(&ys[1..], &[0.0, 0.0], "{ys:?}");
    // The fall's own reward is kept for the critic's start.
    assert_eq!(l.explored[2].reward, Some(-1.0));
}

#[test]
fn the_torso_gain_is_a_second_action_explored_fitted_learned_and_checkpointed() {
    let walking = |seed| {
        let mut cfg = LearnerConfig::new(LearnTask::Walking, FeatureKind::Kdr, seed);
        cfg.n_explore = 40;
        cfg.explore_skip_sections = 0;
        cfg.sections_per_trial = 8;
        cfg
    };
    let with = walking(5)
        .with_overrides("[torso_gain]\nrange = [-0.5, 1.0]\n")
        .unwrap();
    let g = with.torso_gain.clone().expect("the table sets it");
    assert_eq!(g.range, [-0.5, 1.0]);
    assert_eq!(
        (g.init, g.sigma_init),
        (0.0, 0.125),
        "defaults fill the rest"
    );
    assert!(walking(5)
        .with_overrides("[torso_gain]\nrange = [1.0, -1.0]\n")
        .is_err());
    assert!(walking(5)
        .with_overrides("[torso_gain]\ninit = 3.0\n")
        .is_err());
    let typo = walking(5).with_overrides("[torso_gain]\nsigma_int = 0.2\n");
    assert!(
        typo.as_ref()
            .is_err_and(|e| e.to_string().contains("sigma_int")),
        "{typo:?}"
    );
    let stepping = LearnerConfig::new(LearnTask::Stepping, FeatureKind::Kdr, 5)
        .with_overrides("[torso_gain]\n");
    assert!(stepping.is_err(), "stepping has no torso balance");
    // The walking "plant": the pitch rate grows with the amplitude and the gain.
    let plant = |k: u64, u: f64, gain: f64| {
        let mut s = section(k, 0.0, false);
        s.psi_pitch_rate = 0.02 * u + 0.05 * gain + 0.3 * s.xf[3];
        s
    };
    let run = |cfg: LearnerConfig, sections: u64| {
        let mut l = Learner::new(cfg);
        let (mut u, mut gain, mut out) = (8.0, 0.0, Vec::new());
        for k in 0..sections {
            let d = l.on_section(&plant(k, u, gain)).unwrap();
            (u, gain) = if d.reset {
                (8.0, 0.0)
            } else {
                (d.u_deg, d.torso_gain_log2)
            };
            out.push((d.u_deg, d.torso_gain_log2, d.exploring, d.reset));
        }
        (l, out)
    };
    let (l, out) = run(with.clone(), 200);
    // Exploration draws it uniformly over its range and keeps it with each sample.
    let explored: Vec<f64> = l
        .explored
        .iter()
        .map(|t| t.torso_gain_log2.unwrap())
        .collect();
    assert!(explored.iter().all(|g| (-0.5..1.0).contains(g)));
    let spread = explored.iter().cloned().fold(f64::MIN, f64::max)
        - explored.iter().cloned().fold(f64::MAX, f64::min);
    assert!(spread > 0.8, "drawn over its range: spread {spread}");
    assert_eq!(
        l.explored[0].action().len(),
        2,
        "KDR conditions on both actions"
    );
    // Learning draws it from its own head, inside its range, and it varies.
    let learned: Vec<f64> = out
        .iter()
        .filter(|(_, _, e, r)| !e && !r)
        .map(|o| o.1)
        .collect();
    assert!(learned.len() > 50);
    assert!(learned.iter().all(|g| (-0.5..=1.0).contains(g)));
    assert!(learned.iter().any(|g| *g != learned[0]));
    let sec = plant(999, 8.0, 0.0);
    assert!((-0.5..=1.0).contains(&l.greedy_torso_gain(&sec)));
    // A checkpoint carries the second head.
    let back: Learner = serde_json::from_str(&serde_json::to_string(&l).unwrap()).unwrap();
    assert_eq!(back.ac, l.ac);
    assert!(back.ac.as_ref().unwrap().second.is_some());
    // Without it: no gain, and the amplitudes of a learner that never heard of it.
    let (plain, out_plain) = run(walking(5), 200);
    assert!(out_plain.iter().all(|o| o.1 == 0.0));
    assert!(plain.explored.iter().all(|t| t.torso_gain_log2.is_none()));
    assert_eq!(plain.greedy_torso_gain(&sec), 0.0);
    let json = serde_json::to_string(&plain).unwrap();
    assert!(
        json.contains("\"torso_gain\":null") && !json.contains("second"),
        "the paper's learner has no second head"
    );
}
