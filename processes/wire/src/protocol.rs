//! The CB robot wire protocol: fixed-layout little-endian UDP datagrams, in two framings.
//!
//! **v2** (authenticated, [`VERSION_V2`]) is what a link with a key speaks: a 48-byte header that
//! names the session, the body, and a 16-byte HMAC-SHA256 tag ([`crate::mac`]) over everything
//! before it. **v1** ([`VERSION_V1`]) is the unkeyed framing: a 40-byte header, the body and a
//! CRC-32 (IEEE 802.3, the zlib/Ethernet polynomial); a link speaks it only between loopback
//! addresses ([`crate::link`]).
//!
//! | offset v2 | offset v1 | size | field      | meaning                                              |
//! |----------:|----------:|-----:|------------|------------------------------------------------------|
//! | 0         | 0         | 4    | magic      | `"CBHW"` (0x43 0x42 0x48 0x57)                       |
//! | 4         | 4         | 2    | version    | 2 or 1                                               |
//! | 6         | 6         | 1    | kind       | [`PacketKind`]: 1 sensor, 2 command, 3 control, 4 hello (v2) |
//! | 7         | 7         | 1    | reserved   | zero                                                 |
//! | 8         | 8         | 2    | length     | whole packet, bytes (header + body + trailer)        |
//! | 10        | 10        | 2    | reserved   | zero                                                 |
//! | 12        | 12        | 4    | robot_id   | which robot this link serves (both directions)       |
//! | 16        | —         | 8    | session    | v2: the session's public id ([`crate::mac::SessionKey`]); 0 in a hello |
//! | 24        | 16        | 8    | seq        | per-sender sequence number, from 1, +1 per packet (per session in v2) |
//! | 32        | 24        | 8    | tick       | control tick (1 ms) the packet belongs to            |
//! | 40        | 32        | 8    | stamp_ns   | sender's `CLOCK_MONOTONIC` when it sent the packet, ns |
//! | 48        | 40        | …    | body       | [`SENSOR_BODY_LEN`], [`COMMAND_BODY_LEN`], [`CONTROL_BODY_LEN`] or [`HELLO_BODY_LEN`] |
//! | end−16    | end−4     | 16/4 | trailer    | v2: HMAC-SHA256 tag, first 16 bytes; v1: CRC-32, of bytes `0 .. end−trailer` |
//!
//! The bodies are the fields of `cb.SensorState.v1`, `cb.JointCommand.v1` and
//! `cb.SimControl.v1` after their shared-memory headers, in the same order and units; see
//! `docs/HARDWARE.md` for the tables. A hello's body is the sender's nonce (32 bytes) and the
//! nonce it answers (32 bytes, zero in the first hello); [`crate::session`] runs the handshake.
//!
//! A receiver checks, in this order: length ≥ header + trailer, magic, version, kind, length
//! field = datagram length = the kind's length ([`open`]); then the trailer (v1: the CRC in
//! [`decode`]; v2: the tag, by the link, with the key of the session the header names). Only a
//! packet whose trailer checks is parsed ([`Frame::parse`]); only then does the link look at the
//! source, the robot id and the sequence number.

use cb_shm_types::{Header, JointCommand, SensorState, SimControl, N_JOINTS};

/// The four magic bytes every packet starts with.
pub const MAGIC: [u8; 4] = *b"CBHW";
/// The unkeyed framing: CRC-32 trailer, no session.
pub const VERSION_V1: u16 = 1;
/// The authenticated framing: session id in the header, HMAC tag trailer.
pub const VERSION_V2: u16 = 2;
/// Bytes of the v1 packet header.
pub const HEADER_LEN: usize = 40;
/// Bytes of the v2 packet header (v1's and the session id).
pub const HEADER_LEN_V2: usize = 48;
/// Bytes of the v1 trailing CRC-32.
pub const CRC_LEN: usize = 4;
/// Bytes of the v2 trailing tag (HMAC-SHA256 truncated to 128 bits, as RFC 2104 §5 allows).
pub const TAG_LEN: usize = 16;
/// Bytes of a sensor body: 60 `f64` (robot time, joints, base, feet, COP, COM, ground truth),
/// then `flags: u32`, `reset_count: u32`, `rejected_commands: u64`.
pub const SENSOR_BODY_LEN: usize = 60 * 8 + 4 + 4 + 8;
/// Bytes of a command body: `sensor_stamp_ns: u64`, 10 torques `f64`, `mode: u32`,
/// `flags: u32` ([`command_flags`]).
pub const COMMAND_BODY_LEN: usize = 8 + N_JOINTS * 8 + 4 + 4;
/// Bytes of a control body: `command: u32`, `seed: u32`, `perturbation: f64`.
pub const CONTROL_BODY_LEN: usize = 4 + 4 + 8;
/// Bytes of a hello body: the sender's nonce, the nonce answered.
pub const HELLO_BODY_LEN: usize = 32 + 32;
/// Bytes of a whole v1 sensor packet (540).
pub const SENSOR_LEN: usize = HEADER_LEN + SENSOR_BODY_LEN + CRC_LEN;
/// Bytes of a whole v1 command packet (140).
pub const COMMAND_LEN: usize = HEADER_LEN + COMMAND_BODY_LEN + CRC_LEN;
/// Bytes of a whole v1 control packet (60).
pub const CONTROL_LEN: usize = HEADER_LEN + CONTROL_BODY_LEN + CRC_LEN;
/// The largest packet of either framing; a receive buffer of this size holds any valid one.
pub const MAX_LEN: usize = HEADER_LEN_V2 + SENSOR_BODY_LEN + TAG_LEN;

