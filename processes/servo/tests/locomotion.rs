//! Sim and servo composed in one process: the robot steps and walks; safe mode; policy age.

use cb_physics::{Model, Sim, DEFAULT_URDF};
use cb_servo::{Servo, ServoParams};
use cb_shm_types::{command_mode, sensor_flags, PolicyCommand, SectionSample, N_JOINTS};

fn run(params: ServoParams, seconds: f64) -> (Vec<SectionSample>, Vec<cb_shm_types::SensorState>) {
    let mut sim = Sim::default_robot().unwrap();
    let mut servo = Servo::new(params);
    let mut s = sim.state();
    let (mut secs, mut states) = (Vec::new(), Vec::new());
    for _ in 0..(seconds * 1000.0) as usize {
        let out = servo.step(Some(&s));
        if let Some(sec) = out.section {
            secs.push(sec);
        }
        s = sim.step(&out.command.torque);
        states.push(s);
    }
    (secs, states)
}

#[test]
fn stepping_in_place_for_30_s_one_section_per_step() {
    let p = ServoParams::stepping();
    let nominal_period = std::f64::consts::TAU / p.omega_c;
    let (secs, states) = run(p, 30.0);
    assert!(
        states.iter().all(|s| s.flags & sensor_flags::FALLEN == 0),
        "fell"
    );
    assert!(secs.iter().all(|s| s.fallen == 0));
    // Steps: swing phases of the right foot (unloaded for at least 50 ms; shorter gaps are
    // touch-down bounces) after the ramp-in.
    let (mut liftoffs, mut unloaded) = (0, 0);
    for s in &states[3000..] {
        if s.foot_force[0] <= 1.0 {
            unloaded += 1;
            if unloaded == 50 {
                liftoffs += 1;
            }
        } else {
            unloaded = 0;
        }
    }
    let n = secs.iter().filter(|s| s.time_s > 3.0).count() as i64;
    assert!(
        liftoffs >= 10,
        "only {liftoffs} right-foot lift-offs: not stepping"
    );
    assert!(
        (n - liftoffs as i64).abs() <= 2,
        "{n} sections for {liftoffs} steps"
    );
    let periods: Vec<f64> = secs.windows(2).map(|w| w[1].time_s - w[0].time_s).collect();
    let mean = periods.iter().sum::<f64>() / periods.len() as f64;
    assert!(
        mean > 0.6 * nominal_period && mean < 1.4 * nominal_period,
        "period {mean} vs 2π/ω_c {nominal_period}"
    );
    // Every section lies on the same side (the COM left of the COP) and at the pendulum's
    // turning point: the COM's lateral velocity there is a small part of its peak (after the
    // first two cycles, while the sway still builds up).
    assert!(secs.iter().all(|s| s.psi_roll > 0.0));
    let peak = states[3000..]
        .iter()
        .map(|s| s.com_vel[1].abs())
        .fold(0.0, f64::max);
    for sec in secs.iter().filter(|s| s.time_s > 6.0) {
        let at = states
            .iter()
            .find(|s| s.time_s == sec.time_s)
            .expect("the section's own state");
        assert!(
            at.com_vel[1].abs() < 0.2 * peak,
            "section at {:.2} s: lateral COM velocity {:.3} m/s, peak {peak:.3}",
            sec.time_s,
            at.com_vel[1]
        );
    }
    // The section's x^f is the state at that tick.
    let last = secs.last().unwrap();
    assert_eq!(last.xf.len(), 26);
    assert!(last.xf.iter().all(|v| v.is_finite()));
}

#[test]
fn walking_moves_forward_without_falling() {
    let (_, states) = run(ServoParams::walking(), 20.0);
    assert!(
        states.iter().all(|s| s.flags & sensor_flags::FALLEN == 0),
        "fell"
    );
    let speed = states.last().unwrap().base_pos[0] / 20.0;
    eprintln!("walking speed over 20 s: {speed:.3} m/s");
    assert!(speed > 0.08, "only {speed} m/s");
    assert!(states.last().unwrap().base_rpy[2].abs() < 0.3, "turned");
}

#[test]
fn stale_sensor_data_engages_safe_mode_within_5_ticks_and_fresh_data_recovers() {
    let mut sim = Sim::default_robot().unwrap();
    let mut servo = Servo::new(ServoParams::stepping());
    let mut s = sim.state();
    for _ in 0..100 {
        let out = servo.step(Some(&s));
        s = sim.step(&out.command.torque);
    }
    assert!(!servo.safe_mode());
    let mut engaged_at = None;
    for k in 1..=10 {
        let out = servo.step(None);
        if out.command.mode == command_mode::SAFE_DAMPING && engaged_at.is_none() {
            engaged_at = Some(k);
            // damping only: torque opposes the joint velocity
            for i in 0..N_JOINTS {
                assert!(out.command.torque[i] * s.joint_vel[i] <= 0.0);
            }
        }
    }
    assert_eq!(
        engaged_at,
        Some(6),
        "safe mode after more than 5 stale ticks"
    );
    let out = servo.step(Some(&s));
    assert_eq!(out.command.mode, command_mode::NORMAL);
    // Non-finite data is treated as no data.
    let mut bad = s;
    bad.joint_pos[2] = f64::NAN;
    let out = servo.step(Some(&bad));
    assert_eq!(out.command.mode, command_mode::SAFE_DAMPING);
    assert!(out.command.torque.iter().all(|t| t.is_finite()));
}

