//! What a member process learns from its supervisor, and the heartbeat it sends back.
//!
//! The supervisor starts each member with these environment variables; a member run by hand
//! may set them itself or take the defaults (group `default`, mode `realtime`). An application
//! adds its own variables ([`crate::supervisor::RunOptions::env`]).
//!
//! | variable | meaning |
//! |---|---|
//! | `CB_GROUP` | group name |
//! | `CB_MEMBER` | this member's name in the launch file |
//! | `CB_MODE` | `realtime` or `lockstep` |
//! | `CB_IOX_PREFIX` | iceoryx2 file prefix of the group's run ([`crate::domain`]) |
//! | `CB_IOX_ROOT` | iceoryx2 root directory of the group's run, in the private state directory |
//! | `CB_DURATION_S` | run length, s of robot time (the clock master stops after it) |
//! | `CB_RT_PRIORITY` | SCHED_FIFO priority for the member's hard loop (realtime mode only) |
//! | `CB_CPU` | CPU to pin the hard loop to |
//! | `CB_OUT` | the run folder, where members may write reports |
//! | `CB_LAUNCH` | absolute path of the launch file the group was started from |
//! | `CB_BASE_DIR` | the folder relative paths in a member's arguments resolve against ([`MemberEnv::resolve`]): the launch file's, or its `base_dir` |
//! | `CB_SEED` | the group seed every member derives its seeds from ([`crate::seed`]) |
//! | `CB_VERBOSE` | `1` when the run is verbose (`cb launch --verbose`) |
//! | `CB_RESTART` | how many times the supervisor restarted this member (0: first start) |
//! | `CB_CONTRACT` | the fingerprint of the shared-memory contract the group's binaries were built with ([`crate::contract`]); a member in another language checks its own tables against it |
//! | `CB_ERROR_FILE` | where the member writes the error it exits with ([`reporting_errors`]), so the supervisor names it |

use crate::clock::monotonic_ns;
use crate::domain::Domain;
use crate::ipc::{GroupContext, IpcError, Publisher};
use crate::launch::Mode;
use crate::rt::RtRequest;
use cb_shm_types::{encode_name, Heartbeat};
use std::path::PathBuf;

/// A member's view of its group, read from the environment (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct MemberEnv {
    /// Group name.
    pub group: String,
    /// Member name.
    pub member: String,
    /// Timing mode.
    pub mode: Mode,
    /// The group's iceoryx2 domain: given by the supervisor, else found through the group's
    /// state file (a member started by hand beside a running group); `None` when neither
    /// names one (the in-process runner, which needs none).
    pub domain: Option<Domain>,
    /// Run length, s of robot time; `None` runs until stopped.
    pub duration_s: Option<f64>,
    /// Real-time request for the hard loop.
    pub rt: RtRequest,
    /// Run folder.
    pub out: Option<PathBuf>,
    /// The group seed ([`crate::seed`]).
    pub seed: u64,
    /// Restarts of this member by its supervisor before this start (0: the first start).
    pub restart: u32,
    /// The folder relative paths in the member's arguments resolve against: the launch file's
    /// ([`crate::launch::LaunchFile::base_dir`]), else the working directory.
    pub base_dir: PathBuf,
}

impl MemberEnv {
    /// The environment of `member` of `group` in `mode` with every other value at its
    /// default (what a member run by hand without variables gets; the in-process runner
    /// starts from it).
    pub fn new(group: &str, member: &str, mode: Mode) -> Self {
        Self {
            group: group.into(),
            member: member.into(),
            mode,
            domain: None,
            duration_s: None,
            rt: RtRequest::default(),
            out: None,
            seed: crate::seed::DEFAULT_GROUP_SEED,
            restart: 0,
            base_dir: std::env::current_dir().unwrap_or_else(|_| PathBuf::from("/")),
        }
    }

    /// A path named in the member's arguments, resolved against [`MemberEnv::base_dir`].
    pub fn resolve(&self, p: &std::path::Path) -> PathBuf {
        crate::launch::resolve_path(&self.base_dir, p)
    }

