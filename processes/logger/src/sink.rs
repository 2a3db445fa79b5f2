//! The MCAP side of the logger: channels, schemas, loss accounting, flushing. Knows nothing of
//! IPC: it is handed payload bytes with their type name, topic and publisher.

use crate::cdr;
use crate::foxglove;
use crate::json;
use crate::kinematics::{Kinematics, KinematicsError, LinkTransform};
use cb_shm_types::describe::{fields_of, from_bytes, Field};
use cb_shm_types::{
    JointCommand, LearnerStats, OscillatorState, Payload, PolicyCommand, SectionSample,
    SensorState, SimControl, TICK_NS,
};
use mcap::records::{MessageHeader, Metadata};
use mcap::{Attachment, Compression, WriteOptions, Writer};
use std::borrow::Cow;
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

/// Chunks are closed (and so readable after a crash) at least this often, ns (chosen here: at
/// least once a second, so a crash loses under a second).
pub const DEFAULT_FLUSH_NS: u64 = 500_000_000;
/// Target uncompressed chunk size, bytes (chosen here: ~0.3 s of a stepping group).
pub const DEFAULT_CHUNK_BYTES: u64 = 4 << 20;
/// zstd level (chosen here: level 3 keeps ~167 k messages/s on one core, `cb bench log`).
pub const DEFAULT_ZSTD_LEVEL: u32 = 3;
/// Name of the metadata record carrying per-topic message and loss counts (written at every
/// flush; the last one is the final count).
pub const LOSS_METADATA: &str = "cb.loss";
/// Name of the metadata record describing the run.
pub const RUN_METADATA: &str = "cb.run";
/// What the run metadata's `time_base` says of the two times of every message.
pub const TIME_BASE: &str =
    "log_time: robot time, ns since the robot's tick 0 (header.tick x 1 ms; \
     topics without a tick of their own take the robot time of the newest one that has); \
     publish_time: wall clock, ns since the Unix epoch (CLOCK_REALTIME, from the payload's \
     header.stamp_ns)";

/// Payloads whose `header.tick` is the robot's tick they belong to (the others count their
/// own cycles there, and are logged at the robot time of the newest ticked sample).
const ROBOT_TICKED: [&str; 7] = [
    SensorState::TYPE_NAME,
    JointCommand::TYPE_NAME,
    OscillatorState::TYPE_NAME,
    SectionSample::TYPE_NAME,
    PolicyCommand::TYPE_NAME,
    LearnerStats::TYPE_NAME,
    SimControl::TYPE_NAME,
];

/// Errors of the MCAP sink.
#[derive(Debug, thiserror::Error)]
pub enum SinkError {
    /// The output file cannot be created.
    #[error("cannot create {path}: {source}")]
    Create {
        /// Output path.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// Writing failed (a full disk, an I/O error): chunks flushed before stay readable.
    #[error("writing {path}: {source}")]
    Write {
        /// Output path.
        path: PathBuf,
        /// Cause.
        source: mcap::McapError,
    },
    /// A payload type this build does not know.
    #[error("unknown payload type `{0}`")]
    UnknownType(String),
    /// The URDF given for the `/tf` channel cannot be posed.
    #[error("the URDF for /tf: {0}")]
    Urdf(#[from] KinematicsError),
    /// The bytes handed in do not match the payload's size.
    #[error("`{type_name}`: {got} bytes, the payload has {want}")]
    Size {
        /// Type name.
        type_name: String,
        /// Bytes given.
        got: usize,
        /// Bytes expected.
        want: usize,
    },
}

/// How messages are encoded.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Encoding {
    /// ROS 2 CDR with `ros2msg` schemas ([`crate::cdr`]); the file has the `ros2` profile.
    #[default]
    Cdr,
    /// JSON with JSON Schemas ([`crate::json`]).
    Json,
}

impl Encoding {
    /// The MCAP message encoding (`cdr`, `json`).
    pub fn message_encoding(self) -> &'static str {
        match self {
            Encoding::Cdr => cdr::MESSAGE_ENCODING,
            Encoding::Json => json::MESSAGE_ENCODING,
        }
    }

