//! Launch files: which processes form a group, in which mode, with which real-time settings.
//!
//! ```toml
//! group = "stepping"          # services are cb/<group>/<topic>
//! mode = "lockstep"           # "realtime" | "lockstep"
//! duration_s = 60.0           # optional default run length, s of robot time
//!
//! [[member]]
//! name = "sim"
//! binary = "cb-sim"           # looked up beside `cb`, then on PATH; or a path
//! args = ["--model", "../cb_biped.urdf"]
//! rt_priority = 80            # SCHED_FIFO 1..=99, optional
//! cpu = 1                     # pin, optional
//! restart = "on-failure"      # "never" (default) | "on-failure"
//! restart_limit = 3           # with on-failure
//! env = { RUST_LOG = "info" }
//! after = []                  # members that must be up (first heartbeat) before this one
//! clock_master = true         # its clean exit ends the run
//! optional = false            # true: its failure is reported, the group goes on (loggers)
//! class = "hard"              # "hard" | "soft"; default: hard with rt_priority, else soft
//! stall_ms = 300              # heartbeat silence that counts as a stall; default by class
//! pacing_stall_ms = 5000      # lockstep clock master: wait for a stopped recorder, ms
//! wait = { spin_us = 20, yield_us = 200, nap_us = 50 }  # lockstep input wait, µs
//! ```
//!
//! A group-level `on_stall = "report"` (default) reports a stalled member; `"stop"` stops the
//! group (the robot to its safe state). A member with `restart = "on-failure"` is killed and
//! restarted when it stalls, whatever `on_stall` says.
//!
//! A group-level `monitor = "NAME"` names the application's run monitor
//! ([`crate::supervisor::monitor`]).
//!
//! **Paths.** A relative path in the file (a binary's path, a path in a member's `args`)
//! resolves against the file's own folder ([`LaunchFile::base_dir`]), not the working
//! directory: the supervisor passes members the file's absolute path (`CB_LAUNCH`) and each
//! resolves its path arguments through [`crate::MemberEnv::resolve`]; so a launch file works
//! from any folder. The run folder (`--out`) is the caller's, relative to where `cb` runs.
//!
//! **Changing a file from code.** Code that needs a launch file starts from a shipped one
//! ([`LaunchFile::load`]), changes keys through [`LaunchFile::member_mut`],
//! [`MemberSpec::set_arg`], [`LaunchFile::add_member`] and [`LaunchFile::remove_member`], and
//! writes it ([`LaunchFile::write`]) with `base_dir` set to the shipped file's folder, so its
//! relative paths keep their meaning wherever it is written.
//!
//! Unknown keys and bad values are errors that name the file, the line and the field.

use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Timing mode of a group.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// The clock master sleeps to absolute 1 ms deadlines; nobody waits on a soft process.
    Realtime,
    /// Virtual time: the clock master computes tick k+1 as soon as the command for tick k
    /// arrives. Deterministic for a seed.
    Lockstep,
}

impl std::str::FromStr for Mode {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "realtime" => Ok(Mode::Realtime),
            "lockstep" => Ok(Mode::Lockstep),
            _ => Err(format!(
                "unknown mode `{s}` (expected `realtime` or `lockstep`)"
            )),
        }
    }
}

impl std::fmt::Display for Mode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Mode::Realtime => "realtime",
            Mode::Lockstep => "lockstep",
        })
    }
}

/// When the supervisor restarts a member that exited.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum RestartPolicy {
    /// Never; a member that fails ends the run.
    #[default]
    Never,
    /// After a failure (non-zero exit or a signal), up to `restart_limit` times.
    OnFailure,
}

/// Whether the robot's safety rests on a member's loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum MemberClass {
    /// A 1 kHz loop of the control path (a robot source, its controller, a hardware bridge): a stall degrades the
    /// run.
    Hard,
    /// Everything else (learner, logger): a stall is reported.
    Soft,
}

/// Default stall limit of a hard member, ms (chosen here: 15 heartbeats of
/// [`crate::member::HEARTBEAT_INTERVAL_NS`]; a lockstep member on a loaded 2-core machine is
/// descheduled for tens of ms at worst).
pub const HARD_STALL_MS: u64 = 300;
/// Default stall limit of a soft member, ms (chosen here: a soft node may compute for 1–2 s
/// inside one step, as the locomotion learner's KDR fit does).
/// A logger, whose queues overflow in about a second, is better given `stall_ms = 1000`.
pub const SOFT_STALL_MS: u64 = 10_000;

/// What the supervisor does when a member stalls and its restart policy does not restart it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum OnStall {
    /// Report it (events, `cb status`, `summary.json`); a stalled hard member makes the run
    /// `degraded`.
    #[default]
    Report,
    /// Stop the group: every member gets SIGTERM and goes to its safe state; the run fails.
    Stop,
}

