//! Latency reports a member writes into the run folder when it exits, for `cb latency`.
//!
//! `<CB_OUT>/latency-<member>.json` holds each of the member's histograms whole (bucket upper
//! edges and counts, ns) with its percentiles, and a few counters; the tool merges them. The
//! hard loop only records into preallocated [`Histogram`]s; the file is written after it ends.

use crate::histogram::Histogram;
use crate::periodic::PeriodicLoop;
use serde_json::{json, Map, Value};
use std::path::{Path, PathBuf};

/// One histogram as JSON: count, p50/p99/p99.9/max, mean and the non-empty buckets.
pub fn histogram_json(h: &Histogram) -> Value {
    let buckets: Vec<[u64; 2]> = h.buckets().map(|(u, c)| [u, c]).collect();
    json!({
        "count": h.count(),
        "p50_ns": h.percentile(50.0),
        "p99_ns": h.percentile(99.0),
        "p999_ns": h.percentile(99.9),
        "max_ns": h.max(),
        "mean_ns": h.mean(),
        "buckets": buckets,
    })
}

/// Path of `member`'s report in `dir`.
pub fn report_path(dir: &Path, member: &str) -> PathBuf {
    dir.join(format!("latency-{member}.json"))
}

/// Writes `member`'s histograms and counters to `dir` (created if missing).
pub fn write(
    dir: &Path,
    member: &str,
    histograms: &[(&str, &Histogram)],
    counters: &[(&str, u64)],
) -> std::io::Result<PathBuf> {
    std::fs::create_dir_all(dir)?;
    let mut hs = Map::new();
    for (name, h) in histograms {
        hs.insert((*name).into(), histogram_json(h));
    }
    let mut cs = Map::new();
    for (name, v) in counters {
        cs.insert((*name).into(), Value::from(*v));
    }
    let v = json!({"member": member, "histograms": hs, "counters": cs});
    let p = report_path(dir, member);
    std::fs::write(
        &p,
        serde_json::to_vec_pretty(&v).map_err(std::io::Error::other)?,
    )?;
    Ok(p)
}

/// Adds `alarms` to `member`'s report in `dir` (creating a report with only them if it has
/// none): the counters the supervisor reads to mark a run `degraded`.
pub fn write_alarms(dir: &Path, member: &str, alarms: &[(&str, u64)]) -> std::io::Result<PathBuf> {
    std::fs::create_dir_all(dir)?;
    let p = report_path(dir, member);
    let mut v = match std::fs::read(&p) {
        Ok(b) => serde_json::from_slice(&b).map_err(std::io::Error::other)?,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => json!({"member": member}),
        Err(e) => return Err(e),
    };
    let mut a = Map::new();
    for (name, n) in alarms {
        a.insert((*name).into(), Value::from(*n));
    }
    v["alarms"] = Value::Object(a);
    std::fs::write(
        &p,
        serde_json::to_vec_pretty(&v).map_err(std::io::Error::other)?,
    )?;
    Ok(p)
}

/// Writes the report of a member driven by `lp`: its wake-up, jitter and compute histograms
/// and its cycle and overrun counts, then the member's own `histograms` and `counters`.
pub fn write_loop(
    dir: &Path,
    member: &str,
    lp: &PeriodicLoop,
    histograms: &[(&str, &Histogram)],
    counters: &[(&str, u64)],
) -> std::io::Result<PathBuf> {
    let mut hs = vec![
        ("wakeup", lp.wakeup_histogram()),
        ("jitter", lp.jitter_histogram()),
        ("compute", lp.compute_histogram()),
    ];
    hs.extend_from_slice(histograms);
    let mut cs = vec![("cycles", lp.cycles_run()), ("overruns", lp.overruns())];
    cs.extend_from_slice(counters);
    write(dir, member, &hs, &cs)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_report_holds_the_whole_histogram() {
        let mut h = Histogram::new();
        for v in 1..=1000u64 {
            h.record(v * 1000);
        }
        let dir = std::env::temp_dir().join(format!("cb-report-{}", std::process::id()));
        let p = write(&dir, "m", &[("x", &h)], &[("late", 3)]).unwrap();
        let v: Value = serde_json::from_slice(&std::fs::read(&p).unwrap()).unwrap();
        let total: u64 = v["histograms"]["x"]["buckets"]
            .as_array()
            .unwrap()
            .iter()
            .map(|b| b[1].as_u64().unwrap())
            .sum();
        assert_eq!(total, 1000);
        assert_eq!(v["counters"]["late"], 3);
        assert!(v["histograms"]["x"]["p99_ns"].as_u64().unwrap() >= 990_000);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
