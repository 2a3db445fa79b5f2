//! The group's members as nodes, run together in one process.
//!
//! * [`members`]: which node each binary of a launch file stands for, and
//!   [`members::launch_in_process`] (`cb launch FILE --in-process`).
//! * [`env`]: the task as an environment with one step per section ([`env::SectionEnv`], for
//!   the Python package's Gymnasium environments).
//! * [`experiment`]: the paper's learning experiments (`cb experiment`), each run a launch
//!   file in the in-process runner.
//! * [`replay`]: a node fed its inputs from an MCAP log, its outputs compared with the logged
//!   ones (`cb replay`).
//! * [`plots`]: PNG plots beside the CSVs of a run folder or an experiment.
//! * [`slurm`]: an experiment as a Slurm job array of shards and a merge job.
//! * [`stats`]: Welch's t-test for the experiments' comparisons.
//!
//! `cb_runtime` schedules nodes and knows no process's logic; this crate knows the process
//! crates and no IPC.

#![deny(missing_docs)]

pub mod env;
pub mod experiment;
pub mod members;
pub mod plots;
pub mod replay;
pub mod slurm;
pub mod stats;
