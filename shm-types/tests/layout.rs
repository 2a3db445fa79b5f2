//! Fails when a payload's layout changes without a version bump.
//!
//! Each payload's layout (size, alignment, every field's offset) is recorded below under its
//! versioned type name. Changing a field changes the fingerprint; the fix is to bump the
//! `vN` in the type name (both `#[type_name]` and the `payload!` line) and record the new
//! layout under the new name. Changing the layout but keeping the name fails here.

use cb_shm_types::*;
use core::mem::{align_of, offset_of, size_of};

macro_rules! fingerprint {
    ($t:ty; $($f:ident),+) => {{
        let mut s = format!("size={};align={}", size_of::<$t>(), align_of::<$t>());
        $( s.push_str(&format!(";{}@{}", stringify!($f), offset_of!($t, $f))); )+
        (<$t as Payload>::TYPE_NAME, s)
    }};
}

fn current() -> Vec<(&'static str, String)> {
    vec![
        fingerprint!(SensorState; header, time_s, joint_pos, joint_vel, joint_torque, base_rpy,
            base_rpy_rate, base_ang_vel, foot_force, foot_cop, cop, com, com_vel, base_pos,
            base_lin_vel, flags, reset_count, rejected_commands),
        fingerprint!(JointCommand; header, sensor_stamp_ns, torque, mode, reserved),
        fingerprint!(OscillatorState; header, phase, robot_phase, cop_y, cop_y_rate, psi_roll,
            psi_pitch, psi_roll_rate, psi_pitch_rate, desired_pos, a_step, a_walk, safe_mode,
            policy_active),
        fingerprint!(SectionSample; header, section_index, time_s, xf, u, psi_roll, psi_pitch,
            psi_roll_rate, psi_pitch_rate, base_pos, base_lin_vel, fallen, reset_count, flags,
            reserved),
        fingerprint!(PolicyCommand; header, section_index, a_step, a_walk, request_reset,
            reset_seed, torso_gain_log2),
        fingerprint!(LearnerStats; header, trial, section_in_trial, reward, trial_return,
            td_error, value, feature, sigma, projection, feature_dim, phase),
        fingerprint!(LoopStats; header, member, cycles, overruns, period_ns, wakeup_ns,
            compute_ns, missed_samples, realtime, memory_locked, refused),
        fingerprint!(Heartbeat; header, member, pid, state, progress),
        fingerprint!(SimControl; header, command, seed, perturbation),
        fingerprint!(EStop; header, engage, reserved, source, reason),
        fingerprint!(RecorderProgress; header, member, pid, state, drained_tick),
    ]
}

