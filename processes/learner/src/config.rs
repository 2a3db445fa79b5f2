//! The learner's settings: the task, the feature kind, every number of its configuration
//! with its default, and a settings file over them ([`LearnerConfig`]).

use crate::actor_critic::AcConfig;
use crate::learner::*;
use cb_kdr::KdrOptions;
use serde::{Deserialize, Serialize};

/// The task, deciding the reward, the KDR target and the modulated amplitude.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LearnTask {
    /// Modulate A_step; reward eq. 10; Y = ψ_roll(k+1); d = 1.
    Stepping,
    /// Modulate A_walk; reward eq. 11; Y = dψ_pitch/dt(k+1); d = 3.
    Walking,
}

/// Which features the policy sees.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FeatureKind {
    /// B from KDR.
    Kdr,
    /// A random orthonormal B (the paper's baseline).
    Random,
}

/// What KDR's target Y is: which variable of the next sections the feature must predict.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum KdrTarget {
    /// The rewarded variable of the next section (the paper's): ψ_roll(k+1) stepping,
    /// dψ_pitch/dt(k+1) walking.
    #[default]
    Rewarded,
    /// How close the next two sections come to a fall: the torso's smallest tilt margin
    /// below the fall detector's [`FALL_TILT_RAD`] over sections k+1 and k+2, rad, 0 at a
    /// fall or a stall (docs/DECISIONS.md). The transitions into a fall are kept as samples.
    FallMargin,
}

/// The second action past the paper's controller: at each section, beside the amplitude, the
/// torso balance's gains for the next step, as log₂ of the factor on the servo's
/// `torso_feedback` (a policy command's `torso_gain_log2`; 0 leaves them as they are).
/// Exploration draws it uniformly over `range`; learning draws it from its own Gaussian head
/// on the same features (`ActorCritic::with_second`). Set by a `[torso_gain]` table in the
/// learner settings; chosen here (docs/EXPERIMENTS.md, "One more lever").
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TorsoGain {
    /// The range of log₂ of the factor: [−1, 1], factors ½ to 2 by default. The pushed sweep
    /// over the factor at 12–16° falls most at ½ and least at 1–2 (docs/EXPERIMENTS.md).
    #[serde(default = "TorsoGain::default_range")]
    pub range: [f64; 2],
    /// The initial policy's mean: 0, the servo parameters' own gains.
    #[serde(default)]
    pub init: f64,
    /// σ's range in log₂ units: [1/16, 1/4], the same shares of the range as A_walk's
    /// [0.5°, 2°] of its 16°.
    #[serde(default = "TorsoGain::default_sigma_range")]
    pub sigma_range: [f64; 2],
    /// The initial σ: 1/8, as A_walk's 1° of 16°.
    #[serde(default = "TorsoGain::default_sigma_init")]
    pub sigma_init: f64,
}

impl TorsoGain {
    fn default_range() -> [f64; 2] {
        [-1.0, 1.0]
    }
    fn default_sigma_range() -> [f64; 2] {
        [0.0625, 0.25]
    }
    fn default_sigma_init() -> f64 {
        0.125
    }

    /// The actor-critic's head for it.
    pub fn head(&self) -> crate::actor_critic::HeadConfig {
        crate::actor_critic::HeadConfig {
            u_range: self.range,
            u_init: self.init,
            sigma_range: self.sigma_range,
            sigma_init: self.sigma_init,
        }
    }
}

/// The torso tilt (roll or pitch) past which the sim counts a fall, rad
/// (`cb_physics::SimConfig::fall_tilt`'s default; the fall-margin target measures from it).
pub const FALL_TILT_RAD: f64 = 0.7;