/// A SCHED_FIFO priority, 1..=99.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct Priority(pub u8);

impl<'de> Deserialize<'de> for Priority {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let v = i64::deserialize(d)?;
        if (1..=99).contains(&v) {
            Ok(Priority(v as u8))
        } else {
            Err(serde::de::Error::custom(format!(
                "rt_priority {v} is out of range (SCHED_FIFO takes 1..=99)"
            )))
        }
    }
}

/// A group name that is not 1–32 characters of `[A-Za-z0-9_-]`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("group name `{0}` must be 1-32 characters of [A-Za-z0-9_-]")]
pub struct BadGroupName(pub String);

impl BadGroupName {
    /// The rule, with the name, as a launch file's error states it.
    pub fn reason(&self) -> String {
        format!("`{}` must be 1-32 characters of [A-Za-z0-9_-]", self.0)
    }
}

/// The rule for a group name, in a launch file and on every command that names a group
/// (`cb stop --group`, `cb estop --group`, ...): 1–32 characters of `[A-Za-z0-9_-]`, so a
/// name is never a path (`../x`) and always fits an iceoryx2 name.
pub fn check_group_name(group: &str) -> Result<(), BadGroupName> {
    let ok = !group.is_empty()
        && group.len() <= 32
        && group
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
    if ok {
        Ok(())
    } else {
        Err(BadGroupName(group.into()))
    }
}

/// A member name: 1–32 characters of `[A-Za-z0-9_-]`.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, serde::Serialize)]
pub struct MemberName(pub String);

impl<'de> Deserialize<'de> for MemberName {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        let ok = !s.is_empty()
            && s.len() <= cb_shm_types::NAME_LEN
            && s.chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
        if ok {
            Ok(MemberName(s))
        } else {
            Err(serde::de::Error::custom(format!(
                "member name `{s}` must be 1-32 characters of [A-Za-z0-9_-]"
            )))
        }
    }
}

/// One process of the group.
#[derive(Debug, Clone, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct MemberSpec {
    /// Member name, unique in the file.
    pub name: MemberName,
    /// Executable: a bare name is looked up beside `cb` and then on PATH; a name with `/` is
    /// a path, relative ones against the launch file's folder.
    #[serde(default)]
    pub binary: String,
    /// Arguments.
    #[serde(default)]
    pub args: Vec<String>,
    /// The whole command line in one key, in place of `binary` and `args`
    /// (`command = ["python3", "-m", "cb.rule", "--trials", "3"]`, a member in another
    /// language): its first word is the binary, the rest the arguments. A parsed file holds
    /// it as `binary` and `args`, so this field is empty after [`LaunchFile::parse`].
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub command: Vec<String>,
    /// SCHED_FIFO priority of the member's hard loop.
    #[serde(default)]
    pub rt_priority: Option<Priority>,
    /// CPU to pin the member to.
    #[serde(default)]
    pub cpu: Option<usize>,
    /// Restart policy.
    #[serde(default)]
    pub restart: RestartPolicy,
    /// Most restarts with `on-failure`.
    #[serde(default = "default_restart_limit")]
    pub restart_limit: u32,
    /// Extra environment variables.
    #[serde(default)]
    pub env: BTreeMap<String, String>,
    /// Members that must have sent their first heartbeat before this one starts.
    #[serde(default)]
    pub after: Vec<MemberName>,
    /// A clean exit (status 0) of this member ends the run.
    #[serde(default)]
    pub clock_master: bool,
    /// Whether the member sends heartbeats (the supervisor waits for the first one).
    #[serde(default = "yes")]
    pub heartbeat: bool,
    /// A failure of this member (past its restart policy) is reported but does not stop the
    /// group: for observers such as the logger, whose loss must not stop the robot.
    #[serde(default)]
    pub optional: bool,
    /// Hard or soft; default: hard when `rt_priority` is set.
    #[serde(default)]
    pub class: Option<MemberClass>,
    /// Heartbeat silence after which the member counts as stalled, ms; default
    /// [`HARD_STALL_MS`] or [`SOFT_STALL_MS`] by class.
    #[serde(default)]
    pub stall_ms: Option<u64>,
    /// A lockstep clock master's wait for a recorder (a logger) that stopped draining, ms,
    /// before it goes on without it; default 5000 ([`crate::pacing::STALL_NS`]). The member
    /// gets it as `CB_PACING_STALL_MS`.
    #[serde(default)]
    pub pacing_stall_ms: Option<u64>,
    /// The phases of a lockstep member's wait for its input, to tune a machine without a
    /// rebuild; default [`crate::lockstep::WaitPolicy::default`]. The member gets them as
    /// `CB_WAIT_SPIN_US`, `CB_WAIT_YIELD_US`, `CB_WAIT_NAP_US`.
    #[serde(default)]
    pub wait: Option<WaitSpec>,
}

