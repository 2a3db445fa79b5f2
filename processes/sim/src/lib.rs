//! The simplified CB biped in rapier3d, and the 1 kHz physics process around it.
//!
//! * [`model`]: the URDF (`assets/cb_biped.urdf`), checked for the ten joints the servo drives.
//! * [`args`]: the command-line options of a process that runs the sim.
//! * [`world`]: [`Sim`], the physics core: `step(torques) -> SensorState`, `reset`, falls.
//! * [`node`]: [`SimNode`], the sim as a node of the group (clock master), and [`Actuation`],
//!   the e-stop and hold policy of a robot source.
//!
//! The core knows nothing of IPC; `main.rs` wires it to the group's topics.

#![deny(missing_docs)]

pub mod args;
pub mod model;
pub mod node;
pub mod world;

pub use args::{SimArgs, CMD_WAIT_NS, HOLD_AFTER_TICKS, RESEND_NS};
pub use model::{Model, ModelError, DEFAULT_URDF};
pub use node::{Actuation, SimNode, ESTOP_KD};
pub use world::{Sim, SimConfig, SimError, HOLD_KD, HOLD_KP, REST_POSTURE};
