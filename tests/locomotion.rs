//! The robot's processes as a group: sim and servo in separate processes over shared memory.

use cb_integration_tests::*;

fn launch(file: &str, tag: &str, duration: &str) -> serde_json::Value {
    let dir = temp_dir(tag);
    let group = unique_group(tag);
    let out = dir.join("run");
    let o = run(cb(&[
        "launch",
        file,
        "--duration",
        duration,
        "--group",
        &group,
        "--out",
        out.to_str().unwrap(),
    ]));
    assert!(o.status.success(), "cb launch {file} failed");
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains("psi_roll ="),
        "no per-section ψ_roll lines printed"
    );
    let s = read_json(&out.join("summary.json"));
    assert!(shm_files(&format!("cb_{group}_")).is_empty());
    s
}

#[test]
fn stepping_as_separate_processes_steps_without_falling_and_is_deterministic() {
    let a = launch("assets/launch/stepping-nominal.toml", "step1", "12");
    assert_eq!(a["status"], "ok");
    assert_eq!(a["falls"], 0);
    assert!((a["sim_seconds"].as_f64().unwrap() - 12.0).abs() < 1e-6);
    assert!(a["sections"].as_u64().unwrap() >= 5, "{}", a["sections"]);
    assert_eq!(a["servo_overruns"], 0);
    // The control path lost nothing (the supervisor's own monitor may drop samples when the
    // machine is busy; it is not in the data path).
    assert_eq!(a["members"]["servo"]["loop_stats"]["missed_samples"], 0);
    assert_eq!(a["members"]["sim"]["loop_stats"]["missed_samples"], 0);
    // Lockstep is deterministic across process launches.
    let b = launch("assets/launch/stepping-nominal.toml", "step2", "12");
    assert_eq!(a["psi_roll_deg_mean"], b["psi_roll_deg_mean"]);
    assert_eq!(a["forward_distance_m"], b["forward_distance_m"]);
}

#[test]
fn walking_as_separate_processes_walks_forward() {
    let s = launch("assets/launch/walking.toml", "walk", "20");
    assert_eq!(s["falls"], 0);
    let v = s["avg_forward_speed_mps"].as_f64().unwrap();
    eprintln!("walking: {v:.3} m/s over 20 s");
    assert!(v > 0.08, "{v} m/s");
}
