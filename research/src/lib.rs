//! What the research probes share: the servo parameters a probe runs with, as flags.
//!
//! The probes (`src/bin/`) are the lab bench behind the docs' tables, not the product: they
//! build the sim and the servo in one process and print tables. This crate is a workspace of
//! its own, which the README's commands do not build.

use cb_servo::ServoParams;
use cb_shm_types::joint::{ANKLE_PITCH, ANKLE_ROLL, LEFT_OFFSET};
use std::path::PathBuf;

/// Servo parameters: `--params FILE` (a `cb-servo --params` file) or the walking defaults,
/// with single values overridden by the other flags.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct ServoFlags {
    /// A servo parameter file (assets/params/); default: the built-in walking parameters.
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// The walk's ramp-in length, s.
    #[arg(long)]
    pub ramp: Option<f64>,
    /// When the walk starts, s.
    #[arg(long)]
    pub start: Option<f64>,
    /// A_walk's smoothing time constant, s.
    #[arg(long)]
    pub tau: Option<f64>,
    /// The walking ankle offset, degrees.
    #[arg(long)]
    pub offset: Option<f64>,
    /// A_pitch, degrees.
    #[arg(long)]
    pub a_pitch: Option<f64>,
    /// The hip and ankle A_roll, degrees.
    #[arg(long)]
    pub a_roll: Option<f64>,
    /// The nominal A_walk, degrees.
    #[arg(long)]
    pub a_walk: Option<f64>,
    /// The torso balance's pitch gain (`--kt 0 --kw 0`: balance off).
    #[arg(long)]
    pub kt: Option<f64>,
    /// The torso balance's pitch-rate gain.
    #[arg(long)]
    pub kw: Option<f64>,
    /// The torso balance's pitch reference, rad.
    #[arg(long)]
    pub tref: Option<f64>,
    /// The ankle strategy's pitch gain, rad/rad.
    #[arg(long)]
    pub ka: Option<f64>,
    /// The ankle strategy's velocity gain, rad per m/s.
    #[arg(long)]
    pub kav: Option<f64>,
    /// Both ankles' pitch k_p, N·m/rad.
    #[arg(long)]
    pub kpa: Option<f64>,
    /// Both ankles' pitch k_d, N·m·s/rad.
    #[arg(long)]
    pub kda: Option<f64>,
    /// Both ankles' roll k_p, N·m/rad.
    #[arg(long)]
    pub kpr: Option<f64>,
    /// Both ankles' roll k_d, N·m·s/rad.
    #[arg(long)]
    pub kdr: Option<f64>,
}

impl ServoFlags {
    /// The parameters these flags give.
    pub fn params(&self) -> anyhow::Result<ServoParams> {
        let mut p = match &self.params {
            Some(f) => ServoParams::load(f)?,
            None => ServoParams::walking(),
        };
        let set = |v: Option<f64>, field: &mut f64| {
            if let Some(v) = v {
                *field = v;
            }
        };
        set(self.ramp, &mut p.walk_ramp_s);
        set(self.tau, &mut p.walk_amplitude_tau_s);
        set(self.start, &mut p.walk_start_s);
        set(self.offset, &mut p.walk_ankle_offset_deg);
        set(self.a_pitch, &mut p.a_pitch_deg);
        set(self.a_walk, &mut p.a_walk_nominal_deg);
        set(self.kt, &mut p.torso_feedback[0]);
        set(self.kw, &mut p.torso_feedback[1]);
        set(self.tref, &mut p.torso_pitch_ref);
        set(self.ka, &mut p.ankle_feedback[0]);
        set(self.kav, &mut p.ankle_feedback[1]);
        for (v, is_kp, joint) in [
            (self.kpa, true, ANKLE_PITCH),
            (self.kda, false, ANKLE_PITCH),
            (self.kpr, true, ANKLE_ROLL),
            (self.kdr, false, ANKLE_ROLL),
        ] {
            if let Some(v) = v {
                let gains = if is_kp { &mut p.kp } else { &mut p.kd };
                gains[joint] = v;
                gains[LEFT_OFFSET + joint] = v;
            }
        }
        if let Some(v) = self.a_roll {
            p.a_hip_roll_deg = v;
            p.a_ankle_roll_deg = v;
        }
        Ok(p)
    }
}
