//! The learner core: one call per Poincaré section.
//!
//! 1. Exploration: the amplitude u is drawn uniformly from its range at every section, and the
//!    transitions (x^f(k), u(k), y(k+1)) are kept until [`LearnerConfig::n_explore`] of them
//!    are in (the paper uses 200).
//! 2. Features: KDR fits B on X = x^f, pass-through u, Y = ψ_roll(k+1) (stepping, d = 1) or
//!    dψ_pitch/dt(k+1) (walking, d = 3), s = 0.75 on standardised data (Sec. IV); or the
//!    random-projection baseline. The feature is x = Bᵀ·standardise(x^f).
//! 3. Learning: actor-critic on x (see [`crate::actor_critic`]); a trial ends at a fall or
//!    after [`LearnerConfig::sections_per_trial`] sections, and the sim is reset.
//!
//! Rewards (eqs. 10, 11): stepping r = −0.1(ψ_d − ψ_roll)² with angles in rad, ψ_d = 2°;
//! walking r = 0.1·dψ_pitch/dt in rad/s; a fall gives −1 and ends the trial. The TD updates
//! see r·[`LearnerConfig::reward_scale`] (a learning-rate scale; returns are reported
//! unscaled).

use crate::actor_critic::{AcConfig, ActorCritic};
use cb_kdr::{fit, random_projection, KdrOptions, Standardizer};
use cb_shm_types::{SectionSample, STATE_DIM};
use nalgebra::DMatrix;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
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
    /// Chosen here (docs/EXPERIMENTS.md, "How we got here").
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
    /// Seed (exploration, policy noise, random projection).
    pub seed: u64,
}

impl LearnerConfig {
    /// Defaults for `task` with `features`.
    pub fn new(task: LearnTask, features: FeatureKind, seed: u64) -> Self {
        let ac = match task {
            // Stepping (chosen here, docs/EXPERIMENTS.md, "How we got here"): the actor sees the TD error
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
            // Walking (chosen here, docs/EXPERIMENTS.md, "How we got here"): the reward's slope with the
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
            // Stepping: 1000 (chosen here, against 100) puts a section's roll error of a few
            // degrees at a TD error of ~0.1–1, within the actor's clip of 5.
            reward_scale: match task {
                LearnTask::Stepping => 1000.0,
                LearnTask::Walking => 300.0,
            },
            fall_reward: PAPER_FALL_REWARD,
            ac,
            seed,
        }
    }

