//! The CB wire protocol between the hardware bridge and the robot's 1 kHz controller.
//!
//! * [`protocol`]: the CB wire protocol v1 (fixed layout, little endian, CRC-32).
//! * [`link`]: one UDP end of it, counting every datagram it drops and why.
//!
//! Both ends use this crate: `cb-hw-bridge` on the group's side, `cb-robot-emu` (or a real
//! controller's port of it) on the robot's. `docs/HARDWARE.md` documents the protocol.

#![deny(missing_docs)]

pub mod link;
pub mod protocol;

pub use link::{LinkConfig, LinkCounters, LinkError, UdpLink};

/// Default UDP address of the robot controller (robot-emu listens here), chosen here.
pub const DEFAULT_ROBOT_ADDR: &str = "127.0.0.1:47001";
/// Default UDP address of the bridge, chosen here.
pub const DEFAULT_BRIDGE_ADDR: &str = "127.0.0.1:47002";
/// Robot id of the CB on the default link, chosen here.
pub const DEFAULT_ROBOT_ID: u32 = 1;