/// Bits of a command packet's `flags`: why the bridge sent what it sent.
pub mod command_flags {
    /// The command watchdog fired: these are damping torques, not the servo's.
    pub const WATCHDOG: u32 = 1 << 0;
    /// The e-stop is engaged: damping torques. The robot latches its own e-stop on it.
    pub const ESTOP: u32 = 1 << 1;
    /// At least one torque was clamped to an effort limit or cut at a joint limit.
    pub const CLAMPED: u32 = 1 << 2;
    /// The servo's command was invalid (non-finite): damping torques instead.
    pub const REJECTED: u32 = 1 << 3;
}

/// What a packet carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum PacketKind {
    /// Robot → bridge: the sensor state of one tick.
    Sensor = 1,
    /// Bridge → robot: the joint torques for one tick.
    Command = 2,
    /// Bridge → robot: a request (reset between trials, e-stop release).
    Control = 3,
    /// Either way, v2 only: the session handshake ([`crate::session`]).
    Hello = 4,
}

/// The framing of a packet.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Framing {
    /// v1: 40-byte header, CRC-32.
    Crc,
    /// v2: 48-byte header with the session id, 16-byte tag.
    Mac,
}

impl Framing {
    /// The version number on the wire.
    pub const fn version(self) -> u16 {
        match self {
            Self::Crc => VERSION_V1,
            Self::Mac => VERSION_V2,
        }
    }
    /// Bytes of the header.
    pub const fn header_len(self) -> usize {
        match self {
            Self::Crc => HEADER_LEN,
            Self::Mac => HEADER_LEN_V2,
        }
    }
    /// Bytes of the trailer.
    pub const fn trailer_len(self) -> usize {
        match self {
            Self::Crc => CRC_LEN,
            Self::Mac => TAG_LEN,
        }
    }
    /// The whole length of a packet of `kind` in this framing.
    pub const fn packet_len(self, kind: PacketKind) -> usize {
        self.header_len() + kind.body_len() + self.trailer_len()
    }
}

impl PacketKind {
    /// The kind of a header byte.
    pub fn from_u8(b: u8) -> Option<Self> {
        match b {
            1 => Some(Self::Sensor),
            2 => Some(Self::Command),
            3 => Some(Self::Control),
            4 => Some(Self::Hello),
            _ => None,
        }
    }

    /// Bytes of this kind's body.
    pub const fn body_len(self) -> usize {
        match self {
            Self::Sensor => SENSOR_BODY_LEN,
            Self::Command => COMMAND_BODY_LEN,
            Self::Control => CONTROL_BODY_LEN,
            Self::Hello => HELLO_BODY_LEN,
        }
    }

    /// The whole v1 packet length of this kind, bytes.
    pub const fn packet_len(self) -> usize {
        Framing::Crc.packet_len(self)
    }
}

/// The decoded packet header.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PacketHeader {
    /// Packet kind.
    pub kind: PacketKind,
    /// Robot id of the link.
    pub robot_id: u32,
    /// v2: the session's public id (0 in a hello); v1: 0 (not on the wire).
    pub session: u64,
    /// Sender's sequence number.
    pub seq: u64,
    /// Control tick.
    pub tick: u64,
    /// Sender's send time, ns on its `CLOCK_MONOTONIC`.
    pub stamp_ns: u64,
}

/// A command as it goes on the wire: the servo's [`JointCommand`] after the bridge's safety
/// layer, and why it is what it is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WireCommand {
    /// Tick of the sensor state this command answers.
    pub tick: u64,
    /// The robot's `stamp_ns` of that sensor packet (the robot measures its round trip).
    pub sensor_stamp_ns: u64,
    /// Joint torques, N·m, in `JOINT_NAMES` order.
    pub torque: [f64; N_JOINTS],
    /// `command_mode` value (normal or safe damping).
    pub mode: u32,
    /// [`command_flags`] bits.
    pub flags: u32,
}

