//! Reading a log back: `cb log info` (topics, counts, time range, losses) and `cb log recover`
//! (rewrite an unfinished file — a logger killed with SIGKILL, a full disk — into a valid,
//! indexed one).

use crate::sink::LOSS_METADATA;
use mcap::records::Record;
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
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
    /// The file's MCAP profile (`ros2` for a CDR log, empty for JSON).
    pub profile: String,
    /// The message encodings of its channels (`cdr`, `json`).
    pub encodings: std::collections::BTreeSet<String>,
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

/// Largest uncompressed size a chunk may claim, bytes (chosen here: 256 times the logger's own
/// chunks, and above any recorder's default; a mangled size field must not make a reader
/// allocate it).
pub const MAX_CHUNK_BYTES: u64 = 256 << 20;

/// MCAP record opcodes the framing check needs (MCAP spec, "Records").
const OP_FOOTER: u8 = 0x02;
const OP_CHUNK: u8 = 0x06;
const OP_DATA_END: u8 = 0x0F;

/// The opcode and length of the record whose header starts at byte `at` of an MCAP file, if
/// the whole header (1 + 8 bytes) is there.
fn record_header(buf: &[u8], at: usize) -> Option<(u8, u64)> {
    let h = buf.get(at..at.checked_add(9)?)?;
    let mut len = [0u8; 8];
    len.copy_from_slice(&h[1..]);
    Some((h[0], u64::from_le_bytes(len)))
}

/// What [`seal`] did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct SealReport {
    /// Bytes of whole records kept.
    pub kept_bytes: u64,
    /// Bytes cut off: a record cut short by the failed write, and any summary after it.
    pub dropped_bytes: u64,
    /// The file had its footer already; nothing changed.
    pub already_finished: bool,
}

/// Ends an unfinished MCAP file in place, so that every reader opens it: the file is cut
/// after its last whole record of the data section, and a data-end record, a footer without
/// a summary (the MCAP spec allows one; readers then scan the data) and the end magic are
/// appended, 50 bytes. The logger seals its file when a write fails (a full disk), after
/// freeing its reserve (`McapSink`), so every chunk written before the failure stays
/// readable as a finished file.
pub fn seal(path: &Path) -> Result<SealReport, InspectError> {
    let buf = read_all(path)?;
    let magic = mcap::MAGIC.len();
    let mut at = magic;
    let mut finished = false;
    while let Some((op, len)) = record_header(&buf, at) {
        let end = (at as u64 + 9).saturating_add(len);
        if op == OP_FOOTER {
            finished = end + magic as u64 == buf.len() as u64 && buf.ends_with(mcap::MAGIC);
            break;
        }
        if op == OP_DATA_END || end > buf.len() as u64 {
            break;
        }
        at = end as usize;
    }
    if finished {
        return Ok(SealReport {
            kept_bytes: buf.len() as u64,
            dropped_bytes: 0,
            already_finished: true,
        });
    }
    let werr = |source| InspectError::Write {
        path: path.to_path_buf(),
        source: mcap::McapError::Io(source),
    };
    let mut tail = Vec::with_capacity(50);
    tail.push(OP_DATA_END);
    tail.extend_from_slice(&4u64.to_le_bytes());
    tail.extend_from_slice(&0u32.to_le_bytes()); // data section CRC: not computed
    tail.push(OP_FOOTER);
    tail.extend_from_slice(&20u64.to_le_bytes());
    tail.extend_from_slice(&0u64.to_le_bytes()); // summary start: no summary
    tail.extend_from_slice(&0u64.to_le_bytes()); // summary offset start: none
    tail.extend_from_slice(&0u32.to_le_bytes()); // summary CRC: not computed
    tail.extend_from_slice(mcap::MAGIC);
    use std::io::{Seek, Write};
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .open(path)
        .map_err(werr)?;
    f.set_len(at as u64).map_err(werr)?;
    f.seek(std::io::SeekFrom::Start(at as u64)).map_err(werr)?;
    f.write_all(&tail).map_err(werr)?;
    f.sync_all().map_err(werr)?;
    Ok(SealReport {
        kept_bytes: at as u64,
        dropped_bytes: (buf.len() - at) as u64,
        already_finished: false,
    })
}

