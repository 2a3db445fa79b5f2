# Generated from the field tables of cb-shm-types by cb_runtime::contract::python_module.
# Do not edit: `CB_BLESS=1 cargo test -p cb-runtime --lib contract` rewrites it, and that
# test fails while this file differs from what the Rust side generates.
"""The group's shared-memory contract: service settings and every payload's fields."""

SAFE_OVERFLOW = True
MAX_PUBLISHERS = 8
MAX_SUBSCRIBERS = 16
MAX_NODES = 32
MAX_BORROWED = 2
NAME_LEN = 32

# The fingerprint of the contract this file was generated from (CB_CONTRACT).
FINGERPRINT = "76c03ec266aca190"

# (name, scalar, shape, offset in bytes, unit) of the common header.
HEADER = [
    ("tick", "u64", (), 0, ""),
    ("stamp_ns", "u64", (), 8, "ns"),
    ("seq", "u64", (), 16, ""),
]

# name: (type name, topic, size in bytes, subscriber buffer, history, fields after the header).
PAYLOADS = {
  "SensorState": ("cb.SensorState.v1", "sensor", 520, 4096, 1, [
      ("time_s", "f64", (), 24, "s"),
      ("joint_pos", "f64", (10,), 32, "rad"),
      ("joint_vel", "f64", (10,), 112, "rad/s"),
      ("joint_torque", "f64", (10,), 192, "N m"),
      ("base_rpy", "f64", (3,), 272, "rad"),
      ("base_rpy_rate", "f64", (3,), 296, "rad/s"),
      ("base_ang_vel", "f64", (3,), 320, "rad/s"),
      ("foot_force", "f64", (2,), 344, "N"),
      ("foot_cop", "f64", (2, 2), 360, "m"),
      ("cop", "f64", (2,), 392, "m"),
      ("com", "f64", (3,), 408, "m"),
      ("com_vel", "f64", (3,), 432, "m/s"),
      ("base_pos", "f64", (3,), 456, "m"),
      ("base_lin_vel", "f64", (3,), 480, "m/s"),
      ("flags", "u32", (), 504, ""),
      ("reset_count", "u32", (), 508, ""),
      ("rejected_commands", "u64", (), 512, ""),
  ]),
  "JointCommand": ("cb.JointCommand.v1", "command", 120, 4096, 0, [
      ("sensor_stamp_ns", "u64", (), 24, "ns"),
      ("torque", "f64", (10,), 32, "N m"),
      ("mode", "u32", (), 112, ""),
      ("reserved", "u32", (), 116, ""),
  ]),
  "OscillatorState": ("cb.OscillatorState.v1", "oscillator", 216, 4096, 0, [
      ("phase", "f64", (4,), 24, "rad"),
      ("robot_phase", "f64", (), 56, "rad"),
      ("cop_y", "f64", (), 64, ""),
      ("cop_y_rate", "f64", (), 72, "1/s"),
      ("psi_roll", "f64", (), 80, "rad"),
      ("psi_pitch", "f64", (), 88, "rad"),
      ("psi_roll_rate", "f64", (), 96, "rad/s"),
      ("psi_pitch_rate", "f64", (), 104, "rad/s"),
      ("desired_pos", "f64", (10,), 112, "rad"),
      ("a_step", "f64", (), 192, "rad"),
      ("a_walk", "f64", (), 200, "rad"),
      ("safe_mode", "u32", (), 208, ""),
      ("policy_active", "u32", (), 212, ""),
  ]),
  "SectionSample": ("cb.SectionSample.v2", "section", 352, 256, 1, [
      ("section_index", "u64", (), 24, ""),
      ("time_s", "f64", (), 32, "s"),
      ("xf", "f64", (26,), 40, "rad, rad/s"),
      ("u", "f64", (), 248, "rad"),
      ("psi_roll", "f64", (), 256, "rad"),
      ("psi_pitch", "f64", (), 264, "rad"),
      ("psi_roll_rate", "f64", (), 272, "rad/s"),
      ("psi_pitch_rate", "f64", (), 280, "rad/s"),
      ("base_pos", "f64", (3,), 288, "m"),
      ("base_lin_vel", "f64", (3,), 312, "m/s"),
      ("fallen", "u32", (), 336, ""),
      ("reset_count", "u32", (), 340, ""),
      ("flags", "u32", (), 344, ""),
      ("reserved", "u32", (), 348, ""),
  ]),
  "PolicyCommand": ("cb.PolicyCommand.v2", "policy", 64, 256, 1, [
      ("section_index", "u64", (), 24, ""),
      ("a_step", "f64", (), 32, "rad"),
      ("a_walk", "f64", (), 40, "rad"),
      ("request_reset", "u32", (), 48, ""),
      ("reset_seed", "u32", (), 52, ""),
      ("torso_gain_log2", "f64", (), 56, ""),
  ]),
  "LearnerStats": ("cb.LearnerStats.v1", "learner_stats", 736, 256, 1, [
      ("trial", "u64", (), 24, ""),
      ("section_in_trial", "u64", (), 32, ""),
      ("reward", "f64", (), 40, "rad"),
      ("trial_return", "f64", (), 48, "rad"),
      ("td_error", "f64", (), 56, ""),
      ("value", "f64", (), 64, ""),
      ("feature", "f64", (3,), 72, ""),
      ("sigma", "f64", (), 96, "rad"),
      ("projection", "f64", (78,), 104, ""),
      ("feature_dim", "u32", (), 728, ""),
      ("phase", "u32", (), 732, ""),
  ]),
  "LoopStats": ("cb.LoopStats.v2", "loop_stats", 168, 256, 8, [
      ("member", "name", (), 24, ""),
      ("cycles", "u64", (), 56, ""),
      ("overruns", "u64", (), 64, ""),
      ("period_ns", "u64", (), 72, "ns"),
      ("wakeup_ns", "u64", (4,), 80, "ns"),
      ("compute_ns", "u64", (4,), 112, "ns"),
      ("missed_samples", "u64", (), 144, ""),
      ("realtime", "u32", (), 152, ""),
      ("memory_locked", "u32", (), 156, ""),
      ("refused", "u64", (), 160, ""),
  ]),
  "Heartbeat": ("cb.Heartbeat.v1", "health", 72, 256, 8, [
      ("member", "name", (), 24, ""),
      ("pid", "u32", (), 56, ""),
      ("state", "u32", (), 60, ""),
      ("progress", "u64", (), 64, ""),
  ]),
  "SimControl": ("cb.SimControl.v1", "sim_control", 40, 64, 0, [
      ("command", "u32", (), 24, ""),
      ("seed", "u32", (), 28, ""),
      ("perturbation", "f64", (), 32, "rad"),
  ]),
  "EStop": ("cb.EStop.v1", "estop", 96, 64, 1, [
      ("engage", "u32", (), 24, ""),
      ("reserved", "u32", (), 28, ""),
      ("source", "name", (), 32, ""),
      ("reason", "name", (), 64, ""),
  ]),
  "RecorderProgress": ("cb.RecorderProgress.v1", "recorder", 72, 256, 0, [
      ("member", "name", (), 24, ""),
      ("pid", "u32", (), 56, ""),
      ("state", "u32", (), 60, ""),
      ("drained_tick", "u64", (), 64, ""),
  ]),
}