/// Learner settings. Defaults follow the paper where it speaks, else "chosen here".
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LearnerConfig {
    /// Task.
    pub task: LearnTask,
    /// Features.
    pub features: FeatureKind,
    /// Exploration transitions before fitting B (paper: 200).
    pub n_explore: usize,
    /// How the exploration phase perturbs the amplitude, degrees: 0 draws u(k) uniformly over
    /// the whole action range `ac.u_range`; a positive value draws it from a Gaussian of this
    /// standard deviation about the initial amplitude `ac.u_init`, clipped to the range (the
    /// initial policy's perturbations; chosen here, docs/EXPERIMENTS.md).
    #[serde(default)]
    pub explore_sd_deg: f64,
    /// Sections at the start of each trial that give no exploration sample: the gait's start-up
    /// from the reset, before it settles on its cycle (the state there does not follow the
    /// Poincaré map of the periodic gait). The exploration still perturbs their amplitudes.
    /// Chosen here (docs/EXPERIMENTS.md, "What decided the settings").
    #[serde(default)]
    pub explore_skip_sections: usize,
    /// Sections per trial at most.
    pub sections_per_trial: usize,
    /// ψ_d of eq. 10, degrees (paper: 2.0).
    pub psi_d_deg: f64,
    /// Kernel width s of eq. 8 for KDR (paper: 0.75).
    pub kdr_sigma: f64,
    /// KDR's regularisation ε (eq. 6; the paper gives none; `cb_kdr::KdrOptions::eps`).
    #[serde(default = "default_kdr_eps")]
    pub kdr_eps: f64,
    /// Whether KDR conditions on the action: Z = [Bᵀx, u(k)] in eq. 6 (true, chosen here) or
    /// Z = Bᵀx alone, the paper's formulation (false).
    #[serde(default = "default_true")]
    pub kdr_with_action: bool,
    /// KDR's target Y ([`KdrTarget`]; default the rewarded variable, the paper's).
    #[serde(default)]
    pub kdr_target: KdrTarget,
    /// Scale of the rewards inside the TD updates.
    pub reward_scale: f64,
    /// The reward the TD updates see at a fall, unscaled (the paper's: −1, Sec. IV, the
    /// default). A trial's reported return always counts a fall as the paper's −1, whatever
    /// this is, so that returns stay comparable: a larger penalty changes only what the
    /// learner learns from. Chosen per experiment (`--learner`), not by default.
    #[serde(default = "default_fall_reward")]
    pub fall_reward: f64,
    /// Actor-critic settings (u in degrees).
    pub ac: AcConfig,
    /// The torso gain as a second action beside the amplitude ([`TorsoGain`]); `None`, the
    /// default: the amplitude alone, the paper's. (Written as null when unset, so that a
    /// settings file's `[torso_gain]` table has a key to go over.)
    #[serde(default)]
    pub torso_gain: Option<TorsoGain>,
    /// Seed (exploration, policy noise, random projection).
    pub seed: u64,
}