    /// The MCAP schema encoding (`ros2msg`, `jsonschema`).
    pub fn schema_encoding(self) -> &'static str {
        match self {
            Encoding::Cdr => cdr::SCHEMA_ENCODING,
            Encoding::Json => json::SCHEMA_ENCODING,
        }
    }
}

impl std::str::FromStr for Encoding {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "cdr" => Ok(Encoding::Cdr),
            "json" => Ok(Encoding::Json),
            _ => Err(format!("`{s}`: the encodings are cdr and json")),
        }
    }
}

/// How the sink writes.
#[derive(Debug, Clone)]
pub struct SinkOptions {
    /// Message encoding.
    pub encoding: Encoding,
    /// Close a chunk at least this often, ns.
    pub flush_ns: u64,
    /// Target chunk size, bytes.
    pub chunk_bytes: u64,
    /// zstd level; `None` writes uncompressed chunks.
    pub zstd_level: Option<u32>,
    /// Also write the channels Foxglove's 3D panel and ROS 2 tools read: `/robot_description`
    /// (the URDF), `/tf` (every link, by forward kinematics) and `joint_states`, derived from
    /// the sensor state ([`crate::foxglove`]).
    pub foxglove: bool,
    /// Of the topics published every tick (sensor, command, oscillator), write only the samples
    /// whose tick is a multiple of this (1: every sample). Loss is still counted on every
    /// sample received; the skipped ones are counted as `decimated`.
    pub decimate: u64,
}

impl Default for SinkOptions {
    fn default() -> Self {
        Self {
            encoding: Encoding::default(),
            flush_ns: DEFAULT_FLUSH_NS,
            chunk_bytes: DEFAULT_CHUNK_BYTES,
            zstd_level: Some(DEFAULT_ZSTD_LEVEL),
            foxglove: true,
            decimate: 1,
        }
    }
}

/// What the file records about the run (metadata and attachments).
#[derive(Debug, Clone, Default)]
pub struct RunInfo {
    /// Group name.
    pub group: String,
    /// Launch file path and text, when the group was launched from one.
    pub launch: Option<(String, String)>,
    /// URDF name and text: attached, published on `/robot_description` and posed on `/tf`.
    pub urdf: Option<(String, String)>,
    /// Extra key/value pairs (git revision, mode, host, ...).
    pub extra: BTreeMap<String, String>,
}

/// Per-topic counts.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize)]
pub struct TopicCount {
    /// Payload type name.
    pub type_name: String,
    /// Messages written.
    pub messages: u64,
    /// Samples lost before the logger saw them (gaps in each publisher's `seq`).
    pub missed: u64,
    /// Publishers seen.
    pub publishers: u64,
    /// Samples received but not written ([`SinkOptions::decimate`]).
    pub decimated: u64,
}

struct Channel {
    id: u16,
    /// Published every tick (decimated when asked).
    every_tick: bool,
    fields: &'static [Field],
    size: usize,
    /// Last seq per publisher id.
    last_seq: HashMap<u128, u64>,
    count: TopicCount,
    /// Robot-ticked ([`ROBOT_TICKED`]).
    ticked: bool,
    /// The derived joint-state channel of a sensor topic.
    derived: Option<u16>,
    sequence: u32,
}

/// An open MCAP file receiving samples.
pub struct McapSink {
    writer: Writer<BufWriter<File>>,
    path: PathBuf,
    opts: SinkOptions,
    channels: HashMap<String, Channel>,
    schemas: HashMap<String, u16>,
    buf: Vec<u8>,
    /// The robot's kinematics, for `/tf`, and the channel once opened.
    kinematics: Option<Kinematics>,
    tf_channel: Option<u16>,
    /// Robot time of the newest robot-ticked sample, ns.
    robot_ns: u64,
    last_flush_ns: u64,
    /// Added to a `CLOCK_MONOTONIC` stamp to get ns since the Unix epoch.
    epoch_offset_ns: i128,
    messages: u64,
    bytes_in: u64,
}

fn epoch_offset_ns() -> i128 {
    let real = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as i128);
    real - cb_runtime::clock::monotonic_ns() as i128
}

