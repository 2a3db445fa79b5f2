//! The table of nodes: each process crate contributes one [`NodeKind`], the function that
//! builds its node from a member's arguments and its environment. The member process's
//! `main.rs` and the in-process runner both go through it, so the two build one node.

use cb_runtime::node::Node;
use cb_runtime::MemberEnv;

use crate::GroupSettings;

/// Builds a node from a member's `args` (as its process parses them), the runtime's
/// [`MemberEnv`] (mode, duration, seed, run folder, restarts) and the group's settings.
pub type BuildNode = fn(&[String], &MemberEnv, &GroupSettings) -> Result<Box<dyn Node>, String>;

/// One entry of the table: the binary a launch file names and how its node is built.
#[derive(Clone, Copy)]
pub struct NodeKind {
    /// The binary's file name (`cb-sim`).
    pub binary: &'static str,
    /// Its constructor.
    pub build: BuildNode,
}

impl std::fmt::Debug for NodeKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("NodeKind")
            .field("binary", &self.binary)
            .finish()
    }
}

/// A member's `args` (a launch file's `args` for it), parsed by the flags `A` that its
/// process `name` parses: the one parser both runners use (errors name `name`).
pub fn parse_args<A: clap::Args + clap::FromArgMatches>(
    name: &'static str,
    args: &[String],
) -> Result<A, String> {
    let cmd = A::augment_args(clap::Command::new(name).no_binary_name(true));
    let m = cmd.try_get_matches_from(args).map_err(|e| e.to_string())?;
    A::from_arg_matches(&m).map_err(|e| e.to_string())
}

/// The entry of `table` for `binary`, if any.
pub fn find<'a>(table: &'a [NodeKind], binary: &str) -> Option<&'a NodeKind> {
    table.iter().find(|k| k.binary == binary)
}
