//! The contract of the CB process group: every payload that crosses shared memory.
//!
//! Every payload is a fixed-size `#[repr(C)]` struct of plain numbers, `ZeroCopySend`, with a
//! versioned type name (`cb.<Name>.v<N>`) and the common [`Header`]. Units are SI throughout
//! (rad, rad/s, N, N·m, m, m/s, s); time stamps are nanoseconds on `CLOCK_MONOTONIC`.
//!
//! A service is named `cb/<group>/<topic>` ([`service_name`]), so two groups on one machine never
//! cross. This crate holds no logic beyond layout, names and small accessors.
//!
//! Changing a payload's layout means bumping the `vN` of its type name: the layout test in
//! `tests/layout.rs` records every layout under its type name and fails when one changes
//! without a new name.

#![deny(missing_docs)]

use iceoryx2::prelude::ZeroCopySend;

pub mod describe;
pub use describe::{Describe, Field, Scalar};

/// Number of actuated joints of the simplified CB (paper, Sec. IV-A: "10 joints").
pub const N_JOINTS: usize = 10;
/// Number of base angles used as state (roll, pitch, yaw; no translation: CB has no sensor).
pub const N_BASE_ANGLES: usize = 3;
/// Dimension of the full state x^f: 13 angles and their 13 velocities (paper, Sec. IV-A).
pub const STATE_DIM: usize = 2 * (N_BASE_ANGLES + N_JOINTS);
/// Largest feature dimension a learner may publish (walking uses 3, paper Sec. IV-B).
pub const MAX_FEATURE_DIM: usize = 3;
/// Length of fixed-size member-name fields, in bytes (UTF-8, zero padded).
pub const NAME_LEN: usize = 32;

/// Defines [`JOINT_NAMES`] and [`STATE_NAMES`] from one list of joint names.
macro_rules! joint_and_state_names {
    ($($joint:literal),* $(,)?) => {
        /// Joint order used in every joint array: right leg then left leg, proximal to distal.
        pub const JOINT_NAMES: [&str; N_JOINTS] = [$($joint),*];

        /// The components of the full state x^f ([`SectionSample::xf`]), in order: the base's
        /// roll, pitch and yaw and the joint angles (rad), then the same 13 as rates (`_rate`,
        /// rad/s).
        pub const STATE_NAMES: [&str; STATE_DIM] = [
            "base_roll",
            "base_pitch",
            "base_yaw",
            $($joint,)*
            "base_roll_rate",
            "base_pitch_rate",
            "base_yaw_rate",
            $(concat!($joint, "_rate"),)*
        ];
    };
}

joint_and_state_names!(
    "r_hip_roll",
    "r_hip_pitch",
    "r_knee_pitch",
    "r_ankle_pitch",
    "r_ankle_roll",
    "l_hip_roll",
    "l_hip_pitch",
    "l_knee_pitch",
    "l_ankle_pitch",
    "l_ankle_roll",
);

/// Index of a joint in [`JOINT_NAMES`] order, for one leg (add [`LEFT_OFFSET`](joint::LEFT_OFFSET) for the left).
pub mod joint {
    /// Hip roll.
    pub const HIP_ROLL: usize = 0;
    /// Hip pitch.
    pub const HIP_PITCH: usize = 1;
    /// Knee pitch.
    pub const KNEE_PITCH: usize = 2;
    /// Ankle pitch.
    pub const ANKLE_PITCH: usize = 3;
    /// Ankle roll.
    pub const ANKLE_ROLL: usize = 4;
    /// Offset from a right-leg joint index to the same left-leg joint.
    pub const LEFT_OFFSET: usize = 5;
}

/// Foot index in per-foot arrays.
pub mod foot {
    /// Right foot.
    pub const RIGHT: usize = 0;
    /// Left foot.
    pub const LEFT: usize = 1;
}

/// Robot time of one control tick, ns ([`Header::tick`]: the CB controller's 1 kHz loop).
pub const TICK_NS: u64 = 1_000_000;

