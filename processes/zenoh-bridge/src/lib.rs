//! `cb-zenoh`: a member that carries chosen soft topics of a group over a Zenoh link, so a
//! learner or a logger can run in a group on another host (docs/SCALING.md).
//!
//! Each sample crosses as its fixed-layout bytes behind a header with its type name, version
//! and layout fingerprint ([`envelope`]), checked at the far end. The hard loop's topics are
//! refused unless asked for ([`topics`]). Off loopback a bridge speaks mutual TLS with access
//! control that denies by default ([`security`]), and a listening one counts the connections
//! that never became a session ([`admission`], [`guard`]). [`bridge::Bridge`] does one round at a time;
//! `main.rs` wires it to the group's heartbeat and the run folder.

pub mod admission;
pub mod bridge;
pub mod envelope;
pub mod guard;
pub mod security;
pub mod topics;

pub use bridge::{Bridge, BridgeError, BridgeOptions, BridgeReport};