/// The recorded layouts. Append, never edit, an entry: a new layout needs a new name.
const RECORDED: &[(&str, &str)] = &[
    ("cb.SensorState.v1", "size=520;align=8;header@0;time_s@24;joint_pos@32;joint_vel@112;joint_torque@192;base_rpy@272;base_rpy_rate@296;base_ang_vel@320;foot_force@344;foot_cop@360;cop@392;com@408;com_vel@432;base_pos@456;base_lin_vel@480;flags@504;reset_count@508;rejected_commands@512"),
    ("cb.JointCommand.v1", "size=120;align=8;header@0;sensor_stamp_ns@24;torque@32;mode@112;reserved@116"),
    ("cb.OscillatorState.v1", "size=216;align=8;header@0;phase@24;robot_phase@56;cop_y@64;cop_y_rate@72;psi_roll@80;psi_pitch@88;psi_roll_rate@96;psi_pitch_rate@104;desired_pos@112;a_step@192;a_walk@200;safe_mode@208;policy_active@212"),
    ("cb.SectionSample.v1", "size=344;align=8;header@0;section_index@24;time_s@32;xf@40;u@248;psi_roll@256;psi_pitch@264;psi_roll_rate@272;psi_pitch_rate@280;base_pos@288;base_lin_vel@312;fallen@336;reset_count@340"),
    ("cb.PolicyCommand.v2", "size=64;align=8;header@0;section_index@24;a_step@32;a_walk@40;request_reset@48;reset_seed@52;torso_gain_log2@56"),
    ("cb.LearnerStats.v1", "size=736;align=8;header@0;trial@24;section_in_trial@32;reward@40;trial_return@48;td_error@56;value@64;feature@72;sigma@96;projection@104;feature_dim@728;phase@732"),
    ("cb.LoopStats.v1", "size=160;align=8;header@0;member@24;cycles@56;overruns@64;period_ns@72;wakeup_ns@80;compute_ns@112;missed_samples@144;realtime@152;memory_locked@156"),
    ("cb.Heartbeat.v1", "size=72;align=8;header@0;member@24;pid@56;state@60;progress@64"),
    ("cb.SimControl.v1", "size=40;align=8;header@0;command@24;seed@28;perturbation@32"),
    ("cb.EStop.v1", "size=96;align=8;header@0;engage@24;reserved@28;source@32;reason@64"),
    ("cb.SectionSample.v2", "size=352;align=8;header@0;section_index@24;time_s@32;xf@40;u@248;psi_roll@256;psi_pitch@264;psi_roll_rate@272;psi_pitch_rate@280;base_pos@288;base_lin_vel@312;fallen@336;reset_count@340;flags@344;reserved@348"),
    ("cb.LoopStats.v2", "size=168;align=8;header@0;member@24;cycles@56;overruns@64;period_ns@72;wakeup_ns@80;compute_ns@112;missed_samples@144;realtime@152;memory_locked@156;refused@160"),
    ("cb.RecorderProgress.v1", "size=72;align=8;header@0;member@24;pid@56;state@60;drained_tick@64"),
];

#[test]
fn every_layout_is_recorded_under_its_type_name() {
    let mut problems = Vec::new();
    for (name, fp) in current() {
        match RECORDED.iter().find(|(n, _)| *n == name) {
            None => problems.push(format!(
                "{name}: no recorded layout; record:\n  (\"{name}\", \"{fp}\"),"
            )),
            Some((_, rec)) if *rec != fp => problems.push(format!(
                "{name}: layout changed without a version bump\n  recorded {rec}\n  now      {fp}"
            )),
            Some(_) => {}
        }
    }
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}

#[test]
fn the_type_name_list_is_complete_and_unique() {
    let cur: Vec<_> = current().into_iter().map(|(n, _)| n).collect();
    assert_eq!(cur.len(), ALL_TYPE_NAMES.len());
    for n in ALL_TYPE_NAMES {
        assert!(cur.contains(&n), "{n} missing from the layout test");
        assert!(
            n.starts_with("cb.") && n.contains(".v"),
            "{n} is not versioned"
        );
    }
    let mut sorted = cur.clone();
    sorted.sort();
    sorted.dedup();
    assert_eq!(sorted.len(), cur.len(), "duplicate type names");
}

/// Each field table tiles its payload: header, then every field back to back to the last
/// byte. A field added to a struct without a table entry (or with a wrong shape) fails here.
#[test]
fn field_tables_tile_every_payload() {
    for name in ALL_TYPE_NAMES {
        let (fields, size) = describe::fields_of(name).expect("every payload is described");
        let mut at = size_of::<Header>();
        for f in fields {
            assert_eq!(
                f.offset, at,
                "{name}: field `{}` starts at {} not {at}",
                f.name, f.offset
            );
            at += f.size();
        }
        assert_eq!(
            at, size,
            "{name}: fields end at {at}, the payload is {size} bytes"
        );
        assert_eq!(describe::topic_of(name).map(|t| t.is_empty()), Some(false));
    }
    assert!(describe::fields_of("cb.Unknown.v1").is_none());
    let mut at = 0;
    for f in describe::HEADER_FIELDS {
        assert_eq!(f.offset, at);
        at += f.size();
    }
    assert_eq!(at, size_of::<Header>());
}