/// The header every payload starts with.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("cb.Header.v1")]
pub struct Header {
    /// Control tick this payload belongs to (1 tick = 1 ms of robot time). The source counts
    /// one tick per physics step (or robot control cycle), across resets: a realtime period
    /// the sim overran is skipped, not counted, so `tick × 1 ms` is robot time, the time the
    /// logger stamps messages with and durations count in.
    pub tick: u64,
    /// When the payload was written, ns on `CLOCK_MONOTONIC`.
    pub stamp_ns: u64,
    /// Per-publisher sequence number, starting at 1 and increasing by 1 per sample sent; a
    /// subscriber counts gaps in it as missed samples.
    pub seq: u64,
}

/// Bit flags of [`SensorState::flags`].
pub mod sensor_flags {
    /// The fall detector fired (torso too low or too tilted).
    pub const FALLEN: u32 = 1 << 0;
    /// `base_pos` and `base_lin_vel` hold simulation ground truth (the real CB cannot sense them).
    pub const GROUND_TRUTH: u32 = 1 << 1;
    /// The source is the hardware bridge, not the simulator.
    pub const HARDWARE: u32 = 1 << 2;
    /// The bridge's command watchdog fired: the robot is on safe (damping) commands.
    pub const WATCHDOG: u32 = 1 << 3;
    /// The e-stop is engaged.
    pub const ESTOP: u32 = 1 << 4;
    /// An external push (a disturbance the sim applies) acts on the torso at this tick.
    pub const PUSHED: u32 = 1 << 5;
    /// The bridge refused a reset request since the last reset (the robot does not accept
    /// them, `--allow-reset` absent): the learner's trial must not wait for it.
    pub const RESET_REFUSED: u32 = 1 << 6;
}

/// What the robot (simulated or real) senses at one tick. Published by `sim` or `hw-bridge`
/// every 1 ms.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("cb.SensorState.v1")]
pub struct SensorState {
    /// Common header; `tick` is the physics tick whose end state this is.
    pub header: Header,
    /// Robot time since the last reset, s (the world's own steps × dt). Until the first reset
    /// it equals `header.tick × dt`; after one, `header.tick` goes on counting.
    pub time_s: f64,
    /// Joint angles, rad, in [`JOINT_NAMES`] order.
    pub joint_pos: [f64; N_JOINTS],
    /// Joint angular velocities, rad/s.
    pub joint_vel: [f64; N_JOINTS],
    /// Joint torques applied during the last step, N·m (after clamping).
    pub joint_torque: [f64; N_JOINTS],
    /// Base (torso) orientation as intrinsic roll, pitch, yaw (Z-Y-X Euler), rad.
    pub base_rpy: [f64; 3],
    /// Time derivatives of `base_rpy`, rad/s.
    pub base_rpy_rate: [f64; 3],
    /// Base angular velocity in the world frame, rad/s.
    pub base_ang_vel: [f64; 3],
    /// Normal contact force under each foot ([`foot`] order), N.
    pub foot_force: [f64; 2],
    /// Centre of pressure of each foot in the world frame (x, y), m; zero where unloaded.
    pub foot_cop: [[f64; 2]; 2],
    /// Whole-body centre of pressure in the world frame (x, y), m.
    pub cop: [f64; 2],
    /// Whole-body centre of mass in the world frame (x, y, z), m.
    pub com: [f64; 3],
    /// Centre-of-mass velocity in the world frame, m/s.
    pub com_vel: [f64; 3],
    /// Simulation ground truth (valid when `flags` has [`sensor_flags::GROUND_TRUTH`]): base
    /// position in the world frame, m.
    pub base_pos: [f64; 3],
    /// Simulation ground truth: base linear velocity in the world frame, m/s.
    pub base_lin_vel: [f64; 3],
    /// [`sensor_flags`] bits.
    pub flags: u32,
    /// How many resets the source has performed (a trial counter).
    pub reset_count: u32,
    /// Joint commands the source rejected so far (non-finite, foreign, stale).
    pub rejected_commands: u64,
}

/// Control mode carried by a [`JointCommand`].
pub mod command_mode {
    /// Normal torque control.
    pub const NORMAL: u32 = 0;
    /// Safe mode: the torques are pure joint damping (stale or invalid sensor data).
    pub const SAFE_DAMPING: u32 = 1;
}

