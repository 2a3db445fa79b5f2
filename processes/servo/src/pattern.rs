//! The nominal joint trajectories of the appendix: side-to-side (eqs. 14–15), foot clearance
//! (eq. 16) and walking (eq. 17).
//!
//! Sign conventions. Our pitch joints all turn about +y (y to the left), so a positive hip
//! pitch swings the leg backwards and a positive knee pitch flexes the knee; a leg shortens
//! with the foot kept flat by (hip, knee, ankle) = (−f, +2f, −f). The paper writes eq. 16 as
//! (+f, −2f, −f) in its own joint conventions; the shape, a 1:2:1 flat-foot shortening, is the
//! same. `lift_sign` and `roll_sign` select the directions (docs/ARCHITECTURE.md: only one combination
//! steps).

use crate::params::{ServoParams, Task};
use cb_shm_types::joint::*;
use cb_shm_types::N_JOINTS;

/// Amplitudes in force, rad.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Amplitudes {
    /// A_h_roll.
    pub hip_roll: f64,
    /// A_a_roll.
    pub ankle_roll: f64,
    /// A_pitch.
    pub pitch: f64,
    /// A_step (policy output for stepping).
    pub step: f64,
    /// A_walk (policy output for walking).
    pub walk: f64,
    /// The factor on the torso balance's gains (a policy command's `2^torso_gain_log2`;
    /// 1 leaves [`ServoParams::torso_feedback`] as it is), dimensionless.
    pub torso_gain: f64,
}

impl Default for Amplitudes {
    /// Every amplitude 0, the torso balance's gains as the parameters give them.
    fn default() -> Self {
        Self {
            hip_roll: 0.0,
            ankle_roll: 0.0,
            pitch: 0.0,
            step: 0.0,
            walk: 0.0,
            torso_gain: 1.0,
        }
    }
}

/// Desired joint angles for oscillator phases `phase` (φ_c^1..4).
///
/// * side-to-side, both legs, phase φ_c^1: hip roll = s_r·A_h_roll·sin φ, ankle roll =
///   −s_r·A_a_roll·sin φ (eqs. 14, 15);
/// * clearance, right leg on φ_c^1, left on φ_c^3 = φ_c^1 + π: f = (A_pitch + A_step)·sin φ,
///   (hip, knee, ankle) += s_l·(−f, +2f, −f) (eq. 16);
/// * walking, right leg on φ_c^2, left on φ_c^4: w = A_walk·sin(φ + δ); hip += w, ankle −= w
///   (eq. 17, the foot kept flat).
pub fn desired_angles(p: &ServoParams, a: &Amplitudes, phase: &[f64; 4]) -> [f64; N_JOINTS] {
    let mut q = p.rest;
    let s1 = phase[0].sin();
    let roll_h = p.roll_sign * a.hip_roll * s1;
    let roll_a = -p.roll_sign * a.ankle_roll * s1;
    let delta = p.walk_phase_deg.to_radians();
    let ankle_off = if p.task == Task::Walking {
        p.walk_ankle_offset_deg.to_radians()
    } else {
        0.0
    };
    for (leg, clear_phase, walk_phase) in [
        (0usize, phase[0], phase[1]),
        (LEFT_OFFSET, phase[2], phase[3]),
    ] {
        q[leg + HIP_ROLL] += roll_h;
        q[leg + ANKLE_ROLL] += roll_a;
        let f = p.lift_sign * (a.pitch + a.step) * clear_phase.sin();
        q[leg + HIP_PITCH] -= f;
        q[leg + KNEE_PITCH] += 2.0 * f;
        q[leg + ANKLE_PITCH] -= f;
        if p.task == Task::Walking {
            let w = a.walk * (walk_phase + delta).sin();
            q[leg + HIP_PITCH] += w;
            q[leg + ANKLE_PITCH] -= w;
            q[leg + ANKLE_PITCH] += ankle_off;
        }
    }
    q
}

/// Adds the torso balance to the stance leg's desired hip pitch (the leg with the larger
/// `foot_force`, N): g·(k_θ·(θ − θ_ref) + k_ω·ω) of the base pitch θ (rad) and pitch rate ω
/// (rad/s), with [`ServoParams::torso_feedback`] = [k_θ, k_ω] and the factor `gain` = g
/// ([`Amplitudes::torso_gain`]). A positive hip pitch turns the pelvis back against the stance
/// thigh (docs/CONTROLLER.md). Nothing when both gains are zero.
#[inline]
pub fn add_torso_balance(
    p: &ServoParams,
    desired: &mut [f64; N_JOINTS],
    foot_force: &[f64; 2],
    pitch: f64,
    pitch_rate: f64,
    gain: f64,
) {
    let [kt, kw] = p.torso_feedback;
    let (kt, kw) = (gain * kt, gain * kw);
    if kt == 0.0 && kw == 0.0 {
        return;
    }
    let stance = if foot_force[0] >= foot_force[1] {
        0
    } else {
        LEFT_OFFSET
    };
    desired[stance + HIP_PITCH] += kt * (pitch - p.torso_pitch_ref) + kw * pitch_rate;
}

