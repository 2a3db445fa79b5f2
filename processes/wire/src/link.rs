//! One end of a UDP link speaking [`crate::protocol`]: sends with its own sequence numbers,
//! receives only valid, in-order packets of the expected kind from the configured peer, and
//! counts every datagram it drops and why.
//!
//! With a key ([`LinkAuth`]) the link speaks v2: it opens sessions ([`crate::session`]), tags
//! every packet and takes only packets whose tag verifies, before it believes anything in them.
//! Without one it speaks v1 (CRC only) and binds only when both its address and the peer's are
//! loopback: an unkeyed link off the machine is an error ([`LinkError::Unauthenticated`]).
//!
//! Used by the bridge (its peer is the robot controller) and by `cb-robot-emu` (its peer is the
//! bridge). Sending and receiving never allocate: the buffers live in the link.

use crate::key::LinkKey;
use crate::protocol::{
    encode_command_sealed, encode_control_sealed, encode_sensor_sealed, open, sensor_is_finite,
    DecodeError, Framing, Packet, PacketHeader, PacketKind, Seal, WireCommand, MAX_LEN,
};
use crate::session::{Outcome, Refusal, Role, Session};
use cb_shm_types::{SensorState, SimControl};
use std::net::{SocketAddr, UdpSocket};
use std::os::fd::AsRawFd;

/// Errors of the link itself (not of a packet: bad packets are counted, not errors).
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// The local address cannot be bound.
    #[error("cannot bind UDP {addr}: {source}")]
    Bind {
        /// The address.
        addr: SocketAddr,
        /// Why.
        source: std::io::Error,
    },
    /// An unkeyed link with an address off this machine.
    #[error("the robot link {local} ↔ {peer} has no key, and an unkeyed link may only join two loopback addresses: give both ends --key-file PATH (one key, made with `cb key new PATH`, copied to the other host), or bind 127.0.0.1")]
    Unauthenticated {
        /// The local address.
        local: SocketAddr,
        /// The peer's.
        peer: SocketAddr,
    },
    /// The socket failed (not a would-block).
    #[error("UDP socket: {0}")]
    Io(#[from] std::io::Error),
}

/// What a link received, sent and dropped. Every datagram received lands in exactly one of
/// `accepted`, `handshakes` or a drop counter.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkCounters {
    /// Datagrams received.
    pub received: u64,
    /// Valid packets handed to the caller.
    pub accepted: u64,
    /// Handshake messages taken (v2).
    pub handshakes: u64,
    /// Shorter than a header and a trailer.
    pub truncated: u64,
    /// Wrong magic.
    pub bad_magic: u64,
    /// Another protocol version.
    pub bad_version: u64,
    /// Unknown kind byte.
    pub unknown_kind: u64,
    /// Length field, datagram and kind disagree.
    pub bad_length: u64,
    /// CRC mismatch (v1).
    pub bad_crc: u64,
    /// A tag that does not verify (v2): a forgery, or another key.
    pub bad_mac: u64,
    /// A packet of an earlier session (v2), or an answer to a hello no longer open.
    pub stale_session: u64,
    /// A hello that is not the step this end expects (v2).
    pub bad_hello: u64,
    /// Opening hellos beyond one answer per `session::ANSWER_MIN_INTERVAL_NS`, or without a
    /// valid cookie beyond `session::OPENING_HELLOS_PER_MS` in a millisecond (v2).
    pub hello_limited: u64,
    /// Opening hellos whose cookie is not this robot's now: recorded in an earlier run (v2).
    pub stale_hello: u64,
    /// Opening hellos whose nonce was answered already: replayed (v2).
    pub replayed_hello: u64,
    /// Valid, but not from the configured peer address.
    pub foreign_source: u64,
    /// Valid, from the peer, but for another robot id.
    pub wrong_robot: u64,
    /// Valid, but a kind this end does not accept (a command sent to the bridge).
    pub wrong_kind: u64,
    /// Sequence number not above the highest accepted (replayed, duplicated, reordered).
    pub out_of_window: u64,
    /// This end's own packets sent back to it (v2: they verify under its own sending key).
    pub reflected: u64,
    /// A sensor packet holding NaN or infinity.
    pub non_finite: u64,
    /// Packets sent.
    pub sent: u64,
    /// Sends the kernel refused (peer not listening: ECONNREFUSED, buffer full).
    pub send_errors: u64,
    /// Data packets not sent because no session was open yet (v2).
    pub unsent_no_session: u64,
    /// Sessions opened (v2).
    pub sessions: u64,
    /// Receives that stopped at [`MAX_DATAGRAMS_PER_RECV`] with datagrams still queued (a
    /// flood): the rest wait for the next call, the caller's loop goes on.
    pub drain_limited: u64,
}

