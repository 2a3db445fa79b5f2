//! The CB runtime: iceoryx2 plumbing, the periodic real-time loop, launch files and the
//! supervisor. Knows payloads (from `cb-shm-types`) but no process's logic.
//!
//! * [`ipc`]: typed, never-blocking publishers and gap-counting subscribers on
//!   `cb/<group>/<topic>`.
//! * [`periodic`]: the absolute-deadline 1 kHz loop with wake-up and compute histograms.
//! * [`rt`]: SCHED_FIFO, mlockall, CPU pinning.
//! * [`launch`] and [`supervisor`]: the process group.
//! * [`member`]: what a member reads from its supervisor, and its heartbeat.
//! * [`lockstep`]: how a lockstep member waits for its input.
//! * [`pacing`]: a lockstep clock master keeps within reach of the group's recorders.
//! * [`robot`]: the ports of the member that stands for the robot (sim or hardware bridge).
//! * [`node`]: a member's behaviour as a node with typed ports, stepping on a bus.
//! * [`runner`]: a node as a member process (realtime or lockstep, over iceoryx2).
//! * [`inprocess`]: every node of a group in one process, and a bus that replays a record.
//! * [`seed`]: the seeds every member derives from the group seed.

#![deny(missing_docs)]

pub mod clock;
pub mod fuzz;
pub mod histogram;
pub mod inprocess;
pub mod ipc;
pub mod launch;
pub mod lockstep;
pub mod member;
pub mod monitor;
pub mod node;
pub mod pacing;
pub mod periodic;
pub mod process;
pub mod report;
pub mod robot;
pub mod rt;
pub mod run_key;
pub mod runner;
pub mod seed;
pub mod signals;
pub mod state_dir;
pub mod supervisor;

pub use histogram::Histogram;
pub use ipc::{GroupContext, IpcError, Publisher, Subscriber};
pub use launch::{LaunchFile, Mode};
pub use member::{Heartbeater, MemberEnv};
pub use node::{Activity, Bus, Node, NodeError, Ports, StepContext, Timing};
pub use periodic::PeriodicLoop;
