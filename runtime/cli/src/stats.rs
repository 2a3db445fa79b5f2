//! Percentile helpers shared by the benchmarks.

use cb_runtime::Histogram;
use serde_json::{json, Value};

/// A latency histogram (ns) as µs figures: p50, p99, p99.9, max.
pub fn us(h: &Histogram) -> [f64; 4] {
    let s = h.summary();
    [
        s[0] as f64 / 1e3,
        s[1] as f64 / 1e3,
        s[2] as f64 / 1e3,
        s[3] as f64 / 1e3,
    ]
}

/// One table row: name and the four µs figures.
pub fn row(name: &str, h: &Histogram) -> String {
    let u = us(h);
    format!(
        "{name:<34} {:>9.2} {:>9.2} {:>9.2} {:>10.2}",
        u[0], u[1], u[2], u[3]
    )
}

/// The header line for [`row`].
pub fn header() -> String {
    format!(
        "{:<34} {:>9} {:>9} {:>9} {:>10}",
        "µs", "p50", "p99", "p99.9", "max"
    )
}

/// `{prefix}_us_p50`, … keys of `h`.
pub fn keys(prefix: &str, h: &Histogram) -> Value {
    let u = us(h);
    json!({
        format!("{prefix}_us_p50"): u[0],
        format!("{prefix}_us_p99"): u[1],
        format!("{prefix}_us_p999"): u[2],
        format!("{prefix}_us_max"): u[3],
    })
}

/// Merges JSON objects.
pub fn merge(parts: &[Value]) -> Value {
    let mut out = serde_json::Map::new();
    for p in parts {
        if let Value::Object(m) = p {
            for (k, v) in m {
                out.insert(k.clone(), v.clone());
            }
        }
    }
    Value::Object(out)
}
