//! The learner core: one call per Poincaré section.
//!
//! 1. Exploration: the amplitude u is drawn uniformly from its range at every section, and the
//!    transitions (x^f(k), u(k), y(k+1)) are kept until [`LearnerConfig::n_explore`] of them
//!    are in (the paper uses 200). With [`LearnerConfig::torso_gain`], u(k) is the amplitude
//!    and the torso gain, both drawn over their ranges.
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

use crate::actor_critic::ActorCritic;
use cb_shm_types::SectionSample;
use nalgebra::DMatrix;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

pub use crate::config::*;
pub use crate::projection::*;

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
    /// The torso gain for the next step, log₂ of the factor ([`LearnerConfig::torso_gain`]);
    /// 0, the servo's own gains, without it.
    pub torso_gain_log2: f64,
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

/// Cross-validated R² of y(k+1) from the exploration data ([`Learner::predictability`]). u(k)
/// is the section's actions ([`Transition::action`]: the amplitude, and the torso gain where
/// it is one).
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
    /// The training reward of section k+1, unscaled ([`LearnerConfig::fall_reward`] at a
    /// fall), where `y` is not the rewarded variable ([`KdrTarget::FallMargin`]); `None`: the
    /// reward of `y`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reward: Option<f64>,
    /// The torso gain of section k, log₂ of the factor, where it is an action
    /// ([`LearnerConfig::torso_gain`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub torso_gain_log2: Option<f64>,
}

impl Transition {
    /// The actions of section k: u(k), and the torso gain where it is one.
    pub fn action(&self) -> Vec<f64> {
        std::iter::once(self.u)
            .chain(self.torso_gain_log2)
            .collect()
    }
}

/// The last exploration section, waiting for the next one to close its transition.
#[derive(Debug, Clone)]
struct Explored {
    /// x^f(k).
    xf: Vec<f64>,
    /// u(k), degrees.
    u: f64,
    /// ψ_roll(k), rad.
    psi_roll: f64,
    /// Its place in the trial (1: the first after a reset).
    section: usize,
    /// Its torso gain, where that is an action.
    torso_gain_log2: Option<f64>,
}

impl Explored {
    /// Its transition to a next section of target `y` (and training reward `reward`).
    fn transition(self, y: f64, reward: Option<f64>) -> Transition {
        Transition {
            xf: self.xf,
            u: self.u,
            y,
            psi_roll: self.psi_roll,
            section: self.section,
            reward,
            torso_gain_log2: self.torso_gain_log2,
        }
    }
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
    prev: Option<Explored>,
    /// [`KdrTarget::FallMargin`]: exploration samples waiting for their second section, with
    /// the sections seen so far.
    #[serde(skip)]
    pending: Vec<(Transition, usize)>,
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
            pending: Vec::new(),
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

    /// One exploration torso gain, log₂ of the factor, uniform over its range; `None` without
    /// the torso gain as an action (and then no draw, so the amplitudes' draws are those of a
    /// learner without it).
    fn explore_torso_gain(&mut self) -> Option<f64> {
        let [lo, hi] = self.cfg.torso_gain.as_ref()?.range;
        Some(self.rng().gen_range(lo..hi))
    }

