//! How an operator's tool reaches a running group: the group's state file names its
//! iceoryx2 domain (never a name rebuilt from the group's), and joining it runs under a
//! deadline ([`cb_runtime::deadline`]), so no tool hangs on a damaged segment.

use anyhow::{Context, Result};
use cb_runtime::deadline::{OpenDeadline, DEFAULT_OPEN_DEADLINE};
use cb_runtime::ipc::Domain;
use cb_runtime::supervisor;
use serde_json::Value;

/// The state file and the domain of the running group `group`; the error says why there is
/// none (a bad name, no state file, a state directory that is not private).
pub fn running(group: &str) -> Result<(Value, Domain)> {
    let state = supervisor::state::load_state(group).map_err(anyhow::Error::msg)?;
    let domain = Domain::from_state(&state)
        .with_context(|| format!("group `{group}`'s state file names no shared memory"))?;
    Ok((state, domain))
}

/// A deadline of [`DEFAULT_OPEN_DEADLINE`] on opening `group`'s shared memory; disarm it once
/// the tool's ports are open.
pub fn open_deadline(group: &str) -> OpenDeadline {
    OpenDeadline::arm(
        DEFAULT_OPEN_DEADLINE,
        format!("group `{group}`'s shared memory"),
        String::new,
    )
}

/// Joins `group` once under its deadline and leaves again: a tool whose own join happens deep
/// in a library call (`cb log`, `cb view`) first proves that the shared memory opens.
pub fn probe(group: &str, domain: &Domain) -> Result<()> {
    let deadline = open_deadline(group);
    let ctx = cb_runtime::GroupContext::new(group, &format!("probe{}", std::process::id()), domain)
        .with_context(|| format!("joining group `{group}`"))?;
    drop(ctx);
    deadline.disarm();
    Ok(())
}
