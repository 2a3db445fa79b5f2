//! `cb latency` end to end: a realtime group for 10 000 ticks loses and reorders nothing, and
//! the tool writes every figure it promises. No assertion here depends on the machine's
//! timing: only counts, presence and consistency.

use cb_integration_tests::*;

#[test]
fn ten_thousand_realtime_ticks_without_a_lost_or_reordered_tick() {
    let dir = temp_dir("lat");
    let out = dir.join("run");
    let o = run(cb(&[
        "latency",
        "--duration",
        "10",
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]));
    assert!(o.status.success(), "cb latency failed");
    let stdout = String::from_utf8_lossy(&o.stdout);
    let v: serde_json::Value = serde_json::from_str(stdout.trim().lines().last().unwrap()).unwrap();
    assert!(v["ticks"].as_u64().unwrap() >= 10_000, "{}", v["ticks"]);
    assert_eq!(v["lost_sensor"], 0, "the servo lost sensor samples");
    assert_eq!(v["lost_commands"], 0, "the sim lost commands");
    assert_eq!(v["out_of_order"], 0, "a tick came out of order");
    for k in [
        "tick_to_cmd_us_p99",
        "servo_wakeup_us_p99",
        "baseline_wakeup_us_p99",
        "ipc_sensor_us_p99",
        "udp_rtt_us_p99",
    ] {
        let x = v[k].as_f64().unwrap_or(-1.0);
        assert!(x > 0.0, "{k} = {}", v[k]);
    }
    // p50 <= p99 <= p99.9 <= max for every series.
    for s in [
        "tick_to_cmd",
        "servo_wakeup",
        "baseline_wakeup",
        "servo_compute",
    ] {
        let q: Vec<f64> = ["p50", "p99", "p999", "max"]
            .iter()
            .map(|p| v[format!("{s}_us_{p}")].as_f64().unwrap())
            .collect();
        assert!(q.windows(2).all(|w| w[0] <= w[1]), "{s}: {q:?}");
    }
    assert!(v["servo_overruns"].is_u64());
    // The histogram CSV holds every tick-to-command sample; the plot is a PNG.
    let csv = std::fs::read_to_string(out.join("latency.csv")).unwrap();
    let n: u64 = csv
        .lines()
        .filter(|l| l.starts_with("tick_to_cmd,"))
        .map(|l| l.rsplit(',').next().unwrap().parse::<u64>().unwrap())
        .sum();
    // Every tick the sim waited for a command (all after the servo's first answer) ended with
    // the command timed or late: none unaccounted for.
    let late = v["late_commands"].as_u64().unwrap();
    let waits = v["command_waits"].as_u64().unwrap();
    // Periods overrun on a loaded machine are skipped, not stepped: the waits are counted
    // against the periods the sim stepped, most of which came after the servo's first answer.
    let steps = v["sim_steps"].as_u64().unwrap();
    assert!(
        waits > 0 && 2 * waits >= steps,
        "the sim waited on only {waits} of the {steps} periods it stepped"
    );
    assert!(n + late >= waits, "{n} timed + {late} late < {waits} waits");
    let png = std::fs::read(out.join("latency.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    // A threshold the run cannot meet fails with the reason named.
    let o = run(cb(&[
        "latency",
        "--duration",
        "1",
        "--out",
        dir.join("run2").to_str().unwrap(),
        "--p99-us",
        "0.001",
    ]));
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("FAIL: tick-to-command p99"));
}