impl LearnerConfig {
    /// Defaults for `task` with `features`.
    pub fn new(task: LearnTask, features: FeatureKind, seed: u64) -> Self {
        let ac = match task {
            // Stepping (chosen here, docs/EXPERIMENTS.md, "What decided the settings"): the actor sees the TD error
            // clipped to ±5 and its mean is held inside the range. Unclipped, the first fall
            // (−1 × reward scale) moved the mean ~13° below the range's bottom, and the roll
            // rewards could not bring it back: both kinds of feature ended at the bottom.
            LearnTask::Stepping => AcConfig {
                u_range: [-3.0, 3.0],
                u_init: 0.0,
                sigma_init: 1.0,
                actor_delta_clip: Some(5.0),
                bound_mean: true,
                ..Default::default()
            },
            // Walking (chosen here, docs/EXPERIMENTS.md, "What decided the settings"): the reward's slope with the
            // amplitude is ~0.005 per section and degree; at the stepping rate the mean
            // climbed ~2° in 60 trials, at 0.3 it reaches the range's top in ~80.
            LearnTask::Walking => AcConfig {
                u_range: [0.0, 16.0],
                u_init: 8.0,
                sigma_init: 1.0,
                alpha_actor: 0.3,
                grid: 4,
                ..Default::default()
            },
        };
        Self {
            task,
            features,
            n_explore: 200,
            // Stepping explores with the initial policy's perturbations, N(0°, 0.25°): under
            // amplitudes drawn over the whole ±3° range the action explained the next roll
            // angle and the KDR feature fitted the leftovers (|corr(x, ψ_roll)| 0.29);
            // about the initial amplitude it finds the torso's roll (0.60 at 0.5° on the
            // filtered section, 0.87 at 0.25° on the turning-point section). Walking explores its whole 0–16° range: its reward's optimum lies at the
            // top, and the feature must see the amplitudes the learner goes to. Chosen here
            // (docs/EXPERIMENTS.md).
            explore_sd_deg: match task {
                LearnTask::Stepping => 0.25,
                LearnTask::Walking => 0.0,
            },
            // The first sections of a trial are the gait's start-up from the reset, where the
            // state does not follow the periodic gait's Poincaré map
            // (docs/EXPERIMENTS.md; `sectiontrace`). Stepping: the COM still moves sideways at
            // the section (≥ 0.1 m/s in section 1 of 6 resets of 6, in section 2 of 4, in
            // section 3 of 3, in sections 4–5 of 1; under 0.012 m/s on the cycle), so they
            // are not the turning point the section stands for. Walking: sections 1–7 come
            // before A_walk's ramp-in ends (4 s in place, 6 s ramp; a section every ~1.17 s,
            // the 7th at 9.0–9.3 s). Chosen here.
            explore_skip_sections: match task {
                LearnTask::Stepping => 3,
                LearnTask::Walking => 7,
            },
            sections_per_trial: 20,
            psi_d_deg: 2.0,
            kdr_sigma: 0.75,
            kdr_eps: default_kdr_eps(),
            kdr_with_action: true,
            kdr_target: KdrTarget::Rewarded,
            // Stepping: 1000 (chosen here, against 100) puts a section's roll error of a few
            // degrees at a TD error of ~0.1–1, within the actor's clip of 5.
            reward_scale: match task {
                LearnTask::Stepping => 1000.0,
                LearnTask::Walking => 300.0,
            },
            fall_reward: PAPER_FALL_REWARD,
            ac,
            torso_gain: None,
            seed,
        }
    }

    /// These settings with the keys of a TOML table `toml` put over them (any subset, nested
    /// tables merged key by key, e.g. `reward_scale = 500` or `[ac]\nalpha_actor = 0.3`).
    /// Unknown keys and values of the wrong type are refused with a clear error, and so are
    /// settings [`validate`](Self::validate) refuses.
    pub fn with_overrides(&self, toml: &str) -> Result<Self, LearnerError> {
        self.with_file(toml, "<settings>")
    }

    /// [`with_overrides`](Self::with_overrides) for the text of settings file `file`, which
    /// errors name with the line and the key: `learner.toml:3: `ac.gamma`: …`.
    pub fn with_file(&self, toml: &str, file: &str) -> Result<Self, LearnerError> {
        // The check's own words, without the error's "learner settings:" prefix.
        let check = |c: &Self| {
            c.validate().map_err(|e| match e {
                LearnerError::Config(m) => m,
                other => other.to_string(),
            })
        };
        cb_runtime::settings::overlay_checked(self, toml, file, check)
            .map_err(|e| LearnerError::Config(e.to_string()))
    }

