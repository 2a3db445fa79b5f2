//! The servo core: one call per 1 ms tick turns the newest sensor state (and policy command)
//! into joint torques, the oscillator state, and — at each Poincaré section — a section sample.
//!
//! Poincaré section (chosen here, documented in docs/CONTROLLER.md): the captions of Figs. 5
//! and 8 define it as dψ_roll/dt = 0, with ψ_roll > 0, one per step cycle. Which rate is
//! [`SectionRate`]: stepping takes the pendulum's turning point over the stance foot (its
//! rate about the pivot crosses from − to +, ψ_roll at its minimum); walking keeps the maximum
//! of the filtered ψ_roll (+ to −). (Sec. II's ψ_roll = 0 would make the stepping reward of
//! eq. 10 a constant at the section.)

use crate::oscillator::{robot_phase, simplified_cop, Oscillators, RateFilter};
use crate::params::{SectionRate, ServoParams, Task};
use crate::pattern::{
    add_ankle_strategy, add_torso_balance, desired_angles, pd_torque, Amplitudes,
};
use cb_shm_types::{
    command_mode, section_end, sensor_flags, JointCommand, OscillatorState, PolicyCommand,
    SectionSample, SensorState, N_JOINTS, STATE_DIM,
};

/// What one tick produces.
#[derive(Debug, Clone, Copy)]
pub struct ServoOutput {
    /// Torques for the robot.
    pub command: JointCommand,
    /// Internal state, for logs and plots.
    pub oscillator: OscillatorState,
    /// A section sample when this tick crossed the Poincaré section (or the robot fell).
    pub section: Option<SectionSample>,
}

/// ψ_roll and ψ_pitch: the angles of the COP→COM pendulum (Fig. 2), rad.
/// ψ_roll > 0 when the COM is left (+y) of the COP; ψ_pitch > 0 when it is ahead (+x).
#[inline]
pub fn pendulum_angles(s: &SensorState) -> (f64, f64) {
    let dz = s.com[2].max(1e-3);
    (
        (s.com[1] - s.cop[1]).atan2(dz),
        (s.com[0] - s.cop[0]).atan2(dz),
    )
}

/// dψ_roll/dt about the pendulum's current pivot, rad/s: the rate of atan2(y_com − y_cop,
/// z_com) with the COP held where it is, (ẏ z − Δy ż)/(z² + Δy²), from the filtered COM
/// velocity (`com_dy`, `com_dz`, m/s). Zero where the COM's lateral sway turns; a COP jump
/// from foot to foot does not move it ([`SectionRate::Pivot`]).
#[inline]
pub fn pivot_roll_rate(s: &SensorState, com_dy: f64, com_dz: f64) -> f64 {
    pivot_rate(s, 1, com_dy, com_dz)
}

/// The rate of atan2(com[axis] − cop[axis], z_com) with the COP held, rad/s, from the COM's
/// velocity along `axis` (`v`) and up (`vz`), m/s: (v z − Δ vz)/(z² + Δ²).
#[inline]
fn pivot_rate(s: &SensorState, axis: usize, v: f64, vz: f64) -> f64 {
    let z = s.com[2].max(1e-3);
    let d = s.com[axis] - s.cop[axis];
    (v * z - d * vz) / (z * z + d * d)
}

/// dψ_pitch/dt about the pendulum's current pivot, rad/s: the rate of atan2(x_com − x_cop, z_com)
/// with the COP held where it is, (ẋ z − Δx ż)/(z² + Δx²), from the filtered COM velocity
/// (`com_dx`, `com_dz`, m/s).
///
/// Chosen here over the filtered rate of ψ_pitch itself (docs/DECISIONS.md): the COP jumps
/// from foot to foot at every touchdown, near the walking section, and a differentiated jump
/// made dψ_pitch/dt at the section swing by ±1 rad/s from step to step at any amplitude. The
/// pendulum's angular velocity is its rotation about the pivot; a pivot switch is not one.
#[inline]
pub fn pivot_pitch_rate(s: &SensorState, com_dx: f64, com_dz: f64) -> f64 {
    pivot_rate(s, 0, com_dx, com_dz)
}

