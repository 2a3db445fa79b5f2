//! Controller parameters: Table I of the paper, the rest posture, the servo gains, and the
//! choices the paper leaves open. Loaded from TOML (`assets/params/*.toml`), with every
//! default embedded so a bare `cb-servo` runs.

use cb_shm_types::N_JOINTS;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;
use std::path::Path;

/// Which task the patterns serve.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Task {
    /// Stepping in place: eqs. 14–16; the policy modulates A_step.
    Stepping,
    /// Walking: eqs. 14–15 and 17; the policy modulates A_walk.
    Walking,
}

/// Which rate of ψ_roll the Poincaré section looks for a zero of.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SectionRate {
    /// The low-pass-filtered rate of ψ_roll itself. ψ_roll jumps with the COP at every
    /// touchdown, and its rate then crosses zero where the COM's sway does not turn.
    Filtered,
    /// The pendulum's angular velocity about its current pivot (the COP held where it is),
    /// from the COM's filtered velocity: zero where the COM's sway turns
    /// ([`crate::servo::pivot_roll_rate`]).
    Pivot,
}

/// Every number of the controller. Angles in rad unless the name says `_deg`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ServoParams {
    /// Task.
    pub task: Task,
    /// Natural frequency of the oscillators ω_c, rad/s (Table I: 3.5).
    pub omega_c: f64,
    /// Coupling constant K_c, 1/s (Table I: 10).
    pub k_c: f64,
    /// Desired phase differences α^1..4, rad (Appendix B: −π/2, 0, π/2, π).
    pub alpha: [f64; 4],
    /// Hip roll amplitude A_h_roll, degrees (Table I: 4.0 stepping, 3.5 walking).
    pub a_hip_roll_deg: f64,
    /// Ankle roll amplitude A_a_roll, degrees (Table I: 4.0 stepping, 3.5 walking).
    pub a_ankle_roll_deg: f64,
    /// Foot-clearance amplitude A_pitch, degrees (Table I: 6.0 stepping, 7.0 walking).
    pub a_pitch_deg: f64,
    /// Nominal A_step (no policy command), degrees (chosen here: 0, the paper's initial policy).
    pub a_step_nominal_deg: f64,
    /// Nominal A_walk (no policy command), degrees (chosen here).
    pub a_walk_nominal_deg: f64,
    /// Range a policy command's A_step is clamped to, degrees.
    pub a_step_range_deg: [f64; 2],
    /// Range a policy command's A_walk is clamped to, degrees.
    pub a_walk_range_deg: [f64; 2],
    /// Phase lead δ of the walking term, degrees: w = A_walk·sin(φ_c^2 + δ) (chosen here; the
    /// paper's eq. 17 has δ = 0 in its own joint conventions, see docs/CONTROLLER.md).
    pub walk_phase_deg: f64,
    /// Rest posture θ^res, rad, per joint in [`cb_shm_types::JOINT_NAMES`] order.
    pub rest: [f64; N_JOINTS],
    /// Extra ankle-pitch rest offset while walking, degrees (negative tilts the body back).
    pub walk_ankle_offset_deg: f64,
    /// Sign of the roll pattern (+1: eq. 14–15 as written in our axes).
    pub roll_sign: f64,
    /// Sign of the clearance pattern: +1 shortens the right leg when sin φ_c^1 > 0.
    pub lift_sign: f64,
    /// Proportional gains, N·m/rad.
    pub kp: [f64; N_JOINTS],
    /// Derivative gains, N·m·s/rad.
    pub kd: [f64; N_JOINTS],
    /// Torque limits, N·m (the URDF's effort limits).
    pub effort_limit: [f64; N_JOINTS],
    /// Damping of safe mode, N·m·s/rad (torque = −kd_safe·θ̇).
    pub kd_safe: f64,
    /// The amplitudes ramp in linearly over this time after a start or reset, s.
    pub ramp_s: f64,
    /// Walking: A_walk starts ramping in at this time, s.
    pub walk_start_s: f64,
    /// Walking: A_walk ramps in over this time, s.
    pub walk_ramp_s: f64,
    /// Walking: time constant of a first-order low-pass between the commanded A_walk and the
    /// one the pattern uses, s; 0 switches at once, as the paper's amplitude, constant between
    /// sections (eq. 10), does. A section-to-section change of A_walk otherwise steps both
    /// legs' desired hip and ankle pitch by ΔA·sin(φ + δ) within one tick. A constant
    /// command walks the same either way once the filter has settled (chosen here; 0 by
    /// default, docs/EXPERIMENTS.md "Smoothing the amplitude").
    pub walk_amplitude_tau_s: f64,
    /// Cut-off of the low-pass filter on the COP and ψ rates, Hz.
    pub rate_filter_hz: f64,
    /// Torso balance [k_θ, k_ω] (rad per rad, rad per rad/s): the stance leg's desired hip
    /// pitch gains k_θ·(θ − θ_ref) + k_ω·ω of the base's pitch θ and pitch rate ω (0, 0: off).
    pub torso_feedback: [f64; 2],
    /// θ_ref of the torso balance, rad.
    pub torso_pitch_ref: f64,
    /// The range a policy command's `torso_gain_log2` is clamped to: log₂ of the factor on
    /// `torso_feedback` (dimensionless; must hold 0, the factor 1 of a command that leaves
    /// the gains alone). [−2, 2] (factors ¼ to 4) by default, chosen here: wider than the
    /// learner's own range (`TorsoGain`, [−1, 1]), so that the servo's clamp only guards
    /// against a faulty command.
    pub torso_gain_log2_range: [f64; 2],
    /// Ankle strategy [k_θ, k_v] (rad per rad, rad per m/s): both ankles' desired pitch gain
    /// k_θ·(θ − θ_ref) + k_v·ẋ_com of the base pitch θ (θ_ref: `torso_pitch_ref`) and the COM's
    /// forward velocity, each ankle weighted by its foot's share of the load (0, 0: off).
    /// Chosen here, for compliant ankles (docs/EXPERIMENTS.md): a positive ankle pitch presses the
    /// toes down and pushes a forward-leaning body back.
    pub ankle_feedback: [f64; 2],
    /// Minimum time between two Poincaré sections, s (rejects noise double-crossings).
    pub section_refractory_s: f64,
    /// Which rate of ψ_roll the Poincaré section takes the zero of.
    pub section_rate: SectionRate,
    /// A policy command older than this is ignored (nominal amplitudes apply), ticks.
    pub policy_max_age_ticks: u64,
    /// A policy command answers one section (its amplitude is meant for the next step); once
    /// the servo has crossed this many sections after it without a newer command, it is
    /// ignored. A dead learner's last amplitude so lasts at most this many steps (chosen here:
    /// 2, one step of grace for a late answer).
    pub policy_max_sections: u64,
    /// Safe mode after this many ticks without a fresh sensor sample.
    pub stale_limit_ticks: u64,
    /// Robot time since the start (or the last section) after which a section sample marked
    /// [`section_end::STALLED`](cb_shm_types::section_end::STALLED) reports a gait that no
    /// longer crosses the section, s (chosen here: 10 s, seven step cycles; the learner ends
    /// the trial on it).
    pub no_section_timeout_s: f64,
    /// Control period, s.
    pub dt: f64,
}