/// A handshake message ([`crate::session`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Hello {
    /// The sender's fresh random nonce for this handshake.
    pub nonce: [u8; 32],
    /// The peer's nonce this hello answers; zero in the opening hello.
    pub echo: [u8; 32],
}

/// A decoded packet.
// Decoded on the stack in the hard loop: boxing the large variant would allocate per packet.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Packet {
    /// A sensor state; its `header` holds the packet's tick (seq and stamp are the link's).
    Sensor(PacketHeader, SensorState),
    /// A command.
    Command(PacketHeader, WireCommand),
    /// A control request.
    Control(PacketHeader, SimControl),
    /// A handshake message (v2).
    Hello(PacketHeader, Hello),
}

impl Packet {
    /// The packet's header.
    pub fn header(&self) -> &PacketHeader {
        match self {
            Packet::Sensor(h, _)
            | Packet::Command(h, _)
            | Packet::Control(h, _)
            | Packet::Hello(h, _) => h,
        }
    }
}

/// Why a datagram is not a valid packet. Each is counted by the receiver.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// Shorter than a header and a trailer.
    #[error("truncated: {len} bytes, a packet has at least {}", HEADER_LEN + CRC_LEN)]
    Truncated {
        /// Datagram length, bytes.
        len: usize,
    },
    /// The first four bytes are not [`MAGIC`].
    #[error("bad magic {0:02x?}")]
    BadMagic([u8; 4]),
    /// Another protocol version than the link speaks.
    #[error("protocol version {got}, this link speaks {want}")]
    BadVersion {
        /// The version in the packet.
        got: u16,
        /// The version the link speaks.
        want: u16,
    },
    /// An unknown kind byte (or a hello in v1).
    #[error("unknown packet kind {0}")]
    UnknownKind(u8),
    /// The length field, the datagram length and the kind's length disagree.
    #[error("length: field {field}, datagram {datagram}, kind needs {expected}")]
    BadLength {
        /// Length field.
        field: usize,
        /// Received bytes.
        datagram: usize,
        /// What the kind needs.
        expected: usize,
    },
    /// The CRC does not match (v1).
    #[error("CRC mismatch: packet {got:08x}, computed {computed:08x}")]
    BadCrc {
        /// CRC in the packet.
        got: u32,
        /// CRC of the bytes received.
        computed: u32,
    },
}

/// Little-endian writer over a fixed buffer (no allocation).
struct Writer<'a> {
    buf: &'a mut [u8],
    at: usize,
}

impl Writer<'_> {
    fn bytes(&mut self, b: &[u8]) {
        self.buf[self.at..self.at + b.len()].copy_from_slice(b);
        self.at += b.len();
    }
    fn u8(&mut self, v: u8) {
        self.bytes(&[v]);
    }
    fn u16(&mut self, v: u16) {
        self.bytes(&v.to_le_bytes());
    }
    fn u32(&mut self, v: u32) {
        self.bytes(&v.to_le_bytes());
    }
    fn u64(&mut self, v: u64) {
        self.bytes(&v.to_le_bytes());
    }
    fn f64(&mut self, v: f64) {
        self.bytes(&v.to_le_bytes());
    }
    fn f64s(&mut self, v: &[f64]) {
        for &x in v {
            self.f64(x);
        }
    }
}

/// Little-endian reader over a slice whose length was checked against the kind's layout.
struct Reader<'a> {
    buf: &'a [u8],
    at: usize,
}

impl Reader<'_> {
    fn take<const N: usize>(&mut self) -> [u8; N] {
        let mut out = [0u8; N];
        out.copy_from_slice(&self.buf[self.at..self.at + N]);
        self.at += N;
        out
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.take())
    }
    fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.take())
    }
    fn f64(&mut self) -> f64 {
        f64::from_le_bytes(self.take())
    }
    fn f64s<const N: usize>(&mut self) -> [f64; N] {
        let mut out = [0.0; N];
        for x in &mut out {
            *x = self.f64();
        }
        out
    }
}

fn write_header(w: &mut Writer<'_>, h: &PacketHeader, f: Framing) {
    w.bytes(&MAGIC);
    w.u16(f.version());
    w.u8(h.kind as u8);
    w.u8(0);
    w.u16(f.packet_len(h.kind) as u16);
    w.u16(0);
    w.u32(h.robot_id);
    if f == Framing::Mac {
        w.u64(h.session);
    }
    w.u64(h.seq);
    w.u64(h.tick);
    w.u64(h.stamp_ns);
}

