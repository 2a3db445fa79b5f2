//! The run monitor of a locomotion run: robot time, falls, sections, forward speed, the
//! servo's overruns.
//!
//! It reads the sensor and section topics like any other subscriber (it is never in the data
//! path) and turns them into the figures of `summary.json`. It is the locomotion
//! application's [`Monitor`], the supervisor's extension point: the supervisor steps it over
//! iceoryx2 and records each fall as a `fell` event of the subject `robot`; the in-process
//! runner steps it beside the group's members. A launch file selects it with
//! `monitor = "locomotion"`, which is `cb`'s default ([`MONITOR_NAME`]).

use cb_runtime::node::{Activity, Bus, Node, NodeError, Ports, StepContext};
use cb_runtime::supervisor::{Monitor, MonitorEvent, MonitorFactory};
use cb_shm_types::{sensor_flags, LearnerStats, SectionSample, SensorState};
use serde_json::{json, Map, Value};

/// The name a launch file gives this monitor (`monitor = "locomotion"`).
pub const MONITOR_NAME: &str = "locomotion";

/// The member whose loop statistics give the summary's `servo_overruns`.
pub const SERVO_MEMBER: &str = "servo";

/// Queue length of the monitor's sensor input, samples (chosen here: 4 s at 1 kHz, so a
/// supervisor busy for a moment loses nothing).
pub const SENSOR_DEPTH: usize = 4096;
/// Queue length of the monitor's section input, samples (chosen here).
pub const SECTION_DEPTH: usize = 256;

/// Watches a run's sensor and section streams.
#[derive(Debug, Clone)]
pub struct RunMonitor {
    verbose: bool,
    first: Option<SensorState>,
    last: Option<SensorState>,
    /// The tick of each fall, in order (the falls are its length).
    fall_ticks: Vec<u64>,
    /// Falls already handed to the supervisor as events.
    falls_reported: usize,
    was_fallen: bool,
    sections: u64,
    psi_roll: Vec<f64>,
    last_reset: u32,
    trial_start: Option<SensorState>,
    distance_m: f64,
    walked_s: f64,
    trials: u64,
}

/// Where a run stands, for a progress line or bar.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RunProgress {
    /// Robot time so far, s (ticks × 1 ms).
    pub robot_s: f64,
    /// Learning trials the learner has finished.
    pub trials: u64,
    /// Falls so far.
    pub falls: u64,
    /// Poincaré sections so far.
    pub sections: u64,
}

impl RunMonitor {
    /// A monitor of a run that has not started; `verbose` prints a line per section and fall.
    pub fn new(verbose: bool) -> Self {
        Self {
            verbose,
            first: None,
            last: None,
            fall_ticks: Vec::new(),
            falls_reported: 0,
            was_fallen: false,
            sections: 0,
            psi_roll: Vec::new(),
            last_reset: 0,
            trial_start: None,
            distance_m: 0.0,
            walked_s: 0.0,
            trials: 0,
        }
    }

    /// Where the run stands.
    pub fn progress(&self) -> RunProgress {
        RunProgress {
            robot_s: self.last.map_or(0.0, |s| s.header.tick as f64 * 1e-3),
            trials: self.trials,
            falls: self.fall_ticks.len() as u64,
            sections: self.sections,
        }
    }

    /// The tick (1 ms of robot time each, counted across resets) of every fall so far, in
    /// order.
    pub fn fall_ticks(&self) -> &[u64] {
        &self.fall_ticks
    }

    fn close_trial(&mut self) {
        if let (Some(a), Some(b)) = (self.trial_start, self.last) {
            self.distance_m += b.base_pos[0] - a.base_pos[0];
            self.walked_s += b.time_s - a.time_s;
        }
    }

    /// Drains both topics.
    pub fn poll(&mut self, bus: &mut dyn Bus) -> bool {
        let mut any = false;
        while let Ok(Some(s)) = bus.receive::<SensorState>() {
            any = true;
            if self.first.is_none() {
                self.first = Some(s);
                self.trial_start = Some(s);
                self.last_reset = s.reset_count;
            }
            if s.reset_count != self.last_reset {
                self.close_trial();
                self.trial_start = Some(s);
                self.last_reset = s.reset_count;
                self.was_fallen = false;
            }
            let fallen = s.flags & sensor_flags::FALLEN != 0;
            if fallen && !self.was_fallen {
                self.fall_ticks.push(s.header.tick);
                // The trial lines say which trials fell; the moment only with --verbose.
                if self.verbose {
                    eprintln!("[cb] fall at t = {:.3} s", s.time_s);
                }
            }
            self.was_fallen = fallen;
            self.last = Some(s);
        }
        while let Ok(Some(l)) = bus.receive::<LearnerStats>() {
            any = true;
            self.trials = self.trials.max(l.trial);
        }
        while let Ok(Some(s)) = bus.receive::<SectionSample>() {
            any = true;
            self.sections += 1;
            self.psi_roll.push(s.psi_roll);
            if self.verbose {
                println!(
                    "section {:4}  t = {:7.3} s  psi_roll = {:+6.2} deg  dpsi_pitch/dt = {:+6.3} rad/s  x = {:+.3} m",
                    s.section_index,
                    s.time_s,
                    s.psi_roll.to_degrees(),
                    s.psi_pitch_rate,
                    s.base_pos[0]
                );
            }
        }
        any
    }