/// Longest `pacing_stall_ms`, ms (chosen here: an hour; a recorder silent longer is gone).
pub const MAX_PACING_STALL_MS: u64 = 3_600_000;

/// Longest phase of a `wait`, µs (chosen here: a second, a thousand ticks).
pub const MAX_WAIT_US: u64 = 1_000_000;

/// A launch file's `wait = { spin_us = 20, yield_us = 200, nap_us = 50 }`: a lockstep
/// member's wait for its input (spin, then yield, then nap), each phase optional.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct WaitSpec {
    /// Busy-spin this long, µs (default 20).
    #[serde(default)]
    pub spin_us: Option<u64>,
    /// Then `sched_yield` until this long since the wait began, µs (default 200).
    #[serde(default)]
    pub yield_us: Option<u64>,
    /// Then sleep this long per nap, µs (default 50).
    #[serde(default)]
    pub nap_us: Option<u64>,
}

impl WaitSpec {
    /// The phases as the member's environment.
    pub fn env(&self) -> Vec<(&'static str, String)> {
        [
            ("CB_WAIT_SPIN_US", self.spin_us),
            ("CB_WAIT_YIELD_US", self.yield_us),
            ("CB_WAIT_NAP_US", self.nap_us),
        ]
        .into_iter()
        .filter_map(|(k, v)| v.map(|v| (k, v.to_string())))
        .collect()
    }
}

impl MemberSpec {
    /// A member `name` running `binary`, every other key at its default; a name outside
    /// 1–32 characters of `[A-Za-z0-9_-]` is an error.
    pub fn new(name: &str, binary: &str) -> Result<Self, String> {
        let mut t = toml::Table::new();
        t.insert("name".into(), name.into());
        t.insert("binary".into(), binary.into());
        MemberSpec::deserialize(toml::Value::Table(t)).map_err(|e| e.to_string())
    }

    /// Sets the value of `flag` in the member's arguments: the argument after an existing
    /// `flag` is replaced, else `flag value` is appended.
    pub fn set_arg(&mut self, flag: &str, value: impl Into<String>) {
        let value = value.into();
        match self.args.iter().position(|a| a == flag) {
            Some(i) if i + 1 < self.args.len() => self.args[i + 1] = value,
            Some(_) => self.args.push(value),
            None => self.args.extend([flag.to_string(), value]),
        }
    }

    /// Removes `flag` and the value after it from the member's arguments; false if it had
    /// no `flag`.
    pub fn remove_arg(&mut self, flag: &str) -> bool {
        match self.args.iter().position(|a| a == flag) {
            Some(i) => {
                self.args.drain(i..(i + 2).min(self.args.len()));
                true
            }
            None => false,
        }
    }

    /// Removes the switch `flag` (a flag without a value) from the member's arguments; false
    /// if it had none.
    pub fn remove_switch(&mut self, flag: &str) -> bool {
        let n = self.args.len();
        self.args.retain(|a| a != flag);
        self.args.len() != n
    }

    /// The member's class in force.
    pub fn class(&self) -> MemberClass {
        self.class.unwrap_or(if self.rt_priority.is_some() {
            MemberClass::Hard
        } else {
            MemberClass::Soft
        })
    }

    /// The member's stall limit in force, ms.
    pub fn stall_ms(&self) -> u64 {
        self.stall_ms.unwrap_or(match self.class() {
            MemberClass::Hard => HARD_STALL_MS,
            MemberClass::Soft => SOFT_STALL_MS,
        })
    }
}

/// Shortest `stall_ms`, ms: two heartbeat periods, so one late beat is not a stall.
pub const MIN_STALL_MS: u64 = 2 * crate::member::HEARTBEAT_INTERVAL_NS / 1_000_000;

fn default_restart_limit() -> u32 {
    3
}
fn yes() -> bool {
    true
}

