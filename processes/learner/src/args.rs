//! The learner's command line: `cb-learner`'s flags, and a launch file's `args` for it in one
//! process; what its settings file may set ([`LearnerArgs::config`]).

use crate::node::RESET_PERTURBATION;
use crate::{FeatureKind, LearnTask, LearnerConfig};
use cb_locomotion::seed::{self, Stream};
use std::path::PathBuf;

/// The learner's command line (`cb-learner`, and a launch file's `args` for it in one process).
#[derive(Debug, Clone, clap::Args)]
pub struct LearnerArgs {
    /// `stepping` or `walking`.
    #[arg(long, default_value = "stepping")]
    pub task: String,
    /// `kdr` or `random`.
    #[arg(long, default_value = "kdr")]
    pub features: String,
    /// Seed of this learner's streams [default: the group seed, `cb launch --seed`].
    #[arg(long)]
    pub seed: Option<u64>,
    /// Checkpoint file, written at every trial's end (default: $CB_OUT/learner.ckpt.json, or
    /// none).
    #[arg(long)]
    pub checkpoint: Option<PathBuf>,
    /// Resume from the checkpoint if there is one. A learner restarted by its supervisor
    /// (`CB_RESTART` > 0) resumes without it; a fresh start overwrites the checkpoint.
    #[arg(long)]
    pub resume: bool,
    /// Stop after this many learning trials (0: run until stopped; `cb launch --trials`
    /// overrides it).
    #[arg(long, default_value_t = 0)]
    pub trials: u64,
    /// Reset perturbation, rad (standard deviation of the joint offsets).
    #[arg(long, default_value_t = RESET_PERTURBATION)]
    pub perturbation: f64,
    /// Exploration samples before the feature is fitted (the paper's 200).
    #[arg(long, default_value_t = 200)]
    pub explore: usize,
    /// Learner settings to put over the task's defaults (TOML, any subset of
    /// `LearnerConfig`, as `cb experiment --learner`); ignored when resuming a checkpoint,
    /// which carries its own.
    #[arg(long)]
    pub settings: Option<PathBuf>,
    /// A fixed rule in the learner's place: `U0,GAIN` answers each section with
    /// u = U0 + GAIN · ψ_roll (degrees, clipped to the task's range; `0,0` is the nominal
    /// policy), for `--trials` trials ([`crate::rule::RuleNode`]). The rule uses the task's
    /// default action range, ψ_d and trial length; `--settings` is refused beside it.
    #[arg(long, value_name = "U0,GAIN", allow_hyphen_values = true)]
    pub rule: Option<String>,
}

/// Errors of the learner's arguments.
#[derive(Debug, thiserror::Error)]
pub enum LearnerArgsError {
    /// A value names nothing.
    #[error("{0}")]
    Value(String),
    /// The settings file is bad (the error names the file, the line and the key), or the
    /// settings with the command line's are.
    #[error("{source}")]
    Settings {
        /// The file.
        path: String,
        /// What is wrong.
        source: crate::learner::LearnerError,
    },
    /// The checkpoint is unreadable.
    #[error(transparent)]
    Checkpoint(crate::learner::LearnerError),
}

impl LearnerArgs {
    /// The task.
    pub fn task(&self) -> Result<LearnTask, LearnerArgsError> {
        match self.task.as_str() {
            "stepping" => Ok(LearnTask::Stepping),
            "walking" => Ok(LearnTask::Walking),
            t => Err(LearnerArgsError::Value(format!(
                "--task {t}: `stepping` or `walking`"
            ))),
        }
    }

    /// The feature kind.
    pub fn features(&self) -> Result<FeatureKind, LearnerArgsError> {
        match self.features.as_str() {
            "kdr" => Ok(FeatureKind::Kdr),
            "random" => Ok(FeatureKind::Random),
            f => Err(LearnerArgsError::Value(format!(
                "--features {f}: `kdr` or `random`"
            ))),
        }
    }

    /// The rule of `--rule`, `(u0_deg, gain)`, if one is given.
    pub fn rule(&self) -> Result<Option<(f64, f64)>, LearnerArgsError> {
        let Some(r) = &self.rule else {
            return Ok(None);
        };
        let bad = || {
            LearnerArgsError::Value(format!(
                "--rule {r}: `U0,GAIN`, two finite numbers (degrees, degrees per degree)"
            ))
        };
        let (a, b) = r.split_once(',').ok_or_else(bad)?;
        let (u0, gain) = (
            a.trim().parse::<f64>().map_err(|_| bad())?,
            b.trim().parse::<f64>().map_err(|_| bad())?,
        );
        if !(u0.is_finite() && gain.is_finite()) {
            return Err(bad());
        }
        if self.settings.is_some() {
            return Err(LearnerArgsError::Value(
                "--rule takes the task's default settings: --settings is for the learner".into(),
            ));
        }
        Ok(Some((u0, gain)))
    }

    /// The learner's configuration for the group seeded `group_seed`, with the settings
    /// text `settings` (the file's, read by the caller) over the task's defaults.
    pub fn config(
        &self,
        group_seed: u64,
        settings: Option<&str>,
    ) -> Result<LearnerConfig, LearnerArgsError> {
        let seed = self.seed.unwrap_or(group_seed);
        let mut cfg = LearnerConfig::new(
            self.task()?,
            self.features()?,
            seed::derive(seed, Stream::Learner, 0),
        );
        cfg.n_explore = self.explore;
        let path = self
            .settings
            .as_ref()
            .map_or_else(|| "(given)".to_string(), |p| p.display().to_string());
        if let Some(txt) = settings {
            cfg = cfg
                .with_file(txt, &path)
                .map_err(|source| LearnerArgsError::Settings {
                    path: path.clone(),
                    source,
                })?;
        }
        cfg.validate()
            .map_err(|source| LearnerArgsError::Settings { path, source })?;
        Ok(cfg)
    }
}
