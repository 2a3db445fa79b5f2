//! The one constructor of the learner's node, for its member process and the in-process
//! runner alike ([`NODE`] in the node table of `cb-locomotion`).

use crate::node::LearnerArgsError;
use crate::rule::{Rule, RuleNode};
use crate::{Learner, LearnerArgs, LearnerNode, LearnerRun};
use cb_locomotion::{GroupSettings, NodeKind};
use cb_runtime::node::Node;
use cb_runtime::MemberEnv;

/// The learner's node around `learner`, told `run`; with `run.resume`, resumed from the
/// checkpoint of `run` where one exists.
pub fn node(learner: Learner, run: LearnerRun) -> Result<LearnerNode, LearnerArgsError> {
    LearnerNode::new(learner, run)
}

/// What a member's learner is told: the group seed, the run folder (checkpoint
/// `learner.ckpt.json` in it unless `--checkpoint` names one) and restarts from `env`, the
/// trials and trial lines from `settings`. A restarted member (`env.restart > 0`) resumes
/// from its checkpoint, as with `--resume`.
pub fn member_run(args: &LearnerArgs, env: &MemberEnv, settings: &GroupSettings) -> LearnerRun {
    let out = env.out.clone();
    LearnerRun {
        group_seed: env.seed,
        trials: settings.trials.unwrap_or(args.trials),
        perturbation: args.perturbation,
        checkpoint: args
            .checkpoint
            .as_deref()
            .map(|c| env.resolve(c))
            .or_else(|| out.as_ref().map(|o| o.join("learner.ckpt.json"))),
        out,
        resume: args.resume || env.restart > 0,
        verbose: settings.trial_lines,
    }
}

/// [`node`] of a member with `args` in `env`: its settings file read (a relative path against
/// the launch file's folder, [`MemberEnv::resolve`], as `--checkpoint`), its configuration
/// made from the group seed, its run from [`member_run`].
pub fn node_from_args(
    args: &LearnerArgs,
    env: &MemberEnv,
    settings: &GroupSettings,
) -> Result<LearnerNode, LearnerArgsError> {
    let text = match args.settings.as_deref().map(|p| env.resolve(p)) {
        Some(p) => Some(std::fs::read_to_string(&p).map_err(|e| {
            LearnerArgsError::Value(format!("learner settings {}: {e}", p.display()))
        })?),
        None => None,
    };
    let cfg = args.config(env.seed, text.as_deref())?;
    node(Learner::new(cfg), member_run(args, env, settings))
}

/// The member's node: the rule of `--rule` ([`RuleNode`]) where one is given, else the learner
/// ([`node_from_args`]).
pub fn any_node_from_args(
    args: &LearnerArgs,
    env: &MemberEnv,
    settings: &GroupSettings,
) -> Result<Box<dyn Node>, LearnerArgsError> {
    let Some((u0_deg, gain)) = args.rule()? else {
        return Ok(Box::new(node_from_args(args, env, settings)?));
    };
    let run = member_run(args, env, settings);
    Ok(Box::new(RuleNode::new(Rule {
        task: args.task()?,
        u0_deg,
        gain,
        trials: run.trials,
        group_seed: run.group_seed,
        perturbation: run.perturbation,
        out: run.out,
        resume: run.resume,
    })))
}

/// The learner arguments of a member's `args`, parsed as the process parses them.
pub fn parse_args(args: &[String]) -> Result<LearnerArgs, String> {
    cb_locomotion::node_kind::parse_args(env!("CARGO_PKG_NAME"), args)
}

/// `cb-learner`'s entry in the node table.
pub const NODE: NodeKind = NodeKind {
    binary: "cb-learner",
    build: |args, env, settings| {
        let a = parse_args(args)?;
        any_node_from_args(&a, env, settings).map_err(|e| e.to_string())
    },
};
