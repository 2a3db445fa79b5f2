//! The gait measured from a run's states: the snapshots of Fig. 9 and Fig. 6, steps, and the forward progress of a walk over a window.

use super::*;

/// A foot carrying more than this is on the ground, N (chosen here: ~5 % of the model's
/// 95 kg weight; a swing foot carries 0).
pub(super) const TOUCHDOWN_N: f64 = 50.0;

/// Fig. 9 shows the robot at every this many steps (chosen here: every third step, as the
/// paper's Fig. 9 spaces its snapshots).
pub const SNAPSHOT_EVERY_STEPS: u64 = 3;

/// Sections of the learned stepping that Fig. 6 shows, the last of its evaluation (chosen
/// here: a few steps, past the ramp-in).
pub const FIG6_SECTIONS: usize = 8;

/// The robot's pose at one moment of a walk, for Fig. 9's snapshot strip.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Snapshot {
    /// Robot time since the reset, s.
    pub time_s: f64,
    /// Base position, m.
    pub base_pos: [f64; 3],
    /// Base roll, pitch, yaw, rad.
    pub base_rpy: [f64; 3],
    /// Joint angles, rad.
    pub joint_pos: [f64; N_JOINTS],
}

/// A foot off the ground for less than this did not take a step (its load flickers as it
/// rolls), s (chosen here: a tenth of the model's ~1 s step cycle).
pub(super) const SWING_MIN_S: f64 = 0.1;

/// Steps: each foot's touchdowns after a swing.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Steps {
    /// When each foot last left the ground (its load fell below [`TOUCHDOWN_N`]), s; `None`
    /// while it is on it.
    lifted: [Option<f64>; 2],
}

impl Steps {
    /// Feet that touched down at `time_s` with loads `force` (N): a foot whose load rose past
    /// [`TOUCHDOWN_N`] after at least [`SWING_MIN_S`] off the ground.
    pub(super) fn touchdowns(&mut self, time_s: f64, force: [f64; 2]) -> u64 {
        let mut n = 0;
        for (lifted, f) in self.lifted.iter_mut().zip(force) {
            match (*lifted, f > TOUCHDOWN_N) {
                (None, false) => *lifted = Some(time_s),
                (Some(t0), true) => {
                    n += u64::from(time_s - t0 >= SWING_MIN_S);
                    *lifted = None;
                }
                _ => {}
            }
        }
        n
    }
}

impl Snapshot {
    pub(super) fn of(s: &SensorState) -> Self {
        Self {
            time_s: s.time_s,
            base_pos: s.base_pos,
            base_rpy: s.base_rpy,
            joint_pos: s.joint_pos,
        }
    }

    /// As a sensor state (the pose fields; the rest zero), for the kinematics.
    pub fn state(&self) -> SensorState {
        let mut s = SensorState::default();
        s.time_s = self.time_s;
        s.base_pos = self.base_pos;
        s.base_rpy = self.base_rpy;
        s.joint_pos = self.joint_pos;
        s
    }
}

/// The base's forward position at `t` (s) along a (t, x) trace, the last one before it when
/// the walk ended earlier (a fall: the distance covered before it counts).
pub(super) fn x_at(trace: &[(f64, f64)], t: f64) -> f64 {
    trace
        .iter()
        .take_while(|(ti, _)| *ti <= t + 1e-9)
        .last()
        .map_or(0.0, |(_, x)| *x)
}

/// Speed over [`SWEEP_WINDOW_S`] of a (t, x) trace, m/s (a walk that fell counts the distance
/// it covered before the fall).
pub(super) fn window_speed(trace: &[(f64, f64)]) -> f64 {
    let (w0, w1) = SWEEP_WINDOW_S;
    (x_at(trace, w1) - x_at(trace, w0)) / (w1 - w0)
}

/// Mean speed over the first [`WALK_EVAL_S`] of a (t, x) trace, m/s: the distance at its end
/// over the whole span, so a walk that falls counts only what it covered before the fall.
pub(super) fn walk_speed(trace: &[(f64, f64)]) -> f64 {
    trace.last().map_or(0.0, |(_, x)| x / WALK_EVAL_S)
}