/// How much of `buf` (an MCAP file) can be handed to a reader: the length up to the end of
/// the last whole top-level record, and why it stops before the end, if it does (a record
/// cut short, or a chunk that claims more than [`MAX_CHUNK_BYTES`]). Walks only the framing
/// (opcode, length), so it costs nothing against the decoding that follows.
pub fn readable_prefix(buf: &[u8]) -> (usize, Option<String>) {
    let magic = mcap::MAGIC.len();
    let mut at = magic;
    loop {
        if at == buf.len() {
            return (at, None);
        }
        let Some((op, len)) = record_header(buf, at) else {
            return (at, Some(format!("record header cut short at byte {at}")));
        };
        let end = (at as u64 + 9).saturating_add(len);
        if end > buf.len() as u64 {
            return (
                at,
                Some(format!(
                    "record at byte {at} is cut short ({len} bytes claimed)"
                )),
            );
        }
        let end = end as usize;
        if op == OP_CHUNK && len >= 24 {
            let mut size = [0u8; 8];
            size.copy_from_slice(&buf[at + 9 + 16..at + 9 + 24]);
            let size = u64::from_le_bytes(size);
            if size > MAX_CHUNK_BYTES {
                return (
                    at,
                    Some(format!(
                        "chunk at byte {at} claims {size} bytes uncompressed (more than {MAX_CHUNK_BYTES})"
                    )),
                );
            }
            // The chunk's own fields must fill its record exactly: start and end time,
            // uncompressed size, CRC, compression (a u32-prefixed string), then the records
            // (a u64-prefixed byte run).
            let body = &buf[at + 9..end];
            let fits = body.len() >= 32 && {
                let mut c = [0u8; 4];
                c.copy_from_slice(&body[28..32]);
                let clen = u32::from_le_bytes(c) as u64;
                let rec_at = 32 + clen;
                rec_at + 8 <= body.len() as u64 && {
                    let r = rec_at as usize;
                    let mut n = [0u8; 8];
                    n.copy_from_slice(&body[r..r + 8]);
                    let records = u64::from_le_bytes(n);
                    rec_at + 8 + records == body.len() as u64 && (clen > 0 || records == size)
                }
            };
            if !fits {
                return (
                    at,
                    Some(format!(
                        "chunk at byte {at} has fields that do not fit its record"
                    )),
                );
            }
        }
        if op == OP_FOOTER {
            // The footer ends the records; the end magic follows.
            return (buf.len(), None);
        }
        at = end;
    }
}

/// Every record of an MCAP file in order, chunks unpacked, tolerating a missing end. Unlike
/// `mcap::read::ChunkFlattener`, it bounds what a record may claim ([`MAX_CHUNK_BYTES`]) and
/// checks each chunk's CRC before handing out its records, so a mangled file is an error at
/// the damaged record, never an allocation of a garbage length.
///
/// Past the data section (its `DataEnd` record) it hands out only the footer: the summary
/// repeats schemas and channels and holds indexes, never data, so a record there that reads as
/// a message (a mangled opcode) is not one. The data section's and the summary's CRCs are
/// checked where the file has them: a mismatch is an error at `DataEnd` or at the footer.
struct Records<'a> {
    buf: &'a [u8],
    reader: LinearReader,
    in_summary: bool,
}

impl<'a> Records<'a> {
    fn new(buf: &'a [u8]) -> Self {
        Self {
            buf,
            reader: LinearReader::new_with_options(
                LinearReaderOptions::default()
                    .with_skip_end_magic(true)
                    .with_record_length_limit(MAX_CHUNK_BYTES as usize)
                    .with_prevalidate_chunk_crcs(true)
                    .with_validate_data_section_crc(true)
                    .with_validate_summary_section_crc(true),
            ),
            in_summary: false,
        }
    }
}

impl Iterator for Records<'_> {
    type Item = mcap::McapResult<Record<'static>>;

    fn next(&mut self) -> Option<Self::Item> {
        while let Some(event) = self.reader.next_event() {
            match event {
                Ok(LinearReadEvent::ReadRequest(need)) => {
                    let n = need.min(self.buf.len());
                    self.reader.insert(n).copy_from_slice(&self.buf[..n]);
                    self.reader.notify_read(n);
                    self.buf = &self.buf[n..];
                }
                Ok(LinearReadEvent::Record { data, opcode }) => {
                    if opcode == OP_DATA_END {
                        self.in_summary = true;
                    } else if self.in_summary && opcode != OP_FOOTER {
                        continue;
                    }
                    return Some(mcap::parse_record(opcode, data).map(Record::into_owned));
                }
                Err(e) => return Some(Err(e)),
            }
        }
        None
    }
}

/// Reads `path` from start to end (tolerating a missing end) and reports what it holds.
pub fn info(path: &Path) -> Result<FileInfo, InspectError> {
    let buf = read_all(path)?;
    let (readable, cut) = readable_prefix(&buf);
    let buf = &buf[..readable];
    let mut out = FileInfo {
        stopped_at: cut,
        path: path.display().to_string(),
        start_ns: u64::MAX,
        ..Default::default()
    };
    let mut schemas: HashMap<u16, String> = HashMap::new();
    let mut channels: HashMap<u16, String> = HashMap::new();
    for rec in Records::new(buf) {
        let rec = match rec {
            Ok(r) => r,
            Err(e) => {
                out.stopped_at = Some(e.to_string());
                break;
            }
        };
        match rec {
            Record::Header(h) => out.profile = h.profile,
            Record::Schema { header, .. } => {
                schemas.insert(header.id, header.name.clone());
            }
            // A channel record may come again in the data section: count it once.
            Record::Channel(c) if !channels.contains_key(&c.id) => {
                channels.insert(c.id, c.topic.clone());
                out.encodings.insert(c.message_encoding.clone());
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
    let (readable, cut) = readable_prefix(&buf);
    let buf = &buf[..readable];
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
    let mut report = RecoverReport {
        stopped_at: cut,
        ..Default::default()
    };
    for rec in Records::new(buf) {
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