/// Bytes set aside beside the log when it is created ([`reserve_path`]) and freed when a write
/// fails, bytes (chosen here: sealing the file needs 50 bytes, `inspect::seal`; 64 KiB covers
/// any file system's block). On a full disk the logger can still end its file properly.
pub const RESERVE_BYTES: usize = 64 << 10;

/// Where the reserve of the log at `path` lies: `<path>.reserve`.
pub fn reserve_path(path: &Path) -> PathBuf {
    let mut p = path.as_os_str().to_owned();
    p.push(".reserve");
    PathBuf::from(p)
}

/// Frees the reserve of the log at `path` (gone already: nothing to do).
pub fn release_reserve(path: &Path) {
    let _ = std::fs::remove_file(reserve_path(path));
}

impl McapSink {
    /// Creates `path` and its reserve ([`RESERVE_BYTES`]) and writes the run's metadata and
    /// attachments.
    pub fn create(path: &Path, opts: SinkOptions, run: &RunInfo) -> Result<Self, SinkError> {
        let create = |source| SinkError::Create {
            path: path.to_path_buf(),
            source,
        };
        std::fs::write(reserve_path(path), vec![0u8; RESERVE_BYTES]).map_err(create)?;
        let file = File::create(path).map_err(create)?;
        let wopts = WriteOptions::new()
            .profile(match opts.encoding {
                Encoding::Cdr => "ros2",
                Encoding::Json => "",
            })
            .library(format!("cb-logger {}", env!("CARGO_PKG_VERSION")))
            .compression(opts.zstd_level.map(|_| Compression::Zstd))
            .compression_level(opts.zstd_level.unwrap_or(0))
            .chunk_size(Some(opts.chunk_bytes))
            // One thread: zstd's worker pool would compete with the hard loops for the cores.
            .compression_threads(0);
        let wr = |source| SinkError::Write {
            path: path.to_path_buf(),
            source,
        };
        let mut writer = wopts
            .create(BufWriter::with_capacity(1 << 20, file))
            .map_err(wr)?;
        let epoch = epoch_offset_ns();
        let mut meta = run.extra.clone();
        meta.insert("group".into(), run.group.clone());
        meta.insert("time_base".into(), TIME_BASE.into());
        meta.insert("monotonic_to_epoch_offset_ns".into(), epoch.to_string());
        if let Some((p, _)) = &run.launch {
            meta.insert("launch_file".into(), p.clone());
        }
        writer
            .write_metadata(&Metadata {
                name: RUN_METADATA.into(),
                metadata: meta,
            })
            .map_err(wr)?;
        let kinematics = match (&run.urdf, opts.foxglove) {
            (Some((_, text)), true) => Some(Kinematics::from_urdf(text)?),
            _ => None,
        };
        // Attachments and the robot description belong to the robot's time 0.
        let now = (cb_runtime::clock::monotonic_ns() as i128 + epoch) as u64;
        for (name, media, text) in [
            run.launch.as_ref().map(|(p, t)| (p, "application/toml", t)),
            run.urdf.as_ref().map(|(p, t)| (p, "application/xml", t)),
        ]
        .into_iter()
        .flatten()
        .map(|(p, m, t)| (p.clone(), m, t.clone()))
        {
            writer
                .attach(&Attachment {
                    log_time: 0,
                    create_time: now,
                    name,
                    media_type: media.into(),
                    data: Cow::Owned(text.into_bytes()),
                })
                .map_err(wr)?;
        }
        if let (Some((_, text)), true) = (&run.urdf, kinematics.is_some()) {
            let enc = opts.encoding;
            let definition = match enc {
                Encoding::Cdr => foxglove::string_msg(),
                Encoding::Json => foxglove::string_schema(),
            };
            let schema = writer
                .add_schema(
                    foxglove::STRING,
                    enc.schema_encoding(),
                    definition.as_bytes(),
                )
                .map_err(wr)?;
            let ch = writer
                .add_channel(
                    schema,
                    foxglove::ROBOT_DESCRIPTION_TOPIC,
                    enc.message_encoding(),
                    &BTreeMap::new(),
                )
                .map_err(wr)?;
            let mut data = Vec::new();
            match enc {
                Encoding::Cdr => foxglove::robot_description_cdr(text, &mut data),
                Encoding::Json => {
                    data = foxglove::robot_description(text).to_string().into_bytes();
                }
            }
            let header = MessageHeader {
                channel_id: ch,
                sequence: 1,
                log_time: 0,
                publish_time: now,
            };
            writer.write_to_known_channel(&header, &data).map_err(wr)?;
        }
        writer.flush().map_err(wr)?;
        Ok(Self {
            writer,
            path: path.to_path_buf(),
            opts,
            channels: HashMap::new(),
            schemas: HashMap::new(),
            buf: Vec::with_capacity(8192),
            kinematics,
            tf_channel: None,
            robot_ns: 0,
            last_flush_ns: cb_runtime::clock::monotonic_ns(),
            epoch_offset_ns: epoch,
            messages: 0,
            bytes_in: 0,
        })
    }