impl Default for ServoParams {
    fn default() -> Self {
        Self::stepping()
    }
}

impl ServoParams {
    /// Stepping-in-place defaults (Table I, stepping column).
    pub fn stepping() -> Self {
        Self {
            task: Task::Stepping,
            omega_c: 3.5,
            k_c: 10.0,
            alpha: [-PI / 2.0, 0.0, PI / 2.0, PI],
            // Table I gives 4.0; on this model 4° rocks irregularly (period 1.0 s, ψ_roll
            // alternating 6–7°) and 5° steps cleanly (period 1.47 s), see docs/CONTROLLER.md.
            a_hip_roll_deg: 5.0,
            a_ankle_roll_deg: 5.0,
            a_pitch_deg: 6.0,
            a_step_nominal_deg: 0.0,
            a_walk_nominal_deg: 0.0,
            a_step_range_deg: [-3.0, 3.0],
            a_walk_range_deg: [0.0, 8.0],
            walk_phase_deg: 180.0,
            rest: [0.0, -0.2, 0.4, -0.2, 0.0, 0.0, -0.2, 0.4, -0.2, 0.0],
            walk_ankle_offset_deg: 0.0,
            roll_sign: 1.0,
            lift_sign: -1.0,
            kp: [2000.0; N_JOINTS],
            kd: [50.0; N_JOINTS],
            effort_limit: [
                300.0, 300.0, 300.0, 200.0, 200.0, 300.0, 300.0, 300.0, 200.0, 200.0,
            ],
            kd_safe: 20.0,
            ramp_s: 2.0,
            walk_start_s: 4.0,
            walk_ramp_s: 6.0,
            walk_amplitude_tau_s: 0.0,
            rate_filter_hz: 10.0,
            torso_feedback: [0.0, 0.0],
            torso_pitch_ref: 0.0,
            torso_gain_log2_range: [-2.0, 2.0],
            ankle_feedback: [0.0, 0.0],
            section_refractory_s: 0.5,
            // The pendulum's turning point (chosen here, docs/CONTROLLER.md): the
            // filtered rate's maximum of ψ_roll sat just after the COP's jump to the new foot,
            // and under perturbed amplitudes it also fired mid-sway 0.5 s after a section.
            section_rate: SectionRate::Pivot,
            policy_max_age_ticks: 5000,
            policy_max_sections: 2,
            stale_limit_ticks: 5,
            no_section_timeout_s: 10.0,
            dt: 1e-3,
        }
    }

