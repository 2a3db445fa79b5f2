//! The one constructor of the sim's node, for its member process and the in-process runner
//! alike ([`NODE`] in the node table of `cb-locomotion`).

use crate::{Sim, SimArgs, SimError, SimNode};
use cb_locomotion::{GroupSettings, NodeKind};
use cb_runtime::node::Node;
use cb_runtime::{MemberEnv, Mode};

/// The sim's node around `sim` for a member in `env`: it stops after `env.duration_s` of
/// robot time, and in realtime builds a reset's world off the 1 ms tick (background resets);
/// lockstep keeps resets in line, which reproducibility needs.
pub fn node(sim: Sim, env: &MemberEnv) -> SimNode {
    let node = SimNode::new(sim, env.duration_s);
    match env.mode {
        Mode::Realtime => node.with_background_resets(),
        Mode::Lockstep => node,
    }
}

/// [`node`] of the world that `args` describe (a `--model` path resolved against the launch
/// file's folder, [`MemberEnv::resolve`]).
pub fn node_from_args(args: &SimArgs, env: &MemberEnv) -> Result<SimNode, SimError> {
    Ok(node(resolved(args, env).build()?, env))
}

/// `args` with their paths resolved against the launch file's folder.
pub fn resolved(args: &SimArgs, env: &MemberEnv) -> SimArgs {
    let mut a = args.clone();
    a.model = a.model.map(|m| env.resolve(&m));
    a
}

/// `cb-sim`'s entry in the node table.
pub const NODE: NodeKind = NodeKind {
    binary: "cb-sim",
    build: |args, env, _settings: &GroupSettings| {
        let a = parse_args(args)?;
        Ok(Box::new(node_from_args(&a, env).map_err(|e| e.to_string())?) as Box<dyn Node>)
    },
};

/// The sim arguments of a member's `args`, parsed as the process parses them.
pub fn parse_args(args: &[String]) -> Result<SimArgs, String> {
    cb_locomotion::node_kind::parse_args(env!("CARGO_PKG_NAME"), args)
}
