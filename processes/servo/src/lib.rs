//! The hard-real-time servo of the paper's appendix: COP phase detection (eq. 12), four
//! coupled phase oscillators (eq. 13), the stepping and walking patterns (eqs. 14–17), a PD
//! joint servo, and Poincaré-section samples for the learner.
//!
//! [`Servo::step`] is the whole core: one call per 1 ms tick, no allocation, no IPC.
//! [`ServoNode`] is the servo as a node of the group: its lockstep handshake with the learner
//! and its realtime phase lock. `main.rs` and the in-process runner build it through
//! [`member::node`] (the node table's [`NODE`]) and hand it to the runner.

#![deny(missing_docs)]

pub mod member;
pub mod node;
pub mod oscillator;
pub mod params;
pub mod pattern;
pub mod servo;

pub use member::NODE;
pub use node::{ServoArgs, ServoNode};
pub use params::{SectionRate, ServoParams, Task};
pub use servo::{
    full_state, pendulum_angles, pivot_pitch_rate, pivot_roll_rate, Servo, ServoOutput,
};