/// The full state x^f of a sensor sample: base roll, pitch, yaw, 10 joint angles, then the 13
/// velocities (paper Sec. IV-A).
#[inline]
pub fn full_state(s: &SensorState) -> [f64; STATE_DIM] {
    let mut x = [0.0; STATE_DIM];
    x[..3].copy_from_slice(&s.base_rpy);
    x[3..13].copy_from_slice(&s.joint_pos);
    x[13..16].copy_from_slice(&s.base_rpy_rate);
    x[16..26].copy_from_slice(&s.joint_vel);
    x
}

fn finite(s: &SensorState) -> bool {
    s.joint_pos
        .iter()
        .chain(&s.joint_vel)
        .chain(&s.base_rpy)
        .chain(&s.base_rpy_rate)
        .chain(&s.foot_force)
        .chain(&s.cop)
        .chain(&s.com)
        .all(|v| v.is_finite())
}

/// The hard-real-time servo core. Allocation-free after construction.
#[derive(Debug, Clone)]
pub struct Servo {
    p: ServoParams,
    osc: Oscillators,
    cop_rate: RateFilter,
    roll_rate: RateFilter,
    /// Filtered COM velocity, forward (x) and vertical (z), m/s: dψ_pitch/dt about the pivot.
    com_x_rate: RateFilter,
    com_z_rate: RateFilter,
    /// Filtered COM lateral velocity, m/s: dψ_roll/dt about the pivot.
    com_y_rate: RateFilter,
    /// Time since start or the last reset, s.
    t: f64,
    tick: u64,
    last_sensor: Option<SensorState>,
    stale_ticks: u64,
    policy: Option<(PolicyCommand, u64)>,
    /// A_walk in force after the low-pass of `walk_amplitude_tau_s` (before the walk ramp),
    /// rad; the command itself when τ = 0.
    walk_smoothed: f64,
    policy_clamped: u64,
    section_index: u64,
    last_section_t: f64,
    prev_roll_rate: f64,
    fall_reported: bool,
    /// The left foot has carried more of the load than the right since the last section (the
    /// turning-point section waits for it: one section per weight shift, [`SectionRate::Pivot`]).
    shifted: bool,
    safe: bool,
    safe_entries: u64,
}

impl Servo {
    /// A servo with parameters `p`.
    pub fn new(p: ServoParams) -> Self {
        Self {
            osc: Oscillators::new(p.omega_c, p.k_c, p.alpha),
            cop_rate: RateFilter::new(p.rate_filter_hz, p.dt),
            roll_rate: RateFilter::new(p.rate_filter_hz, p.dt),
            com_x_rate: RateFilter::new(p.rate_filter_hz, p.dt),
            com_z_rate: RateFilter::new(p.rate_filter_hz, p.dt),
            com_y_rate: RateFilter::new(p.rate_filter_hz, p.dt),
            t: 0.0,
            tick: 0,
            last_sensor: None,
            stale_ticks: 0,
            policy: None,
            walk_smoothed: p.a_walk_nominal_deg.to_radians(),
            policy_clamped: 0,
            section_index: 0,
            last_section_t: f64::NEG_INFINITY,
            prev_roll_rate: 0.0,
            fall_reported: false,
            shifted: true,
            safe: false,
            safe_entries: 0,
            p,
        }
    }

    /// The parameters.
    pub fn params(&self) -> &ServoParams {
        &self.p
    }

    /// Whether the servo is in safe mode (damping only).
    pub fn safe_mode(&self) -> bool {
        self.safe
    }

    /// Times safe mode was entered.
    pub fn safe_entries(&self) -> u64 {
        self.safe_entries
    }

    /// Policy commands whose amplitude was outside the allowed range (clamped) or not finite
    /// (dropped).
    pub fn policy_rejected(&self) -> u64 {
        self.policy_clamped
    }