    /// These settings with the keys of a TOML table `toml` put over them (any subset, nested
    /// tables merged key by key, e.g. `reward_scale = 500` or `[ac]\nalpha_actor = 0.3`).
    /// Unknown keys and values of the wrong type are refused with a clear error, and so are
    /// settings [`validate`](Self::validate) refuses.
    pub fn with_overrides(&self, toml: &str) -> Result<Self, LearnerError> {
        let bad = |d: String| LearnerError::Config(d);
        let over: toml::Table = toml::from_str(toml).map_err(|e| bad(e.to_string()))?;
        let over = serde_json::to_value(over).map_err(|e| bad(e.to_string()))?;
        let mut base = serde_json::to_value(self).map_err(|e| bad(e.to_string()))?;
        merge(&mut base, &over, "").map_err(bad)?;
        let cfg: Self = serde_json::from_value(base).map_err(|e| bad(e.to_string()))?;
        cfg.validate()?;
        Ok(cfg)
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
/// other nine fits are unchanged (`kdrrefit` example; docs/EXPERIMENTS.md, "How we got here"). Chosen
/// here; the extra starts run only the first, widest annealing stage (20 iterations each).
const KDR_RESTARTS: usize = 10;

/// How many of KDR's starts, the best after its widest annealing stage, go on through the
/// later stages (the fit's default is 1): 3 (chosen here). The wide stage's ranking is not
/// always the final one; on the stepping data it lowered J by ~10⁻⁵ of its value.
const KDR_FINALISTS: usize = 3;

/// KDR's ε unless set: `cb_kdr::KdrOptions`'s default, 10⁻³ (chosen there).
fn default_kdr_eps() -> f64 {
    KdrOptions::default().eps
}

/// The paper's reward at a fall (Sec. IV, after eqs. 10 and 11).
pub const PAPER_FALL_REWARD: f64 = -1.0;

/// [`PAPER_FALL_REWARD`], for serde defaults.
fn default_fall_reward() -> f64 {
    PAPER_FALL_REWARD
}

/// `true`, for serde defaults.
fn default_true() -> bool {
    true
}

/// Puts `over` onto `base` key by key (objects merged recursively); a key `base` does not
/// have is an error naming its path.
fn merge(base: &mut serde_json::Value, over: &serde_json::Value, path: &str) -> Result<(), String> {
    match (base, over) {
        (serde_json::Value::Object(b), serde_json::Value::Object(o)) => {
            for (k, v) in o {
                let p = if path.is_empty() {
                    k.clone()
                } else {
                    format!("{path}.{k}")
                };
                let slot = b
                    .get_mut(k)
                    .ok_or_else(|| format!("unknown setting `{p}`"))?;
                merge(slot, v, &p)?;
            }
            Ok(())
        }
        (b, o) => {
            *b = o.clone();
            Ok(())
        }
    }
}

/// The projection to the feature space.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Projection {
    /// Column means of x^f.
    pub mean: Vec<f64>,
    /// Column scales of x^f.
    pub scale: Vec<f64>,
    /// B, column-major STATE_DIM × d.
    pub b: Vec<f64>,
    /// d.
    pub dim: usize,
    /// Feature scale: the features are divided by their exploration std (so the NGnet grid fits).
    pub feature_scale: Vec<f64>,
}

impl Projection {
    /// x = Bᵀ·standardise(x^f), each component in units of its exploration spread. `xf` holds
    /// [`STATE_DIM`] values (a section's state, or a transition's).
    pub fn feature(&self, xf: &[f64]) -> Vec<f64> {
        (0..self.dim)
            .map(|c| {
                let mut z = 0.0;
                for r in 0..STATE_DIM {
                    z += self.b[c * STATE_DIM + r] * (xf[r] - self.mean[r]) / self.scale[r];
                }
                z / self.feature_scale[c]
            })
            .collect()
    }
}

/// What the learner answers to a section.
#[derive(Debug, Clone, PartialEq)]
pub struct Decision {
    /// The amplitude to apply until the next section, degrees.
    pub u_deg: f64,
    /// The trial ended: reset the robot.
    pub reset: bool,
    /// Reward of this section (unscaled).
    pub reward: f64,
    /// TD error (scaled units; 0 while exploring).
    pub td_error: f64,
    /// Feature value (empty while exploring).
    pub feature: Vec<f64>,
    /// Value estimate.
    pub value: f64,
    /// σ of the policy, degrees.
    pub sigma: f64,
    /// Whether the learner is still exploring.
    pub exploring: bool,
    /// Return of the trial that just ended (with `reset`).
    pub trial_return: Option<f64>,
}

/// Errors of the learner.
#[derive(Debug, thiserror::Error)]
pub enum LearnerError {
    /// KDR refused the exploration data.
    #[error("fitting the features: {0}")]
    Kdr(#[from] cb_kdr::KdrError),
    /// The learner's state is inconsistent (e.g. a hand-edited checkpoint).
    #[error("learner state: {0}")]
    State(String),
    /// Learner settings (an override file) were refused.
    #[error("learner settings: {0}")]
    Config(String),
    /// A checkpoint could not be read or written.
    #[error("checkpoint {path}: {detail}")]
    Checkpoint {
        /// Path.
        path: String,
        /// What happened.
        detail: String,
    },
}

/// Cross-validated R² of y(k+1) from the exploration data ([`Learner::predictability`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Predictability {
    /// From u(k) alone.
    pub u: f64,
    /// From u(k) and ψ_roll(k).
    pub u_psi_roll: f64,
    /// From u(k) and the learner's feature (KDR or random, refitted per fold).
    pub u_feature: f64,
    /// From u(k) and the whole state x^f(k).
    pub u_state: f64,
}

/// One exploration transition.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Transition {
    /// x^f(k).
    pub xf: Vec<f64>,
    /// u(k), degrees.
    pub u: f64,
    /// y(k+1) (ψ_roll in rad, or dψ_pitch/dt in rad/s).
    pub y: f64,
    /// ψ_roll(k), rad (for the Fig. 4 plot).
    pub psi_roll: f64,
    /// Place of section k in its trial: 1 is the first section after a reset.
    #[serde(default)]
    pub section: usize,
}

