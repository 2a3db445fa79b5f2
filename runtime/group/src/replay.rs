//! `cb replay LOG.mcap --node servo|learner`: a node fed its logged inputs, its outputs
//! compared with the logged ones.
//!
//! The log must hold every sample of the node's topics. The learner's (sections, policy
//! answers, statistics, resets) are logged whole even by a logger with `--decimate`, so the
//! main job's own log replays it; the servo's 1 kHz topics need a logger without `--decimate`
//! (as in `assets/launch/stepping-logged.toml`). The node is rebuilt from the launch file
//! attached to the log, and stepped as its runner stepped it:
//!
//! * **servo, realtime**: one step per logged joint command, in publication order. The step
//!   had the sensor state of the command's tick if no earlier step had it (else it timed out
//!   and stepped on the last state), and every policy command answering a section before that
//!   tick.
//! * **servo, lockstep**: each logged sensor state in tick order, each policy command right
//!   after the section it answers; the node steps until it is idle after each.
//! * **learner**: each logged section sample in order (the group seed from the log's
//!   metadata, or `--seed`).
//!
//! Outputs are compared field by field; the header's `stamp_ns` and `seq` (set by the
//! publisher at the time) are not. Identical outputs prove that the node is a pure function of
//! its inputs and its state; the first difference says where it is not.

use crate::members::{self, GroupRun};
use cb_logger::json;
use cb_runtime::inprocess::ReplayBus;
use cb_runtime::launch::{LaunchFile, Mode};
use cb_runtime::node::{Activity, Node, StepContext};
use cb_shm_types::describe::{as_bytes, fields_of, from_bytes};
use cb_shm_types::{
    JointCommand, LearnerStats, OscillatorState, Payload, PolicyCommand, SectionSample,
    SensorState, SimControl,
};
use mcap::read::{LinearReader, MessageStream, Options};
use mcap::records::Record;
use serde_json::{json as j, Value};
use std::any::TypeId;
use std::collections::BTreeMap;
use std::path::Path;

/// Errors of a replay.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The file cannot be read.
    #[error("reading {path}: {detail}")]
    Read {
        /// The file.
        path: String,
        /// Why.
        detail: String,
    },
    /// The log lacks what the replay needs.
    #[error("{0}")]
    Log(String),
    /// The node could not be rebuilt.
    #[error(transparent)]
    Members(#[from] members::MembersError),
    /// The node failed.
    #[error("the node failed: {0}")]
    Node(#[from] cb_runtime::node::NodeError),
}

/// Which node to replay.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReplayNode {
    /// The servo (`cb-servo`).
    Servo,
    /// The learner (`cb-learner`).
    Learner,
}

/// The first output that differs.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Mismatch {
    /// The tick of the logged output.
    pub tick: u64,
    /// Its topic.
    pub topic: String,
    /// The first field that differs (`-` where an output is missing).
    pub field: String,
    /// The logged value.
    pub logged: String,
    /// The replayed value.
    pub replayed: String,
}

/// What a replay found.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ReplayReport {
    /// Steps replayed.
    pub ticks: u64,
    /// Outputs compared.
    pub compared: u64,
    /// Outputs that differ.
    pub mismatches: u64,
    /// The first of them.
    pub first_mismatch: Option<Mismatch>,
    /// The log's mode.
    pub mode: String,
}

impl ReplayReport {
    /// The report as JSON (`cb replay --json`): `ticks`, `mismatches`,
    /// `first_mismatch_tick` and the rest.
    pub fn to_json(&self) -> Value {
        j!({
            "ticks": self.ticks,
            "compared": self.compared,
            "mismatches": self.mismatches,
            "first_mismatch_tick": self.first_mismatch.as_ref().map(|m| m.tick),
            "first_mismatch": self.first_mismatch,
            "mode": self.mode,
        })
    }
}

/// A log's messages of the cb topics, decoded, in file order, and what it says of the run.
struct Log {
    /// (type name, payload bytes).
    messages: Vec<(String, Vec<u8>)>,
    meta: BTreeMap<String, String>,
    /// The attached launch file: (the path it was run from, its text).
    launch: Option<(String, String)>,
}

