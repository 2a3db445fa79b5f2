//! The simplified CB biped in rapier3d: the physics that the sim process (`cb-sim`) and the
//! robot emulator (`cb-robot-emu`) both run.
//!
//! * [`model`]: the URDF (`assets/cb_biped.urdf`), checked for the ten joints the servo drives.
//! * [`args`]: the command-line options of a process that runs the physics.
//! * [`world`]: [`Sim`], the physics core: `step(torques) -> SensorState`, `reset`, falls.
//! * [`disturbance`]: [`Pushes`], random pushes on the torso after every reset.
//! * [`actuation`]: [`Actuation`], the e-stop and hold policy of a robot source.
//!
//! The core knows nothing of IPC.

#![deny(missing_docs)]

pub mod actuation;
pub mod args;
pub mod disturbance;
pub mod model;
pub mod world;

pub use actuation::{Actuation, ESTOP_KD};
pub use args::{SimArgs, CMD_WAIT_NS, HOLD_AFTER_TICKS, RESEND_NS};
pub use disturbance::{PushHeading, PushSchedule, Pushes, PushesError, STEPPING_IMPULSE_NS};
pub use model::{Model, ModelError, DEFAULT_URDF};
pub use world::{Sim, SimConfig, SimError, HOLD_KD, HOLD_KP, REST_POSTURE};
