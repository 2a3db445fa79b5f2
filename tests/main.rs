//! The cross-process integration tests, one module per concern, in one test binary
//! (`tests/Cargo.toml` says why). `cargo test --test integration <module>::` runs one of them.
//!
//! The harness starts tests in the order of their names, two at a time on two cores. The two
//! long ones that mostly wait come first, so that each holds one thread while the other works
//! through the tests that keep the cores busy: `faults` (the fault table, about 200 s) and
//! `hosts` (the groups joined over Zenoh, one pair at a time, about 60 s), which sorts after
//! the short `group` and `hardware` tests.

mod faults;
mod group;
mod hardware;
mod hosts;
mod latency;
mod locomotion;
mod logger;
mod replay;
mod slurm;
mod topic;