/// A parsed, validated launch file.
#[derive(Debug, Clone, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct LaunchFile {
    /// Group name (services `cb/<group>/<topic>`).
    pub group: String,
    /// Timing mode.
    pub mode: Mode,
    /// Default run length, s of robot time.
    #[serde(default)]
    pub duration_s: Option<f64>,
    /// How long to wait for each member's first heartbeat, s.
    #[serde(default = "default_startup_timeout")]
    pub startup_timeout_s: f64,
    /// What a stalled member (past its restart policy) does to the group.
    #[serde(default)]
    pub on_stall: OnStall,
    /// The run monitor the application should watch the run with, by name
    /// ([`crate::supervisor::monitor`]); `None`: the application's default. `cb` knows
    /// `locomotion` (its default) and `none`.
    #[serde(default)]
    pub monitor: Option<String>,
    /// The folder relative paths in the file resolve against when it is not the file's own
    /// (a launch file written by code from another, [`LaunchFile::write`]); relative to the
    /// file's folder itself when relative.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub base_dir: Option<PathBuf>,
    /// The members, started in dependency order (`after`), file order otherwise.
    #[serde(rename = "member")]
    pub members: Vec<MemberSpec>,
    /// Where the file was read from (set by [`LaunchFile::load`]).
    #[serde(skip)]
    pub path: PathBuf,
}

fn default_startup_timeout() -> f64 {
    10.0
}