/// Adds the ankle strategy to both ankles' desired pitch: k_θ·(θ − θ_ref) + k_v·ẋ_com of the
/// base pitch θ (rad) and the COM's forward velocity ẋ_com (m/s), with
/// [`ServoParams::ankle_feedback`] = [k_θ, k_v], each ankle weighted by its foot's share of
/// `foot_force` (N), so that the term moves from foot to foot with the load and leaves a swing
/// foot alone. Nothing when both gains are zero or neither foot is loaded.
#[inline]
pub fn add_ankle_strategy(
    p: &ServoParams,
    desired: &mut [f64; N_JOINTS],
    foot_force: &[f64; 2],
    pitch: f64,
    com_vx: f64,
) {
    let [kt, kv] = p.ankle_feedback;
    let total = foot_force[0].max(0.0) + foot_force[1].max(0.0);
    if (kt == 0.0 && kv == 0.0) || total <= 0.0 {
        return;
    }
    let delta = kt * (pitch - p.torso_pitch_ref) + kv * com_vx;
    for (leg, f) in [(0usize, foot_force[0]), (LEFT_OFFSET, foot_force[1])] {
        desired[leg + ANKLE_PITCH] += delta * f.max(0.0) / total;
    }
}

/// PD joint servo: τ = kp·(θ_d − θ) − kd·θ̇, clamped to the effort limits, N·m.
#[inline]
pub fn pd_torque(
    p: &ServoParams,
    desired: &[f64; N_JOINTS],
    pos: &[f64; N_JOINTS],
    vel: &[f64; N_JOINTS],
) -> [f64; N_JOINTS] {
    let mut t = [0.0; N_JOINTS];
    for i in 0..N_JOINTS {
        let lim = p.effort_limit[i];
        t[i] = (p.kp[i] * (desired[i] - pos[i]) - p.kd[i] * vel[i]).clamp(-lim, lim);
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn stepping_pattern_matches_hand_computed_values() {
        let mut p = ServoParams::stepping();
        p.lift_sign = 1.0;
        p.roll_sign = 1.0;
        let a = Amplitudes {
            hip_roll: 4f64.to_radians(),
            ankle_roll: 4f64.to_radians(),
            pitch: 6f64.to_radians(),
            step: 1f64.to_radians(),
            walk: 0.0,
            torso_gain: 1.0,
        };
        // φ_c^1 = π/2: sin = 1; φ_c^3 = 3π/2: sin = −1.
        let phase = [PI / 2.0, PI, 3.0 * PI / 2.0, 0.0];
        let q = desired_angles(&p, &a, &phase);
        let d = |x: f64| x.to_radians();
        let f = d(7.0);
        let expect = [
            d(4.0),
            -0.2 - f,
            0.4 + 2.0 * f,
            -0.2 - f,
            -d(4.0),
            d(4.0),
            -0.2 + f,
            0.4 - 2.0 * f,
            -0.2 + f,
            -d(4.0),
        ];
        for i in 0..N_JOINTS {
            assert!(
                (q[i] - expect[i]).abs() < 1e-12,
                "joint {i}: {} vs {}",
                q[i],
                expect[i]
            );
        }
        // Flat feet: hip + knee + ankle pitch is the rest sum on both legs.
        assert!((q[1] + q[2] + q[3]).abs() < 1e-12);
        assert!((q[6] + q[7] + q[8]).abs() < 1e-12);
        // The signs flip the patterns and nothing else.
        p.lift_sign = -1.0;
        p.roll_sign = -1.0;
        let q2 = desired_angles(&p, &a, &phase);
        for i in 0..N_JOINTS {
            assert!(
                (q2[i] - p.rest[i] + (q[i] - p.rest[i])).abs() < 1e-12,
                "joint {i}"
            );
        }
    }

    #[test]
    fn walking_pattern_adds_the_phase_shifted_term() {
        let mut p = ServoParams::walking();
        p.walk_phase_deg = 90.0;
        p.walk_ankle_offset_deg = 0.0;
        let a = Amplitudes {
            walk: 0.1,
            ..Default::default()
        };
        // φ_c^2 = 0 → sin(0 + 90°) = 1 on the right; φ_c^4 = π → −1 on the left.
        let q = desired_angles(&p, &a, &[0.0, 0.0, PI, PI]);
        assert!((q[1] - (-0.2 + 0.1)).abs() < 1e-12);
        assert!((q[3] - (-0.2 - 0.1)).abs() < 1e-12);
        assert!((q[6] - (-0.2 - 0.1)).abs() < 1e-12);
        assert!((q[8] - (-0.2 + 0.1)).abs() < 1e-12);
        assert!((q[2] - 0.4).abs() < 1e-12);
    }

    #[test]
    fn pd_is_clamped_to_the_effort_limits() {
        let p = ServoParams::stepping();
        let t = pd_torque(&p, &[1.0; N_JOINTS], &[0.0; N_JOINTS], &[0.0; N_JOINTS]);
        assert_eq!(t[0], 300.0);
        assert_eq!(t[3], 200.0);
        let t = pd_torque(&p, &[0.0; N_JOINTS], &[0.01; N_JOINTS], &[0.1; N_JOINTS]);
        assert!((t[1] - (-20.0 - 5.0)).abs() < 1e-9);
    }
}