    fn err(&self, source: mcap::McapError) -> SinkError {
        SinkError::Write {
            path: self.path.clone(),
            source,
        }
    }

    /// The schema `name` (in the sink's encoding), added on first use with the definition
    /// `cdr_text` or `json_text` makes.
    fn schema_id(
        &mut self,
        name: &str,
        cdr_text: impl FnOnce() -> String,
        json_text: impl FnOnce() -> String,
    ) -> Result<u16, SinkError> {
        if let Some(&id) = self.schemas.get(name) {
            return Ok(id);
        }
        let enc = self.opts.encoding;
        let text = match enc {
            Encoding::Cdr => cdr_text(),
            Encoding::Json => json_text(),
        };
        let id = self
            .writer
            .add_schema(name, enc.schema_encoding(), text.as_bytes())
            .map_err(|e| self.err(e))?;
        self.schemas.insert(name.to_string(), id);
        Ok(id)
    }

    fn open_channel(&mut self, topic: &str, type_name: &str) -> Result<(), SinkError> {
        let (fields, size) =
            fields_of(type_name).ok_or_else(|| SinkError::UnknownType(type_name.into()))?;
        let enc = self.opts.encoding;
        let schema_name = match enc {
            Encoding::Cdr => cdr::ros_type(type_name).unwrap_or_else(|| type_name.to_string()),
            Encoding::Json => type_name.to_string(),
        };
        let schema = self.schema_id(
            &schema_name,
            || cdr::schema(type_name, fields),
            || json::schema(type_name, fields),
        )?;
        let mut meta = BTreeMap::new();
        meta.insert("type_name".to_string(), type_name.to_string());
        let id = self
            .writer
            .add_channel(schema, topic, enc.message_encoding(), &meta)
            .map_err(|e| self.err(e))?;
        let derived = if self.opts.foxglove && type_name == SensorState::TYPE_NAME {
            let base = topic.rsplit_once('/').map_or("", |(b, _)| b).to_string();
            let js = self.schema_id(
                foxglove::JOINT_STATE,
                foxglove::joint_state_msg,
                foxglove::joint_state_schema,
            )?;
            let empty = BTreeMap::new();
            let w = &mut self.writer;
            let js = w
                .add_channel(
                    js,
                    &format!("{base}/joint_states"),
                    enc.message_encoding(),
                    &empty,
                )
                .map_err(|e| self.err(e))?;
            if self.kinematics.is_some() && self.tf_channel.is_none() {
                let tf = self.schema_id(
                    foxglove::TF_MESSAGE,
                    foxglove::tf_message_msg,
                    foxglove::tf_message_schema,
                )?;
                let w = &mut self.writer;
                let tf = w
                    .add_channel(tf, foxglove::TF_TOPIC, enc.message_encoding(), &empty)
                    .map_err(|e| self.err(e))?;
                self.tf_channel = Some(tf);
            }
            Some(js)
        } else {
            None
        };
        self.channels.insert(
            topic.to_string(),
            Channel {
                id,
                every_tick: [
                    SensorState::TYPE_NAME,
                    JointCommand::TYPE_NAME,
                    OscillatorState::TYPE_NAME,
                ]
                .contains(&type_name),
                ticked: ROBOT_TICKED.contains(&type_name),
                fields,
                size,
                last_seq: HashMap::new(),
                count: TopicCount {
                    type_name: type_name.into(),
                    ..Default::default()
                },
                derived,
                sequence: 0,
            },
        );
        Ok(())
    }