#[test]
fn a_policy_command_applies_until_it_is_older_than_the_limit_and_is_clamped() {
    let mut p = ServoParams::stepping();
    p.ramp_s = 0.001;
    p.policy_max_age_ticks = 50;
    let mut servo = Servo::new(p.clone());
    let sim = Sim::default_robot().unwrap();
    let s = sim.state();
    servo.step(Some(&s));
    let cmd = PolicyCommand {
        a_step: 1f64.to_radians(),
        ..Default::default()
    };
    servo.set_policy(cmd);
    let out = servo.step(Some(&s));
    assert!((out.oscillator.a_step - 1f64.to_radians()).abs() < 1e-12);
    assert_eq!(out.oscillator.policy_active, 1);
    for _ in 0..60 {
        servo.step(Some(&s));
    }
    let out = servo.step(Some(&s));
    assert_eq!(
        out.oscillator.policy_active, 0,
        "a stale command still applied"
    );
    assert_eq!(out.oscillator.a_step, p.a_step_nominal_deg.to_radians());
    // Out of range: clamped and counted; non-finite: dropped.
    servo.set_policy(PolicyCommand {
        a_step: 1.0,
        ..Default::default()
    });
    assert_eq!(servo.policy_rejected(), 1);
    let out = servo.step(Some(&s));
    assert!((out.oscillator.a_step - p.a_step_range_deg[1].to_radians()).abs() < 1e-12);
    servo.set_policy(PolicyCommand {
        a_step: f64::NAN,
        ..Default::default()
    });
    assert_eq!(servo.policy_rejected(), 2);
}

#[test]
fn the_servo_effort_limits_are_the_urdf_ones() {
    let m = Model::parse(DEFAULT_URDF, "cb_biped.urdf").unwrap();
    for (p, name) in [
        (ServoParams::stepping(), "stepping"),
        (ServoParams::walking(), "walking"),
    ] {
        for i in 0..N_JOINTS {
            assert_eq!(p.effort_limit[i], m.limits[i].effort, "{name} joint {i}");
        }
    }
}

#[test]
fn the_shipped_parameter_files_load() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/params");
    let s = ServoParams::load(&root.join("stepping.toml")).unwrap();
    assert_eq!(s, ServoParams::stepping());
    let w = ServoParams::load(&root.join("walking.toml")).unwrap();
    assert_eq!(w, ServoParams::walking());
    // The long-trial probe's file (docs/EXPERIMENTS.md) differs from walking only in A_walk's
    // range, so the probe compares like with like.
    let mut wide = ServoParams::load(&root.join("walking-20deg.toml")).unwrap();
    assert_eq!(wide.a_walk_range_deg, [0.0, 20.0]);
    wide.a_walk_range_deg = w.a_walk_range_deg;
    assert_eq!(wide, w);
    // The offset probe's file changes the swing ankle's offset and the range, nothing else.
    let mut off = ServoParams::load(&root.join("walking-offset1.toml")).unwrap();
    assert_eq!(off.a_walk_range_deg, [0.0, 21.0]);
    assert_eq!(off.walk_ankle_offset_deg, -1.0);
    off.a_walk_range_deg = w.a_walk_range_deg;
    off.walk_ankle_offset_deg = w.walk_ankle_offset_deg;
    assert_eq!(off, w);
    let e = ServoParams::parse("task = \"stepping\"\nomega = 3.0\n", "x.toml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("x.toml:2: `omega`: unknown setting"), "{e}");
    // A range check's error is put at the line of the key it names.
    let e = ServoParams::parse("task = \"stepping\"\n\nramp_s = -1.0\n", "x.toml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("x.toml:3: `ramp_s`:"), "{e}");
}

#[test]
fn a_non_finite_torso_gain_is_refused_at_load() {
    let e = ServoParams::parse(
        "task = \"walking\"\ntorso_feedback = [nan, 0.2]\n",
        "x.toml",
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("torso_feedback"), "{e}");
    let e = ServoParams::parse("task = \"walking\"\ntorso_pitch_ref = inf\n", "x.toml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("torso_pitch_ref"), "{e}");
}