/// The learner. Serialisable as a whole: a checkpoint is this struct as JSON.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Learner {
    /// Settings.
    pub cfg: LearnerConfig,
    /// Exploration data (kept for plots and for refitting).
    pub explored: Vec<Transition>,
    /// The feature map, once fitted.
    pub projection: Option<Projection>,
    /// The actor-critic, once learning.
    pub ac: Option<ActorCritic>,
    /// Trial number (learning trials only).
    pub trial: u64,
    /// Sections in the current trial.
    pub section_in_trial: usize,
    /// Return of the current trial so far.
    pub trial_return: f64,
    /// Returns of every finished learning trial.
    pub returns: Vec<f64>,
    /// Resets of the sim asked for so far (each trial's end, exploration included): the
    /// number of the next reset's seed, kept here so a resumed learner seeds its resets as an
    /// uninterrupted one (`LearnerNode`).
    #[serde(default)]
    pub resets: u64,
    /// The amplitude sent with the last reset request, degrees: the servo runs the next
    /// trial's first step cycle on it, so a resumed learner sends it again.
    #[serde(default)]
    pub reset_u_deg: f64,
    /// A baseline instead of a learner: from the learning start every section is answered
    /// with this amplitude, degrees, nothing is learned, and the trials' returns are counted
    /// as a learner's are ([`hold_constant`](Self::hold_constant)).
    #[serde(default)]
    pub constant_deg: Option<f64>,
    rng_state: u64,
    draws: u64,
    #[serde(skip)]
    prev: Option<(Vec<f64>, f64, f64, usize)>,
}

impl Learner {
    /// A fresh learner.
    pub fn new(cfg: LearnerConfig) -> Self {
        Self {
            rng_state: cfg.seed,
            cfg,
            explored: Vec::new(),
            projection: None,
            ac: None,
            trial: 0,
            section_in_trial: 0,
            trial_return: 0.0,
            returns: Vec::new(),
            resets: 0,
            reset_u_deg: 0.0,
            constant_deg: None,
            draws: 0,
            prev: None,
        }
    }

    /// Turns this learner into the baseline that holds amplitude `u_deg` (degrees) from the
    /// learning start on: the same trials, resets and rewards as a learner, no learning.
    /// `cb experiment walking --disturbance pushes` runs it beside the learners.
    pub fn hold_constant(&mut self, u_deg: f64) {
        self.constant_deg = Some(u_deg);
    }

    fn rng(&mut self) -> ChaCha8Rng {
        // A fresh generator per draw from (seed, count): the state is two integers, so a
        // checkpoint continues the exact same random sequence.
        self.draws += 1;
        ChaCha8Rng::seed_from_u64(
            self.rng_state
                .wrapping_mul(0x9E37_79B9_7F4A_7C15)
                .wrapping_add(self.draws),
        )
    }

    /// One exploration amplitude, degrees ([`LearnerConfig::explore_sd_deg`]).
    fn explore_amplitude(&mut self) -> f64 {
        let [lo, hi] = self.cfg.ac.u_range;
        let sd = self.cfg.explore_sd_deg;
        let mut rng = self.rng();
        if sd > 0.0 {
            let e: f64 = StandardNormal.sample(&mut rng);
            (self.cfg.ac.u_init + sd * e).clamp(lo, hi)
        } else {
            rng.gen_range(lo..hi)
        }
    }

    /// The reward of a section (eqs. 10, 11; −1 at a fall), unscaled: what a trial's return
    /// counts.
    pub fn reward(&self, s: &SectionSample) -> f64 {
        if s.fallen != 0 {
            return PAPER_FALL_REWARD;
        }
        self.reward_of_target(self.target(s))
    }

    /// The reward the TD updates learn from, unscaled: [`reward`](Self::reward), except
    /// [`LearnerConfig::fall_reward`] at a fall.
    fn training_reward(&self, r: f64, fallen: bool) -> f64 {
        if fallen {
            self.cfg.fall_reward
        } else {
            r
        }
    }

    /// The reward (unscaled) of a section whose target (ψ_roll or dψ_pitch/dt) is `y`, the
    /// robot standing: eqs. 10, 11 as functions of the target.
    fn reward_of_target(&self, y: f64) -> f64 {
        match self.cfg.task {
            LearnTask::Stepping => -0.1 * (self.cfg.psi_d_deg.to_radians() - y).powi(2),
            LearnTask::Walking => 0.1 * y,
        }
    }

