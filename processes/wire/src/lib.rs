//! The CB wire protocol between the hardware bridge and the robot's 1 kHz controller.
//!
//! * [`protocol`]: the packet layouts, v2 (authenticated) and v1 (unkeyed, loopback only).
//! * [`mac`]: HMAC-SHA256 tags, the hello and session keys.
//! * [`key`]: the link key file (32 random bytes, mode 0600) and `cb key new`.
//! * [`session`]: the v2 handshake (both sides' nonces) and the per-session window.
//! * [`link`]: one UDP end of it, counting every datagram it drops and why.
//!
//! Both ends use this crate: `cb-hw-bridge` on the group's side, `cb-robot-emu` (or a real
//! controller's port of it) on the robot's. Depends on `cb-shm-types` (the payloads),
//! `cb-runtime` (the clock), RustCrypto's `hmac` and `sha2`, and `rand`'s OS source.
//! `docs/HARDWARE.md` documents the protocol, `docs/SECURITY.md` what it defends against.

#![deny(missing_docs)]

pub mod key;
pub mod link;
pub mod mac;
pub mod protocol;
pub mod session;

pub use key::{KeyError, LinkKey};
pub use link::{LinkAuth, LinkConfig, LinkCounters, LinkError, UdpLink};
pub use session::Role;

/// Default UDP address of the robot controller (robot-emu listens here), chosen here.
pub const DEFAULT_ROBOT_ADDR: &str = "127.0.0.1:47001";
/// Default UDP address of the bridge, chosen here.
pub const DEFAULT_BRIDGE_ADDR: &str = "127.0.0.1:47002";
/// Robot id of the CB on the default link, chosen here.
pub const DEFAULT_ROBOT_ID: u32 = 1;