/// Writes the v1 CRC of `buf[..len − 4]` into its last four bytes; returns `len`.
pub(crate) fn finish_crc(buf: &mut [u8], len: usize) -> usize {
    let crc = crc32fast::hash(&buf[..len - CRC_LEN]);
    buf[len - CRC_LEN..len].copy_from_slice(&crc.to_le_bytes());
    len
}

/// How a packet is sealed: the v1 CRC, or the v2 tag with a key.
#[derive(Clone, Copy)]
pub enum Seal<'a> {
    /// v1: CRC-32.
    Crc,
    /// v2: the tag of this key (a session's, or the hello key).
    Mac(&'a crate::mac::MacKey),
}

impl Seal<'_> {
    fn framing(&self) -> Framing {
        match self {
            Seal::Crc => Framing::Crc,
            Seal::Mac(_) => Framing::Mac,
        }
    }
    fn finish(&self, buf: &mut [u8], len: usize) -> usize {
        match self {
            Seal::Crc => finish_crc(buf, len),
            Seal::Mac(k) => {
                let tag = k.tag(&buf[..len - TAG_LEN]);
                buf[len - TAG_LEN..len].copy_from_slice(&tag);
                len
            }
        }
    }
}

fn sealed(
    buf: &mut [u8],
    h: &PacketHeader,
    seal: Seal<'_>,
    body: impl FnOnce(&mut Writer<'_>),
) -> usize {
    let f = seal.framing();
    let len = f.packet_len(h.kind);
    let mut w = Writer { buf, at: 0 };
    write_header(&mut w, h, f);
    body(&mut w);
    debug_assert_eq!(w.at, len - f.trailer_len());
    seal.finish(w.buf, len)
}

/// Encodes a sensor packet into `buf` (at least [`MAX_LEN`] bytes); returns its length.
/// `h.kind` must be [`PacketKind::Sensor`]; the state's own header is not sent.
pub fn encode_sensor_sealed(
    buf: &mut [u8],
    h: &PacketHeader,
    s: &SensorState,
    seal: Seal<'_>,
) -> usize {
    debug_assert_eq!(h.kind, PacketKind::Sensor);
    sealed(buf, h, seal, |w| {
        w.f64(s.time_s);
        w.f64s(&s.joint_pos);
        w.f64s(&s.joint_vel);
        w.f64s(&s.joint_torque);
        w.f64s(&s.base_rpy);
        w.f64s(&s.base_rpy_rate);
        w.f64s(&s.base_ang_vel);
        w.f64s(&s.foot_force);
        w.f64s(&s.foot_cop[0]);
        w.f64s(&s.foot_cop[1]);
        w.f64s(&s.cop);
        w.f64s(&s.com);
        w.f64s(&s.com_vel);
        w.f64s(&s.base_pos);
        w.f64s(&s.base_lin_vel);
        w.u32(s.flags);
        w.u32(s.reset_count);
        w.u64(s.rejected_commands);
    })
}

/// Encodes a command packet into `buf`; returns its length.
pub fn encode_command_sealed(
    buf: &mut [u8],
    h: &PacketHeader,
    c: &WireCommand,
    seal: Seal<'_>,
) -> usize {
    debug_assert_eq!(h.kind, PacketKind::Command);
    sealed(buf, h, seal, |w| {
        w.u64(c.sensor_stamp_ns);
        w.f64s(&c.torque);
        w.u32(c.mode);
        w.u32(c.flags);
    })
}

/// Encodes a control packet into `buf`; returns its length.
pub fn encode_control_sealed(
    buf: &mut [u8],
    h: &PacketHeader,
    c: &SimControl,
    seal: Seal<'_>,
) -> usize {
    debug_assert_eq!(h.kind, PacketKind::Control);
    sealed(buf, h, seal, |w| {
        w.u32(c.command);
        w.u32(c.seed);
        w.f64(c.perturbation);
    })
}

/// Encodes a v2 hello into `buf`, tagged with the hello key; returns its length.
pub fn encode_hello(
    buf: &mut [u8],
    h: &PacketHeader,
    m: &Hello,
    key: &crate::mac::MacKey,
) -> usize {
    debug_assert_eq!(h.kind, PacketKind::Hello);
    sealed(buf, h, Seal::Mac(key), |w| {
        w.bytes(&m.nonce);
        w.bytes(&m.echo);
    })
}

/// Encodes a v1 sensor packet (CRC); returns its length.
pub fn encode_sensor(buf: &mut [u8], h: &PacketHeader, s: &SensorState) -> usize {
    encode_sensor_sealed(buf, h, s, Seal::Crc)
}

/// Encodes a v1 command packet (CRC); returns its length.
pub fn encode_command(buf: &mut [u8], h: &PacketHeader, c: &WireCommand) -> usize {
    encode_command_sealed(buf, h, c, Seal::Crc)
}

/// Encodes a v1 control packet (CRC); returns its length.
pub fn encode_control(buf: &mut [u8], h: &PacketHeader, c: &SimControl) -> usize {
    encode_control_sealed(buf, h, c, Seal::Crc)
}

/// A datagram whose framing checked out (length, magic, version, kind), its trailer not yet.
#[derive(Debug, Clone, Copy)]
pub struct Frame<'a> {
    bytes: &'a [u8],
    framing: Framing,
    kind: PacketKind,
}