    /// Reads the environment; `default_member` names the member when `CB_MEMBER` is unset.
    /// Malformed values are errors naming the variable.
    pub fn from_env(default_member: &str) -> Result<Self, String> {
        let var = |k: &str| std::env::var(k).ok().filter(|v| !v.is_empty());
        let group = var("CB_GROUP").unwrap_or_else(|| "default".into());
        let member = var("CB_MEMBER").unwrap_or_else(|| default_member.into());
        let mode = match var("CB_MODE").as_deref() {
            None => Mode::Realtime,
            Some(m) => m.parse().map_err(|e| format!("CB_MODE: {e}"))?,
        };
        let domain = Domain::for_member(&group).ok();
        let duration_s = match var("CB_DURATION_S") {
            None => None,
            Some(s) => Some(
                s.parse::<f64>()
                    .ok()
                    .filter(|d| d.is_finite() && *d > 0.0)
                    .ok_or_else(|| {
                        format!("CB_DURATION_S: `{s}` is not a positive number of seconds")
                    })?,
            ),
        };
        let priority = match var("CB_RT_PRIORITY") {
            None => None,
            Some(s) => Some(
                s.parse::<u8>()
                    .ok()
                    .filter(|p| (1..=99).contains(p))
                    .ok_or_else(|| format!("CB_RT_PRIORITY: `{s}` is not in 1..=99"))?,
            ),
        };
        let cpu = match var("CB_CPU") {
            None => None,
            Some(s) => Some(
                s.parse::<usize>()
                    .map_err(|_| format!("CB_CPU: `{s}` is not a CPU index"))?,
            ),
        };
        let seed = match var("CB_SEED") {
            None => crate::seed::DEFAULT_GROUP_SEED,
            Some(s) => s
                .parse::<u64>()
                .map_err(|_| format!("CB_SEED: `{s}` is not a whole number"))?,
        };
        let restart = match var("CB_RESTART") {
            None => 0,
            Some(s) => s
                .parse::<u32>()
                .map_err(|_| format!("CB_RESTART: `{s}` is not a whole number"))?,
        };
        Ok(Self {
            restart,
            group,
            member,
            mode,
            domain,
            duration_s,
            rt: RtRequest {
                // Lockstep is a simulation run as fast as the cores allow: its members spin and
                // yield, and under SCHED_FIFO they would starve every normal process (the
                // logger, the learner) on a small machine. Priorities apply in realtime only.
                priority: if mode == Mode::Realtime {
                    priority
                } else {
                    None
                },
                cpu,
                lock_memory: priority.is_some(),
            },
            out: var("CB_OUT").map(PathBuf::from),
            seed,
            base_dir: match (var("CB_BASE_DIR"), var("CB_LAUNCH")) {
                (Some(d), _) => PathBuf::from(d),
                (None, Some(l)) => crate::launch::base_dir_of(std::path::Path::new(&l)),
                (None, None) => std::env::current_dir().unwrap_or_else(|_| PathBuf::from("/")),
            },
        })
    }

    /// The group's domain, or the error that says why there is none.
    pub fn domain(&self) -> Result<&Domain, IpcError> {
        self.domain.as_ref().ok_or_else(|| IpcError::NoDomain {
            group: self.group.clone(),
            why: Domain::for_member(&self.group)
                .err()
                .map_or_else(String::new, |e| e.to_string()),
        })
    }

    /// Joins the group as this member, in its domain, within [`MEMBER_OPEN_DEADLINE`]: a
    /// member whose shared memory does not open in time writes that to its error file and
    /// exits ([`crate::deadline`]), so `cb launch` names it rather than waiting.
    pub fn connect(&self) -> Result<GroupContext, IpcError> {
        let domain = self.domain()?;
        let deadline = crate::deadline::OpenDeadline::arm(
            MEMBER_OPEN_DEADLINE,
            format!(
                "member `{}`: group `{}`'s shared memory",
                self.member, self.group
            ),
            String::new,
        );
        let ctx = GroupContext::new(&self.group, &self.member, domain);
        deadline.disarm();
        ctx
    }
}

/// How long a member's join of its group may take before it gives up (5 s; chosen here: a
/// healthy join takes milliseconds, and the launch's startup timeout is longer).
pub const MEMBER_OPEN_DEADLINE: std::time::Duration = std::time::Duration::from_secs(5);

/// The environment variable naming a member's error file.
pub const ERROR_FILE_ENV: &str = "CB_ERROR_FILE";

/// Runs a member's `main` body; an error it returns is also written (its chain of causes on one
/// line) to the file `CB_ERROR_FILE` names, in the supervisor's private state directory, so
/// that `cb launch` says why a member did not come up or died instead of only its exit code.
/// Without the variable (a member run by hand) it only returns the error.
pub fn reporting_errors<E: std::fmt::Display>(
    body: impl FnOnce() -> Result<(), E>,
) -> Result<(), E> {
    let r = body();
    if let Err(e) = &r {
        record_error(&format!("{e:#}"));
    }
    r
}

/// Writes `message` to the member's error file, if it has one (best effort: a member that
/// cannot write it still exits with its error on stderr).
pub fn record_error(message: &str) {
    let Some(p) = std::env::var_os(ERROR_FILE_ENV).map(PathBuf::from) else {
        return;
    };
    if let (Some(dir), Some(name)) = (p.parent(), p.file_name().and_then(|n| n.to_str())) {
        let _ = crate::state_dir::write_file(dir, name, message.as_bytes());
    }
}

/// Sends a [`Heartbeat`] at most every `interval_ns`; cheap to call every cycle.
pub struct Heartbeater {
    publisher: Publisher<Heartbeat>,
    beat: Heartbeat,
    interval_ns: u64,
    next_ns: u64,
}

/// Heartbeat period, ns (50 Hz; chosen here: a stall of a hard member is seen within its
/// `stall_ms` of 300 ms by default, at about 1 µs of publishing per 20 ms).
pub const HEARTBEAT_INTERVAL_NS: u64 = 20_000_000;

impl Heartbeater {
    /// A heartbeat publisher for `member` of the group behind `ctx`.
    pub fn new(ctx: &GroupContext) -> Result<Self, IpcError> {
        let mut beat = Heartbeat::default();
        beat.member = encode_name(ctx.member());
        beat.pid = std::process::id();
        Ok(Self {
            publisher: ctx.publisher()?,
            beat,
            interval_ns: HEARTBEAT_INTERVAL_NS,
            next_ns: 0,
        })
    }

    /// Sends a beat if the interval has passed (or `force`). Never allocates.
    #[inline]
    pub fn beat(&mut self, state: u32, progress: u64, force: bool) -> Result<(), IpcError> {
        let now = monotonic_ns();
        if force || now >= self.next_ns {
            self.next_ns = now + self.interval_ns;
            self.beat.state = state;
            self.beat.progress = progress;
            self.publisher.publish(self.beat, progress)?;
        }
        Ok(())
    }
}