/// Errors reading a launch file.
#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    /// The file could not be read.
    #[error("{file}: cannot read: {source}")]
    Io {
        /// The file.
        file: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// Syntax error, unknown key, or a bad value.
    #[error("{file}:{line}:{column}: {field}{message}")]
    Invalid {
        /// The file.
        file: PathBuf,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// "field `x`: " when the field is known, else empty.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// A member's binary exists nowhere it was looked for.
    #[error("{file}: member `{member}`: binary `{binary}` not found (looked in {searched})")]
    MissingBinary {
        /// The file.
        file: PathBuf,
        /// The member.
        member: String,
        /// The binary named.
        binary: String,
        /// Where it looked.
        searched: String,
    },
}

fn line_col(src: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(src.len());
    let before = &src[..offset];
    let line = before.matches('\n').count() + 1;
    let col = before.rfind('\n').map_or(offset, |p| offset - p - 1) + 1;
    (line, col)
}

/// The key assigned on `line` (1-based), if the line reads `key = ...`.
fn key_on_line(src: &str, line: usize) -> Option<String> {
    let l = src.lines().nth(line.checked_sub(1)?)?;
    let (k, _) = l.split_once('=')?;
    let k = k.trim().trim_matches('"');
    (!k.is_empty() && !k.starts_with('[') && !k.starts_with('#')).then(|| k.to_string())
}

/// Offset of the `n`-th (0-based) `[[member]]` header in `src`, to point at a member.
fn member_offset(src: &str, n: usize) -> usize {
    src.match_indices("[[member]]").nth(n).map_or(0, |(i, _)| i)
}

/// Offset of the line that sets `key` in the `n`-th member's table, else of its header.
fn member_key_offset(src: &str, n: usize, key: &str) -> usize {
    let start = member_offset(src, n);
    let body = &src[start..];
    let end = body[1..].find("[[member]]").map_or(body.len(), |e| e + 1);
    let mut at = start;
    for line in body[..end].split_inclusive('\n') {
        if line
            .trim_start()
            .strip_prefix(key)
            .is_some_and(|r| r.trim_start().starts_with('='))
        {
            return at;
        }
        at += line.len();
    }
    start
}

impl LaunchFile {
    /// Reads and validates `path`.
    pub fn load(path: &Path) -> Result<Self, LaunchError> {
        let src = std::fs::read_to_string(path).map_err(|source| LaunchError::Io {
            file: path.to_path_buf(),
            source,
        })?;
        Self::parse(&src, path)
    }

    /// Parses and validates `src`; `path` is only used in messages.
    pub fn parse(src: &str, path: &Path) -> Result<Self, LaunchError> {
        let invalid = |offset: usize, field: Option<String>, message: String| {
            let (line, column) = line_col(src, offset);
            let field = field
                .or_else(|| key_on_line(src, line))
                .map(|f| format!("field `{f}`: "))
                .unwrap_or_default();
            LaunchError::Invalid {
                file: path.to_path_buf(),
                line,
                column,
                field,
                message,
            }
        };
        let mut lf: LaunchFile = toml::from_str(src).map_err(|e| {
            let off = e.span().map_or(0, |s| s.start);
            invalid(off, None, e.message().to_string())
        })?;
        lf.path = path.to_path_buf();
        // Where the top-level values are, from the TOML parser's spans (a key's name may also
        // stand in a comment above it).
        #[derive(Deserialize, Default)]
        #[serde(default)]
        struct Spans {
            group: Option<toml::Spanned<toml::Value>>,
            duration_s: Option<toml::Spanned<toml::Value>>,
            startup_timeout_s: Option<toml::Spanned<toml::Value>>,
        }
        let spans: Spans = toml::from_str(src).unwrap_or_default();
        let at = |v: &Option<toml::Spanned<toml::Value>>| v.as_ref().map_or(0, |v| v.span().start);

        let group_off = at(&spans.group);
        if let Err(e) = check_group_name(&lf.group) {
            return Err(invalid(group_off, Some("group".into()), e.reason()));
        }
        if let Some(d) = lf.duration_s {
            if !(d.is_finite() && d > 0.0) {
                return Err(invalid(
                    at(&spans.duration_s),
                    Some("duration_s".into()),
                    format!("{d} is not a positive number of seconds"),
                ));
            }
        }
        if !(lf.startup_timeout_s.is_finite() && lf.startup_timeout_s > 0.0) {
            return Err(invalid(
                at(&spans.startup_timeout_s),
                Some("startup_timeout_s".into()),
                "must be a positive number of seconds".into(),
            ));
        }
        if lf.members.is_empty() {
            return Err(invalid(
                0,
                Some("member".into()),
                "the group has no [[member]]".into(),
            ));
        }
        for (i, m) in lf.members.iter_mut().enumerate() {
            if m.command.is_empty() {
                continue;
            }
            if !m.binary.is_empty() || !m.args.is_empty() {
                return Err(invalid(
                    member_key_offset(src, i, "command"),
                    Some("command".into()),
                    format!(
                        "member `{}`: give either `command` or `binary` and `args`, not both",
                        m.name.0
                    ),
                ));
            }
            let mut words = std::mem::take(&mut m.command).into_iter();
            m.binary = words.next().unwrap_or_default();
            m.args = words.collect();
        }
        for (i, m) in lf.members.iter().enumerate() {
            let off = member_offset(src, i);
            if lf.members[..i].iter().any(|o| o.name == m.name) {
                return Err(invalid(
                    off,
                    Some("name".into()),
                    format!("member name `{}` is used twice", m.name.0),
                ));
            }
            if m.binary.trim().is_empty() {
                return Err(invalid(
                    off,
                    Some("binary".into()),
                    "is empty (give `binary`, or `command` with at least one word)".into(),
                ));
            }
            if m.pacing_stall_ms
                .is_some_and(|ms| ms == 0 || ms > MAX_PACING_STALL_MS)
            {
                return Err(invalid(
                    member_key_offset(src, i, "pacing_stall_ms"),
                    Some("pacing_stall_ms".into()),
                    format!(
                        "member `{}`: must be 1 to {MAX_PACING_STALL_MS} ms",
                        m.name.0
                    ),
                ));
            }
            if let Some(w) = m.wait.filter(|w| {
                [w.spin_us, w.yield_us, w.nap_us]
                    .iter()
                    .flatten()
                    .any(|us| *us > MAX_WAIT_US)
            }) {
                return Err(invalid(
                    member_key_offset(src, i, "wait"),
                    Some("wait".into()),
                    format!(
                        "member `{}`: each phase is at most {MAX_WAIT_US} µs (got {w:?})",
                        m.name.0
                    ),
                ));
            }
            if m.stall_ms.is_some_and(|s| s < MIN_STALL_MS) {
                return Err(invalid(
                    off,
                    Some("stall_ms".into()),
                    format!(
                        "member `{}`: {} ms is under two heartbeat periods ({MIN_STALL_MS} ms)",
                        m.name.0,
                        m.stall_ms.unwrap_or_default()
                    ),
                ));
            }
            for dep in &m.after {
                if !lf.members.iter().any(|o| &o.name == dep) {
                    return Err(invalid(
                        off,
                        Some("after".into()),
                        format!(
                            "member `{}` waits for `{}`, which is not in the file",
                            m.name.0, dep.0
                        ),
                    ));
                }
                if dep == &m.name {
                    return Err(invalid(
                        off,
                        Some("after".into()),
                        "a member cannot wait for itself".into(),
                    ));
                }
            }
        }
        if lf.start_order().is_none() {
            return Err(invalid(
                0,
                Some("after".into()),
                "the `after` dependencies form a cycle".into(),
            ));
        }
        Ok(lf)
    }

    /// Member indices in start order: dependencies first, file order among equals. `None` on a
    /// cycle.
    pub fn start_order(&self) -> Option<Vec<usize>> {
        let n = self.members.len();
        let mut done = vec![false; n];
        let mut order = Vec::with_capacity(n);
        while order.len() < n {
            let next = (0..n).find(|&i| {
                !done[i]
                    && self.members[i].after.iter().all(|d| {
                        self.members
                            .iter()
                            .position(|m| &m.name == d)
                            .is_some_and(|j| done[j])
                    })
            })?;
            done[next] = true;
            order.push(next);
        }
        Some(order)
    }

    /// Resolves every member's binary, or names the first missing one.
    pub fn resolve_binaries(&self) -> Result<Vec<PathBuf>, LaunchError> {
        let base = self.base_dir();
        self.members
            .iter()
            .map(|m| {
                let named = if m.binary.contains('/') {
                    resolve_path(&base, Path::new(&m.binary))
                        .display()
                        .to_string()
                } else {
                    m.binary.clone()
                };
                resolve_binary(&named).map_err(|searched| LaunchError::MissingBinary {
                    file: self.path.clone(),
                    member: m.name.0.clone(),
                    binary: m.binary.clone(),
                    searched,
                })
            })
            .collect()
    }

    /// The folder that relative paths in the file resolve against (a binary's path, and the
    /// paths in members' arguments, which each member resolves through
    /// [`crate::MemberEnv::resolve`]): the file's own folder, absolute; the working directory
    /// for a file given as text ([`LaunchFile::parse`] with a path that names no file).
    pub fn base_dir(&self) -> PathBuf {
        let own = base_dir_of(&self.path);
        match &self.base_dir {
            Some(b) => resolve_path(&own, b),
            None => own,
        }
    }

    /// The member named `name`.
    pub fn member(&self, name: &str) -> Option<&MemberSpec> {
        self.members.iter().find(|m| m.name.0 == name)
    }

    /// The member named `name`, to change before a run.
    pub fn member_mut(&mut self, name: &str) -> Option<&mut MemberSpec> {
        self.members.iter_mut().find(|m| m.name.0 == name)
    }

    /// Adds `member` after the others; a name the file already has is an error.
    pub fn add_member(&mut self, member: MemberSpec) -> Result<(), String> {
        if self.member(&member.name.0).is_some() {
            return Err(format!("the file already has a member `{}`", member.name.0));
        }
        self.members.push(member);
        Ok(())
    }

    /// Removes the member named `name`, and its name from the others' `after`.
    pub fn remove_member(&mut self, name: &str) -> Option<MemberSpec> {
        let i = self.members.iter().position(|m| m.name.0 == name)?;
        let m = self.members.remove(i);
        for other in &mut self.members {
            other.after.retain(|a| a.0 != name);
        }
        Some(m)
    }

    /// The file as TOML text that [`LaunchFile::parse`] reads back to an equal file, with
    /// `base_dir` set to this file's folder, so that its relative paths keep their meaning
    /// wherever the text is written.
    pub fn to_toml(&self) -> String {
        let mut f = self.clone();
        f.base_dir = Some(self.base_dir());
        // A launch file is plain tables and arrays: serialising one cannot fail.
        toml::to_string(&f).unwrap_or_default()
    }

    /// Writes [`LaunchFile::to_toml`] to `path` and makes `path` the file's path: code that
    /// starts from a shipped launch file, changes keys through this API and hands the file to
    /// `cb launch`.
    pub fn write(&mut self, path: &Path) -> Result<(), LaunchError> {
        std::fs::write(path, self.to_toml()).map_err(|source| LaunchError::Io {
            file: path.to_path_buf(),
            source,
        })?;
        // What the written text says, so this value stays what `load(path)` gives.
        self.base_dir = Some(self.base_dir());
        self.path = path.to_path_buf();
        Ok(())
    }
}

/// The folder relative paths of the launch file at `path` resolve against (see
/// [`LaunchFile::base_dir`]).
pub fn base_dir_of(path: &Path) -> PathBuf {
    let cwd = || std::env::current_dir().unwrap_or_else(|_| PathBuf::from("/"));
    if !path.is_file() {
        return cwd();
    }
    std::path::absolute(path)
        .ok()
        .and_then(|p| p.parent().map(Path::to_path_buf))
        .unwrap_or_else(cwd)
}

/// `p` resolved against `base`: an absolute path as it is, a relative one joined to `base`.
pub fn resolve_path(base: &Path, p: &Path) -> PathBuf {
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        base.join(p)
    }
}