impl<'a> Frame<'a> {
    /// The packet's kind (not yet authenticated).
    pub fn kind(&self) -> PacketKind {
        self.kind
    }
    /// The framing.
    pub fn framing(&self) -> Framing {
        self.framing
    }
    /// v2: the session id the header names (not yet authenticated); v1: 0.
    pub fn session(&self) -> u64 {
        match self.framing {
            Framing::Crc => 0,
            Framing::Mac => u64::from_le_bytes(self.bytes[16..24].try_into().unwrap_or([0; 8])),
        }
    }
    /// The bytes the trailer covers.
    pub fn covered(&self) -> &'a [u8] {
        &self.bytes[..self.bytes.len() - self.framing.trailer_len()]
    }
    /// The trailer's bytes.
    pub fn trailer(&self) -> &'a [u8] {
        &self.bytes[self.bytes.len() - self.framing.trailer_len()..]
    }
    /// v1: checks the CRC.
    pub fn check_crc(&self) -> Result<(), DecodeError> {
        let t = self.trailer();
        let got = u32::from_le_bytes([t[0], t[1], t[2], t[3]]);
        let computed = crc32fast::hash(self.covered());
        if got == computed {
            Ok(())
        } else {
            Err(DecodeError::BadCrc { got, computed })
        }
    }
    /// v2: whether the tag is `key`'s (constant time).
    pub fn check_tag(&self, key: &crate::mac::MacKey) -> bool {
        key.verify(self.covered(), self.trailer())
    }

    /// Parses the header and body. Call only once the trailer checked.
    pub fn parse(&self) -> Packet {
        let mut r = Reader {
            buf: self.bytes,
            at: 12,
        };
        let robot_id = r.u32();
        let session = match self.framing {
            Framing::Crc => 0,
            Framing::Mac => r.u64(),
        };
        let h = PacketHeader {
            kind: self.kind,
            robot_id,
            session,
            seq: r.u64(),
            tick: r.u64(),
            stamp_ns: r.u64(),
        };
        let shm_header = Header {
            tick: h.tick,
            stamp_ns: h.stamp_ns,
            seq: h.seq,
        };
        match self.kind {
            PacketKind::Sensor => {
                let mut s = SensorState::default();
                s.header = shm_header;
                s.time_s = r.f64();
                s.joint_pos = r.f64s();
                s.joint_vel = r.f64s();
                s.joint_torque = r.f64s();
                s.base_rpy = r.f64s();
                s.base_rpy_rate = r.f64s();
                s.base_ang_vel = r.f64s();
                s.foot_force = r.f64s();
                s.foot_cop = [r.f64s(), r.f64s()];
                s.cop = r.f64s();
                s.com = r.f64s();
                s.com_vel = r.f64s();
                s.base_pos = r.f64s();
                s.base_lin_vel = r.f64s();
                s.flags = r.u32();
                s.reset_count = r.u32();
                s.rejected_commands = r.u64();
                Packet::Sensor(h, s)
            }
            PacketKind::Command => Packet::Command(
                h,
                WireCommand {
                    tick: h.tick,
                    sensor_stamp_ns: r.u64(),
                    torque: r.f64s(),
                    mode: r.u32(),
                    flags: r.u32(),
                },
            ),
            PacketKind::Control => {
                let mut c = SimControl::default();
                c.header = shm_header;
                c.command = r.u32();
                c.seed = r.u32();
                c.perturbation = r.f64();
                Packet::Control(h, c)
            }
            PacketKind::Hello => Packet::Hello(
                h,
                Hello {
                    nonce: r.take(),
                    echo: r.take(),
                },
            ),
        }
    }
}

