//! The ports of a robot source: the member that stands for the robot in a group (`cb-sim`, or
//! `cb-hw-bridge` in front of a real controller). It publishes the sensor state and consumes
//! joint commands, simulator control and e-stop requests (its loop statistics are the
//! runner's). One declaration, so that the sim and the bridge honour one contract.

use cb_runtime::node::Ports;
use cb_shm_types::{EStop, JointCommand, SensorState, SimControl};

/// Queue length of each of a robot source's inputs, samples (chosen here: a few ms of
/// commands at 1 kHz).
pub const ROBOT_SOURCE_DEPTH: usize = 64;

/// The ports of a robot source: inputs `command`, `sim_control`, `estop`; output `sensor`.
pub fn robot_source_ports() -> Ports {
    Ports::new()
        .input::<JointCommand>(ROBOT_SOURCE_DEPTH)
        .input::<SimControl>(ROBOT_SOURCE_DEPTH)
        .input::<EStop>(ROBOT_SOURCE_DEPTH)
        .output::<SensorState>()
}
