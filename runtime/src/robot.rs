//! The ports of a robot source: the member that stands for the robot in a group (`cb-sim`, or
//! `cb-hw-bridge` in front of a real controller). It publishes the sensor state and its loop
//! statistics and consumes joint commands, simulator control and e-stop requests. One
//! definition, so that the sim and the bridge honour one contract.

use crate::ipc::{GroupContext, IpcError, Publisher, Subscriber};
use cb_shm_types::{EStop, JointCommand, LoopStats, SensorState, SimControl};

/// Queue length of a robot source's subscriptions (chosen here: a few ms of commands).
pub const ROBOT_SOURCE_BUFFER: usize = 64;

/// Every port a robot source uses.
pub struct RobotSourcePorts {
    /// `sensor`: the state of each tick.
    pub sensor: Publisher<SensorState>,
    /// `loop_stats`: about once a second.
    pub stats: Publisher<LoopStats>,
    /// `command`: the servo's joint torques.
    pub command: Subscriber<JointCommand>,
    /// `sim_control`: resets between trials.
    pub control: Subscriber<SimControl>,
    /// `estop`: engage / release.
    pub estop: Subscriber<EStop>,
}

impl RobotSourcePorts {
    /// Opens them in `ctx`.
    pub fn open(ctx: &GroupContext) -> Result<Self, IpcError> {
        Ok(Self {
            sensor: ctx.publisher()?,
            stats: ctx.publisher()?,
            command: ctx.subscriber(ROBOT_SOURCE_BUFFER)?,
            control: ctx.subscriber(ROBOT_SOURCE_BUFFER)?,
            estop: ctx.subscriber(ROBOT_SOURCE_BUFFER)?,
        })
    }
}