    /// Takes a policy command (applied from the next tick until it is older than
    /// `policy_max_age_ticks`, or `policy_max_sections` sections have passed after the one it
    /// answers). A non-finite amplitude is dropped; an out-of-range one clamped. A command
    /// that ends the trial (`request_reset`) carries no amplitude for the next one: it clears
    /// the policy, and the nominal amplitudes run until the learner answers a section of the
    /// new trial (the reset clears it anyway; this also holds when the command lands after
    /// the reset, as a restarted learner's may).
    pub fn set_policy(&mut self, mut cmd: PolicyCommand) {
        if cmd.request_reset != 0 {
            self.policy = None;
            return;
        }
        if !cmd.a_step.is_finite() || !cmd.a_walk.is_finite() || !cmd.torso_gain_log2.is_finite() {
            self.policy_clamped += 1;
            return;
        }
        let (s0, s1) = (
            self.p.a_step_range_deg[0].to_radians(),
            self.p.a_step_range_deg[1].to_radians(),
        );
        let (w0, w1) = (
            self.p.a_walk_range_deg[0].to_radians(),
            self.p.a_walk_range_deg[1].to_radians(),
        );
        let [g0, g1] = self.p.torso_gain_log2_range;
        let (a, w) = (cmd.a_step.clamp(s0, s1), cmd.a_walk.clamp(w0, w1));
        let g = cmd.torso_gain_log2.clamp(g0, g1);
        if a != cmd.a_step || w != cmd.a_walk || g != cmd.torso_gain_log2 {
            self.policy_clamped += 1;
        }
        cmd.a_step = a;
        cmd.a_walk = w;
        cmd.torso_gain_log2 = g;
        self.policy = Some((cmd, self.tick));
    }

    /// Advances A_walk's low-pass by `dt` s towards the command in force and returns the
    /// amplitudes in force now, rad, and whether a fresh policy command supplies them. With
    /// `walk_amplitude_tau_s = 0` A_walk is the command itself.
    fn advance_amplitudes(&mut self, dt: f64) -> (Amplitudes, bool) {
        let p = &self.p;
        let ramp = (self.t / p.ramp_s).clamp(0.0, 1.0);
        let fresh = self.policy.filter(|(c, at)| {
            self.tick.saturating_sub(*at) <= p.policy_max_age_ticks
                && self.section_index <= c.section_index + p.policy_max_sections
        });
        let (step, walk, torso_gain) = match fresh {
            // 2⁰ = 1 exactly: a command that leaves the gains alone multiplies them by 1.
            Some((c, _)) => (c.a_step, c.a_walk, c.torso_gain_log2.exp2()),
            None => (
                p.a_step_nominal_deg.to_radians(),
                p.a_walk_nominal_deg.to_radians(),
                1.0,
            ),
        };
        self.walk_smoothed = if p.walk_amplitude_tau_s > 0.0 {
            let k = (dt / p.walk_amplitude_tau_s).min(1.0);
            self.walk_smoothed + k * (walk - self.walk_smoothed)
        } else {
            walk
        };
        let walk_ramp = if p.task == Task::Walking {
            ((self.t - p.walk_start_s) / p.walk_ramp_s.max(1e-9)).clamp(0.0, 1.0)
        } else {
            0.0
        };
        (
            Amplitudes {
                hip_roll: ramp * p.a_hip_roll_deg.to_radians(),
                ankle_roll: ramp * p.a_ankle_roll_deg.to_radians(),
                pitch: ramp * p.a_pitch_deg.to_radians(),
                step: ramp * step,
                walk: walk_ramp * self.walk_smoothed,
                torso_gain,
            },
            fresh.is_some(),
        )
    }

    /// Starts the gait over from its reset posture, as the servo does by itself when the
    /// sensor's `reset_count` changes: oscillators, filters, the section count and the
    /// policy command go back to their initial state (the tick counter, the stale-data
    /// watch and its counters do not). For a driver that hands the servo a new simulation
    /// (`cb experiment`).
    pub fn restart(&mut self) {
        self.osc.reset();
        self.cop_rate.reset();
        self.roll_rate.reset();
        self.com_x_rate.reset();
        self.com_z_rate.reset();
        self.com_y_rate.reset();
        self.t = 0.0;
        self.section_index = 0;
        self.last_section_t = f64::NEG_INFINITY;
        self.prev_roll_rate = 0.0;
        self.fall_reported = false;
        self.shifted = true;
        self.policy = None;
        self.walk_smoothed = self.p.a_walk_nominal_deg.to_radians();
    }