/// Finds `binary`: a path if it contains `/`; else beside the running executable (and its
/// parent, for test binaries in `target/*/deps`), then on `PATH`. On failure returns where it
/// looked.
pub fn resolve_binary(binary: &str) -> Result<PathBuf, String> {
    let is_exec = |p: &Path| p.is_file();
    if binary.contains('/') {
        let p = PathBuf::from(binary);
        return if is_exec(&p) {
            Ok(p)
        } else {
            Err(format!("`{}`", p.display()))
        };
    }
    let mut dirs = Vec::new();
    if let Ok(exe) = std::env::current_exe() {
        if let Some(d) = exe.parent() {
            dirs.push(d.to_path_buf());
            if let Some(pp) = d.parent() {
                dirs.push(pp.to_path_buf());
            }
        }
    }
    if let Some(path) = std::env::var_os("PATH") {
        dirs.extend(std::env::split_paths(&path));
    }
    for d in &dirs {
        let c = d.join(binary);
        if is_exec(&c) {
            return Ok(c);
        }
    }
    Err(format!(
        "the directory of `cb` and PATH ({} places)",
        dirs.len()
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"
group = "g1"
mode = "lockstep"

[[member]]
name = "a"
binary = "cb-ticker"
clock_master = true
after = ["b"]

[[member]]
name = "b"
binary = "cb-echo"
restart = "on-failure"
restart_limit = 2
rt_priority = 50
"#;

    fn err(src: &str) -> String {
        LaunchFile::parse(src, Path::new("x.toml"))
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn a_good_file_parses_and_orders_dependencies_first() {
        let lf = LaunchFile::parse(GOOD, Path::new("x.toml")).unwrap();
        assert_eq!(lf.mode, Mode::Lockstep);
        assert_eq!(lf.members[1].restart, RestartPolicy::OnFailure);
        assert_eq!(lf.members[1].rt_priority, Some(Priority(50)));
        assert_eq!(lf.start_order().unwrap(), vec![1, 0]);
    }

    #[test]
    fn a_command_key_is_the_binary_and_its_arguments() {
        let src = GOOD.replace(
            "binary = \"cb-ticker\"",
            "command = [\"python3\", \"-m\", \"cb.rule\", \"--trials\", \"3\"]",
        );
        let lf = LaunchFile::parse(&src, Path::new("x.toml")).unwrap();
        let a = lf.member("a").unwrap();
        assert_eq!(a.binary, "python3");
        assert_eq!(a.args, ["-m", "cb.rule", "--trials", "3"]);
        assert!(a.command.is_empty());
        // Written back, it reads as the same member.
        let again = LaunchFile::parse(&lf.to_toml(), Path::new("y.toml")).unwrap();
        assert_eq!(again.member("a"), lf.member("a"));
        // Both forms in one member, or an empty command, are refused at their line.
        let both = GOOD.replace(
            "binary = \"cb-ticker\"",
            "binary = \"cb-ticker\"\ncommand = [\"python3\"]",
        );
        let e = err(&both);
        assert!(
            e.contains("field `command`") && e.contains("not both"),
            "{e}"
        );
        assert!(e.starts_with("x.toml:8:"), "{e}");
        let empty = GOOD.replace("binary = \"cb-ticker\"", "command = []");
        assert!(
            err(&empty).contains("field `binary`: is empty"),
            "{}",
            err(&empty)
        );
    }

    #[test]
    fn an_unknown_key_names_file_line_and_field() {
        let src = GOOD.replace("restart_limit = 2", "restart_limt = 2");
        let e = err(&src);
        assert!(e.starts_with("x.toml:15:"), "{e}");
        assert!(e.contains("restart_limt"), "{e}");
    }

    #[test]
    fn the_lockstep_tuning_keys_are_checked_and_reach_the_member_as_its_environment() {
        let src = GOOD.replace(
            "restart_limit = 2",
            "restart_limit = 2\npacing_stall_ms = 800\nwait = { spin_us = 5, nap_us = 100 }",
        );
        let lf = LaunchFile::parse(&src, Path::new("x.toml")).unwrap();
        let b = lf.member("b").unwrap();
        assert_eq!(b.pacing_stall_ms, Some(800));
        assert_eq!(
            b.wait.unwrap().env(),
            vec![
                ("CB_WAIT_SPIN_US", "5".to_string()),
                ("CB_WAIT_NAP_US", "100".to_string())
            ]
        );
        assert_eq!(
            LaunchFile::parse(&lf.to_toml(), Path::new("y.toml"))
                .unwrap()
                .member("b"),
            Some(b)
        );
        let e = err(&GOOD.replace(
            "restart_limit = 2",
            "restart_limit = 2\npacing_stall_ms = 0",
        ));
        assert!(
            e.starts_with("x.toml:16:") && e.contains("field `pacing_stall_ms`"),
            "{e}"
        );
        let e = err(&GOOD.replace(
            "restart_limit = 2",
            "restart_limit = 2\nwait = { spin = 5 }",
        ));
        assert!(e.starts_with("x.toml:16:") && e.contains("spin"), "{e}");
    }

    #[test]
    fn a_bad_top_level_value_is_located_by_the_parser_not_by_a_comment_naming_its_key() {
        let src = format!("# duration_s = 20 would be a short run\n{GOOD}").replacen(
            "mode = \"lockstep\"",
            "mode = \"lockstep\"\nduration_s = -1.0",
            1,
        );
        let e = err(&src);
        // Line 1 is the comment; the value stands on line 5.
        assert!(e.starts_with("x.toml:5:"), "{e}");
        assert!(e.contains("field `duration_s`"), "{e}");
    }

    #[test]
    fn a_bad_value_names_the_field() {
        let e = err(&GOOD.replace("rt_priority = 50", "rt_priority = 150"));
        assert!(
            e.contains("x.toml:16:") && e.contains("field `rt_priority`"),
            "{e}"
        );
        let e = err(&GOOD.replace("\"lockstep\"", "\"fast\""));
        assert!(e.contains("x.toml:3:") && e.contains("field `mode`"), "{e}");
        let e = err(&GOOD.replace("restart = \"on-failure\"", "restart = \"always\""));
        assert!(e.contains("field `restart`"), "{e}");
    }

    #[test]
    fn semantic_errors_are_caught() {
        assert!(err(&GOOD.replace("after = [\"b\"]", "after = [\"zz\"]")).contains("`zz`"));
        let dup = format!("{GOOD}\n[[member]]\nname = \"a\"\nbinary = \"x\"\n");
        assert!(err(&dup).contains("used twice"), "{}", err(&dup));
        let cyc = GOOD.replace("rt_priority = 50", "rt_priority = 50\nafter = [\"a\"]");
        assert!(err(&cyc).contains("cycle"));
        assert!(err("group = \"g\"\nmode = \"realtime\"\nmember = []\n").contains("no [[member]]"));
        assert!(err(&GOOD.replace("group = \"g1\"", "group = \"a/b\"")).contains("field `group`"));
    }

    #[test]
    fn a_missing_binary_is_named() {
        let src = GOOD.replace("cb-ticker", "no-such-binary-xyz");
        let lf = LaunchFile::parse(&src, Path::new("x.toml")).unwrap();
        let e = lf.resolve_binaries().unwrap_err().to_string();
        assert!(
            e.contains("no-such-binary-xyz") && e.contains("member `a`"),
            "{e}"
        );
    }

    #[test]
    fn every_shipped_launch_file_survives_the_round_trip_through_the_api() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/launch");
        let mut n = 0;
        for e in std::fs::read_dir(&dir).unwrap() {
            let p = e.unwrap().path();
            let lf = LaunchFile::load(&p).unwrap();
            let back = LaunchFile::parse(&lf.to_toml(), Path::new("<written>")).unwrap();
            assert_eq!(back.members, lf.members, "{}", p.display());
            assert_eq!(
                (back.group.as_str(), back.mode),
                (lf.group.as_str(), lf.mode)
            );
            // Written anywhere, its relative paths still resolve where the shipped file's do.
            assert_eq!(back.base_dir(), lf.base_dir(), "{}", p.display());
            n += 1;
        }
        assert!(n >= 8, "{n} launch files");
    }

    #[test]
    fn a_member_is_changed_and_removed_through_the_api() {
        let mut lf = LaunchFile::parse(GOOD, Path::new("<x>")).unwrap();
        let b = lf.member_mut("b").unwrap();
        b.set_arg("--x", "1");
        b.set_arg("--x", "2");
        b.set_arg("--y", "3");
        assert_eq!(lf.member("b").unwrap().args, ["--x", "2", "--y", "3"]);
        assert!(lf.remove_member("b").is_some());
        assert!(lf.member("b").is_none());
        assert!(lf
            .members
            .iter()
            .all(|m| m.after.iter().all(|a| a.0 != "b")));
        assert!(lf.remove_member("b").is_none());
    }
}

#[cfg(test)]
mod fuzz {
    use super::*;
    use proptest::prelude::*;

    /// A launch file with every kind of key (members, dependencies, policies).
    const SEED: &str = include_str!("../../assets/launch/stepping.toml");

    proptest! {
        #![proptest_config(ProptestConfig {
            rng_seed: proptest::test_runner::RngSeed::Fixed(crate::fuzz::seed()),
            cases: crate::fuzz::cases(10_000),
            failure_persistence: None,
            ..ProptestConfig::default()
        })]

        #[test]
        fn a_mangled_launch_file_is_an_error_with_a_position_never_a_panic(
            edits in prop::collection::vec((any::<usize>(), 0u8..6, any::<u8>()), 1..10)
        ) {
            let bytes = crate::fuzz::mutate(SEED.as_bytes(), &edits);
            let src = String::from_utf8_lossy(&bytes);
            match LaunchFile::parse(&src, Path::new("f.toml")) {
                Ok(lf) => prop_assert!(!lf.members.is_empty()),
                Err(LaunchError::Invalid { line, column, .. }) => {
                    prop_assert!(line >= 1 && line <= src.lines().count() + 1, "line {line}");
                    prop_assert!(column >= 1);
                }
                Err(e) => prop_assert!(false, "unexpected error kind: {e}"),
            }
        }
    }
}
