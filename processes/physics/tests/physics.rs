//! The simulated biped: model figures, standing, falling, resetting, determinism.

use cb_physics::{Model, Sim, SimConfig, DEFAULT_URDF, REST_POSTURE};
use cb_shm_types::{sensor_flags, SensorState, N_JOINTS};

const KP: f64 = 2000.0;
const KD: f64 = 50.0;

fn pd(s: &SensorState, q: &[f64; N_JOINTS]) -> [f64; N_JOINTS] {
    let mut t = [0.0; N_JOINTS];
    for i in 0..N_JOINTS {
        t[i] = KP * (q[i] - s.joint_pos[i]) - KD * s.joint_vel[i];
    }
    t
}

fn model() -> Model {
    Model::parse(DEFAULT_URDF, "cb_biped.urdf").unwrap()
}

#[test]
fn the_model_is_cb_sized() {
    let m = model();
    assert!(
        (m.total_mass() - 95.0).abs() < 0.5,
        "mass {}",
        m.total_mass()
    );
    // Straight legs: the top of the torso stands at CB's 1.59 m.
    let mut sim = Sim::new(
        m,
        SimConfig::default().with_initial_posture([0.0; N_JOINTS]),
    )
    .unwrap();
    let s = sim.step(&[0.0; N_JOINTS]);
    let h = sim.top_height();
    assert!((h - 1.59).abs() < 0.015, "height {h}");
    // The sensed joint angles are the ones it was built with.
    assert!(
        s.joint_pos.iter().all(|q| q.abs() < 0.01),
        "{:?}",
        s.joint_pos
    );
}

#[test]
fn a_pd_hold_of_the_rest_posture_stands_for_10_s() {
    let mut sim = Sim::default_robot().unwrap();
    let mg = sim.total_mass() * 9.81;
    let mut s = sim.state();
    for k in 0..10_000 {
        s = sim.step(&pd(&s, &REST_POSTURE));
        assert_eq!(s.flags & sensor_flags::FALLEN, 0, "fell at tick {k}");
        if k >= 1000 {
            let fz = s.foot_force[0] + s.foot_force[1];
            assert!(
                (fz - mg).abs() < 0.02 * mg,
                "tick {k}: normal force {fz} vs m·g {mg}"
            );
            // COP inside the support polygon: between the outer foot edges, within the
            // feet's length (feet 0.24 m long, centred 3 cm ahead of the ankles).
            assert!(s.cop[0] > -0.09 && s.cop[0] < 0.15, "cop x {}", s.cop[0]);
            assert!(s.cop[1].abs() < 0.19, "cop y {}", s.cop[1]);
            for f in 0..2 {
                assert!(s.foot_force[f] > 0.3 * mg, "foot {f} unloaded");
            }
        }
    }
    assert!((s.time_s - 10.0).abs() < 1e-9);
    assert!(s.base_pos[2] > 0.8);
}

#[test]
fn a_push_makes_it_fall_and_a_reset_restores_the_posture() {
    let mut sim = Sim::default_robot().unwrap();
    let mut s = sim.state();
    for _ in 0..500 {
        s = sim.step(&pd(&s, &REST_POSTURE));
    }
    // 600 N sideways for 0.2 s.
    let mut fell = false;
    for k in 0..5000 {
        if k < 200 {
            sim.push([0.0, 600.0, 0.0]);
        } else {
            sim.clear_push();
        }
        s = sim.step(&pd(&s, &REST_POSTURE));
        if s.flags & sensor_flags::FALLEN != 0 {
            fell = true;
            break;
        }
    }
    assert!(fell, "a 120 N·s push did not topple it: {:?}", s.base_rpy);
    let r = sim.reset(0.0, 0).unwrap();
    assert_eq!(r.flags & sensor_flags::FALLEN, 0);
    assert_eq!(r.reset_count, 1);
    assert_eq!(sim.tick(), 0);
    for i in 0..N_JOINTS {
        assert!((r.joint_pos[i] - REST_POSTURE[i]).abs() < 1e-5, "joint {i}");
    }
    assert!(r.base_rpy[0].abs() < 1e-6 && r.base_rpy[1].abs() < 1e-6);
    // ... and it stands again, flag low.
    let mut s = r;
    for _ in 0..1000 {
        s = sim.step(&pd(&s, &REST_POSTURE));
    }
    assert_eq!(s.flags & sensor_flags::FALLEN, 0);
}