/// Joint torques for one tick. Published by `servo` in answer to each sensor state.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("cb.JointCommand.v1")]
pub struct JointCommand {
    /// Common header; `tick` equals the tick of the sensor state it answers.
    pub header: Header,
    /// `stamp_ns` of the sensor state this command answers, for tick-to-command latency.
    pub sensor_stamp_ns: u64,
    /// Joint torques, N·m, in [`JOINT_NAMES`] order.
    pub torque: [f64; N_JOINTS],
    /// [`command_mode`] value.
    pub mode: u32,
    /// Reserved, zero.
    pub reserved: u32,
}

/// The servo's internal state at one tick, for logging and plots.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("cb.OscillatorState.v1")]
pub struct OscillatorState {
    /// Common header.
    pub header: Header,
    /// Oscillator phases φ_c^1..4, rad, wrapped to [0, 2π) (paper eq. 13).
    pub phase: [f64; 4],
    /// Robot phase φ(y_cop), rad (paper eq. 12).
    pub robot_phase: f64,
    /// Lateral COP used for the phase, normalised (simplified COP detection, dimensionless).
    pub cop_y: f64,
    /// Filtered rate of `cop_y`, 1/s.
    pub cop_y_rate: f64,
    /// ψ_roll: roll angle of the COP→COM pendulum, rad (paper Fig. 2).
    pub psi_roll: f64,
    /// ψ_pitch: pitch angle of the COP→COM pendulum, rad.
    pub psi_pitch: f64,
    /// dψ_roll/dt, rad/s: the rate the Poincaré section looks at (the servo's `section_rate`:
    /// about the COP from the filtered COM velocity, or the filtered rate of ψ_roll itself).
    pub psi_roll_rate: f64,
    /// dψ_pitch/dt, rad/s: the pendulum's rotation about the COP (the COP's own jumps from foot
    /// to foot excluded), from the filtered COM velocity.
    pub psi_pitch_rate: f64,
    /// Desired joint angles, rad.
    pub desired_pos: [f64; N_JOINTS],
    /// A_step in force, rad (paper eq. 16).
    pub a_step: f64,
    /// A_walk in force, rad (paper eq. 17).
    pub a_walk: f64,
    /// 1 while the servo is in safe mode.
    pub safe_mode: u32,
    /// 1 while a fresh policy command is applied, 0 when nominal amplitudes are used.
    pub policy_active: u32,
}

/// One Poincaré-section crossing: the learner's sample. Published by `servo` once per step.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("cb.SectionSample.v2")]
pub struct SectionSample {
    /// Common header; `tick` is the tick of the crossing.
    pub header: Header,
    /// Index of this crossing since the servo started (or since the last reset), from 0.
    pub section_index: u64,
    /// Robot time of the crossing, s.
    pub time_s: f64,
    /// The full state x^f: base roll, pitch, yaw, the 10 joint angles (rad), then their 13
    /// velocities (rad/s), in [`JOINT_NAMES`] order (paper Sec. IV-A, 26-D).
    pub xf: [f64; STATE_DIM],
    /// The policy output in force since the previous section: A_step (stepping) or A_walk
    /// (walking), rad.
    pub u: f64,
    /// ψ_roll at the crossing, rad.
    pub psi_roll: f64,
    /// ψ_pitch at the crossing, rad.
    pub psi_pitch: f64,
    /// dψ_roll/dt at the crossing, rad/s (as in [`OscillatorState`]).
    pub psi_roll_rate: f64,
    /// dψ_pitch/dt at the crossing, rad/s (about the COP, as in [`OscillatorState`]).
    pub psi_pitch_rate: f64,
    /// Simulation ground truth base position at the crossing, m (zeros on hardware).
    pub base_pos: [f64; 3],
    /// Simulation ground truth base velocity, m/s.
    pub base_lin_vel: [f64; 3],
    /// How the trial stands ([`section_end`]): 0 going on, 1 the robot has fallen, 2 the gait
    /// stalled (no section for the servo's timeout). Nonzero ends the trial.
    pub fallen: u32,
    /// The source's reset counter at the crossing (trial number).
    pub reset_count: u32,
    /// The source's [`sensor_flags`] at the crossing (`RESET_REFUSED`: the robot did not take
    /// the last reset asked for, so the trial goes on from where it stands).
    pub flags: u32,
    /// Zero; keeps the layout 8-aligned.
    pub reserved: u32,
}

