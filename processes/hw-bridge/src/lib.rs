//! The hardware bridge: the sim's contract on the group side (publishes `cb.SensorState.v1`
//! each tick, consumes `cb.JointCommand.v1`), a robot controller on the other.
//!
//! * [`protocol`], [`link`]: the CB wire protocol and its UDP end (from `cb-wire`, which the
//!   robot's side shares).
//! * [`hardware`]: [`HardwareInterface`], ros2_control's `read`/`write` seam; [`UdpRobot`].
//! * [`limits`]: joint and effort limits from the URDF (`cb-limits`, shared with the sim and
//!   the robot's controller).
//! * [`bridge`]: [`Bridge`], the safety core (watchdog, limits, e-stop); no IPC, no sockets.
//! * [`node`]: [`BridgeNode`], the bridge as a node of the group; `main.rs` hands it to the
//!   runner.
//!
//! The robot controller is the clock master: the bridge publishes each state as it arrives and
//! forwards the servo's command at once. `docs/HARDWARE.md` documents the protocol.

#![deny(missing_docs)]

pub mod bridge;
pub mod hardware;
pub use cb_limits as limits;
pub mod node;

pub use cb_wire::{link, protocol};

pub use bridge::{Bridge, BridgeConfig, BridgeCounters};
pub use cb_wire::{
    LinkConfig, LinkCounters, LinkError, UdpLink, DEFAULT_BRIDGE_ADDR, DEFAULT_ROBOT_ADDR,
    DEFAULT_ROBOT_ID,
};
pub use hardware::{HardwareError, HardwareInterface, UdpRobot};
pub use limits::{Limits, LimitsError};
pub use node::{BridgeArgs, BridgeNode};

/// The robot's URDF compiled in (`assets/cb_biped.urdf`), used when no `--urdf` is given.
pub const DEFAULT_URDF: &str = include_str!("../../../assets/cb_biped.urdf");