/// Checks a datagram's framing for a link that speaks `framing`: length, magic, version, kind
/// and length field, in that order. Never panics, whatever the bytes.
pub fn open(d: &[u8], framing: Framing) -> Result<Frame<'_>, DecodeError> {
    if d.len() < HEADER_LEN + CRC_LEN {
        return Err(DecodeError::Truncated { len: d.len() });
    }
    let magic: [u8; 4] = [d[0], d[1], d[2], d[3]];
    if magic != MAGIC {
        return Err(DecodeError::BadMagic(magic));
    }
    let version = u16::from_le_bytes([d[4], d[5]]);
    if version != framing.version() {
        return Err(DecodeError::BadVersion {
            got: version,
            want: framing.version(),
        });
    }
    let kind = match PacketKind::from_u8(d[6]) {
        Some(PacketKind::Hello) if framing == Framing::Crc => None,
        k => k,
    }
    .ok_or(DecodeError::UnknownKind(d[6]))?;
    let field = u16::from_le_bytes([d[8], d[9]]) as usize;
    let expected = framing.packet_len(kind);
    if field != expected || d.len() != expected {
        return Err(DecodeError::BadLength {
            field,
            datagram: d.len(),
            expected,
        });
    }
    Ok(Frame {
        bytes: d,
        framing,
        kind,
    })
}

/// Decodes and checks one v1 datagram (framing, then CRC). Never panics, whatever the bytes.
pub fn decode(d: &[u8]) -> Result<Packet, DecodeError> {
    let f = open(d, Framing::Crc)?;
    f.check_crc()?;
    Ok(f.parse())
}

/// Whether every number a sensor state carries is finite.
pub fn sensor_is_finite(s: &SensorState) -> bool {
    let arrays: [&[f64]; 15] = [
        core::slice::from_ref(&s.time_s),
        &s.joint_pos,
        &s.joint_vel,
        &s.joint_torque,
        &s.base_rpy,
        &s.base_rpy_rate,
        &s.base_ang_vel,
        &s.foot_force,
        &s.foot_cop[0],
        &s.foot_cop[1],
        &s.cop,
        &s.com,
        &s.com_vel,
        &s.base_pos,
        &s.base_lin_vel,
    ];
    arrays.iter().all(|a| a.iter().all(|x| x.is_finite()))
}

