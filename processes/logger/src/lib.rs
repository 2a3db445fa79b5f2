//! `cb-logger`: records every topic of a process group into an MCAP file.
//!
//! * [`cdr`]: payload → ROS 2 CDR and `ros2msg` definitions (package `cb_msgs`), from the field
//!   tables of `cb-shm-types`: the default encoding.
//! * [`json`]: payload → JSON and JSON Schema, from the same tables.
//! * [`payload`]: a logged message back into its payload, whatever its encoding.
//! * [`foxglove`]: the robot description, link transforms and joint states in shapes
//!   Foxglove's 3D panel and ROS 2 tools understand.
//! * [`kinematics`]: forward kinematics of the URDF, for the link transforms.
//! * [`sink`]: the MCAP file (zstd chunks closed at least twice a second, loss counts).
//! * [`recorder`]: discovery of a group's services and draining of their subscriptions.
//! * [`inspect`]: `cb log info` and `cb log recover`.
//! * [`member`]: the `cb-logger` member's command line and the options it makes of them.
//!
//! [`record`] ties them together; the `cb-logger` binary (a launch-file member) and `cb log`
//! (attach to a running group) both call it.

#![deny(missing_docs)]

pub mod cdr;
pub mod foxglove;
pub mod inspect;
pub mod json;
pub mod kinematics;
pub mod member;
pub mod payload;
pub mod recorder;
pub mod sink;

pub use inspect::{info, recover, FileInfo, RecoverReport};
pub use member::LoggerArgs;
pub use recorder::{RecordError, Recorder};
pub use sink::{Encoding, McapSink, RunInfo, SinkOptions, TopicCount};

use cb_runtime::clock::{monotonic_ns, sleep_ns};
use cb_runtime::pacing::ProgressReporter;
use std::collections::BTreeMap;
use std::path::PathBuf;

/// The git revision this crate was built from (`build.rs`; `-dirty` with uncommitted changes):
/// the `git_revision` of every log's metadata.
pub const GIT_REVISION: &str = env!("CB_GIT_REVISION");

/// The robot model attached to every log unless another is given.
pub const DEFAULT_URDF: &str = include_str!("../../../assets/cb_biped.urdf");

/// How often subscriptions are drained, ns (chosen here: 1 ms keeps a 4096-sample buffer of a
/// 1 kHz topic far from full even at 20x lockstep speed).
pub const POLL_NS: u64 = 1_000_000;
/// How often the group is scanned for new services, ns (chosen here).
pub const RESCAN_NS: u64 = 1_000_000_000;

/// What [`record`] does.
#[derive(Debug, Clone)]
pub struct RecordOptions {
    /// Group to record.
    pub group: String,
    /// The group's iceoryx2 domain (`None`: the member was given none, an error at the start).
    pub domain: Option<cb_runtime::Domain>,
    /// iceoryx2 node name of the logger (unique in the group).
    pub member: String,
    /// Output file.
    pub out: PathBuf,
    /// Subscribe to every known topic at once instead of only to the services that exist
    /// (a launch-file member started before the others).
    pub subscribe_known: bool,
    /// Stop after this long, s of wall time (`None`: until asked to stop).
    pub duration_s: Option<f64>,
    /// File options.
    pub sink: SinkOptions,
    /// Metadata and attachments.
    pub run: RunInfo,
}

/// What a recording wrote.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct RecordReport {
    /// Output file.
    pub path: String,
    /// Samples written.
    pub messages: u64,
    /// Samples lost (seq gaps), all topics.
    pub missed: u64,
    /// Wall time recorded, s.
    pub seconds: f64,
    /// Per topic.
    pub topics: BTreeMap<String, TopicCount>,
    /// Services not logged (unknown payload types).
    pub foreign: Vec<String>,
    /// The error that ended the recording early, if any (data flushed before it is kept).
    pub error: Option<String>,
    /// After an error: how the file was sealed (every whole chunk kept, the file finished).
    pub sealed: Option<Result<inspect::SealReport, String>>,
}