    /// Writes one sample: `bytes` is the whole payload of type `type_name` as published on
    /// `topic` by publisher `publisher` (an id unique per publisher port).
    pub fn write(
        &mut self,
        topic: &str,
        type_name: &str,
        bytes: &[u8],
        publisher: u128,
    ) -> Result<(), SinkError> {
        if !self.channels.contains_key(topic) {
            self.open_channel(topic, type_name)?;
        }
        let epoch = self.epoch_offset_ns;
        let ch = self.channels.get_mut(topic).expect("opened above");
        if bytes.len() != ch.size {
            return Err(SinkError::Size {
                type_name: type_name.into(),
                got: bytes.len(),
                want: ch.size,
            });
        }
        // Header: tick, stamp_ns, seq (see cb_shm_types::Header).
        let word = |i: usize| {
            let mut a = [0u8; 8];
            a.copy_from_slice(&bytes[8 * i..8 * i + 8]);
            u64::from_ne_bytes(a)
        };
        let (tick, stamp, seq) = (word(0), word(1), word(2));
        match ch.last_seq.insert(publisher, seq) {
            None => ch.count.publishers += 1,
            Some(last) if seq > last + 1 => ch.count.missed += seq - last - 1,
            Some(_) => {}
        }
        let every = self.opts.decimate.max(1);
        if ch.every_tick && every > 1 && !tick.is_multiple_of(every) {
            ch.count.decimated += 1;
            return Ok(());
        }
        ch.count.messages += 1;
        ch.sequence = ch.sequence.wrapping_add(1);
        if ch.ticked {
            self.robot_ns = tick.saturating_mul(TICK_NS);
        }
        let log_time = self.robot_ns;
        let header = MessageHeader {
            channel_id: ch.id,
            sequence: ch.sequence,
            log_time,
            publish_time: (stamp as i128 + epoch).max(0) as u64,
        };
        let enc = self.opts.encoding;
        match enc {
            Encoding::Cdr => cdr::encode(bytes, ch.fields, &mut self.buf),
            Encoding::Json => {
                self.buf.clear();
                json::encode(bytes, ch.fields, &mut self.buf);
            }
        }
        let derived = ch.derived;
        let w = &mut self.writer;
        let r = w.write_to_known_channel(&header, &self.buf);
        if let (Ok(()), Some(js), Some(s)) = (&r, derived, from_bytes::<SensorState>(bytes)) {
            let root = self.kinematics.as_ref().map_or("", |k| k.root());
            let buf = &mut self.buf;
            let werr = |source| SinkError::Write {
                path: self.path.clone(),
                source,
            };
            match enc {
                Encoding::Cdr => foxglove::joint_state_cdr(&s, log_time, root, buf),
                Encoding::Json => {
                    buf.clear();
                    let v = foxglove::joint_state(&s, log_time, root);
                    let _ = serde_json::to_writer(&mut *buf, &v);
                }
            }
            let h = MessageHeader {
                channel_id: js,
                ..header
            };
            w.write_to_known_channel(&h, buf).map_err(werr)?;
            if let (Some(k), Some(tf)) = (&self.kinematics, self.tf_channel) {
                let mut ts: Vec<LinkTransform<'_>> = Vec::with_capacity(k.transform_count());
                k.transforms(&s, &mut ts);
                match enc {
                    Encoding::Cdr => foxglove::tf_message_cdr(&ts, log_time, buf),
                    Encoding::Json => {
                        buf.clear();
                        let v = foxglove::tf_message(&ts, log_time);
                        let _ = serde_json::to_writer(&mut *buf, &v);
                    }
                }
                let h = MessageHeader {
                    channel_id: tf,
                    ..header
                };
                w.write_to_known_channel(&h, buf).map_err(werr)?;
            }
        }
        r.map_err(|e| self.err(e))?;
        self.messages += 1;
        self.bytes_in += bytes.len() as u64;
        Ok(())
    }

