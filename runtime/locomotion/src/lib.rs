//! What a locomotion group shares above `cb-runtime`: the CB application's layer, which the
//! runtime itself knows nothing of.
//!
//! * [`robot`]: the ports of the member that stands for the robot (the sim, or the hardware
//!   bridge in front of a real controller): one declaration both honour.
//! * [`seed`]: the named seed streams (learner, sim resets, evaluations) over the runtime's
//!   seed derivation.
//! * [`settings`]: what a locomotion group tells every member beyond the runtime's
//!   environment (the learning trials, `CB_TRIALS`).
//! * [`monitor`]: the run monitor, the supervisor's extension for this application: robot
//!   time, falls (as `fell` events), sections, forward speed and the servo's overruns in
//!   `summary.json`.
//! * [`node_kind`]: the entry each process crate contributes to the table of nodes, so a
//!   member is built by one function in its process and in one process alike.
//!
//! May depend on `cb-runtime` and `cb-shm-types` only; the process crates depend on it.

#![deny(missing_docs)]

pub mod monitor;
pub mod node_kind;
pub mod robot;
pub mod seed;
pub mod settings;

pub use monitor::{RunMonitor, RunProgress};
pub use node_kind::NodeKind;
pub use settings::GroupSettings;
