//! The CB runtime: iceoryx2 plumbing, the periodic real-time loop, launch files and the
//! supervisor. Knows the payloads of `cb-shm-types` (its own heartbeat and loop statistics
//! among them) but no process's logic. Depends on iceoryx2, serde and libc only.
//!
//! * [`deadline`]: a deadline on opening a group's shared memory, so no tool hangs.
//! * [`domain`]: a group's iceoryx2 domain, private to its user and unguessable.
//! * [`ipc`]: typed, never-blocking publishers and gap-counting subscribers on
//!   `cb/<group>/<topic>`.
//! * [`periodic`]: the absolute-deadline 1 kHz loop with wake-up and compute histograms.
//! * [`rt`]: SCHED_FIFO, mlockall, CPU pinning.
//! * [`launch`] and [`supervisor`]: the process group.
//! * [`member`]: what a member reads from its supervisor, and its heartbeat.
//! * [`lockstep`]: how a lockstep member waits for its input.
//! * [`pacing`]: a lockstep clock master keeps within reach of the group's recorders.
//! * [`node`]: a member's behaviour as a node with typed ports, stepping on a bus.
//! * [`runner`]: a node as a member process (realtime or lockstep, over iceoryx2).
//! * [`inprocess`]: every node of a group in one process, and a bus that replays a record.
//! * [`contract`]: the shared-memory contract as text and fingerprint, for non-Rust members.
//! * [`seed`]: the seeds every member derives from the group seed.
//! * [`settings`]: a member's TOML settings file over its defaults, with file:line errors.
//!
//! It knows no robot: an application adds its own figures to a run through the supervisor's
//! extension point ([`supervisor::monitor`]) and its own settings through the members'
//! environment.

#![deny(missing_docs)]

pub mod clock;
pub mod contract;
pub mod deadline;
pub mod domain;
pub mod fuzz;
pub mod histogram;
pub mod inprocess;
pub mod ipc;
pub mod launch;
pub mod lockstep;
pub mod member;
pub mod node;
pub mod pacing;
pub mod periodic;
pub mod process;
pub mod report;
pub mod rt;
pub mod run_key;
pub mod runner;
pub mod seed;
pub mod settings;
pub mod signals;
pub mod state_dir;
pub mod supervisor;

pub use domain::Domain;
pub use histogram::Histogram;
pub use ipc::{GroupContext, IpcError, Publisher, Subscriber};
pub use launch::{LaunchFile, MemberName, MemberSpec, Mode};
pub use member::{Heartbeater, MemberEnv};
pub use node::{Activity, Bus, Node, NodeError, Ports, StepContext, Timing};
pub use periodic::PeriodicLoop;