    /// Walking defaults (Table I, walking column, and the walking term).
    pub fn walking() -> Self {
        Self {
            task: Task::Walking,
            // Table I gives 3.5° and 7.0°; on this model those fall sideways within 6 s, and
            // the stepping amplitudes walk (docs/CONTROLLER.md has the sweep).
            a_hip_roll_deg: 5.0,
            a_ankle_roll_deg: 5.0,
            a_pitch_deg: 6.0,
            // With the torso balance, 8° walks at ~0.12 m/s over the first 20 s and the gait
            // takes 0–16° (0.21 m/s at 16°; falls begin at 18°): docs/CONTROLLER.md.
            a_walk_nominal_deg: 8.0,
            a_walk_range_deg: [0.0, 16.0],
            walk_ankle_offset_deg: -2.0,
            // Chosen here (research/src/bin/fallprobe.rs): without it the walk fell forward in 15 % of
            // perturbed starts at its one working setting and in 90–100 % at any neighbour.
            torso_feedback: [1.0, 0.2],
            // Walking keeps the section its results were measured on (docs/CONTROLLER.md).
            section_rate: SectionRate::Filtered,
            ..Self::stepping()
        }
    }

    /// Reads a TOML file; keys left out keep the defaults of the file's `task`.
    pub fn load(path: &Path) -> Result<Self, ParamsError> {
        let src = std::fs::read_to_string(path)
            .map_err(|e| ParamsError(format!("{}: {e}", path.display())))?;
        Self::parse(&src, &path.display().to_string())
    }

    /// Parses TOML text (`source` names it in errors) and validates it.
    pub fn parse(src: &str, source: &str) -> Result<Self, ParamsError> {
        // The task decides the defaults the other keys override.
        #[derive(Deserialize)]
        struct TaskOnly {
            task: Option<Task>,
        }
        let task = toml::from_str::<toml::Table>(src)
            .ok()
            .and_then(|t| t.get("task").cloned())
            .and_then(|v| {
                TaskOnly::deserialize(toml::Value::Table(toml::Table::from_iter([(
                    "task".to_string(),
                    v,
                )])))
                .ok()
            })
            .and_then(|t| t.task)
            .unwrap_or(Task::Stepping);
        let base = match task {
            Task::Stepping => Self::stepping(),
            Task::Walking => Self::walking(),
        };
        let p = cb_runtime::settings::overlay_checked(&base, src, source, Self::validate)
            .map_err(|e| ParamsError(e.to_string()))?;
        Ok(p)
    }

    /// Checks ranges.
    pub fn validate(&self) -> Result<(), String> {
        let all = [
            self.omega_c,
            self.k_c,
            self.dt,
            self.ramp_s,
            self.rate_filter_hz,
        ];
        if all.iter().any(|v| !v.is_finite() || *v <= 0.0) {
            return Err("omega_c, k_c, dt, ramp_s and rate_filter_hz must be positive".into());
        }
        if !self.walk_amplitude_tau_s.is_finite() || self.walk_amplitude_tau_s < 0.0 {
            return Err("walk_amplitude_tau_s must be finite and non-negative".into());
        }
        if self
            .torso_feedback
            .iter()
            .chain(&self.ankle_feedback)
            .chain([&self.torso_pitch_ref])
            .any(|v| !v.is_finite())
        {
            return Err("torso_feedback, ankle_feedback and torso_pitch_ref must be finite".into());
        }
        if self
            .kp
            .iter()
            .chain(&self.kd)
            .chain(&self.effort_limit)
            .any(|v| !v.is_finite() || *v < 0.0)
        {
            return Err("gains and effort limits must be finite and non-negative".into());
        }
        let [glo, ghi] = self.torso_gain_log2_range;
        if !(glo.is_finite() && ghi.is_finite() && glo <= 0.0 && 0.0 <= ghi) {
            return Err("torso_gain_log2_range must be finite and hold 0".into());
        }
        if self.a_step_range_deg[0] > self.a_step_range_deg[1]
            || self.a_walk_range_deg[0] > self.a_walk_range_deg[1]
        {
            return Err("amplitude ranges must be [min, max]".into());
        }
        Ok(())
    }
}

/// A parameter file is unreadable or invalid.
#[derive(Debug, thiserror::Error)]
#[error("servo parameters: {0}")]
pub struct ParamsError(pub String);
