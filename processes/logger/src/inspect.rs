//! Reading a log back: `cb log info` (topics, counts, time range, losses) and `cb log recover`
//! (rewrite an unfinished file — a logger killed with SIGKILL, a full disk — into a valid,
//! indexed one).

use crate::sink::LOSS_METADATA;
use mcap::read::{ChunkFlattener, Options};
use mcap::records::Record;
use mcap::{Attachment, Writer};
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

/// Errors reading or recovering a log.
#[derive(Debug, thiserror::Error)]
pub enum InspectError {
    /// The file cannot be read.
    #[error("cannot read {path}: {source}")]
    Read {
        /// Path.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// Not an MCAP file (no magic at its start).
    #[error("{0}: not an MCAP file")]
    NotMcap(PathBuf),
    /// The output cannot be written.
    #[error("writing {path}: {source}")]
    Write {
        /// Path.
        path: PathBuf,
        /// Cause.
        source: mcap::McapError,
    },
    /// Refusing to overwrite.
    #[error("{0} exists: give another output path")]
    Exists(PathBuf),
}

/// One channel of a log.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct TopicInfo {
    /// Schema name (`cb.X.vN`, `foxglove.FrameTransform`, ...).
    pub schema: String,
    /// Message encoding.
    pub encoding: String,
    /// Messages found.
    pub messages: u64,
    /// Samples the logger counted as lost (from the last `cb.loss` record), when recorded.
    pub missed: Option<u64>,
    /// First and last log time, ns since the Unix epoch.
    pub first_ns: u64,
    /// Last log time.
    pub last_ns: u64,
}

/// What `cb log info` reports.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct FileInfo {
    /// Path read.
    pub path: String,
    /// Whether the file ends properly (footer and end magic): `false` after a crash.
    pub finished: bool,
    /// Where reading stopped early, if it did (a truncated or damaged tail).
    pub stopped_at: Option<String>,
    /// Messages in all.
    pub messages: u64,
    /// First log time, ns since the Unix epoch.
    pub start_ns: u64,
    /// Last log time.
    pub end_ns: u64,
    /// Per topic.
    pub topics: BTreeMap<String, TopicInfo>,
    /// Samples lost in all (sum over topics of the recorded counts).
    pub missed: u64,
    /// Attachment names.
    pub attachments: Vec<String>,
    /// Metadata records (the last of each name).
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
}

fn read_all(path: &Path) -> Result<Vec<u8>, InspectError> {
    let buf = std::fs::read(path).map_err(|source| InspectError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    if !buf.starts_with(mcap::MAGIC) {
        return Err(InspectError::NotMcap(path.to_path_buf()));
    }
    Ok(buf)
}

/// Reads `path` from start to end (tolerating a missing end) and reports what it holds.
pub fn info(path: &Path) -> Result<FileInfo, InspectError> {
    let buf = read_all(path)?;
    let mut out = FileInfo {
        path: path.display().to_string(),
        start_ns: u64::MAX,
        ..Default::default()
    };
    let mut schemas: HashMap<u16, String> = HashMap::new();
    let mut channels: HashMap<u16, String> = HashMap::new();
    let reader =
        ChunkFlattener::new_with_options(&buf, Options::IgnoreEndMagic.into()).map_err(|e| {
            InspectError::Read {
                path: path.to_path_buf(),
                source: std::io::Error::other(e),
            }
        })?;
    for rec in reader {
        let rec = match rec {
            Ok(r) => r,
            Err(e) => {
                out.stopped_at = Some(e.to_string());
                break;
            }
        };
        match rec {
            Record::Schema { header, .. } => {
                schemas.insert(header.id, header.name.clone());
            }
            // A channel record comes again in the summary section: count it once.
            Record::Channel(c) if !channels.contains_key(&c.id) => {
                channels.insert(c.id, c.topic.clone());
                let t = out.topics.entry(c.topic).or_default();
                t.schema = schemas.get(&c.schema_id).cloned().unwrap_or_default();
                t.encoding = c.message_encoding;
                t.first_ns = u64::MAX;
            }
            Record::Message { header, .. } => {
                out.messages += 1;
                out.start_ns = out.start_ns.min(header.log_time);
                out.end_ns = out.end_ns.max(header.log_time);
                if let Some(t) = channels
                    .get(&header.channel_id)
                    .and_then(|n| out.topics.get_mut(n))
                {
                    t.messages += 1;
                    t.first_ns = t.first_ns.min(header.log_time);
                    t.last_ns = t.last_ns.max(header.log_time);
                }
            }
            Record::Attachment { header, .. } => out.attachments.push(header.name),
            Record::Metadata(m) => {
                out.metadata.insert(m.name.clone(), m.metadata);
            }
            Record::Footer(_) => out.finished = true,
            _ => {}
        }
    }
    if out.start_ns == u64::MAX {
        out.start_ns = 0;
    }
    if let Some(loss) = out.metadata.get(LOSS_METADATA) {
        for (topic, t) in out.topics.iter_mut() {
            t.missed = loss
                .get(&format!("{topic}.missed"))
                .and_then(|v| v.parse().ok());
            out.missed += t.missed.unwrap_or(0);
        }
    }
    for t in out.topics.values_mut() {
        if t.messages == 0 {
            t.first_ns = 0;
        }
    }
    Ok(out)
}

/// What `cb log recover` kept.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct RecoverReport {
    /// Messages written to the output.
    pub messages: u64,
    /// Channels.
    pub channels: u64,
    /// Attachments.
    pub attachments: u64,
    /// Metadata records.
    pub metadata: u64,
    /// Why reading the input stopped before its end, if it did.
    pub stopped_at: Option<String>,
}