/// Most datagrams one [`UdpLink::recv`] call reads before it returns (chosen here: a 1 kHz
/// loop's socket work stays bounded, about 64 tag checks, whatever arrives; the genuine peer
/// sends one or two per tick).
pub const MAX_DATAGRAMS_PER_RECV: usize = 64;

/// Datagrams of a noise class (malformed, foreign, reflected, of the wrong kind) a run may see
/// before they are an alarm (chosen here: a stray datagram of an earlier run is not an attack;
/// a stream of them is).
pub const NOISE_ALARM_FLOOR: u64 = 10;

impl LinkCounters {
    /// Datagrams dropped, all reasons together.
    pub fn dropped(&self) -> u64 {
        self.malformed()
            + self.bad_mac
            + self.stale_session
            + self.bad_hello
            + self.hello_limited
            + self.stale_hello
            + self.replayed_hello
            + self.foreign_source
            + self.wrong_robot
            + self.wrong_kind
            + self.out_of_window
            + self.reflected
            + self.non_finite
    }

    /// Malformed datagrams, all reasons together.
    pub fn malformed(&self) -> u64 {
        self.truncated
            + self.bad_magic
            + self.bad_version
            + self.unknown_kind
            + self.bad_length
            + self.bad_crc
    }

    /// Every counter with its name (for reports).
    pub fn named(&self) -> [(&'static str, u64); 27] {
        [
            ("received", self.received),
            ("accepted", self.accepted),
            ("handshakes", self.handshakes),
            ("dropped", self.dropped()),
            ("truncated", self.truncated),
            ("bad_magic", self.bad_magic),
            ("bad_version", self.bad_version),
            ("unknown_kind", self.unknown_kind),
            ("bad_length", self.bad_length),
            ("bad_crc", self.bad_crc),
            ("bad_mac", self.bad_mac),
            ("stale_session", self.stale_session),
            ("bad_hello", self.bad_hello),
            ("hello_limited", self.hello_limited),
            ("stale_hello", self.stale_hello),
            ("replayed_hello", self.replayed_hello),
            ("foreign_source", self.foreign_source),
            ("wrong_robot", self.wrong_robot),
            ("wrong_kind", self.wrong_kind),
            ("out_of_window", self.out_of_window),
            ("reflected", self.reflected),
            ("non_finite", self.non_finite),
            ("sent", self.sent),
            ("send_errors", self.send_errors),
            ("unsent_no_session", self.unsent_no_session),
            ("sessions", self.sessions),
            ("drain_limited", self.drain_limited),
        ]
    }

    /// The refusals that make a run `degraded`: forged packets (`bad_mac`), packets of an
    /// earlier session (`stale_session`), refused packets of the live one (`out_of_window`),
    /// and, past [`NOISE_ALARM_FLOOR`] each, reflected packets, verified packets of the wrong
    /// kind, stale and replayed hellos, malformed datagrams and datagrams from another address
    /// (0 below the floor).
    pub fn alarms(&self) -> [(&'static str, u64); 9] {
        let noise = |n: u64| if n > NOISE_ALARM_FLOOR { n } else { 0 };
        [
            ("bad_mac", self.bad_mac),
            ("stale_session", self.stale_session),
            ("out_of_window", self.out_of_window),
            ("reflected", noise(self.reflected)),
            ("wrong_kind", noise(self.wrong_kind)),
            ("stale_hello", noise(self.stale_hello)),
            ("replayed_hello", noise(self.replayed_hello)),
            ("malformed", noise(self.malformed())),
            ("foreign_source", noise(self.foreign_source)),
        ]
    }

    fn count(&mut self, e: &DecodeError) {
        match e {
            DecodeError::Truncated { .. } => self.truncated += 1,
            DecodeError::BadMagic(_) => self.bad_magic += 1,
            DecodeError::BadVersion { .. } => self.bad_version += 1,
            DecodeError::UnknownKind(_) => self.unknown_kind += 1,
            DecodeError::BadLength { .. } => self.bad_length += 1,
            DecodeError::BadCrc { .. } => self.bad_crc += 1,
        }
    }

    fn refused(&mut self, r: Refusal) {
        match r {
            Refusal::BadMac => self.bad_mac += 1,
            Refusal::StaleSession => self.stale_session += 1,
            Refusal::BadHello => self.bad_hello += 1,
            Refusal::HelloLimited => self.hello_limited += 1,
            Refusal::OutOfWindow => self.out_of_window += 1,
            Refusal::Reflected => self.reflected += 1,
            Refusal::StaleHello => self.stale_hello += 1,
            Refusal::ReplayedHello => self.replayed_hello += 1,
            Refusal::WrongKind => self.wrong_kind += 1,
        }
    }
}

/// The key of an authenticated link and this end's side of its handshake.
#[derive(Debug, Clone)]
pub struct LinkAuth {
    /// The pre-shared link key.
    pub key: LinkKey,
    /// Initiator (the bridge) or responder (the robot).
    pub role: Role,
}

/// Configuration of a [`UdpLink`].
#[derive(Debug, Clone)]
pub struct LinkConfig {
    /// Local address to bind.
    pub local: SocketAddr,
    /// The peer: packets go there, and only packets from there are accepted.
    pub peer: SocketAddr,
    /// Robot id carried by every packet, both ways.
    pub robot_id: u32,
    /// The kinds this end accepts from the peer.
    pub accept: &'static [PacketKind],
    /// The key (v2); `None`: unkeyed v1, loopback only.
    pub auth: Option<LinkAuth>,
}

/// An unkeyed link may join only two loopback addresses ([`LinkError::Unauthenticated`]);
/// a keyed one any. [`UdpLink::bind`] checks it; a member checks it early with this, before
/// it joins its group.
pub fn check_addresses(local: SocketAddr, peer: SocketAddr, keyed: bool) -> Result<(), LinkError> {
    if keyed || (local.ip().is_loopback() && peer.ip().is_loopback()) {
        Ok(())
    } else {
        Err(LinkError::Unauthenticated { local, peer })
    }
}

/// One end of the link.
pub struct UdpLink {
    socket: UdpSocket,
    cfg: LinkConfig,
    session: Option<Session>,
    tx_seq: u64,
    rx_last_seq: u64,
    counters: LinkCounters,
    rx: [u8; 2048],
    tx: [u8; MAX_LEN],
    last_tx_len: usize,
}

impl UdpLink {
    /// Binds the local address (non-blocking socket). Refuses an unkeyed link that is not
    /// loopback on both ends.
    pub fn bind(cfg: LinkConfig) -> Result<Self, LinkError> {
        check_addresses(cfg.local, cfg.peer, cfg.auth.is_some())?;
        let socket = UdpSocket::bind(cfg.local).map_err(|source| LinkError::Bind {
            addr: cfg.local,
            source,
        })?;
        socket.set_nonblocking(true)?;
        let session = cfg
            .auth
            .as_ref()
            .map(|a| Session::new(a.role, a.key.bytes(), cfg.robot_id));
        Ok(Self {
            socket,
            cfg,
            session,
            tx_seq: 0,
            rx_last_seq: 0,
            counters: LinkCounters::default(),
            rx: [0; 2048],
            tx: [0; MAX_LEN],
            last_tx_len: 0,
        })
    }

    /// The bound local address.
    pub fn local_addr(&self) -> Result<SocketAddr, LinkError> {
        Ok(self.socket.local_addr()?)
    }

    /// The counters so far.
    pub fn counters(&self) -> &LinkCounters {
        &self.counters
    }

    /// Whether the link is authenticated (v2).
    pub fn authenticated(&self) -> bool {
        self.session.is_some()
    }

    /// v2: whether a session is open (data can flow). v1: always.
    pub fn ready(&self) -> bool {
        self.session.as_ref().is_none_or(|s| s.current_id() != 0)
    }

    /// The bytes of the last datagram sent (tests that replay a capture).
    pub fn last_sent(&self) -> &[u8] {
        &self.tx[..self.last_tx_len]
    }

    /// Changes the peer (a robot-emu told where the bridge is only once it is up).
    pub fn set_peer(&mut self, peer: SocketAddr) {
        self.cfg.peer = peer;
    }

    /// Encodes the next data packet of `kind` straight into the send buffer (`encode` writes
    /// the body under the header and seal it is given) and sends it; returns its send stamp,
    /// `None` (counted) when no session is open and nothing went out.
    fn send_data(
        &mut self,
        kind: PacketKind,
        tick: u64,
        encode: impl FnOnce(&mut [u8], &PacketHeader, Seal<'_>) -> usize,
    ) -> Result<Option<u64>, LinkError> {
        let stamp_ns = cb_runtime::clock::monotonic_ns();
        let (session, seq, seal) = match &mut self.session {
            None => {
                self.tx_seq += 1;
                (0, self.tx_seq, Seal::Crc)
            }
            Some(s) => match s.next_tx() {
                Some((id, seq, key)) => (id, seq, Seal::Mac(key)),
                None => {
                    self.counters.unsent_no_session += 1;
                    return Ok(None);
                }
            },
        };
        let h = PacketHeader {
            kind,
            robot_id: self.cfg.robot_id,
            session,
            seq,
            tick,
            stamp_ns,
        };
        let n = encode(&mut self.tx, &h, seal);
        self.send(n)?;
        Ok(Some(stamp_ns))
    }

    fn send(&mut self, len: usize) -> Result<(), LinkError> {
        self.last_tx_len = len;
        match self.socket.send_to(&self.tx[..len], self.cfg.peer) {
            Ok(_) => {
                self.counters.sent += 1;
                Ok(())
            }
            // The peer is not (yet) listening, or the buffer is full: counted, not fatal.
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::ConnectionRefused
                ) =>
            {
                self.counters.send_errors += 1;
                Ok(())
            }
            Err(e) => Err(e.into()),
        }
    }

    /// Sends the sensor state of `tick`; returns the packet's send stamp (ns), also when no
    /// session is open yet and nothing went out.
    pub fn send_sensor(&mut self, tick: u64, s: &SensorState) -> Result<u64, LinkError> {
        let sent = self.send_data(PacketKind::Sensor, tick, |b, h, seal| {
            encode_sensor_sealed(b, h, s, seal)
        })?;
        Ok(sent.unwrap_or_else(cb_runtime::clock::monotonic_ns))
    }

    /// Sends a command (not sent, and counted, while no session is open).
    pub fn send_command(&mut self, c: &WireCommand) -> Result<(), LinkError> {
        self.send_data(PacketKind::Command, c.tick, |b, h, seal| {
            encode_command_sealed(b, h, c, seal)
        })
        .map(drop)
    }

    /// Sends a control request (not sent, and counted, while no session is open).
    pub fn send_control(&mut self, tick: u64, c: &SimControl) -> Result<(), LinkError> {
        self.send_data(PacketKind::Control, tick, |b, h, seal| {
            encode_control_sealed(b, h, c, seal)
        })
        .map(drop)
    }

    /// v2 initiator: sends the hello or confirmation due now, if any.
    fn handshake(&mut self) -> Result<(), LinkError> {
        let Some(s) = &mut self.session else {
            return Ok(());
        };
        if let Some(n) = s.poll(cb_runtime::clock::monotonic_ns(), &mut self.tx) {
            self.send(n)?;
        }
        Ok(())
    }

    /// The next valid packet, waiting at most `timeout_ns` (0: only what is queued). Invalid
    /// datagrams are counted and skipped, at most [`MAX_DATAGRAMS_PER_RECV`] a call (then it
    /// returns `None` and counts `drain_limited`); handshake messages are answered here.
    pub fn recv(&mut self, timeout_ns: u64) -> Result<Option<Packet>, LinkError> {
        self.handshake()?;
        let t0 = if timeout_ns > 0 {
            cb_runtime::clock::monotonic_ns()
        } else {
            0
        };
        let mut read = 0usize;
        loop {
            if read >= MAX_DATAGRAMS_PER_RECV {
                self.counters.drain_limited += 1;
                return Ok(None);
            }
            match self.socket.recv_from(&mut self.rx) {
                Ok((n, src)) => {
                    read += 1;
                    if let Some(p) = self.check(n, src)? {
                        return Ok(Some(p));
                    }
                }
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                    if timeout_ns == 0 {
                        return Ok(None);
                    }
                    let waited = cb_runtime::clock::monotonic_ns() - t0;
                    if waited >= timeout_ns {
                        return Ok(None);
                    }
                    // Wake for the next hello too, while a handshake is under way.
                    let wait = if self.ready() {
                        timeout_ns - waited
                    } else {
                        (timeout_ns - waited).min(crate::session::HELLO_INTERVAL_NS)
                    };
                    self.poll_readable(wait)?;
                    self.handshake()?;
                }
                // A previous send to a closed port reports ECONNREFUSED on the next receive.
                Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => {
                    self.counters.send_errors += 1;
                }
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => return Ok(None),
                Err(e) => return Err(e.into()),
            }
        }
    }

    /// Blocks until the socket is readable or `ns` passed (`ppoll`, ns resolution).
    fn poll_readable(&self, ns: u64) -> Result<(), LinkError> {
        let mut fds = libc::pollfd {
            fd: self.socket.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        };
        let ts = libc::timespec {
            tv_sec: (ns / 1_000_000_000) as libc::time_t,
            tv_nsec: (ns % 1_000_000_000) as libc::c_long,
        };
        // SAFETY: one valid pollfd, a valid timespec, no signal mask.
        let r = unsafe { libc::ppoll(&mut fds, 1, &ts, core::ptr::null()) };
        if r < 0 {
            let e = std::io::Error::last_os_error();
            if e.kind() != std::io::ErrorKind::Interrupted {
                return Err(e.into());
            }
        }
        Ok(())
    }

    fn check(&mut self, n: usize, src: SocketAddr) -> Result<Option<Packet>, LinkError> {
        self.counters.received += 1;
        let framing = if self.session.is_some() {
            Framing::Mac
        } else {
            Framing::Crc
        };
        let frame = match open(&self.rx[..n], framing) {
            Ok(f) => f,
            Err(e) => {
                self.counters.count(&e);
                return Ok(None);
            }
        };
        // Cheap before the tag: only the peer's address is looked at further.
        if src != self.cfg.peer {
            self.counters.foreign_source += 1;
            return Ok(None);
        }
        let p = match &mut self.session {
            None => {
                if let Err(e) = frame.check_crc() {
                    self.counters.count(&e);
                    return Ok(None);
                }
                let p = frame.parse();
                if p.header().robot_id == self.cfg.robot_id
                    && self.cfg.accept.contains(&p.header().kind)
                {
                    if p.header().seq <= self.rx_last_seq {
                        self.counters.out_of_window += 1;
                        return Ok(None);
                    }
                    self.rx_last_seq = p.header().seq;
                }
                p
            }
            Some(s) => {
                let before = s.opened;
                let out = s.on_frame(&frame, cb_runtime::clock::monotonic_ns(), &mut self.tx);
                self.counters.sessions += s.opened - before;
                match out {
                    Outcome::Data(p) => p,
                    Outcome::Handshake { reply, .. } => {
                        self.counters.handshakes += 1;
                        if let Some(len) = reply {
                            self.send(len)?;
                        }
                        return Ok(None);
                    }
                    Outcome::Refused(r) => {
                        self.counters.refused(r);
                        return Ok(None);
                    }
                }
            }
        };
        let h = *p.header();
        if h.robot_id != self.cfg.robot_id {
            self.counters.wrong_robot += 1;
            return Ok(None);
        }
        if !self.cfg.accept.contains(&h.kind) {
            self.counters.wrong_kind += 1;
            return Ok(None);
        }
        if let Packet::Sensor(_, s) = &p {
            if !sensor_is_finite(s) {
                // Its sequence number still counts: a replay of it is out of the window.
                self.counters.non_finite += 1;
                return Ok(None);
            }
        }
        self.counters.accepted += 1;
        Ok(Some(p))
    }
}