    fn target(&self, s: &SectionSample) -> f64 {
        match self.cfg.task {
            LearnTask::Stepping => s.psi_roll,
            LearnTask::Walking => s.psi_pitch_rate,
        }
    }

    /// The actor-critic at the start of learning. The critic starts at the value of the
    /// exploration phase's mean reward, not at 0: a critic that starts far below the returns
    /// gives TD errors of one sign for tens of trials, and the actor's and σ's steps follow
    /// their noise.
    fn initial_actor_critic(&self) -> ActorCritic {
        let mut ac = ActorCritic::new(self.cfg.dim(), self.cfg.ac.clone());
        let n = self.explored.len().max(1) as f64;
        let r_mean = self
            .explored
            .iter()
            .map(|t| self.reward_of_target(t.y))
            .sum::<f64>()
            / n;
        let v0 = self.cfg.reward_scale * r_mean / (1.0 - self.cfg.ac.gamma).max(1e-3);
        ac.critic.weights.fill(v0);
        ac
    }

    /// Whether the learner stands between its exploration and its first learning section:
    /// the features are fitted and the actor-critic has not yet learned.
    pub fn at_learning_start(&self) -> bool {
        self.ac.is_some() && self.trial == 0 && self.section_in_trial == 0
    }

    /// Puts the learner on another kind of feature, fitted on the same exploration data, with
    /// the actor-critic back at its start: the learner is then exactly the one a run on
    /// `features` would have reached at the end of the same exploration (the exploration does
    /// not depend on the feature kind). Lets a comparison of feature kinds explore once and
    /// give both kinds the very same data (`cb experiment`). Refused, with
    /// [`LearnerError::State`], anywhere but [at the learning start](Self::at_learning_start).
    pub fn switch_features(&mut self, features: FeatureKind) -> Result<(), LearnerError> {
        if !self.at_learning_start() {
            return Err(LearnerError::State(
                "the feature kind can change only between the exploration and the first learning section".into(),
            ));
        }
        if self.cfg.features != features {
            self.cfg.features = features;
            self.fit_features()?;
        }
        self.ac = Some(self.initial_actor_critic());
        Ok(())
    }

    /// Fits the projection from the exploration data.
    pub fn fit_features(&mut self) -> Result<(), LearnerError> {
        self.projection = Some(fit_projection(&self.cfg, &self.explored)?);
        Ok(())
    }

    /// How well the next section's target y(k+1) (ψ_roll or dψ_pitch/dt) is predicted from the
    /// exploration data by u(k) alone and by u(k) with each candidate input, as cross-validated
    /// R² ([`cb_kdr::dimension::cv_r2`]; the feature map is refitted on each fold's training
    /// rows). It says whether the feature carries information about the next reward beyond
    /// the action: the question the paper's Fig. 4 answers with a correlation.
    pub fn predictability(&self) -> Result<Predictability, LearnerError> {
        let data = &self.explored;
        let n = data.len();
        let y = DMatrix::from_fn(n, 1, |r, _| data[r].y);
        let cols = |idx: &[usize], f: &dyn Fn(&Transition) -> Vec<f64>| {
            let v: Vec<Vec<f64>> = idx.iter().map(|&i| f(&data[i])).collect();
            let w = v.first().map_or(0, Vec::len);
            DMatrix::from_fn(idx.len(), w, |r, c| v[r][c])
        };
        let plain = |f: &dyn Fn(&Transition) -> Vec<f64>| {
            cb_kdr::dimension::cv_r2(&y, |tr, te| -> Result<_, LearnerError> {
                Ok((cols(tr, f), cols(te, f)))
            })
        };
        let u = plain(&|t| vec![t.u])?;
        let u_psi_roll = plain(&|t| vec![t.u, t.psi_roll])?;
        let live = live_columns(data);
        let u_state = plain(&|t| {
            let mut v = vec![t.u];
            v.extend(live.iter().map(|&c| t.xf[c]));
            v
        })?;
        let u_feature = cb_kdr::dimension::cv_r2(&y, |tr, te| -> Result<_, LearnerError> {
            let train: Vec<Transition> = tr.iter().map(|&i| data[i].clone()).collect();
            let p = fit_projection(&self.cfg, &train)?;
            let f = |t: &Transition| {
                let mut v = vec![t.u];
                v.extend(p.feature(&t.xf));
                v
            };
            Ok((cols(tr, &f), cols(te, &f)))
        })?;
        Ok(Predictability {
            u,
            u_psi_roll,
            u_feature,
            u_state,
        })
    }