/// Values of [`SectionSample::fallen`].
pub mod section_end {
    /// The trial goes on.
    pub const NONE: u32 = 0;
    /// The robot has fallen (the sample is sent at the fall, not at a crossing).
    pub const FALLEN: u32 = 1;
    /// No section was crossed for the servo's `no_section_timeout_s`: the gait stalled.
    pub const STALLED: u32 = 2;
}

/// Amplitude modulation from the learner, applied by the servo from the next tick on.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("cb.PolicyCommand.v2")]
pub struct PolicyCommand {
    /// Common header; `tick` is the tick of the section sample it answers.
    pub header: Header,
    /// Section index this command answers.
    pub section_index: u64,
    /// A_step, rad (paper eq. 16).
    pub a_step: f64,
    /// A_walk, rad (paper eq. 17).
    pub a_walk: f64,
    /// Nonzero asks the simulator to reset (a trial ended).
    pub request_reset: u32,
    /// Seed for the reset's perturbation.
    pub reset_seed: u32,
    /// The torso balance's gains for the next step, as log₂ of the factor on the servo
    /// parameters' `torso_feedback` (dimensionless): 0 leaves them as they are, 1 doubles
    /// them. A lever past the paper's controller (docs/EXPERIMENTS.md); the servo clamps it
    /// to its `torso_gain_log2_range`.
    pub torso_gain_log2: f64,
}

/// Learner progress, once per section.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("cb.LearnerStats.v1")]
pub struct LearnerStats {
    /// Common header.
    pub header: Header,
    /// Trial number, from 0.
    pub trial: u64,
    /// Section within the trial.
    pub section_in_trial: u64,
    /// Reward at this section (paper eqs. 10, 11; −1 at a fall).
    pub reward: f64,
    /// Accumulated reward of the trial so far.
    pub trial_return: f64,
    /// TD error.
    pub td_error: f64,
    /// Value estimate V(x).
    pub value: f64,
    /// Feature x = Bᵀx^f (first `feature_dim` entries valid).
    pub feature: [f64; MAX_FEATURE_DIM],
    /// Exploration standard deviation σ of the Gaussian policy, rad.
    pub sigma: f64,
    /// Projection matrix B, column-major `STATE_DIM × feature_dim`.
    pub projection: [f64; STATE_DIM * MAX_FEATURE_DIM],
    /// Number of valid feature dimensions.
    pub feature_dim: u32,
    /// 0 while exploring (collecting samples for KDR), 1 while learning.
    pub phase: u32,
}

/// Statistics of one member's periodic loop, published about once a second.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("cb.LoopStats.v2")]
pub struct LoopStats {
    /// Common header.
    pub header: Header,
    /// Member name, UTF-8, zero padded.
    pub member: [u8; NAME_LEN],
    /// Cycles run.
    pub cycles: u64,
    /// Deadlines missed (each skipped period counts once).
    pub overruns: u64,
    /// Loop period, ns.
    pub period_ns: u64,
    /// Wake-up latency (actual − intended wake-up), ns: p50, p99, p99.9, max.
    pub wakeup_ns: [u64; 4],
    /// Compute time per cycle, ns: p50, p99, p99.9, max.
    pub compute_ns: [u64; 4],
    /// Samples this member missed on its inputs (seq gaps).
    pub missed_samples: u64,
    /// 1 when the loop runs under SCHED_FIFO.
    pub realtime: u32,
    /// 1 when memory is locked (mlockall).
    pub memory_locked: u32,
    /// Packets the member refused so far as forged, stale or out of its window: the sum of
    /// its alarm counters (`Node::alarms`, docs/SECURITY.md). Non-zero makes the run
    /// `degraded`.
    pub refused: u64,
}

/// Member life-cycle states carried by [`Heartbeat::state`].
pub mod member_state {
    /// Initialising.
    pub const STARTING: u32 = 0;
    /// Running normally.
    pub const RUNNING: u32 = 1;
    /// Running in a safe mode (e.g. servo damping).
    pub const SAFE: u32 = 2;
    /// Shutting down.
    pub const STOPPING: u32 = 3;
}