/// Rewrites `input` — finished or not — into `output`, a valid MCAP file with a summary and
/// indexes, keeping every record up to the first one that cannot be read (an unclosed chunk
/// of a killed logger is lost; every closed one is kept).
pub fn recover(input: &Path, output: &Path) -> Result<RecoverReport, InspectError> {
    if output.exists() {
        return Err(InspectError::Exists(output.to_path_buf()));
    }
    let buf = read_all(input)?;
    let werr = |source| InspectError::Write {
        path: output.to_path_buf(),
        source,
    };
    let file = std::fs::File::create(output).map_err(|source| InspectError::Read {
        path: output.to_path_buf(),
        source,
    })?;
    let mut w = mcap::WriteOptions::new()
        .profile("")
        .compression(Some(mcap::Compression::Zstd))
        .compression_threads(0)
        .create(std::io::BufWriter::new(file))
        .map_err(werr)?;
    let mut report = RecoverReport::default();
    let reader =
        ChunkFlattener::new_with_options(&buf, Options::IgnoreEndMagic.into()).map_err(werr)?;
    for rec in reader {
        let rec = match rec {
            Ok(r) => r,
            Err(e) => {
                report.stopped_at = Some(e.to_string());
                break;
            }
        };
        copy_record(&mut w, rec, &mut report).map_err(werr)?;
    }
    let mut inner = {
        w.finish().map_err(werr)?;
        w.into_inner()
    };
    use std::io::Write;
    inner.flush().map_err(|e| werr(e.into()))?;
    Ok(report)
}

fn copy_record<W: std::io::Write + std::io::Seek>(
    w: &mut Writer<W>,
    rec: Record<'_>,
    report: &mut RecoverReport,
) -> Result<(), mcap::McapError> {
    match rec {
        Record::Schema { header, data } => {
            w.add_schema_with_id(header.id, &header.name, &header.encoding, &data)?;
        }
        Record::Channel(c) => {
            w.add_channel_with_id(
                c.id,
                c.schema_id,
                &c.topic,
                &c.message_encoding,
                &c.metadata,
            )?;
            report.channels += 1;
        }
        Record::Message { header, data } => {
            w.write_to_known_channel(&header, &data)?;
            report.messages += 1;
        }
        Record::Attachment { header, data, .. } => {
            w.attach(&Attachment {
                log_time: header.log_time,
                create_time: header.create_time,
                name: header.name,
                media_type: header.media_type,
                data,
            })?;
            report.attachments += 1;
        }
        Record::Metadata(m) => {
            w.write_metadata(&m)?;
            report.metadata += 1;
        }
        _ => {}
    }
    Ok(())
}