/// `e` and its causes, `: `-separated (the OS error of a failed write is a cause of the MCAP
/// writer's error).
fn with_causes(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut src = e.source();
    while let Some(c) = src {
        let c_s = c.to_string();
        if !s.contains(&c_s) {
            s.push_str(": ");
            s.push_str(&c_s);
        }
        src = c.source();
    }
    s
}

/// Records until `stop()` returns true (it is first called once every subscription exists) or
/// the duration passes; `progress` is called about once
/// a second with the samples written so far. An error of the file (a full disk) ends the
/// recording with [`RecordReport::error`] set: the sink's reserve is freed and the file sealed
/// in place ([`inspect::seal`]), a finished file of every chunk written before the failure.
pub fn record(
    opts: &RecordOptions,
    stop: &mut dyn FnMut() -> bool,
    progress: &mut dyn FnMut(u64, &BTreeMap<String, TopicCount>),
) -> Result<RecordReport, RecordError> {
    let mut sink = McapSink::create(&opts.out, opts.sink.clone(), &opts.run)?;
    let domain = opts
        .domain
        .as_ref()
        .ok_or_else(|| cb_runtime::IpcError::NoDomain {
            group: opts.group.clone(),
            why: "the logger was given no iceoryx2 domain (CB_IOX_PREFIX, CB_IOX_ROOT)".into(),
        })?;
    let mut rec = Recorder::attach(&opts.group, &opts.member, domain)?;
    if opts.subscribe_known {
        rec.subscribe_known()?;
    }
    let t0 = monotonic_ns();
    let until = opts
        .duration_s
        .map(|d| t0 + (d * 1e9) as u64)
        .unwrap_or(u64::MAX);
    // Lockstep clock masters pace themselves by this (`cb_runtime::pacing`): it says which
    // tick every subscription had been drained past before the latest full poll.
    let mut pacing = ProgressReporter::new(rec.context())?;
    let mut next_scan = t0 + RESCAN_NS;
    let mut next_progress = t0 + 1_000_000_000;
    let mut error = None;
    loop {
        let now = monotonic_ns();
        // Everything published before this state is out of every subscription once the poll
        // below has gone round them all.
        let drained = rec.clock_tick();
        let step = rec
            .poll(&mut sink)
            .and_then(|_| sink.maybe_flush(now).map_err(RecordError::from));
        if let Err(e) = step {
            error = Some(e);
            break;
        }
        // A report that cannot be sent only costs pacing: the clock master gives this
        // recorder up after its stall limit; the recording goes on.
        let _ = pacing.report(drained);
        if now >= next_scan {
            next_scan = now + RESCAN_NS;
            rec.rescan()?;
        }
        if now >= next_progress {
            next_progress = now + 1_000_000_000;
            progress(sink.messages(), &sink.counts());
        }
        if stop() || now >= until {
            // A last drain: what was published up to now is in the file.
            if let Err(e) = rec.poll(&mut sink) {
                error = Some(e);
            }
            break;
        }
        sleep_ns(POLL_NS);
    }
    // Whatever ended the recording, no clock master waits for this recorder any more.
    let _ = pacing.finish();
    let seconds = (monotonic_ns() - t0) as f64 * 1e-9;
    let messages = sink.messages();
    let path = sink.path().display().to_string();
    let (topics, error) = match error {
        None => match sink.finish() {
            Ok(t) => (t, None),
            Err(e) => (BTreeMap::new(), Some(with_causes(&e))),
        },
        Some(e) => {
            let t = sink.counts();
            drop(sink);
            (t, Some(with_causes(&e)))
        }
    };
    let sealed = error.as_ref().map(|_| {
        sink::release_reserve(&opts.out);
        inspect::seal(&opts.out).map_err(|e| e.to_string())
    });
    Ok(RecordReport {
        path,
        messages,
        missed: topics.values().map(|t| t.missed).sum(),
        seconds,
        topics,
        foreign: rec.foreign().iter().cloned().collect(),
        error,
        sealed,
    })
}