/// A member's heartbeat, at about 10 Hz. The supervisor waits for the first one before it
/// starts the next member.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("cb.Heartbeat.v1")]
pub struct Heartbeat {
    /// Common header.
    pub header: Header,
    /// Member name, UTF-8, zero padded.
    pub member: [u8; NAME_LEN],
    /// Process id.
    pub pid: u32,
    /// [`member_state`] value.
    pub state: u32,
    /// Member-specific progress counter (ticks, sections).
    pub progress: u64,
}

/// Simulator control commands ([`SimControl::command`]).
pub mod sim_command {
    /// Reset the robot to its rest posture (perturbed by `perturbation`, seeded by `seed`).
    pub const RESET: u32 = 1;
    /// Release the robot's latched e-stop (the bridge sends it when its own e-stop is
    /// released; a robot controller latches its e-stop on a command flagged `ESTOP`).
    pub const ESTOP_RELEASE: u32 = 2;
}

/// A request to the simulator (or emulated robot), e.g. a reset between trials.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("cb.SimControl.v1")]
pub struct SimControl {
    /// Common header.
    pub header: Header,
    /// [`sim_command`] value.
    pub command: u32,
    /// Seed of the perturbation.
    pub seed: u32,
    /// Perturbation size: standard deviation of the initial joint-angle offsets, rad.
    pub perturbation: f64,
}

/// Values of [`EStop::engage`].
pub mod estop_command {
    /// Release the e-stop: normal commands pass again.
    pub const RELEASE: u32 = 0;
    /// Engage the e-stop: the robot gets damping commands until released (latched).
    pub const ENGAGE: u32 = 1;
}

/// An emergency stop request, from `cb estop` or any member. The hardware bridge (and the sim)
/// latch it: while engaged, every joint command sent to the robot is pure damping, and the
/// sensor state carries [`sensor_flags::ESTOP`].
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("cb.EStop.v1")]
pub struct EStop {
    /// Common header.
    pub header: Header,
    /// [`estop_command`] value.
    pub engage: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// Who asked (a member or tool name), UTF-8, zero padded.
    pub source: [u8; NAME_LEN],
    /// Why, UTF-8, zero padded (truncated to [`NAME_LEN`] bytes).
    pub reason: [u8; NAME_LEN],
}

/// Values of [`RecorderProgress::state`].
pub mod recorder_state {
    /// Recording: a lockstep clock master keeps within
    /// [`RECORDER_MAX_LAG_TICKS`](crate::RECORDER_MAX_LAG_TICKS) of its `drained_tick`.
    pub const RECORDING: u32 = 1;
    /// Finished (or stopped): no longer waited for.
    pub const FINISHED: u32 = 0;
}

/// How far, in ticks, a lockstep clock master may run ahead of the slowest live recorder's
/// [`RecorderProgress::drained_tick`] (chosen here: a quarter of a 1 kHz topic's 4096-sample buffer,
/// so the three quarters left absorb the recorder's ~10 ms report period at any speed).
pub const RECORDER_MAX_LAG_TICKS: u64 = 1024;

/// A recorder's (the logger's) report of how far it has drained the group, about every 10 ms.
///
/// In lockstep, time is the simulation's to choose: the clock master (the sim) does not run
/// more than [`RECORDER_MAX_LAG_TICKS`] ahead of a live recorder, so a logger starved of CPU
/// slows the run instead of losing samples. In realtime nothing waits for it.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("cb.RecorderProgress.v1")]
pub struct RecorderProgress {
    /// Common header.
    pub header: Header,
    /// Recorder's node name, UTF-8, zero padded.
    pub member: [u8; NAME_LEN],
    /// Process id.
    pub pid: u32,
    /// [`recorder_state`] value.
    pub state: u32,
    /// Every sample published before the clock master's sensor state of this tick has been
    /// taken out of the recorder's subscriptions (0 until the first one is seen).
    pub drained_tick: u64,
}