fn read_log(path: &Path) -> Result<Log, ReplayError> {
    let err = |d: String| ReplayError::Read {
        path: path.display().to_string(),
        detail: d,
    };
    let buf = std::fs::read(path).map_err(|e| err(e.to_string()))?;
    let mut meta = BTreeMap::new();
    let mut launch = None;
    let reader = LinearReader::new_with_options(&buf, Options::IgnoreEndMagic.into())
        .map_err(|e| err(e.to_string()))?;
    for rec in reader {
        match rec {
            Ok(Record::Metadata(m)) if m.name == cb_logger::sink::RUN_METADATA => {
                meta.extend(m.metadata);
            }
            Ok(Record::Attachment { header, data, .. })
                if header.media_type == "application/toml" =>
            {
                launch = Some((
                    header.name.clone(),
                    String::from_utf8_lossy(&data).into_owned(),
                ));
            }
            Ok(_) => {}
            // A log cut short (a killed logger) replays up to where it ends.
            Err(_) => break,
        }
    }
    let mut messages = Vec::new();
    let stream = MessageStream::new_with_options(&buf, Options::IgnoreEndMagic.into())
        .map_err(|e| err(e.to_string()))?;
    for m in stream {
        let Ok(m) = m else { break };
        let Some(decoded) = cb_logger::payload::decode(&m.channel, &m.data) else {
            continue;
        };
        let (type_name, bytes) =
            decoded.map_err(|e| err(format!("a message of {}: {e}", m.channel.topic)))?;
        messages.push((type_name.to_string(), bytes));
    }
    Ok(Log {
        messages,
        meta,
        launch,
    })
}

impl Log {
    fn of<T: Payload>(&self) -> Vec<T> {
        self.messages
            .iter()
            .filter(|(n, _)| n == T::TYPE_NAME)
            .filter_map(|(_, b)| from_bytes::<T>(b))
            .collect()
    }
}

/// Compares a logged output with the replayed one; the first field that differs.
fn compare<T: Payload>(logged: &T, replayed: &T) -> Option<(String, String, String)> {
    let (fields, _) = fields_of(T::TYPE_NAME)?;
    let (a, b) = (as_bytes(logged), as_bytes(replayed));
    if logged.header().tick != replayed.header().tick {
        return Some((
            "header.tick".into(),
            logged.header().tick.to_string(),
            replayed.header().tick.to_string(),
        ));
    }
    for f in fields {
        let r = f.offset..f.offset + f.size();
        if a.get(r.clone()) != b.get(r.clone()) {
            let show = |x: &[u8]| {
                let mut out = Vec::new();
                json::encode(x, std::slice::from_ref(f), &mut out);
                serde_json::from_slice::<Value>(&out).map_or_else(
                    |_| String::from_utf8_lossy(&out).into_owned(),
                    |v| v[f.name].to_string(),
                )
            };
            return Some((f.name.to_string(), show(a), show(b)));
        }
    }
    None
}

/// Collects outputs and compares them with the logged ones, in order, per topic.
struct Checker {
    compared: u64,
    mismatches: u64,
    first: Option<Mismatch>,
}

impl Checker {
    fn check<T: Payload>(&mut self, topic: &str, logged: Option<&T>, replayed: Option<&T>) {
        let diff = match (logged, replayed) {
            (Some(l), Some(r)) => compare(l, r),
            (Some(l), None) => Some((
                "-".into(),
                format!("tick {}", l.header().tick),
                "none".into(),
            )),
            (None, Some(r)) => Some((
                "-".into(),
                "none".into(),
                format!("tick {}", r.header().tick),
            )),
            (None, None) => return,
        };
        self.compared += 1;
        if let Some((field, logged_v, replayed_v)) = diff {
            self.mismatches += 1;
            if self.first.is_none() {
                let tick = logged.or(replayed).map_or(0, |v| v.header().tick);
                self.first = Some(Mismatch {
                    tick,
                    topic: topic.into(),
                    field,
                    logged: logged_v,
                    replayed: replayed_v,
                });
            }
        }
    }
}

/// The outputs of `T` the last steps published.
fn taken<T: Payload>(out: &[(TypeId, Box<dyn std::any::Any + Send>)]) -> Vec<T> {
    out.iter()
        .filter(|(t, _)| *t == TypeId::of::<T>())
        .filter_map(|(_, v)| v.downcast_ref::<T>().copied())
        .collect()
}

