//! The hardware interface: the one seam between the process group and a robot.
//!
//! Shaped like ros2_control's `SystemInterface`: [`HardwareInterface::read`] fills the state
//! interfaces (one [`SensorState`] per controller tick), [`HardwareInterface::write`] sends the
//! command interfaces (one [`WireCommand`]: ten joint torques). The bridge's safety layer and its
//! shared-memory side know nothing of the transport; another robot's transport (EtherCAT, CAN,
//! a vendor SDK) is one more implementation of this trait. [`UdpRobot`] implements it for the
//! CB wire protocol of [`crate::protocol`].

use crate::link::{LinkAuth, LinkConfig, LinkCounters, LinkError, UdpLink};
use crate::protocol::{Packet, PacketKind, WireCommand};
use cb_shm_types::{SensorState, SimControl};
use std::net::SocketAddr;

/// Errors of a transport (not of a bad packet: those are counted and dropped).
#[derive(Debug, thiserror::Error)]
pub enum HardwareError {
    /// The UDP link failed.
    #[error(transparent)]
    Link(#[from] LinkError),
}

/// A robot, seen from the bridge.
pub trait HardwareInterface {
    /// The robot's next state, waiting at most `timeout_ns` (0: only what has arrived). The
    /// returned state's `header` holds the robot's tick, sequence number and send stamp.
    fn read(&mut self, timeout_ns: u64) -> Result<Option<SensorState>, HardwareError>;
    /// Sends one command to the robot.
    fn write(&mut self, command: &WireCommand) -> Result<(), HardwareError>;
    /// Passes a request (a reset between trials) to the robot controller.
    fn request(&mut self, tick: u64, control: &SimControl) -> Result<(), HardwareError>;
    /// What the transport received, sent and dropped.
    fn counters(&self) -> LinkCounters;
}

/// The CB robot controller over UDP.
pub struct UdpRobot {
    link: UdpLink,
}

impl UdpRobot {
    /// Binds `local` and talks to the controller at `robot` (robot id `robot_id`), with `key`
    /// over v2 (the bridge opens the sessions), or unkeyed v1 between loopback addresses.
    pub fn bind(
        local: SocketAddr,
        robot: SocketAddr,
        robot_id: u32,
        key: Option<cb_wire::LinkKey>,
    ) -> Result<Self, HardwareError> {
        Ok(Self {
            link: UdpLink::bind(LinkConfig {
                local,
                peer: robot,
                robot_id,
                accept: &[PacketKind::Sensor],
                auth: key.map(|key| LinkAuth {
                    key,
                    role: cb_wire::Role::Initiator,
                }),
            })?,
        })
    }

    /// Whether the link is authenticated and a session is open (v2), or unkeyed (v1).
    pub fn ready(&self) -> bool {
        self.link.ready()
    }

    /// The bound local address.
    pub fn local_addr(&self) -> Result<SocketAddr, HardwareError> {
        Ok(self.link.local_addr()?)
    }
}

impl HardwareInterface for UdpRobot {
    fn read(&mut self, timeout_ns: u64) -> Result<Option<SensorState>, HardwareError> {
        match self.link.recv(timeout_ns)? {
            Some(Packet::Sensor(_, s)) => Ok(Some(s)),
            // The link accepts sensor packets only.
            Some(_) | None => Ok(None),
        }
    }

    fn write(&mut self, command: &WireCommand) -> Result<(), HardwareError> {
        Ok(self.link.send_command(command)?)
    }

    fn request(&mut self, tick: u64, control: &SimControl) -> Result<(), HardwareError> {
        Ok(self.link.send_control(tick, control)?)
    }

    fn counters(&self) -> LinkCounters {
        *self.link.counters()
    }
}