impl WireCommand {
    /// The wire form of a servo command (before the safety layer).
    pub fn from_joint_command(c: &JointCommand) -> Self {
        Self {
            tick: c.header.tick,
            sensor_stamp_ns: c.sensor_stamp_ns,
            torque: c.torque,
            mode: c.mode,
            flags: 0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn header(kind: PacketKind) -> PacketHeader {
        PacketHeader {
            kind,
            robot_id: 7,
            session: 0,
            seq: 42,
            tick: 1234,
            stamp_ns: 99_000,
        }
    }

    fn state() -> SensorState {
        let mut s = SensorState::default();
        s.time_s = 1.234;
        for i in 0..N_JOINTS {
            s.joint_pos[i] = 0.1 * i as f64 - 0.3;
            s.joint_vel[i] = -1e-300 * i as f64;
            s.joint_torque[i] = f64::MAX / (i + 1) as f64;
        }
        s.base_rpy = [0.01, -0.02, 0.03];
        s.foot_force = [400.0, 532.5];
        s.foot_cop = [[0.01, -0.1], [0.02, 0.1]];
        s.com = [0.0, 0.001, 0.9];
        s.base_pos = [1.0, 2.0, 3.0];
        s.flags = 0b11;
        s.reset_count = 5;
        s.rejected_commands = u64::MAX;
        s
    }

    #[test]
    fn lengths_are_the_documented_ones() {
        assert_eq!(SENSOR_LEN, 540);
        assert_eq!(COMMAND_LEN, 140);
        assert_eq!(CONTROL_LEN, 60);
    }

    #[test]
    fn fields_sit_at_the_offsets_docs_hardware_md_gives() {
        let f64_at = |b: &[u8], at: usize| f64::from_le_bytes(b[at..at + 8].try_into().unwrap());
        let u32_at = |b: &[u8], at: usize| u32::from_le_bytes(b[at..at + 4].try_into().unwrap());
        let mut buf = [0u8; MAX_LEN];
        let s = state();
        encode_sensor(&mut buf, &header(PacketKind::Sensor), &s);
        assert_eq!(&buf[..4], b"CBHW");
        assert_eq!(u32_at(&buf, 12), 7, "robot_id");
        assert_eq!(
            u64::from_le_bytes(buf[16..24].try_into().unwrap()),
            42,
            "seq"
        );
        assert_eq!(f64_at(&buf, 40), s.time_s);
        assert_eq!(f64_at(&buf, 48 + 8), s.joint_pos[1]);
        assert_eq!(f64_at(&buf, 288 + 8), s.base_rpy[1]);
        assert_eq!(f64_at(&buf, 360 + 8), s.foot_force[1]);
        assert_eq!(f64_at(&buf, 376 + 16), s.foot_cop[1][0]);
        assert_eq!(f64_at(&buf, 424 + 16), s.com[2]);
        assert_eq!(f64_at(&buf, 472 + 16), s.base_pos[2]);
        assert_eq!(u32_at(&buf, 520), s.flags);
        assert_eq!(u32_at(&buf, 524), s.reset_count);
        assert_eq!(u32_at(&buf, 536), crc32fast::hash(&buf[..536]));
        let c = WireCommand {
            tick: 3,
            sensor_stamp_ns: 77,
            torque: [0.5, 1.5, 2.5, 3.5, 4.5, 5.5, 6.5, 7.5, 8.5, 9.5],
            mode: 1,
            flags: 0b1010,
        };
        encode_command(&mut buf, &header(PacketKind::Command), &c);
        assert_eq!(u64::from_le_bytes(buf[40..48].try_into().unwrap()), 77);
        assert_eq!(f64_at(&buf, 48 + 72), 9.5);
        assert_eq!((u32_at(&buf, 128), u32_at(&buf, 132)), (1, 0b1010));
        assert_eq!(u32_at(&buf, 136), crc32fast::hash(&buf[..136]));
        // The documented CRC: CRC-32/ISO-HDLC check value of "123456789".
        assert_eq!(crc32fast::hash(b"123456789"), 0xCBF4_3926);
    }

    #[test]
    fn every_kind_round_trips_bit_for_bit() {
        let mut buf = [0u8; MAX_LEN];
        let s = state();
        let n = encode_sensor(&mut buf, &header(PacketKind::Sensor), &s);
        let Ok(Packet::Sensor(h, d)) = decode(&buf[..n]) else {
            panic!("not a sensor packet")
        };
        assert_eq!(h, header(PacketKind::Sensor));
        let mut want = s;
        want.header = Header {
            tick: 1234,
            stamp_ns: 99_000,
            seq: 42,
        };
        assert_eq!(
            cb_shm_types::describe::as_bytes(&d),
            cb_shm_types::describe::as_bytes(&want)
        );

        let c = WireCommand {
            tick: 1234,
            sensor_stamp_ns: 98_000,
            torque: [1.5, -2.5, 0.0, -0.0, 1e-310, 6.0, 7.0, 8.0, 9.0, -10.0],
            mode: 1,
            flags: command_flags::WATCHDOG | command_flags::CLAMPED,
        };
        let n = encode_command(&mut buf, &header(PacketKind::Command), &c);
        assert_eq!(n, COMMAND_LEN);
        assert_eq!(
            decode(&buf[..n]),
            Ok(Packet::Command(header(PacketKind::Command), c))
        );

        let mut ctl = SimControl::default();
        ctl.command = 1;
        ctl.seed = 77;
        ctl.perturbation = 0.05;
        let n = encode_control(&mut buf, &header(PacketKind::Control), &ctl);
        let Ok(Packet::Control(_, d)) = decode(&buf[..n]) else {
            panic!("not a control packet")
        };
        assert_eq!((d.command, d.seed, d.perturbation), (1, 77, 0.05));
    }

    #[test]
    fn each_defect_has_its_error() {
        let mut buf = [0u8; MAX_LEN];
        let n = encode_sensor(&mut buf, &header(PacketKind::Sensor), &state());
        let good = buf[..n].to_vec();
        assert!(matches!(
            decode(&good[..43]),
            Err(DecodeError::Truncated { len: 43 })
        ));
        assert!(matches!(
            decode(&good[..n - 1]),
            Err(DecodeError::BadLength { .. })
        ));
        let mut b = good.clone();
        b[0] = b'X';
        assert!(matches!(decode(&b), Err(DecodeError::BadMagic(_))));
        let mut b = good.clone();
        b[4] = 2;
        assert_eq!(decode(&b), Err(DecodeError::BadVersion { got: 2, want: 1 }));
        let mut b = good.clone();
        b[6] = 9;
        assert_eq!(decode(&b), Err(DecodeError::UnknownKind(9)));
        let mut b = good.clone();
        b[100] ^= 0x01;
        assert!(matches!(decode(&b), Err(DecodeError::BadCrc { .. })));
        // A command-length datagram claiming to be a sensor packet.
        let mut b = good[..COMMAND_LEN].to_vec();
        b[8..10].copy_from_slice(&(COMMAND_LEN as u16).to_le_bytes());
        assert!(matches!(decode(&b), Err(DecodeError::BadLength { .. })));
    }

    #[test]
    fn random_bytes_and_every_single_bit_flip_are_rejected_without_panicking() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut buf = [0u8; 2048];
        for _ in 0..20_000 {
            let len = rng.gen_range(0..buf.len());
            rng.fill(&mut buf[..len]);
            assert!(decode(&buf[..len]).is_err());
        }
        // Random bytes behind a valid magic, version and length: the CRC catches them.
        for _ in 0..5_000 {
            rng.fill(&mut buf[..SENSOR_LEN]);
            buf[..4].copy_from_slice(&MAGIC);
            buf[4..6].copy_from_slice(&VERSION_V1.to_le_bytes());
            buf[6] = 1;
            buf[8..10].copy_from_slice(&(SENSOR_LEN as u16).to_le_bytes());
            assert!(matches!(
                decode(&buf[..SENSOR_LEN]),
                Err(DecodeError::BadCrc { .. })
            ));
        }
        let n = encode_command(
            &mut buf,
            &header(PacketKind::Command),
            &WireCommand {
                tick: 1,
                sensor_stamp_ns: 2,
                torque: [3.0; N_JOINTS],
                mode: 0,
                flags: 0,
            },
        );
        for bit in 0..n * 8 {
            let mut b = buf[..n].to_vec();
            b[bit / 8] ^= 1 << (bit % 8);
            assert!(decode(&b).is_err(), "bit {bit} flipped and still accepted");
        }
    }

    #[test]
    fn non_finite_sensor_values_are_found() {
        let mut s = state();
        assert!(sensor_is_finite(&s));
        s.foot_cop[1][0] = f64::NAN;
        assert!(!sensor_is_finite(&s));
        let mut s = state();
        s.com_vel[2] = f64::INFINITY;
        assert!(!sensor_is_finite(&s));
    }
}

#[cfg(test)]
mod fuzz {
    use super::*;
    use proptest::prelude::*;

