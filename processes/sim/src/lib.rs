//! The simulated CB biped as a member of the group: [`SimNode`], the 1 kHz clock master, on
//! the physics of `cb-physics` (re-exported here).
//!
//! `main.rs` and the in-process runner build the node through [`member::node`] (the node
//! table's [`NODE`]), and hand it to the runner.

#![deny(missing_docs)]

pub mod member;
pub mod node;

pub use cb_physics::*;
pub use member::NODE;
pub use node::SimNode;