/// Implemented by every payload: access to its header and an all-zero value.
///
/// # Safety
///
/// An implementor must be `#[repr(C)]` plain data: only `f64`, `u64`, `u32` and `u8` fields
/// and arrays of them, laid out without padding, so that every one of its
/// `size_of::<Self>()` bytes is initialised and any bit pattern is a valid value.
/// [`describe::as_bytes`], [`describe::from_bytes`] and [`Payload::zeroed`] rely on it. The
/// `payload!` macro of this crate is the only implementor, and the layout test
/// (`tests/layout.rs`) checks for every payload that its fields tile the struct exactly.
pub unsafe trait Payload: ZeroCopySend + Copy + core::fmt::Debug + 'static {
    /// Topic suffix of the service carrying this payload (`cb/<group>/<TOPIC>`).
    const TOPIC: &'static str;
    /// Versioned type name (the same string as `#[type_name]`).
    const TYPE_NAME: &'static str;
    /// Samples a subscriber may queue (the service's maximum subscriber buffer).
    const BUFFER: usize;
    /// Samples delivered to a late subscriber.
    const HISTORY: usize;
    /// The header.
    fn header(&self) -> &Header;
    /// The header, mutable.
    fn header_mut(&mut self) -> &mut Header;
    /// A value with every field zero.
    fn zeroed() -> Self;
}

macro_rules! payload {
    ($t:ty, $topic:literal, $name:literal, buffer = $buf:expr, history = $hist:expr) => {
        // SAFETY: every payload is `#[repr(C)]` plain numbers without padding (see the
        // trait's contract; the layout test checks it).
        unsafe impl Payload for $t {
            const TOPIC: &'static str = $topic;
            const TYPE_NAME: &'static str = $name;
            const BUFFER: usize = $buf;
            const HISTORY: usize = $hist;
            fn header(&self) -> &Header {
                &self.header
            }
            fn header_mut(&mut self) -> &mut Header {
                &mut self.header
            }
            fn zeroed() -> Self {
                // SAFETY: the payload is `#[repr(C)]` of integers, floats and arrays of them,
                // for which the all-zero bit pattern is a valid value.
                unsafe { core::mem::zeroed() }
            }
        }
        impl Default for $t {
            fn default() -> Self {
                <$t as Payload>::zeroed()
            }
        }
    };
}

// Buffers: 1 kHz topics hold 4 s, so a logger that drains them every few ms loses nothing.
payload!(
    SensorState,
    "sensor",
    "cb.SensorState.v1",
    buffer = 4096,
    history = 1
);
payload!(
    JointCommand,
    "command",
    "cb.JointCommand.v1",
    buffer = 4096,
    history = 0
);
payload!(
    OscillatorState,
    "oscillator",
    "cb.OscillatorState.v1",
    buffer = 4096,
    history = 0
);
payload!(
    SectionSample,
    "section",
    "cb.SectionSample.v2",
    buffer = 256,
    history = 1
);
payload!(
    PolicyCommand,
    "policy",
    "cb.PolicyCommand.v2",
    buffer = 256,
    history = 1
);
payload!(
    LearnerStats,
    "learner_stats",
    "cb.LearnerStats.v1",
    buffer = 256,
    history = 1
);
payload!(
    LoopStats,
    "loop_stats",
    "cb.LoopStats.v2",
    buffer = 256,
    history = 8
);
payload!(
    Heartbeat,
    "health",
    "cb.Heartbeat.v1",
    buffer = 256,
    history = 8
);
payload!(
    SimControl,
    "sim_control",
    "cb.SimControl.v1",
    buffer = 64,
    history = 0
);

payload!(EStop, "estop", "cb.EStop.v1", buffer = 64, history = 1);
payload!(
    RecorderProgress,
    "recorder",
    "cb.RecorderProgress.v1",
    buffer = 256,
    history = 0
);

/// Type names of every payload, in one list (the logger and the layout test use it).
pub const ALL_TYPE_NAMES: [&str; 11] = [
    SensorState::TYPE_NAME,
    JointCommand::TYPE_NAME,
    OscillatorState::TYPE_NAME,
    SectionSample::TYPE_NAME,
    PolicyCommand::TYPE_NAME,
    LearnerStats::TYPE_NAME,
    LoopStats::TYPE_NAME,
    Heartbeat::TYPE_NAME,
    SimControl::TYPE_NAME,
    EStop::TYPE_NAME,
    RecorderProgress::TYPE_NAME,
];