    /// The feature of a section (after the fit).
    pub fn feature(&self, s: &SectionSample) -> Option<Vec<f64>> {
        self.projection.as_ref().map(|p| p.feature(&s.xf))
    }

    /// Handles one section sample; returns the amplitude for the next step cycle and whether
    /// to reset.
    pub fn on_section(&mut self, s: &SectionSample) -> Result<Decision, LearnerError> {
        let r = self.reward(s);
        let fallen = s.fallen != 0;
        self.section_in_trial += 1;
        let end = fallen || self.section_in_trial >= self.cfg.sections_per_trial;
        if self.ac.is_none() {
            // Exploration.
            if let Some((xf, u, psi, section)) = self.prev.take() {
                if !fallen && section > self.cfg.explore_skip_sections {
                    self.explored.push(Transition {
                        xf,
                        u,
                        y: self.target(s),
                        psi_roll: psi,
                        section,
                    });
                }
            }
            if self.explored.len() >= self.cfg.n_explore {
                self.fit_features()?;
                self.ac = Some(self.initial_actor_critic());
                self.section_in_trial = 0;
                self.trial_return = 0.0;
                return Ok(Decision {
                    u_deg: self.cfg.ac.u_init,
                    reset: true,
                    reward: r,
                    td_error: 0.0,
                    feature: Vec::new(),
                    value: 0.0,
                    sigma: self.cfg.ac.sigma_init,
                    exploring: false,
                    trial_return: None,
                });
            }
            let u = if end {
                self.cfg.ac.u_init
            } else {
                self.explore_amplitude()
            };
            if end {
                self.section_in_trial = 0;
            } else {
                self.prev = Some((s.xf.to_vec(), u, s.psi_roll, self.section_in_trial));
            }
            return Ok(Decision {
                u_deg: u,
                reset: end,
                reward: r,
                td_error: 0.0,
                feature: Vec::new(),
                value: 0.0,
                sigma: 0.0,
                exploring: true,
                trial_return: None,
            });
        }
        let x = self.feature(s).unwrap_or_default();
        if let Some(u) = self.constant_deg {
            return Ok(self.hold(u, r, fallen, end, x));
        }
        let scale = self.cfg.reward_scale;
        let r_train = self.training_reward(r, fallen);
        let mut rng = self.rng();
        let ac = self
            .ac
            .as_mut()
            .expect("learning phase has an actor-critic");
        // The first section of a trial has no predecessor: its reward belongs to no action.
        let td = if self.section_in_trial > 1 || fallen {
            self.trial_return += r;
            ac.learn(r_train * scale, &x, fallen)
        } else {
            0.0
        };
        let value = ac.value(&x);
        let sigma = ac.sigma();
        if end {
            ac.end_trial();
            let ret = self.trial_return;
            self.returns.push(ret);
            self.trial += 1;
            self.section_in_trial = 0;
            self.trial_return = 0.0;
            return Ok(Decision {
                u_deg: ac.mean(&x),
                reset: true,
                reward: r,
                td_error: td,
                feature: x,
                value,
                sigma,
                exploring: false,
                trial_return: Some(ret),
            });
        }
        let u = ac.act(&x, &mut rng);
        Ok(Decision {
            u_deg: u,
            reset: false,
            reward: r,
            td_error: td,
            feature: x,
            value,
            sigma,
            exploring: false,
            trial_return: None,
        })
    }

    /// A section of the constant baseline: the return counted as [`on_section`](Self::on_section)
    /// counts it, the amplitude `u` whatever the state.
    fn hold(&mut self, u: f64, r: f64, fallen: bool, end: bool, x: Vec<f64>) -> Decision {
        if self.section_in_trial > 1 || fallen {
            self.trial_return += r;
        }
        let mut trial_return = None;
        if end {
            trial_return = Some(self.trial_return);
            self.returns.push(self.trial_return);
            self.trial += 1;
            self.section_in_trial = 0;
            self.trial_return = 0.0;
        }
        Decision {
            u_deg: u,
            reset: end,
            reward: r,
            td_error: 0.0,
            feature: x,
            value: 0.0,
            sigma: 0.0,
            exploring: false,
            trial_return,
        }
    }

