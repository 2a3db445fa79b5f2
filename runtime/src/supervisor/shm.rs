//! The group's shared memory: the iceoryx2 resources of dead nodes and the domain segment,
//! removed so a clean stop leaves nothing in /dev/shm.

use crate::ipc::{group_config, IpcError};
use iceoryx2::prelude::*;
use std::path::PathBuf;

/// Removes the iceoryx2 resources of dead nodes under `prefix`; returns how many it removed.
pub fn remove_stale_resources(prefix: &str) -> Result<usize, IpcError> {
    let config = group_config(prefix)?;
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

/// Removes the group's iceoryx2 domain segment once no node of `prefix` is alive, so a clean
/// stop leaves nothing in /dev/shm. Returns whether it removed it.
pub fn remove_domain_if_unused(prefix: &str) -> bool {
    let Ok(config) = group_config(prefix) else {
        return false;
    };
    let mut alive = 0;
    let _ = Node::<ipc::Service>::list(&config, |state| {
        if matches!(state, NodeState::Alive(_)) {
            alive += 1;
        }
        CallbackProgression::Continue
    });
    // SAFETY: no node of this (group-private) domain is alive, which is the function's
    // precondition; a process that joins the domain concurrently recreates the segment.
    alive == 0
        && unsafe { iceoryx2::testing::remove_global_mgmt_segment::<ipc::Service>(&config) }
            .unwrap_or(false)
}

/// Files of `prefix` left in /dev/shm (a clean stop leaves none).
pub fn shm_leftovers(prefix: &str) -> Vec<PathBuf> {
    std::fs::read_dir("/dev/shm")
        .map(|rd| {
            rd.filter_map(|e| e.ok())
                .filter(|e| e.file_name().to_string_lossy().starts_with(prefix))
                .map(|e| e.path())
                .collect()
        })
        .unwrap_or_default()
}
