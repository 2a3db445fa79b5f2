//! The hardware bridge: the sim's contract on the group side (publishes `cb.SensorState.v1`
//! each tick, consumes `cb.JointCommand.v1`), a robot controller on the other.
//!
//! * [`protocol`]: the CB wire protocol v1 (fixed layout, little endian, CRC-32).
//! * [`link`]: one UDP end of it, counting every datagram it drops and why.
//! * [`hardware`]: [`HardwareInterface`], ros2_control's `read`/`write` seam; [`UdpRobot`].
//! * [`limits`]: joint and effort limits from the URDF.
//! * [`bridge`]: [`Bridge`], the safety core (watchdog, limits, e-stop); no IPC, no sockets.
//!
//! The robot controller is the clock master: the bridge publishes each state as it arrives and
//! forwards the servo's command at once. `docs/HARDWARE.md` documents the protocol.

#![deny(missing_docs)]

pub mod bridge;
pub mod hardware;
pub mod limits;
pub mod link;
pub mod protocol;

pub use bridge::{Bridge, BridgeConfig, BridgeCounters};
pub use hardware::{HardwareError, HardwareInterface, UdpRobot};
pub use limits::{Limits, LimitsError};
pub use link::{LinkConfig, LinkCounters, LinkError, UdpLink};

/// The robot's URDF compiled in (`assets/cb_biped.urdf`), used when no `--urdf` is given.
pub const DEFAULT_URDF: &str = include_str!("../../../assets/cb_biped.urdf");

/// Default UDP address of the robot controller (robot-emu listens here), chosen here.
pub const DEFAULT_ROBOT_ADDR: &str = "127.0.0.1:47001";
/// Default UDP address of the bridge, chosen here.
pub const DEFAULT_BRIDGE_ADDR: &str = "127.0.0.1:47002";
/// Robot id of the CB on the default link, chosen here.
pub const DEFAULT_ROBOT_ID: u32 = 1;
