//! The simulated CB biped as a member of the group: [`SimNode`], the 1 kHz clock master, on
//! the physics of `cb-physics` (re-exported here).
//!
//! `main.rs` hands the node to the runner.

#![deny(missing_docs)]

pub mod node;

pub use cb_physics::*;
pub use node::SimNode;