    /// Refuses settings the learner cannot run on: non-finite or non-positive rates and
    /// scales, an empty action range, fewer than 10 exploration samples.
    pub fn validate(&self) -> Result<(), LearnerError> {
        let a = &self.ac;
        let bad = |d: &str| Err(LearnerError::Config(d.to_string()));
        let pos = [
            self.reward_scale,
            self.kdr_sigma,
            self.kdr_eps,
            a.alpha_critic,
            a.alpha_actor,
            a.grid_span,
        ];
        if pos.iter().any(|v| !v.is_finite() || *v <= 0.0) {
            return bad("reward_scale, kdr_sigma, kdr_eps, alpha_critic, alpha_actor and grid_span must be finite and positive");
        }
        let unit = [a.gamma, a.lambda];
        if unit.iter().any(|v| !(0.0..=1.0).contains(v)) || !a.alpha_sigma.is_finite() {
            return bad("gamma and lambda must lie in [0, 1], alpha_sigma must be finite");
        }
        let [ulo, uhi] = a.u_range;
        let [slo, shi] = a.sigma_range;
        if !(ulo.is_finite() && uhi.is_finite() && ulo < uhi && (ulo..=uhi).contains(&a.u_init)) {
            return bad("u_range must be finite and increasing, with u_init inside it");
        }
        let sigma_ok = slo.is_finite() && shi.is_finite() && 0.0 < slo && slo < shi;
        if !(sigma_ok && (slo..=shi).contains(&a.sigma_init)) {
            return bad("sigma_range must be positive and increasing, with sigma_init inside it");
        }
        if a.actor_delta_clip
            .is_some_and(|m| !(m.is_finite() && m > 0.0))
        {
            return bad("ac.actor_delta_clip must be finite and positive when given");
        }
        if !(self.fall_reward.is_finite() && self.fall_reward <= 0.0) {
            return bad("fall_reward must be finite and not positive");
        }
        if !(self.explore_sd_deg.is_finite() && self.explore_sd_deg >= 0.0) {
            return bad("explore_sd_deg must be finite and non-negative");
        }
        if self.n_explore < 10 || self.sections_per_trial < 2 || a.grid < 2 {
            return bad("n_explore ≥ 10, sections_per_trial ≥ 2 and grid ≥ 2 are needed");
        }
        if let Some(g) = &self.torso_gain {
            if self.task == LearnTask::Stepping {
                return bad("torso_gain is a walking action: stepping has no torso balance");
            }
            let [lo, hi] = g.range;
            let [slo, shi] = g.sigma_range;
            let range_ok =
                lo.is_finite() && hi.is_finite() && lo < hi && (lo..=hi).contains(&g.init);
            let sigma_ok = slo.is_finite() && shi.is_finite() && 0.0 < slo && slo < shi;
            if !(range_ok && sigma_ok && (slo..=shi).contains(&g.sigma_init)) {
                return bad("torso_gain: range and sigma_range must be finite and increasing (sigma_range positive), with init and sigma_init inside them");
            }
        }
        if self.explore_skip_sections + 2 > self.sections_per_trial {
            return bad("explore_skip_sections must leave a transition in each trial: at most sections_per_trial − 2");
        }
        Ok(())
    }

    /// The feature dimension (paper: 1 stepping, 3 walking).
    pub fn dim(&self) -> usize {
        match self.task {
            LearnTask::Stepping => 1,
            LearnTask::Walking => 3,
        }
    }
}

/// KDR's random starts besides the gKDR one: 10 (the fit's default is 2). With 2, one
/// stepping fit in ten (seed 2, run 5) ended with all three starts in a minimum of J = 70.7
/// with |corr(x, ψ_roll)| 0.31; 5 or more random starts reach J = 45.2 and 0.98 there, and the
/// other nine fits are unchanged (`kdrrefit` probe; docs/EXPERIMENTS.md, "What decided the settings"). Chosen
/// here; the extra starts run only the first, widest annealing stage (20 iterations each).
pub(crate) const KDR_RESTARTS: usize = 10;

/// How many of KDR's starts, the best after its widest annealing stage, go on through the
/// later stages (the fit's default is 1): 3 (chosen here). The wide stage's ranking is not
/// always the final one; on the stepping data it lowered J by ~10⁻⁵ of its value.
pub(crate) const KDR_FINALISTS: usize = 3;

/// KDR's ε unless set: `cb_kdr::KdrOptions`'s default, 10⁻³ (chosen there).
pub(crate) fn default_kdr_eps() -> f64 {
    KdrOptions::default().eps
}

/// The paper's reward at a fall (Sec. IV, after eqs. 10 and 11).
pub const PAPER_FALL_REWARD: f64 = -1.0;

/// [`PAPER_FALL_REWARD`], for serde defaults.
pub(crate) fn default_fall_reward() -> f64 {
    PAPER_FALL_REWARD
}

/// `true`, for serde defaults.
pub(crate) fn default_true() -> bool {
    true
}