/// Replays `node` from the log at `path` (see the module docs); `seed` over the log's, and
/// the servo on `servo_params` instead of its launch file's (a what-if: the first tick where
/// other gains would have answered otherwise).
pub fn replay(
    path: &Path,
    which: ReplayNode,
    seed: Option<u64>,
    servo_params: Option<&Path>,
) -> Result<ReplayReport, ReplayError> {
    let log = read_log(path)?;
    let (name, text) = log.launch.as_ref().ok_or_else(|| {
        ReplayError::Log(
            "the log has no launch file attached: it was not written by a group's logger".into(),
        )
    })?;
    // Parsed at the path it was run from, so its relative paths resolve as they did in the run
    // (where that file is gone, against the working directory).
    let launch = LaunchFile::parse(text, Path::new(name)).map_err(members::MembersError::from)?;
    let mode = match log.meta.get("mode").map(String::as_str) {
        Some("realtime") => Mode::Realtime,
        _ => Mode::Lockstep,
    };
    // A logger's `--decimate` thins the 1 kHz topics (sensor, command, oscillator) only: the
    // servo needs them whole, the learner's topics (sections, answers) are always whole.
    if which == ReplayNode::Servo && log.meta.get("decimate").is_some_and(|d| d != "1") {
        return Err(ReplayError::Log(format!(
            "the log keeps every {}th tick of the 1 kHz topics (sensor, command, oscillator): the servo's replay needs every tick (a logger without --decimate, as in assets/launch/stepping-logged.toml); `--node learner` needs only the sections, which are whole",
            log.meta["decimate"]
        )));
    }
    let binary = match which {
        ReplayNode::Servo => "cb-servo",
        ReplayNode::Learner => "cb-learner",
    };
    let spec = members::member_running(&launch, binary)
        .ok_or_else(|| ReplayError::Log(format!("the log's launch file has no {binary} member")))?;
    let group_seed = seed.or_else(|| log.meta.get("seed").and_then(|s| s.parse().ok()));
    let run = GroupRun {
        seed: group_seed,
        ..Default::default()
    };
    let mut node = members::member_node(&launch, spec, &run, None)?
        .ok_or_else(|| ReplayError::Log(format!("{binary} has no node")))?;
    if let (ReplayNode::Servo, Some(p)) = (which, servo_params) {
        let params = cb_servo::ServoParams::load(p)
            .map_err(|e| ReplayError::Log(format!("servo parameters: {e}")))?;
        node = Box::new(cb_servo::member::node(params, 0));
    }
    let mut checker = Checker {
        compared: 0,
        mismatches: 0,
        first: None,
    };
    let ticks = match which {
        ReplayNode::Servo => replay_servo(&log, node.as_mut(), mode, &mut checker)?,
        ReplayNode::Learner => replay_learner(&log, node.as_mut(), &mut checker)?,
    };
    Ok(ReplayReport {
        ticks,
        compared: checker.compared,
        mismatches: checker.mismatches,
        first_mismatch: checker.first,
        mode: mode.to_string(),
    })
}

fn replay_servo(
    log: &Log,
    node: &mut dyn Node,
    mode: Mode,
    c: &mut Checker,
) -> Result<u64, ReplayError> {
    let sensors: BTreeMap<u64, SensorState> = log
        .of::<SensorState>()
        .into_iter()
        .map(|s| (s.header.tick, s))
        .collect();
    let mut commands = log.of::<JointCommand>();
    let mut oscillators = log.of::<OscillatorState>();
    commands.sort_by_key(|m| m.header.seq);
    oscillators.sort_by_key(|m| m.header.seq);
    let sections: BTreeMap<u64, SectionSample> = log
        .of::<SectionSample>()
        .into_iter()
        .map(|s| (s.header.tick, s))
        .collect();
    let mut policies = log.of::<PolicyCommand>();
    policies.sort_by_key(|p| p.header.seq);
    if commands.is_empty() {
        return Err(ReplayError::Log("the log holds no joint command".into()));
    }
    // The servo's last word (`Node::stop`: a damping command for its last state, with no
    // oscillator sample of its own), when the logger caught it: replayed after the steps.
    let closing = (commands.len() > oscillators.len()
        && commands
            .last()
            .is_some_and(|c| c.mode == cb_shm_types::command_mode::SAFE_DAMPING))
    .then(|| commands.pop())
    .flatten();
    let mut bus = ReplayBus::for_node(node, usize::from(!policies.is_empty()));
    bus.collect::<JointCommand>();
    bus.collect::<OscillatorState>();
    bus.collect::<SectionSample>();
    let mut policy_at = 0usize;
    let mut steps = 0u64;
    match mode {
        Mode::Realtime => {
            let cx = StepContext {
                mode: Mode::Realtime,
                idle_ns: 0,
                skipped: 0,
            };
            let mut used = 0u64;
            for (k, logged) in commands.iter().enumerate() {
                let tick = logged.header.tick;
                while policy_at < policies.len() && policies[policy_at].header.tick < tick {
                    bus.feed(policies[policy_at]);
                    policy_at += 1;
                }
                // The first step of a tick had its state; a later one timed out.
                let fresh = tick > used;
                if fresh {
                    if let Some(s) = sensors.get(&tick) {
                        bus.feed(*s);
                        node.poll_trigger(&mut bus);
                    }
                    used = tick;
                }
                node.step(&cx, &mut bus)?;
                steps += 1;
                let out = bus.take();
                c.check("command", Some(logged), taken::<JointCommand>(&out).first());
                c.check(
                    "oscillator",
                    oscillators.get(k),
                    taken::<OscillatorState>(&out).first(),
                );
                let sec = taken::<SectionSample>(&out);
                let logged_sec = if fresh { sections.get(&tick) } else { None };
                c.check("section", logged_sec, sec.first());
            }
        }
        Mode::Lockstep => {
            let cx = StepContext {
                mode: Mode::Lockstep,
                idle_ns: 0,
                skipped: 0,
            };
            let (mut ci, mut oi) = (0usize, 0usize);
            // The states the servo answered, in the order the sim sent them: a state the sim
            // sent again (its tick unanswered for a while, at a start on a loaded machine)
            // comes twice, with its own stamp, and was answered twice; one sent before the
            // servo subscribed was never seen. A command names its state by stamp.
            let answered: std::collections::HashSet<u64> =
                commands.iter().map(|c| c.sensor_stamp_ns).collect();
            let mut states: Vec<SensorState> = log
                .of::<SensorState>()
                .into_iter()
                .filter(|s| answered.contains(&s.header.stamp_ns))
                .collect();
            states.sort_by_key(|s| s.header.seq);
            // A state answered twice (re-sent by the sim while the group started on a loaded
            // machine) was answered twice by the live runner's re-send of the same command; the
            // replayed node answers each tick once, so each tick's first logged answer is the
            // one compared.
            let commands = first_per_tick(&commands, |c| c.header.tick);
            let oscillators = first_per_tick(&oscillators, |o| o.header.tick);
            for s in &states {
                let tick = &s.header.tick;
                bus.feed(*s);
                loop {
                    let act = node.step(&cx, &mut bus)?;
                    let out = bus.take();
                    for cmd in taken::<JointCommand>(&out) {
                        c.check("command", commands.get(ci), Some(&cmd));
                        ci += 1;
                    }
                    for o in taken::<OscillatorState>(&out) {
                        c.check("oscillator", oscillators.get(oi), Some(&o));
                        oi += 1;
                    }
                    for sec in taken::<SectionSample>(&out) {
                        c.check("section", sections.get(&sec.header.tick), Some(&sec));
                        // The learner's answer to it, as the group delivered it.
                        while policy_at < policies.len() && policies[policy_at].header.tick <= *tick
                        {
                            bus.feed(policies[policy_at]);
                            policy_at += 1;
                        }
                    }
                    if act == Activity::Idle {
                        break;
                    }
                }
                steps += 1;
            }
        }
    }
    if let Some(logged) = closing {
        node.stop(&mut bus)?;
        let out = bus.take();
        c.check(
            "command",
            Some(&logged),
            taken::<JointCommand>(&out).first(),
        );
    }
    Ok(steps)
}