/// The iceoryx2 service name of `topic` in `group`: `cb/<group>/<topic>`.
pub fn service_name(group: &str, topic: &str) -> String {
    format!("cb/{group}/{topic}")
}

/// Writes `name` into a fixed, zero-padded field (truncated at a char boundary if too long).
pub fn encode_name(name: &str) -> [u8; NAME_LEN] {
    let mut out = [0u8; NAME_LEN];
    let mut end = name.len().min(NAME_LEN);
    while !name.is_char_boundary(end) {
        end -= 1;
    }
    out[..end].copy_from_slice(&name.as_bytes()[..end]);
    out
}

/// Reads a fixed, zero-padded name field back into a string (invalid UTF-8 is replaced).
pub fn decode_name(field: &[u8; NAME_LEN]) -> String {
    let end = field.iter().position(|&b| b == 0).unwrap_or(NAME_LEN);
    String::from_utf8_lossy(&field[..end]).into_owned()
}

// Compile-time layout guards: sizes are multiples of 8 (f64/u64 alignment, no tail padding
// surprises across compilers) and every payload is 8-aligned.
macro_rules! assert_layout {
    ($t:ty, $size:expr) => {
        const _: () = assert!(core::mem::size_of::<$t>() == $size);
        const _: () = assert!(core::mem::align_of::<$t>() == 8);
    };
}
assert_layout!(Header, 24);
assert_layout!(
    SensorState,
    24 + 8 + 3 * 80 + 3 * 24 + 16 + 32 + 16 + 24 + 24 + 24 + 24 + 8 + 8
);
assert_layout!(JointCommand, 24 + 8 + 80 + 8);
assert_layout!(OscillatorState, 24 + 32 + 7 * 8 + 80 + 16 + 8);
assert_layout!(SectionSample, 24 + 8 + 8 + 208 + 5 * 8 + 48 + 8 + 8);
assert_layout!(PolicyCommand, 24 + 8 + 16 + 8 + 8);
assert_layout!(LearnerStats, 24 + 16 + 32 + 24 + 8 + 624 + 8);
assert_layout!(LoopStats, 24 + 32 + 24 + 32 + 32 + 8 + 8 + 8);
assert_layout!(Heartbeat, 24 + 32 + 8 + 8);
assert_layout!(SimControl, 24 + 8 + 8);
assert_layout!(EStop, 24 + 8 + 32 + 32);
assert_layout!(RecorderProgress, 24 + 32 + 8 + 8);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_truncate() {
        assert_eq!(decode_name(&encode_name("servo")), "servo");
        let long = "x".repeat(40);
        assert_eq!(decode_name(&encode_name(&long)).len(), NAME_LEN);
        // a multi-byte char straddling the limit is dropped, not split
        let s = format!("{}é", "a".repeat(31));
        assert_eq!(decode_name(&encode_name(&s)), "a".repeat(31));
    }

    #[test]
    fn type_names_match_the_derive() {
        // SAFETY: type_name() is only unsafe to implement, not to call.
        unsafe {
            assert_eq!(SensorState::type_name(), SensorState::TYPE_NAME);
            assert_eq!(JointCommand::type_name(), JointCommand::TYPE_NAME);
            assert_eq!(OscillatorState::type_name(), OscillatorState::TYPE_NAME);
            assert_eq!(SectionSample::type_name(), SectionSample::TYPE_NAME);
            assert_eq!(PolicyCommand::type_name(), PolicyCommand::TYPE_NAME);
            assert_eq!(LearnerStats::type_name(), LearnerStats::TYPE_NAME);
            assert_eq!(LoopStats::type_name(), LoopStats::TYPE_NAME);
            assert_eq!(Heartbeat::type_name(), Heartbeat::TYPE_NAME);
            assert_eq!(SimControl::type_name(), SimControl::TYPE_NAME);
            assert_eq!(EStop::type_name(), EStop::TYPE_NAME);
            assert_eq!(RecorderProgress::type_name(), RecorderProgress::TYPE_NAME);
        }
    }

    #[test]
    fn service_names_are_scoped_by_group() {
        assert_eq!(service_name("a", SensorState::TOPIC), "cb/a/sensor");
        assert_ne!(service_name("a", "sensor"), service_name("b", "sensor"));
    }
}