    fn packets() -> Vec<Vec<u8>> {
        let h = |kind| PacketHeader {
            kind,
            robot_id: 7,
            session: 0,
            seq: 42,
            tick: 1234,
            stamp_ns: 99_000,
        };
        let mut s = SensorState::default();
        s.time_s = 1.5;
        s.joint_pos[3] = 0.25;
        let mut c = JointCommand::default();
        c.torque[2] = 12.0;
        let mut k = SimControl::default();
        k.command = cb_shm_types::sim_command::RESET;
        let mut out = Vec::new();
        let mut buf = [0u8; MAX_LEN];
        let n = encode_sensor(&mut buf, &h(PacketKind::Sensor), &s);
        out.push(buf[..n].to_vec());
        let n = encode_command(
            &mut buf,
            &h(PacketKind::Command),
            &WireCommand::from_joint_command(&c),
        );
        out.push(buf[..n].to_vec());
        let n = encode_control(&mut buf, &h(PacketKind::Control), &k);
        out.push(buf[..n].to_vec());
        out
    }

    proptest! {
        #![proptest_config(ProptestConfig {
            rng_seed: proptest::test_runner::RngSeed::Fixed(cb_runtime::fuzz::seed()),
            cases: cb_runtime::fuzz::cases(20_000),
            failure_persistence: None,
            ..ProptestConfig::default()
        })]

        #[test]
        fn any_datagram_decodes_or_is_refused_never_a_panic(
            bytes in prop::collection::vec(any::<u8>(), 0..700)
        ) {
            let _ = decode(&bytes);
        }

        #[test]
        fn a_mangled_packet_with_a_valid_crc_decodes_or_is_refused(
            which in 0usize..3,
            edits in prop::collection::vec((any::<usize>(), 0u8..6, any::<u8>()), 1..8),
            fix_crc in any::<bool>(),
        ) {
            // Past the CRC too, so the field checks behind it see mangled fields.
            let mut p = cb_runtime::fuzz::mutate(&packets()[which], &edits);
            if fix_crc && p.len() >= CRC_LEN {
                let n = p.len();
                finish_crc(&mut p, n);
            }
            if let Ok(pk) = decode(&p) {
                // Whatever decodes has the length of its kind.
                let want = match pk.header().kind {
                    PacketKind::Sensor => SENSOR_LEN,
                    PacketKind::Command => COMMAND_LEN,
                    PacketKind::Control => CONTROL_LEN,
                    PacketKind::Hello => usize::MAX,
                };
                prop_assert_eq!(p.len(), want);
            }
        }
    }
}
