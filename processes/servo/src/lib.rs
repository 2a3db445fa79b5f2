//! The hard-real-time servo of the paper's appendix: COP phase detection (eq. 12), four
//! coupled phase oscillators (eq. 13), the stepping and walking patterns (eqs. 14–17), a PD
//! joint servo, and Poincaré-section samples for the learner.
//!
//! [`Servo::step`] is the whole core: one call per 1 ms tick, no allocation, no IPC;
//! `main.rs` wires it to the group's topics.

#![deny(missing_docs)]

pub mod oscillator;
pub mod params;
pub mod pattern;
pub mod servo;

pub use params::{SectionRate, ServoParams, Task};
pub use servo::{
    full_state, pendulum_angles, pivot_pitch_rate, pivot_roll_rate, Servo, ServoOutput,
};