fn run(seed: u64) -> Vec<SensorState> {
    let mut sim = Sim::default_robot().unwrap();
    let mut s = sim.reset(0.02, seed).unwrap();
    let mut v = Vec::new();
    for k in 0..1500 {
        let mut q = REST_POSTURE;
        q[1] += 0.1 * (k as f64 * 0.01).sin();
        s = sim.step(&pd(&s, &q));
        v.push(s);
    }
    v
}

#[test]
fn same_seed_and_commands_give_a_bit_identical_stream() {
    let a = run(7);
    let b = run(7);
    let c = run(8);
    let bits = |s: &SensorState| {
        let mut v: Vec<u64> = Vec::new();
        for x in s
            .joint_pos
            .iter()
            .chain(&s.joint_vel)
            .chain(&s.base_rpy)
            .chain(&s.foot_force)
            .chain(&s.cop)
            .chain(&s.com)
            .chain(&s.base_pos)
        {
            v.push(x.to_bits());
        }
        v
    };
    assert!(
        a.iter().zip(&b).all(|(x, y)| bits(x) == bits(y)),
        "same seed diverged"
    );
    assert!(
        a.iter().zip(&c).any(|(x, y)| bits(x) != bits(y)),
        "the seed changed nothing"
    );
}

#[test]
fn non_finite_commands_are_rejected_and_efforts_clamped() {
    let mut sim = Sim::default_robot().unwrap();
    let s = sim.step(&[1000.0; N_JOINTS]);
    assert_eq!(s.joint_torque[0], 300.0, "clamped to the URDF effort limit");
    assert_eq!(s.joint_torque[3], 200.0);
    let mut bad = [0.0; N_JOINTS];
    bad[4] = f64::NAN;
    let s = sim.step(&bad);
    assert_eq!(sim.rejected_commands(), 1);
    assert_eq!(s.rejected_commands, 1);
    assert_eq!(s.joint_torque[0], 300.0, "the last valid torque applies");
}

/// The base velocity just before and just after a push, m/s.
type Kick = ([f64; 3], [f64; 3]);

/// The pushes of a reset: every tick the PUSHED flag is up, the base velocity before and
/// after each push, and the pushes counted.
fn pushed_run(seed: u64, seconds: f64) -> (Vec<u64>, Vec<Kick>, u64) {
    let cfg =
        SimConfig::default().with_pushes(cb_physics::Pushes::walking().with_impulse(20.0, 20.0));
    let mut sim = Sim::new(model(), cfg).unwrap();
    let mut s = sim.reset(0.0, seed).unwrap();
    let mut flagged = Vec::new();
    let mut kicks = Vec::new();
    let mut before = [0.0; 3];
    for _ in 0..(seconds / 1e-3) as u64 {
        let was = s.flags & sensor_flags::PUSHED != 0;
        let v = s.base_lin_vel;
        s = sim.step(&pd(&s, &REST_POSTURE));
        let now = s.flags & sensor_flags::PUSHED != 0;
        if now {
            flagged.push(sim.tick());
        }
        if now && !was {
            before = v;
        }
        if was && !now {
            kicks.push((before, s.base_lin_vel));
        }
    }
    (flagged, kicks, sim.pushes_so_far())
}

#[test]
fn pushes_come_from_the_resets_seed_and_move_the_robot_by_their_impulse() {
    let (flags, kicks, n) = pushed_run(3, 16.0);
    // From 10 s, one every 2–4 s: one or two pushes by 16 s, each flagged for 0.1 s.
    assert!((1..=3).contains(&n), "{n} pushes");
    assert_eq!(flags.len() as u64, 100 * n, "ticks flagged");
    assert!(
        flags[0] > 12_000 && flags[0] <= 14_001,
        "first push at tick {}",
        flags[0]
    );
    assert_eq!(kicks.len() as u64, n);
    // 20 N·s on 95 kg: ~0.21 m/s horizontally (the legs, held stiff, take some of it).
    for (b, a) in &kicks {
        let dv = (a[0] - b[0]).hypot(a[1] - b[1]);
        assert!((0.08..0.3).contains(&dv), "Δv {dv} m/s");
    }
    // The same seed pushes the same way; another seed elsewhere.
    assert_eq!(pushed_run(3, 16.0).0, flags);
    assert_ne!(pushed_run(4, 16.0).0, flags);
    // No pushes asked for: none.
    let mut sim = Sim::default_robot().unwrap();
    let mut s = sim.reset(0.0, 3).unwrap();
    for _ in 0..14_000 {
        s = sim.step(&pd(&s, &REST_POSTURE));
        assert_eq!(s.flags & sensor_flags::PUSHED, 0);
    }
}