    /// The greedy amplitude (policy mean) for a section, degrees.
    /// The constant baseline's is its amplitude.
    pub fn greedy(&self, s: &SectionSample) -> Option<f64> {
        if let Some(u) = self.constant_deg {
            return Some(u);
        }
        Some(self.ac.as_ref()?.mean(&self.feature(s)?))
    }

    /// Writes a checkpoint (JSON) atomically.
    pub fn save(&self, path: &std::path::Path) -> Result<(), LearnerError> {
        let err = |d: String| LearnerError::Checkpoint {
            path: path.display().to_string(),
            detail: d,
        };
        let txt = serde_json::to_vec(self).map_err(|e| err(e.to_string()))?;
        let tmp = path.with_extension("tmp");
        std::fs::write(&tmp, txt).map_err(|e| err(e.to_string()))?;
        std::fs::rename(&tmp, path).map_err(|e| err(e.to_string()))
    }

    /// Reads a checkpoint.
    pub fn load(path: &std::path::Path) -> Result<Self, LearnerError> {
        let err = |d: String| LearnerError::Checkpoint {
            path: path.display().to_string(),
            detail: d,
        };
        let txt = std::fs::read(path).map_err(|e| err(e.to_string()))?;
        serde_json::from_slice(&txt).map_err(|e| err(e.to_string()))
    }
}

/// Fits the feature map (KDR or the random baseline, per `cfg.features`) on exploration
/// transitions `data`.
pub fn fit_projection(
    cfg: &LearnerConfig,
    data: &[Transition],
) -> Result<Projection, LearnerError> {
    let n = data.len();
    let d = cfg.dim();
    // Columns that never moved get zero weight in B.
    let live = live_columns(data);
    let xl = DMatrix::from_fn(n, live.len(), |r, c| data[r].xf[live[c]]);
    let map = Standardizer::fit(&xl, "x^f", true)?;
    let bl = match cfg.features {
        FeatureKind::Kdr => {
            let u = DMatrix::from_fn(n, 1, |r, _| data[r].u);
            let y = DMatrix::from_fn(n, 1, |r, _| data[r].y);
            let opts = KdrOptions {
                dim: d,
                sigma_x: Some(cfg.kdr_sigma),
                sigma_y: Some(cfg.kdr_sigma),
                eps: cfg.kdr_eps,
                restarts: KDR_RESTARTS,
                finalists: KDR_FINALISTS,
                seed: cfg.seed,
                ..Default::default()
            };
            fit(&xl, &y, cfg.kdr_with_action.then_some(&u), &opts)?.b
        }
        FeatureKind::Random => random_projection(live.len(), d, cfg.seed.wrapping_add(1000)),
    };
    let mut mean = vec![0.0; STATE_DIM];
    let mut scale = vec![1.0; STATE_DIM];
    let mut b = vec![0.0; STATE_DIM * d];
    for (k, &c) in live.iter().enumerate() {
        mean[c] = map.mean[k];
        scale[c] = map.scale[k];
        for j in 0..d {
            b[j * STATE_DIM + c] = bl[(k, j)];
        }
    }
    let mut p = Projection {
        mean,
        scale,
        b,
        dim: d,
        feature_scale: vec![1.0; d],
    };
    // Feature spread over the exploration data.
    for j in 0..d {
        let f: Vec<f64> = data.iter().map(|t| p.feature(&t.xf)[j]).collect();
        let m = f.iter().sum::<f64>() / n as f64;
        let sd = (f.iter().map(|v| (v - m).powi(2)).sum::<f64>() / n as f64).sqrt();
        p.feature_scale[j] = sd.max(1e-9);
    }
    Ok(p)
}

/// The state columns that moved over `data` (variance above 1e-16): a column that never moved
/// (e.g. a joint the pattern does not drive) cannot be standardised.
fn live_columns(data: &[Transition]) -> Vec<usize> {
    let n = data.len() as f64;
    (0..STATE_DIM)
        .filter(|&c| {
            let m = data.iter().map(|t| t.xf[c]).sum::<f64>() / n;
            data.iter().map(|t| (t.xf[c] - m).powi(2)).sum::<f64>() / n > 1e-16
        })
        .collect()
}
