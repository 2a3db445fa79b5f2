//! The soft-real-time learner of Morimoto et al. (ICRA 2008, Sec. III-B and IV): KDR features
//! from 200 Poincaré-section samples, and an actor-critic on them that modulates the pattern
//! amplitude once per section.
//!
//! * [`ngnet`]: normalized Gaussian networks for the value function and the policy mean.
//! * [`actor_critic`]: TD(λ) critic, Gaussian actor with eligibility traces.
//! * [`learner`]: exploration, trials, rewards, checkpoints.
//! * [`config`]: its settings and their defaults; [`projection`]: the feature fit (KDR or
//!   random).
//! * [`node`]: [`LearnerNode`], the learner as a node of the group: its answers, resets and
//!   their seeds, run files.
//! * [`rule`]: [`rule::RuleNode`], a fixed linear rule in the learner's place (the twin of the
//!   Python package's `cb.rule`).
//! * [`args`]: its command line and settings file.
//! * [`member`]: its one constructor ([`member::node`], the node table's [`NODE`]), which
//!   `main.rs` and the in-process runner call.

#![deny(missing_docs)]

pub mod actor_critic;
pub mod args;
pub mod config;
pub mod learner;
pub mod member;
pub mod ngnet;
pub mod node;
pub mod projection;
pub mod rule;

pub use learner::{Decision, FeatureKind, LearnTask, Learner, LearnerConfig};
pub use member::NODE;
pub use node::{policy_command, LearnerArgs, LearnerNode, LearnerRun};