    /// Closes the current chunk if `flush_ns` has passed since the last one (call often);
    /// returns whether it flushed.
    pub fn maybe_flush(&mut self, now_ns: u64) -> Result<bool, SinkError> {
        if now_ns.saturating_sub(self.last_flush_ns) < self.opts.flush_ns {
            return Ok(false);
        }
        self.flush(now_ns)?;
        Ok(true)
    }

    /// Writes the loss counts and closes the current chunk: everything so far is readable
    /// even if the process dies next.
    pub fn flush(&mut self, now_ns: u64) -> Result<(), SinkError> {
        self.last_flush_ns = now_ns;
        let meta = self.loss_metadata();
        let w = &mut self.writer;
        let r = w.write_metadata(&meta).and_then(|_| w.flush());
        r.map_err(|e| self.err(e))
    }

    /// The `cb.loss` record: `<topic>.messages` and `<topic>.missed` for every topic, and
    /// `<topic>.decimated` where decimation skipped samples.
    fn loss_metadata(&self) -> Metadata {
        let mut m = BTreeMap::new();
        for (topic, ch) in &self.channels {
            m.insert(format!("{topic}.messages"), ch.count.messages.to_string());
            m.insert(format!("{topic}.missed"), ch.count.missed.to_string());
            if ch.count.decimated > 0 {
                m.insert(format!("{topic}.decimated"), ch.count.decimated.to_string());
            }
        }
        Metadata {
            name: LOSS_METADATA.into(),
            metadata: m,
        }
    }

    /// Per-topic counts so far.
    pub fn counts(&self) -> BTreeMap<String, TopicCount> {
        self.channels
            .iter()
            .map(|(t, c)| (t.clone(), c.count.clone()))
            .collect()
    }

    /// Samples written so far (derived Foxglove messages not counted).
    pub fn messages(&self) -> u64 {
        self.messages
    }

    /// Payload bytes received so far.
    pub fn bytes_in(&self) -> u64 {
        self.bytes_in
    }

    /// The output path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Writes the final counts, the summary and the footer.
    pub fn finish(self) -> Result<BTreeMap<String, TopicCount>, SinkError> {
        let counts = self.counts();
        let meta = self.loss_metadata();
        let path = self.path;
        let mut w = self.writer;
        let r = w.write_metadata(&meta).and_then(|_| w.finish().map(|_| ()));
        let r = r.and_then(|_| {
            use std::io::Write;
            w.into_inner().flush().map_err(mcap::McapError::from)
        });
        r.map_err(|source| SinkError::Write {
            path: path.clone(),
            source,
        })?;
        release_reserve(&path);
        Ok(counts)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use cb_shm_types::describe::as_bytes;
    use cb_shm_types::SectionSample;

    #[test]
    fn decimation_keeps_every_nth_tick_of_the_1khz_topics_and_counts_the_rest() {
        let dir = std::env::temp_dir().join(format!("cb-sink-decimate-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("d.mcap");
        let opts = SinkOptions {
            decimate: 10,
            foxglove: false,
            ..Default::default()
        };
        let mut sink = McapSink::create(&path, opts, &RunInfo::default()).unwrap();
        for tick in 1..=100u64 {
            let mut s = SensorState::default();
            s.header.tick = tick;
            s.header.seq = tick;
            sink.write("cb/g/sensor", SensorState::TYPE_NAME, as_bytes(&s), 1)
                .unwrap();
        }
        // A gap of 5 in seq is still seen, though the samples around it are skipped.
        let mut s = SensorState::default();
        s.header.tick = 107;
        s.header.seq = 106;
        sink.write("cb/g/sensor", SensorState::TYPE_NAME, as_bytes(&s), 1)
            .unwrap();
        for k in 1..=3u64 {
            let mut x = SectionSample::default();
            x.header.tick = 3 * k;
            x.header.seq = k;
            sink.write("cb/g/section", SectionSample::TYPE_NAME, as_bytes(&x), 2)
                .unwrap();
        }
        let counts = sink.finish().unwrap();
        let sensor = &counts["cb/g/sensor"];
        assert_eq!(
            (sensor.messages, sensor.decimated, sensor.missed),
            (10, 91, 5)
        );
        assert_eq!(
            (
                counts["cb/g/section"].messages,
                counts["cb/g/section"].decimated
            ),
            (3, 0)
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
