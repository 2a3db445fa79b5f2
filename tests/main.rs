//! The cross-process integration tests, one module per concern, in one test binary
//! (`tests/Cargo.toml` says why, and why the fault table, `faults.rs`, has a binary of its
//! own). `cargo test --test integration <module>::` runs one of them.
//!
//! The harness starts tests in the order of their names, two at a time on two cores. `hosts`
//! (the groups joined over Zenoh, one pair at a time, about 60 s, mostly waiting on realtime
//! runs) sorts early, after the short `group` and `hardware` tests, so that it holds one thread
//! while the other works through the tests that keep the cores busy.

mod group;
mod hardware;
mod hosts;
mod latency;
mod local_users;
mod locomotion;
mod logger;
mod python;
mod replay;
mod robotlink;
mod slurm;
mod topic;