    /// The command that leaves the robot safe when the servo stops: damping (`kd_safe`) of the
    /// last sensor state's joint velocities, in `SAFE_DAMPING` mode, for that state's tick.
    /// `None` before any state.
    pub fn stop_command(&self) -> Option<JointCommand> {
        let s = self.last_sensor?;
        let mut c = JointCommand::default();
        c.header.tick = s.header.tick;
        c.sensor_stamp_ns = s.header.stamp_ns;
        c.mode = command_mode::SAFE_DAMPING;
        for i in 0..N_JOINTS {
            let v = if s.joint_vel[i].is_finite() {
                s.joint_vel[i]
            } else {
                0.0
            };
            let lim = self.p.effort_limit[i];
            c.torque[i] = (-self.p.kd_safe * v).clamp(-lim, lim);
        }
        Some(c)
    }

    /// One 1 ms tick. `sensor` is the sample that arrived since the last tick, if any.
    pub fn step(&mut self, sensor: Option<&SensorState>) -> ServoOutput {
        self.tick += 1;
        let dt = self.p.dt;
        let mut out = ServoOutput {
            command: JointCommand::default(),
            oscillator: OscillatorState::default(),
            section: None,
        };
        match sensor {
            Some(s) if finite(s) => {
                if self
                    .last_sensor
                    .is_some_and(|l| l.reset_count != s.reset_count)
                {
                    self.restart();
                }
                self.last_sensor = Some(*s);
                self.stale_ticks = 0;
            }
            Some(_) => {
                // Non-finite data: treat as no data.
                self.stale_ticks = self.stale_ticks.max(self.p.stale_limit_ticks + 1);
            }
            None => self.stale_ticks += 1,
        }
        let stale = self.stale_ticks > self.p.stale_limit_ticks || self.last_sensor.is_none();
        if stale && !self.safe {
            self.safe_entries += 1;
        }
        self.safe = stale;
        let Some(s) = self.last_sensor else {
            out.command.mode = command_mode::SAFE_DAMPING;
            out.oscillator.safe_mode = 1;
            return out;
        };
        out.command.header.tick = s.header.tick;
        out.command.sensor_stamp_ns = s.header.stamp_ns;
        if self.safe {
            for i in 0..N_JOINTS {
                let v = if s.joint_vel[i].is_finite() {
                    s.joint_vel[i]
                } else {
                    0.0
                };
                let lim = self.p.effort_limit[i];
                out.command.torque[i] = (-self.p.kd_safe * v).clamp(-lim, lim);
            }
            out.command.mode = command_mode::SAFE_DAMPING;
            out.oscillator.safe_mode = 1;
            out.oscillator.phase = self.osc.phase;
            return out;
        }

        // Phase detection (eq. 12) and oscillators (eq. 13).
        let y = simplified_cop(s.foot_force[0], s.foot_force[1]);
        let y_rate = self.cop_rate.update(y);
        let phi = robot_phase(y, y_rate, self.p.omega_c);
        self.osc.step(phi, dt);

        // Pendulum state.
        let (psi_roll, psi_pitch) = pendulum_angles(&s);
        let filtered_roll_rate = self.roll_rate.update(psi_roll);
        let com_dz = self.com_z_rate.update(s.com[2]);
        let com_dy = self.com_y_rate.update(s.com[1]);
        let roll_rate = match self.p.section_rate {
            SectionRate::Filtered => filtered_roll_rate,
            SectionRate::Pivot => pivot_roll_rate(&s, com_dy, com_dz),
        };
        let pitch_rate = pivot_pitch_rate(&s, self.com_x_rate.update(s.com[0]), com_dz);

        let (amp, policy_active) = self.advance_amplitudes(dt);
        let mut desired = desired_angles(&self.p, &amp, &self.osc.phase);
        add_torso_balance(
            &self.p,
            &mut desired,
            &s.foot_force,
            s.base_rpy[1],
            s.base_rpy_rate[1],
            amp.torso_gain,
        );
        add_ankle_strategy(
            &self.p,
            &mut desired,
            &s.foot_force,
            s.base_rpy[1],
            s.com_vel[0],
        );
        out.command.torque = pd_torque(&self.p, &desired, &s.joint_pos, &s.joint_vel);
        out.command.mode = command_mode::NORMAL;

        let o = &mut out.oscillator;
        o.header.tick = s.header.tick;
        o.phase = self.osc.phase;
        o.robot_phase = phi;
        o.cop_y = y;
        o.cop_y_rate = y_rate;
        o.psi_roll = psi_roll;
        o.psi_pitch = psi_pitch;
        o.psi_roll_rate = roll_rate;
        o.psi_pitch_rate = pitch_rate;
        o.desired_pos = desired;
        o.a_step = amp.step;
        o.a_walk = amp.walk;
        o.policy_active = u32::from(policy_active);

        // Poincaré section: a zero of dψ_roll/dt with ψ_roll > 0, after the ramp-in.
        let fallen = s.flags & sensor_flags::FALLEN != 0;
        let turned = match self.p.section_rate {
            // A maximum of the filtered ψ_roll: in practice the peak just after the COP has
            // jumped to the new stance foot.
            SectionRate::Filtered => self.prev_roll_rate > 0.0 && roll_rate <= 0.0,
            // The pendulum's turning point over the (right) stance foot: the COM's sway stops
            // nearest above its pivot, ψ_roll at its minimum. Only once the left foot has
            // carried the load since the last section: one section per step cycle by
            // construction, whatever the pendulum does within one stance.
            SectionRate::Pivot => {
                self.shifted |= s.foot_force[1] > s.foot_force[0];
                self.shifted && self.prev_roll_rate < 0.0 && roll_rate >= 0.0
            }
        };
        let crossed = turned
            && psi_roll > 0.0
            && self.t >= self.p.ramp_s
            && self.t - self.last_section_t >= self.p.section_refractory_s;
        self.prev_roll_rate = roll_rate;
        // A gait that stops crossing the section (it stands still, or rocks below ψ_roll = 0)
        // reports so once per timeout: the learner ends the trial on it.
        let since = self.t - self.last_section_t.max(0.0);
        let stalled = !crossed && !fallen && since > self.p.no_section_timeout_s;
        if (crossed && !fallen) || (fallen && !self.fall_reported) || stalled {
            self.fall_reported |= fallen;
            self.shifted = false;
            self.last_section_t = self.t;
            let mut sec = SectionSample::default();
            sec.header.tick = s.header.tick;
            sec.section_index = self.section_index;
            sec.time_s = s.time_s;
            sec.xf = full_state(&s);
            sec.u = match self.p.task {
                Task::Stepping => amp.step,
                Task::Walking => amp.walk,
            };
            sec.psi_roll = psi_roll;
            sec.psi_pitch = psi_pitch;
            sec.psi_roll_rate = roll_rate;
            sec.psi_pitch_rate = pitch_rate;
            sec.base_pos = s.base_pos;
            sec.base_lin_vel = s.base_lin_vel;
            sec.fallen = if fallen {
                section_end::FALLEN
            } else if stalled {
                section_end::STALLED
            } else {
                section_end::NONE
            };
            sec.reset_count = s.reset_count;
            sec.flags = s.flags;
            self.section_index += 1;
            out.section = Some(sec);
        }
        self.t += dt;
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(com: [f64; 3], cop: [f64; 2]) -> SensorState {
        let mut s = SensorState::default();
        s.com = com;
        s.cop = cop;
        s
    }

    #[test]
    fn the_pitch_rate_is_the_rotation_about_a_fixed_pivot_and_ignores_a_cop_jump() {
        // COM 0.5 m up, 0.05 m ahead of the COP, moving forward at 0.2 m/s and down at
        // 0.01 m/s: the rate equals the time derivative of atan2(Δx, z) with the COP held.
        let (com, cop) = ([0.05, 0.0, 0.5], [0.0, 0.0]);
        let (vx, vz, h) = (0.2, -0.01, 1e-6);
        let angle = |t: f64| (com[0] + vx * t - cop[0]).atan2(com[2] + vz * t);
        let fd = (angle(h) - angle(-h)) / (2.0 * h);
        let r = pivot_pitch_rate(&state(com, cop), vx, vz);
        assert!((r - fd).abs() < 1e-6, "{r} vs {fd}");
        // The COP jumping 0.1 m forward (a touchdown) changes the geometry, not the rate's
        // order of magnitude: no 1/dt term.
        let after = pivot_pitch_rate(&state(com, [0.1, 0.0]), vx, vz);
        assert!((after - r).abs() < 0.05, "{r} -> {after}");
        assert!(after > 0.3 && after < 0.5, "{after}");
    }

    #[test]
    fn the_roll_rate_about_the_pivot_is_the_lateral_rotation_and_ignores_a_cop_jump() {
        // COM 0.5 m up, 0.04 m left of the COP, moving right at 0.1 m/s and up at 0.02 m/s.
        let (com, cop) = ([0.0, 0.04, 0.5], [0.0, 0.0]);
        let (vy, vz, h) = (-0.1, 0.02, 1e-6);
        let angle = |t: f64| (com[1] + vy * t - cop[1]).atan2(com[2] + vz * t);
        let fd = (angle(h) - angle(-h)) / (2.0 * h);
        let r = pivot_roll_rate(&state(com, cop), vy, vz);
        assert!((r - fd).abs() < 1e-6, "{r} vs {fd}");
        assert!(r < 0.0, "moving towards the pivot: ψ_roll falls");
        // A COP jump of 0.1 m to the other foot keeps the rate's sign and size; a COM at rest
        // laterally (the sway's turning point) gives a rate near zero wherever the COP is.
        let after = pivot_roll_rate(&state(com, [0.0, -0.1]), vy, vz);
        assert!(after < 0.0 && (after - r).abs() < 0.05, "{r} -> {after}");
        let turning = pivot_roll_rate(&state(com, [0.0, -0.1]), 0.0, 0.0);
        assert!(turning.abs() < 1e-12, "{turning}");
    }

    #[test]
    fn the_stop_command_damps_the_last_state_in_safe_mode() {
        let mut servo = Servo::new(ServoParams::stepping());
        assert!(servo.stop_command().is_none(), "no state yet");
        let mut s = state([0.0, 0.0, 0.8], [0.0, 0.0]);
        s.header.tick = 41;
        s.joint_vel = [0.5; N_JOINTS];
        s.joint_vel[3] = -0.25;
        servo.step(Some(&s));
        let c = servo.stop_command().unwrap();
        assert_eq!((c.header.tick, c.mode), (41, command_mode::SAFE_DAMPING));
        let p = ServoParams::stepping();
        assert!(
            (c.torque[0] + p.kd_safe * 0.5).abs() < 1e-12,
            "{}",
            c.torque[0]
        );
        assert!(
            (c.torque[3] - p.kd_safe * 0.25).abs() < 1e-12,
            "{}",
            c.torque[3]
        );
    }

    #[test]
    fn the_torso_balance_moves_only_the_stance_hip_by_its_gains() {
        let mut s = state([0.0, 0.0, 0.8], [0.0, 0.0]);
        s.base_rpy[1] = 0.1;
        s.base_rpy_rate[1] = -0.5;
        s.foot_force = [100.0, 800.0]; // left stance
        let mut on = ServoParams::walking();
        on.torso_feedback = [1.0, 0.2];
        on.torso_pitch_ref = 0.02;
        let mut off = on.clone();
        off.torso_feedback = [0.0, 0.0];
        let a = Servo::new(on).step(Some(&s)).oscillator.desired_pos;
        let b = Servo::new(off).step(Some(&s)).oscillator.desired_pos;
        let want = 1.0 * (0.1 - 0.02) + 0.2 * -0.5;
        let left_hip = cb_shm_types::joint::LEFT_OFFSET + cb_shm_types::joint::HIP_PITCH;
        for i in 0..N_JOINTS {
            let d = a[i] - b[i];
            let expect = if i == left_hip { want } else { 0.0 };
            assert!((d - expect).abs() < 1e-12, "joint {i}: {d} vs {expect}");
        }
    }

    #[test]
    fn a_policy_commands_torso_gain_scales_the_balance_and_is_checked() {
        let mut s = state([0.0, 0.0, 0.8], [0.0, 0.0]);
        s.base_rpy[1] = 0.1;
        s.base_rpy_rate[1] = -0.5;
        s.foot_force = [800.0, 100.0]; // right stance
        let mut on = ServoParams::walking();
        on.torso_feedback = [1.0, 0.2];
        let mut off = on.clone();
        off.torso_feedback = [0.0, 0.0];
        let p = on.clone();
        let hip = cb_shm_types::joint::HIP_PITCH;
        let term = |log2: f64| {
            let cmd = PolicyCommand {
                a_step: p.a_step_nominal_deg.to_radians(),
                a_walk: p.a_walk_nominal_deg.to_radians(),
                torso_gain_log2: log2,
                ..Default::default()
            };
            let mut with = Servo::new(on.clone());
            let mut without = Servo::new(off.clone());
            with.set_policy(cmd);
            without.set_policy(cmd);
            let d = with.step(Some(&s)).oscillator.desired_pos[hip]
                - without.step(Some(&s)).oscillator.desired_pos[hip];
            (d, with.policy_clamped)
        };
        let want = 0.1 + 0.2 * -0.5;
        let (one, c) = term(0.0);
        assert!((one - want).abs() < 1e-12 && c == 0, "{one} {c}");
        let (two, _) = term(1.0);
        assert!((two - 2.0 * want).abs() < 1e-12, "{two}");
        // Past the range: clamped to its top, 2² = 4, and counted.
        let (top, c) = term(9.0);
        assert!((top - 4.0 * want).abs() < 1e-12 && c == 1, "{top} {c}");
        // Not finite: the command is dropped, the nominal gains stay.
        let (nan, c) = term(f64::NAN);
        assert!((nan - want).abs() < 1e-12 && c == 1, "{nan} {c}");
    }

    #[test]
    fn the_ankle_strategy_moves_the_ankle_pitches_by_load_share() {
        let mut s = state([0.0, 0.0, 0.8], [0.0, 0.0]);
        s.base_rpy[1] = 0.05;
        s.com_vel[0] = 0.2;
        s.foot_force = [300.0, 100.0]; // right foot carries 3/4
        let mut on = ServoParams::stepping();
        on.ankle_feedback = [2.0, 1.0];
        on.torso_pitch_ref = 0.01;
        let mut off = on.clone();
        off.ankle_feedback = [0.0, 0.0];
        let a = Servo::new(on.clone()).step(Some(&s)).oscillator.desired_pos;
        let b = Servo::new(off).step(Some(&s)).oscillator.desired_pos;
        let want = 2.0 * (0.05 - 0.01) + 1.0 * 0.2;
        use cb_shm_types::joint::{ANKLE_PITCH, LEFT_OFFSET};
        for i in 0..N_JOINTS {
            let d = a[i] - b[i];
            let expect = match i {
                ANKLE_PITCH => 0.75 * want,
                j if j == LEFT_OFFSET + ANKLE_PITCH => 0.25 * want,
                _ => 0.0,
            };
            assert!((d - expect).abs() < 1e-12, "joint {i}: {d} vs {expect}");
        }
        // No load on either foot (airborne): no term, and no division by zero.
        s.foot_force = [0.0, 0.0];
        let c = Servo::new(on).step(Some(&s)).oscillator.desired_pos;
        assert!(c.iter().zip(&b).all(|(x, y)| x == y && x.is_finite()));
    }

    #[test]
    fn the_state_names_label_the_full_state_in_order() {
        use cb_shm_types::{JOINT_NAMES, STATE_NAMES};
        let mut s = SensorState::default();
        for i in 0..3 {
            s.base_rpy[i] = 1.0 + i as f64;
            s.base_rpy_rate[i] = 101.0 + i as f64;
        }
        for i in 0..N_JOINTS {
            s.joint_pos[i] = 10.0 + i as f64;
            s.joint_vel[i] = 110.0 + i as f64;
        }
        let x = full_state(&s);
        let base = ["base_roll", "base_pitch", "base_yaw"];
        for (k, name) in STATE_NAMES.iter().enumerate() {
            let (stem, rate) = match name.strip_suffix("_rate") {
                Some(stem) => (stem, 100.0),
                None => (*name, 0.0),
            };
            let want = match base.iter().position(|b| *b == stem) {
                Some(i) => 1.0 + i as f64,
                None => 10.0 + JOINT_NAMES.iter().position(|j| *j == stem).unwrap() as f64,
            } + rate;
            assert_eq!(x[k], want, "{name}");
        }
    }

    /// A_walk in force after `ticks` more ticks of a standing sensor sample.
    fn a_walk_after(servo: &mut Servo, ticks: usize) -> f64 {
        let s = state([0.0, 0.0, 0.8], [0.0, 0.0]);
        let mut a = f64::NAN;
        for _ in 0..ticks {
            a = servo.step(Some(&s)).oscillator.a_walk;
        }
        a
    }

    #[test]
    fn the_walk_amplitude_switches_at_once_by_default_and_follows_a_low_pass_with_a_tau() {
        let mut p = ServoParams::walking();
        (p.walk_start_s, p.walk_ramp_s) = (0.0, 0.1);
        let (nominal, target) = (p.a_walk_nominal_deg.to_radians(), 12f64.to_radians());
        let command = PolicyCommand {
            header: Default::default(),
            section_index: 0,
            a_step: p.a_step_nominal_deg.to_radians(),
            a_walk: target,
            request_reset: 0,
            reset_seed: 0,
            torso_gain_log2: 0.0,
        };
        // The paper's switch: the next tick runs the commanded amplitude.
        let mut instant = Servo::new(p.clone());
        assert!((a_walk_after(&mut instant, 200) - nominal).abs() < 1e-12);
        instant.set_policy(command);
        assert!((a_walk_after(&mut instant, 1) - target).abs() < 1e-12);

        // τ = 0.2 s: 63 % of the step after 0.2 s, settled (< 0.1 % of it) after 2 s.
        p.walk_amplitude_tau_s = 0.2;
        let mut smooth = Servo::new(p);
        assert!((a_walk_after(&mut smooth, 200) - nominal).abs() < 1e-12);
        smooth.set_policy(command);
        let step = target - nominal;
        let first = a_walk_after(&mut smooth, 1) - nominal;
        assert!(first > 0.0 && first < 0.01 * step, "{first}");
        let at_tau = (a_walk_after(&mut smooth, 199) - nominal) / step;
        assert!((at_tau - 0.632).abs() < 0.01, "{at_tau}");
        let settled = a_walk_after(&mut smooth, 1800);
        assert!((settled - target).abs() < 1e-3 * step, "{settled}");
        // A restart starts the filter over at the nominal amplitude (the policy is cleared).
        smooth.restart();
        let back = a_walk_after(&mut smooth, 200);
        assert!((back - nominal).abs() < 1e-12, "{back} vs {nominal}");
    }

    #[test]
    fn a_negative_or_non_finite_walk_amplitude_tau_is_refused() {
        for bad in ["-0.1", "nan", "inf"] {
            let src = format!("task = \"walking\"\nwalk_amplitude_tau_s = {bad}\n");
            let e = ServoParams::parse(&src, "test").unwrap_err().to_string();
            assert!(e.contains("walk_amplitude_tau_s"), "{bad}: {e}");
        }
        let ok = ServoParams::parse("task = \"walking\"\nwalk_amplitude_tau_s = 0.2\n", "t");
        assert_eq!(ok.unwrap().walk_amplitude_tau_s, 0.2);
    }
}
