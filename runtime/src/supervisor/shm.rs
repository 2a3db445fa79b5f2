//! The group's shared memory: the iceoryx2 resources of dead nodes, and the whole domain
//! ([`Domain`]) once no node of it is alive, so a clean stop leaves nothing in /dev/shm or
//! under the domain's root.

use crate::domain::Domain;
use crate::ipc::IpcError;
use iceoryx2::prelude::*;
use std::path::PathBuf;

/// Removes the iceoryx2 resources of dead nodes of `domain`; returns how many it removed.
pub fn remove_stale_resources(domain: &Domain) -> Result<usize, IpcError> {
    let config = domain.config()?;
    let mut dead = Vec::new();
    let _ = Node::<ipc::Service>::list(&config, |state| {
        if let NodeState::Dead(view) = state {
            dead.push(view);
        }
        CallbackProgression::Continue
    });
    let mut n = 0;
    for view in dead {
        if view.try_remove_stale_resources().is_ok() {
            n += 1;
        }
    }
    Ok(n)
}

/// Removes `domain` whole (its management segment, every other segment of its prefix, its
/// root) once no node of it is alive. Returns whether it did.
pub fn remove_domain_if_unused(domain: &Domain) -> bool {
    let Ok(config) = domain.config() else {
        return false;
    };
    let mut alive = 0;
    let _ = Node::<ipc::Service>::list(&config, |state| {
        if matches!(state, NodeState::Alive(_)) {
            alive += 1;
        }
        CallbackProgression::Continue
    });
    if alive > 0 {
        return false;
    }
    // SAFETY: no node of this (group-private) domain is alive, which is the function's
    // precondition; a process that joins the domain concurrently recreates the segment.
    let _ = unsafe { iceoryx2::testing::remove_global_mgmt_segment::<ipc::Service>(&config) };
    domain.remove();
    true
}

/// Files of `domain` left in /dev/shm (a clean stop leaves none).
pub fn shm_leftovers(domain: &Domain) -> Vec<PathBuf> {
    domain.segments()
}
