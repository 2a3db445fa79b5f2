//! The run's `summary.json`: the supervisor's part (status, members, events, alarms); the
//! run monitor adds its own fields ([`super::monitor`]).
//!
//! **Status.** `failed` when the run ended on an error; `degraded` when a hard member stalled
//! or a member raised an alarm ([`crate::node::Node::alarms`]), or another user's file appeared in
//! the group's shared-memory domain; `ok` otherwise.

use super::member::describe_exit;
use super::shm::shm_leftovers;
use super::Supervisor;
use crate::clock::monotonic_ns;
use crate::launch::MemberClass;
use serde_json::{json, Map, Value};
use std::collections::BTreeMap;

impl Supervisor {
    /// Each member's alarms (non-zero counters of [`crate::node::Node::alarms`], from its
    /// report in the run folder), each member with one an event. A run with an alarm ends
    /// `degraded`.
    pub(super) fn collect_alarms(&mut self) -> Value {
        let Some(out) = self.opts.out.clone() else {
            return Value::Null;
        };
        let mut all = serde_json::Map::new();
        for i in 0..self.members.len() {
            let name = self.name(i);
            let Ok(text) = std::fs::read(crate::report::report_path(&out, &name)) else {
                continue;
            };
            let Ok(v) = serde_json::from_slice::<Value>(&text) else {
                continue;
            };
            let Some(Value::Object(a)) = v.get("alarms") else {
                continue;
            };
            let raised: Vec<String> = a
                .iter()
                .filter(|(_, n)| n.as_u64().unwrap_or(0) > 0)
                .map(|(k, n)| format!("{k} {n}"))
                .collect();
            if !raised.is_empty() {
                self.event(&name, "refused", raised.join(", "));
                all.insert(name, Value::Object(a.clone()));
            }
        }
        Value::Object(all)
    }

    /// The supervisor's own summary: status, members with their loop statistics and stalls,
    /// the events, what is left in /dev/shm. The run monitor's fields are merged over it by
    /// the caller.
    pub(super) fn summary(&self, error: Option<String>, alarms: Value) -> Map<String, Value> {
        let mut members = BTreeMap::new();
        for i in 0..self.members.len() {
            let m = &self.members[i];
            let stats = m.last_stats.map(|s| {
                json!({
                    "cycles": s.cycles,
                    "overruns": s.overruns,
                    "period_ns": s.period_ns,
                    "wakeup_ns_p50": s.wakeup_ns[0], "wakeup_ns_p99": s.wakeup_ns[1],
                    "wakeup_ns_p999": s.wakeup_ns[2], "wakeup_ns_max": s.wakeup_ns[3],
                    "compute_ns_p50": s.compute_ns[0], "compute_ns_p99": s.compute_ns[1],
                    "compute_ns_p999": s.compute_ns[2], "compute_ns_max": s.compute_ns[3],
                    "missed_samples": s.missed_samples,
                    "realtime": s.realtime == 1,
                    "memory_locked": s.memory_locked == 1,
                    "refused": s.refused,
                })
            });
            let spec = &self.launch.members[m.idx];
            let longest = m.health.longest_ns(monotonic_ns());
            members.insert(
                self.name(i),
                json!({
                    "pid": m.pid,
                    "exit": m.exit.as_ref().map(describe_exit),
                    "exit_code": m.exit.as_ref().and_then(|s| s.code()),
                    "restarts": m.restarts,
                    "class": spec.class(),
                    "stall_ms": spec.stall_ms(),
                    "stalls": m.health.stalls,
                    "longest_stall_ms": longest as f64 * 1e-6,
                    "loop_stats": stats,
                }),
            );
        }
        let stalled: Vec<String> = (0..self.members.len())
            .filter(|&i| self.members[i].health.stalls > 0)
            .map(|i| self.name(i))
            .collect();
        let hard_stalled = (0..self.members.len()).any(|i| {
            self.members[i].health.stalls > 0
                && self.launch.members[self.members[i].idx].class() == MemberClass::Hard
        });
        let alarmed = alarms.as_object().is_some_and(|a| !a.is_empty()) || self.intrusion.is_some();
        let status = match (&error, hard_stalled || alarmed) {
            (Some(_), _) => "failed",
            (None, true) => "degraded",
            (None, false) => "ok",
        };
        let v = json!({
            "group": self.group,
            "mode": self.mode.to_string(),
            "launch_file": self.launch.path.display().to_string(),
            "status": status,
            "stalled": stalled,
            "alarms": alarms,
            "error": error,
            "wall_s": (monotonic_ns() - self.start_ns) as f64 * 1e-9,
            "members": members,
            "events": self.events,
            "shm_leftovers": self.domain.iter().flat_map(shm_leftovers).map(|p| p.display().to_string()).collect::<Vec<_>>(),
        });
        match v {
            Value::Object(m) => m,
            _ => Map::new(),
        }
    }
}