    /// The run's figures: `sim_seconds`, `ticks`, `falls`, `sections`,
    /// `avg_forward_speed_mps`, `forward_distance_m`, `psi_roll_deg_mean`, `psi_roll_deg_std`,
    /// `sensor_missed`, `section_missed`.
    pub fn figures(&mut self, bus: &dyn Bus) -> Map<String, Value> {
        self.close_trial();
        self.trial_start = self.last;
        // Ticks run on across resets (1 tick = 1 ms of robot time); time_s restarts at each.
        let sim_seconds = self.last.map_or(0.0, |s| s.header.tick as f64 * 1e-3);
        let n = self.psi_roll.len() as f64;
        let mean = if n > 0.0 {
            self.psi_roll.iter().sum::<f64>() / n
        } else {
            0.0
        };
        let std = if n > 1.0 {
            (self
                .psi_roll
                .iter()
                .map(|p| (p - mean).powi(2))
                .sum::<f64>()
                / (n - 1.0))
                .sqrt()
        } else {
            0.0
        };
        let speed = if self.walked_s > 0.0 {
            self.distance_m / self.walked_s
        } else {
            0.0
        };
        let v = json!({
            "sim_seconds": sim_seconds,
            "ticks": self.last.map_or(0, |s| s.header.tick),
            "falls": self.fall_ticks.len(),
            "sections": self.sections,
            "avg_forward_speed_mps": speed,
            "forward_distance_m": self.distance_m,
            "psi_roll_deg_mean": mean.to_degrees(),
            "psi_roll_deg_std": std.to_degrees(),
            "sensor_missed": bus.missed::<SensorState>(),
            "section_missed": bus.missed::<SectionSample>(),
        });
        match v {
            Value::Object(m) => m,
            _ => Map::new(),
        }
    }
}

impl Node for RunMonitor {
    fn ports(&self) -> Ports {
        Ports::new()
            .input::<SensorState>(SENSOR_DEPTH)
            .input::<SectionSample>(SECTION_DEPTH)
            .input::<LearnerStats>(SECTION_DEPTH)
    }

    fn step(&mut self, _cx: &StepContext, bus: &mut dyn Bus) -> Result<Activity, NodeError> {
        Ok(if self.poll(bus) {
            Activity::Active
        } else {
            Activity::Idle
        })
    }

    fn fork(&self) -> Option<Box<dyn Node>> {
        Some(Box::new(self.clone()))
    }

    cb_runtime::node_downcast!();
}

impl Monitor for RunMonitor {
    /// A `fell` event of the subject `robot` for each fall since the last call, so the
    /// summary's timeline says when the robot fell beside what happened to the members.
    fn take_events(&mut self, each: &mut dyn FnMut(MonitorEvent)) {
        while self.falls_reported < self.fall_ticks.len() {
            let tick = self.fall_ticks[self.falls_reported];
            self.falls_reported += 1;
            each(MonitorEvent {
                subject: "robot".into(),
                what: "fell".into(),
                detail: format!(
                    "fall {} at tick {tick} ({:.3} s of robot time)",
                    self.falls_reported,
                    tick as f64 * 1e-3
                ),
            });
        }
    }

    /// [`RunMonitor::figures`], and `servo_overruns` (the overruns of member
    /// [`SERVO_MEMBER`]'s loop, `null` without one) when `summary` has members with loop
    /// statistics.
    fn summary(&mut self, bus: &dyn Bus, summary: &Map<String, Value>) -> Map<String, Value> {
        let mut m = self.figures(bus);
        if let Some(Value::Object(members)) = summary.get("members") {
            let overruns = members
                .get(SERVO_MEMBER)
                .and_then(|s| s["loop_stats"]["overruns"].as_u64());
            m.insert("servo_overruns".into(), json!(overruns));
        }
        m
    }
}

/// The factory `cb launch` gives the supervisor: a launch file that names no monitor, or
/// `locomotion`, gets a [`RunMonitor`]; `none` gets none; any other name is refused with the
/// names known.
pub fn factory() -> MonitorFactory {
    MonitorFactory(std::sync::Arc::new(|req| match req.name {
        None | Some(MONITOR_NAME) => Ok(Some(Box::new(RunMonitor::new(req.verbose)) as _)),
        Some("none") => Ok(None),
        Some(n) => Err(format!(
            "unknown monitor `{n}` (known: `{MONITOR_NAME}`, the default, and `none`)"
        )),
    }))
}
