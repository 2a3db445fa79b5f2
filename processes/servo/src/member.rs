//! The one constructor of the servo's node, for its member process and the in-process runner
//! alike ([`NODE`] in the node table of `cb-locomotion`).

use crate::node::ServoArgsError;
use crate::{ServoArgs, ServoNode, ServoParams};
use cb_locomotion::{GroupSettings, NodeKind};
use cb_runtime::node::Node;
use cb_runtime::MemberEnv;

/// The servo's node with `params`, waking `lead_us` µs before the sim's publication in
/// realtime (lockstep ignores it). The servo makes no choice of its own by mode: the node
/// runs the lockstep handshake or the realtime phase lock as its step is told.
pub fn node(params: ServoParams, lead_us: u64) -> ServoNode {
    ServoNode::new(params, lead_us)
}

/// [`node`] with the parameters and lead that `args` name (a `--params` path resolved
/// against the launch file's folder, [`MemberEnv::resolve`]).
pub fn node_from_args(args: &ServoArgs, env: &MemberEnv) -> Result<ServoNode, ServoArgsError> {
    Ok(node(resolved(args, env).params()?, args.lead_us))
}

/// `args` with their paths resolved against the launch file's folder.
pub fn resolved(args: &ServoArgs, env: &MemberEnv) -> ServoArgs {
    let mut a = args.clone();
    a.params = a.params.map(|p| env.resolve(&p));
    a
}

/// The servo arguments of a member's `args`, parsed as the process parses them.
pub fn parse_args(args: &[String]) -> Result<ServoArgs, String> {
    cb_locomotion::node_kind::parse_args(env!("CARGO_PKG_NAME"), args)
}

/// `cb-servo`'s entry in the node table.
pub const NODE: NodeKind = NodeKind {
    binary: "cb-servo",
    build: |args, env, _settings: &GroupSettings| {
        let a = parse_args(args)?;
        Ok(Box::new(node_from_args(&a, env).map_err(|e| e.to_string())?) as Box<dyn Node>)
    },
};