    /// The reward of a section (eqs. 10, 11; −1 at a fall), unscaled: what a trial's return
    /// counts.
    pub fn reward(&self, s: &SectionSample) -> f64 {
        section_reward(self.cfg.task, self.cfg.psi_d_deg, s)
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
        reward_of_target(self.cfg.task, self.cfg.psi_d_deg, y)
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
        let mut ac = match &self.cfg.torso_gain {
            Some(g) => ActorCritic::with_second(self.cfg.dim(), self.cfg.ac.clone(), g.head()),
            None => ActorCritic::new(self.cfg.dim(), self.cfg.ac.clone()),
        };
        let n = self.explored.len().max(1) as f64;
        let r_mean = self
            .explored
            .iter()
            .map(|t| t.reward.unwrap_or_else(|| self.reward_of_target(t.y)))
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
        let u = plain(&|t| t.action())?;
        let u_psi_roll = plain(&|t| {
            let mut v = t.action();
            v.push(t.psi_roll);
            v
        })?;
        let live = live_columns(data);
        let u_state = plain(&|t| {
            let mut v = t.action();
            v.extend(live.iter().map(|&c| t.xf[c]));
            v
        })?;
        let u_feature = cb_kdr::dimension::cv_r2(&y, |tr, te| -> Result<_, LearnerError> {
            let train: Vec<Transition> = tr.iter().map(|&i| data[i].clone()).collect();
            let p = fit_projection(&self.cfg, &train)?;
            let f = |t: &Transition| {
                let mut v = t.action();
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

    /// An exploration section with the fall-margin target: section `s` (reward `r`, the
    /// trial's last when `end`) closes the margins of the samples waiting for it, and its
    /// predecessor's sample starts waiting; a fall, or a stall (which ends a trial as a fall
    /// does), closes every margin at 0.
    fn explore_fall_margin(&mut self, s: &SectionSample, r: f64, end: bool) {
        let margin = if s.fallen != 0 {
            0.0
        } else {
            (FALL_TILT_RAD - s.xf[0].abs().max(s.xf[1].abs())).max(0.0)
        };
        for (t, seen) in &mut self.pending {
            t.y = t.y.min(margin);
            *seen += 1;
        }
        if let Some(e) = self.prev.take() {
            if e.section > self.cfg.explore_skip_sections {
                // What the critic learns from: the fall's training reward.
                let t = e.transition(margin, Some(self.training_reward(r, s.fallen != 0)));
                self.pending.push((t, 1));
            }
        }
        // Complete after two sections, oldest first; at a trial's end with what it saw.
        while self
            .pending
            .first()
            .is_some_and(|(_, seen)| end || *seen >= 2)
        {
            let (t, _) = self.pending.remove(0);
            self.explored.push(t);
        }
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
            match self.cfg.kdr_target {
                KdrTarget::Rewarded => {
                    if let Some(e) = self.prev.take() {
                        if !fallen && e.section > self.cfg.explore_skip_sections {
                            self.explored.push(e.transition(self.target(s), None));
                        }
                    }
                }
                KdrTarget::FallMargin => self.explore_fall_margin(s, r, end),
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
                    torso_gain_log2: 0.0,
                });
            }
            let (u, g) = if end {
                (self.cfg.ac.u_init, None)
            } else {
                (self.explore_amplitude(), self.explore_torso_gain())
            };
            if end {
                self.section_in_trial = 0;
            } else {
                self.prev = Some(Explored {
                    xf: s.xf.to_vec(),
                    u,
                    psi_roll: s.psi_roll,
                    section: self.section_in_trial,
                    torso_gain_log2: g,
                });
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
                torso_gain_log2: g.unwrap_or(0.0),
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
                torso_gain_log2: ac.mean_second(&x).unwrap_or(0.0),
                feature: x,
                value,
                sigma,
                exploring: false,
                trial_return: Some(ret),
            });
        }
        let (u, g) = ac.act_both(&x, &mut rng);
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
            torso_gain_log2: g.unwrap_or(0.0),
        })
    }

    /// A section of the constant baseline: the return counted as [`on_section`](Self::on_section)
    /// counts it, the amplitude `u` whatever the state, and the torso gain held at its
    /// initial mean ([`TorsoGain::init`]; the servo's own gains without it).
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
            torso_gain_log2: self.constant_torso_gain(),
        }
    }

    /// The constant baseline's torso gain, log₂ of the factor: the settings' initial mean, the
    /// same for the baseline and the learners' first policy.
    fn constant_torso_gain(&self) -> f64 {
        self.cfg.torso_gain.as_ref().map_or(0.0, |g| g.init)
    }

    /// The greedy amplitude (policy mean) for a section, degrees.
    /// The constant baseline's is its amplitude.
    pub fn greedy(&self, s: &SectionSample) -> Option<f64> {
        if let Some(u) = self.constant_deg {
            return Some(u);
        }
        Some(self.ac.as_ref()?.mean(&self.feature(s)?))
    }

    /// The greedy torso gain (its policy mean) for a section, log₂ of the factor; the constant
    /// baseline's is its held gain; 0, the servo's own gains, without it as an action and
    /// before learning.
    pub fn greedy_torso_gain(&self, s: &SectionSample) -> f64 {
        if self.constant_deg.is_some() {
            return self.constant_torso_gain();
        }
        self.ac
            .as_ref()
            .zip(self.feature(s))
            .and_then(|(ac, x)| ac.mean_second(&x))
            .unwrap_or(0.0)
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

/// The reward of section `s` for `task` (eq. 10 with ψ_d = `psi_d_deg` stepping, eq. 11
/// walking; the paper's −1 at a fall), unscaled: what a trial's return counts.
pub fn section_reward(task: LearnTask, psi_d_deg: f64, s: &SectionSample) -> f64 {
    if s.fallen != 0 {
        return PAPER_FALL_REWARD;
    }
    let y = match task {
        LearnTask::Stepping => s.psi_roll,
        LearnTask::Walking => s.psi_pitch_rate,
    };
    reward_of_target(task, psi_d_deg, y)
}

/// Eqs. 10, 11 as functions of the target `y` (ψ_roll stepping, dψ_pitch/dt walking), the robot
/// standing.
fn reward_of_target(task: LearnTask, psi_d_deg: f64, y: f64) -> f64 {
    match task {
        LearnTask::Stepping => -0.1 * (psi_d_deg.to_radians() - y).powi(2),
        LearnTask::Walking => 0.1 * y,
    }
}
