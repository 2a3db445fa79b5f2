//! What the logger takes as a member of a launch file: its command line, and the recording
//! options it makes of them and of its [`MemberEnv`].

use crate::{Encoding, RecordOptions, RunInfo, SinkOptions};
use cb_runtime::MemberEnv;
use std::path::PathBuf;

/// The logger's command line (`cb-logger`).
#[derive(Debug, Clone, clap::Parser)]
#[command(about = "Record every topic of a group into an MCAP file")]
pub struct LoggerArgs {
    /// Output file (default: `$CB_OUT/log.mcap`, else `<group>.mcap`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Stop after this many seconds of wall time.
    #[arg(long)]
    pub duration: Option<f64>,
    /// URDF to attach (default: the embedded assets/cb_biped.urdf).
    #[arg(long)]
    pub urdf: Option<PathBuf>,
    /// Close a chunk at least this often, ms.
    #[arg(long, default_value_t = 500)]
    pub flush_ms: u64,
    /// Leave out the robot description, transform and joint-state channels.
    #[arg(long)]
    pub no_foxglove: bool,
    /// Message encoding: `cdr` (ROS 2, with `ros2msg` schemas) or `json`.
    #[arg(long, default_value = "cdr")]
    pub encoding: Encoding,
    /// Write only every Nth tick of the 1 kHz topics (sensor, command, oscillator); the
    /// others are written whole. Loss is still counted on every sample.
    #[arg(long, default_value_t = 1)]
    pub decimate: u64,
}

/// The URDF to attach could not be read.
#[derive(Debug, thiserror::Error)]
#[error("reading {path}: {source}")]
pub struct UrdfError {
    /// The file.
    pub path: String,
    /// Why.
    pub source: std::io::Error,
}

impl LoggerArgs {
    /// The recording options of member `env`: its group, the file, what the file records of
    /// the run (mode, seed, the launch file and the URDF as attachments).
    pub fn options(&self, env: &MemberEnv) -> Result<RecordOptions, UrdfError> {
        // Paths in the arguments resolve against the launch file's folder.
        let out = self
            .out
            .as_deref()
            .map(|o| env.resolve(o))
            .unwrap_or_else(|| match &env.out {
                Some(dir) => dir.join("log.mcap"),
                None => PathBuf::from(format!("{}.mcap", env.group)),
            });
        let mut run = RunInfo {
            group: env.group.clone(),
            ..Default::default()
        };
        let decimate = self.decimate.max(1);
        for (k, v) in [
            ("git_revision", crate::GIT_REVISION.to_string()),
            ("mode", env.mode.to_string()),
            ("member", env.member.clone()),
            ("seed", env.seed.to_string()),
            ("decimate", decimate.to_string()),
            ("encoding", self.encoding.message_encoding().to_string()),
        ] {
            run.extra.insert(k.into(), v);
        }
        if let Ok(p) = std::env::var("CB_LAUNCH") {
            if let Ok(text) = std::fs::read_to_string(&p) {
                run.launch = Some((p, text));
            }
        }
        let urdf = self.urdf.as_deref().map(|u| env.resolve(u));
        run.urdf = Some(match &urdf {
            Some(p) => (
                p.display().to_string(),
                std::fs::read_to_string(p).map_err(|source| UrdfError {
                    path: p.display().to_string(),
                    source,
                })?,
            ),
            None => ("cb_biped.urdf".into(), crate::DEFAULT_URDF.into()),
        });
        Ok(RecordOptions {
            group: env.group.clone(),
            domain: env.domain.clone(),
            member: env.member.clone(),
            out,
            subscribe_known: true,
            duration_s: self.duration,
            sink: SinkOptions {
                flush_ns: self.flush_ms.clamp(10, 1000) * 1_000_000,
                foxglove: !self.no_foxglove,
                decimate,
                encoding: self.encoding,
                ..Default::default()
            },
            run,
        })
    }
}