fn replay_learner(log: &Log, node: &mut dyn Node, c: &mut Checker) -> Result<u64, ReplayError> {
    let mut sections = log.of::<SectionSample>();
    sections.sort_by_key(|s| s.header.seq);
    let mut policies = log.of::<PolicyCommand>();
    let mut stats = log.of::<LearnerStats>();
    let mut controls = log.of::<SimControl>();
    policies.sort_by_key(|p| p.header.seq);
    stats.sort_by_key(|p| p.header.seq);
    controls.sort_by_key(|p| p.header.seq);
    if policies.is_empty() {
        return Err(ReplayError::Log(
            "the log holds no policy command: no learner ran".into(),
        ));
    }
    let mut bus = ReplayBus::for_node(node, 1);
    bus.collect::<PolicyCommand>();
    bus.collect::<LearnerStats>();
    bus.collect::<SimControl>();
    let cx = StepContext {
        mode: Mode::Lockstep,
        idle_ns: 0,
        skipped: 0,
    };
    let (mut pi, mut si, mut ki) = (0usize, 0usize, 0usize);
    let mut steps = 0u64;
    for s in sections {
        bus.feed(s);
        let act = node.step(&cx, &mut bus)?;
        steps += 1;
        let out = bus.take();
        for p in taken::<PolicyCommand>(&out) {
            c.check("policy", policies.get(pi), Some(&p));
            pi += 1;
        }
        for p in taken::<LearnerStats>(&out) {
            c.check("learner", stats.get(si), Some(&p));
            si += 1;
        }
        for p in taken::<SimControl>(&out) {
            c.check("sim_control", controls.get(ki), Some(&p));
            ki += 1;
        }
        if act == Activity::Done || pi >= policies.len() {
            break;
        }
    }
    Ok(steps)
}

/// `v` without the entries whose tick repeats the one before (`tick` reads it).
fn first_per_tick<T: Copy>(v: &[T], tick: impl Fn(&T) -> u64) -> Vec<T> {
    let mut out: Vec<T> = Vec::with_capacity(v.len());
    for x in v {
        if out.last().is_none_or(|l| tick(l) != tick(x)) {
            out.push(*x);
        }
    }
    out
}
