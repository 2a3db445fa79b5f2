//! What the probe examples share: servo parameters from the environment.

use cb_servo::ServoParams;
use cb_shm_types::joint::{ANKLE_PITCH, ANKLE_ROLL, LEFT_OFFSET};

/// An environment variable read as a number (None when unset or not a number).
pub fn env_f64(key: &str) -> Option<f64> {
    std::env::var(key).ok().and_then(|v| v.parse().ok())
}

/// Servo parameters: `PARAMS=FILE` (a `cb-servo --params` file) or the walking defaults, with
/// single values overridden by RAMP, START (walk ramp-in length and start, s), OFFSET (walking
/// ankle offset, deg), APITCH, AROLL (A_pitch; hip and ankle A_roll, deg), AWALK (nominal
/// A_walk, deg), TAU (A_walk's smoothing time constant, s), KPA (both ankles' pitch k_p,
/// N·m/rad), KT, KW (torso balance gains; `KT=0 KW=0`: off), TREF (its pitch reference, rad),
/// KA, KAV (ankle strategy gains, rad/rad and rad per m/s), KDA (both ankles' pitch k_d), KPR,
/// KDR (both ankles' roll k_p, k_d).
pub fn servo_params_from_env() -> anyhow::Result<ServoParams> {
    let mut p = match std::env::var("PARAMS") {
        Ok(f) => ServoParams::load(std::path::Path::new(&f))?,
        Err(_) => ServoParams::walking(),
    };
    let set = |key: &str, field: &mut f64| {
        if let Some(v) = env_f64(key) {
            *field = v;
        }
    };
    set("RAMP", &mut p.walk_ramp_s);
    set("TAU", &mut p.walk_amplitude_tau_s);
    set("START", &mut p.walk_start_s);
    set("OFFSET", &mut p.walk_ankle_offset_deg);
    set("APITCH", &mut p.a_pitch_deg);
    set("AWALK", &mut p.a_walk_nominal_deg);
    set("KT", &mut p.torso_feedback[0]);
    set("KW", &mut p.torso_feedback[1]);
    set("TREF", &mut p.torso_pitch_ref);
    set("KA", &mut p.ankle_feedback[0]);
    set("KAV", &mut p.ankle_feedback[1]);
    for (key, is_kp, joint) in [
        ("KPA", true, ANKLE_PITCH),
        ("KDA", false, ANKLE_PITCH),
        ("KPR", true, ANKLE_ROLL),
        ("KDR", false, ANKLE_ROLL),
    ] {
        if let Some(v) = env_f64(key) {
            let gains = if is_kp { &mut p.kp } else { &mut p.kd };
            gains[joint] = v;
            gains[LEFT_OFFSET + joint] = v;
        }
    }
    if let Some(v) = env_f64("AROLL") {
        p.a_hip_roll_deg = v;
        p.a_ankle_roll_deg = v;
    }
    Ok(p)
}
