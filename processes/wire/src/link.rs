//! One end of a UDP link speaking [`crate::protocol`]: sends with its own sequence numbers,
//! receives only valid, in-order packets of the expected kind from the configured peer, and
//! counts every datagram it drops and why.
//!
//! Used by the bridge (its peer is the robot controller) and by `cb-robot-emu` (its peer is the
//! bridge). Sending and receiving never allocate: the buffers live in the link.

use crate::protocol::{
    decode, encode_command, encode_control, encode_sensor, sensor_is_finite, DecodeError, Packet,
    PacketHeader, PacketKind, WireCommand, MAX_LEN,
};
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
    /// The socket failed (not a would-block).
    #[error("UDP socket: {0}")]
    Io(#[from] std::io::Error),
}

/// What a link received, sent and dropped. Every datagram received lands in exactly one of
/// `accepted` or a drop counter.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkCounters {
    /// Datagrams received.
    pub received: u64,
    /// Valid packets handed to the caller.
    pub accepted: u64,
    /// Shorter than a header and a CRC.
    pub truncated: u64,
    /// Wrong magic.
    pub bad_magic: u64,
    /// Another protocol version.
    pub bad_version: u64,
    /// Unknown kind byte.
    pub unknown_kind: u64,
    /// Length field, datagram and kind disagree.
    pub bad_length: u64,
    /// CRC mismatch.
    pub bad_crc: u64,
    /// Valid, but not from the configured peer address.
    pub foreign_source: u64,
    /// Valid, from the peer, but for another robot id.
    pub wrong_robot: u64,
    /// Valid, but a kind this end does not accept (a command sent to the bridge).
    pub wrong_kind: u64,
    /// Sequence number not above the last accepted one (replayed, duplicated, reordered).
    pub out_of_order: u64,
    /// A sensor packet holding NaN or infinity.
    pub non_finite: u64,
    /// Packets sent.
    pub sent: u64,
    /// Sends the kernel refused (peer not listening: ECONNREFUSED, buffer full).
    pub send_errors: u64,
}

impl LinkCounters {
    /// Datagrams dropped, all reasons together.
    pub fn dropped(&self) -> u64 {
        self.truncated
            + self.bad_magic
            + self.bad_version
            + self.unknown_kind
            + self.bad_length
            + self.bad_crc
            + self.foreign_source
            + self.wrong_robot
            + self.wrong_kind
            + self.out_of_order
            + self.non_finite
    }

    /// Every counter with its name (for reports).
    pub fn named(&self) -> [(&'static str, u64); 16] {
        [
            ("received", self.received),
            ("accepted", self.accepted),
            ("dropped", self.dropped()),
            ("truncated", self.truncated),
            ("bad_magic", self.bad_magic),
            ("bad_version", self.bad_version),
            ("unknown_kind", self.unknown_kind),
            ("bad_length", self.bad_length),
            ("bad_crc", self.bad_crc),
            ("foreign_source", self.foreign_source),
            ("wrong_robot", self.wrong_robot),
            ("wrong_kind", self.wrong_kind),
            ("out_of_order", self.out_of_order),
            ("non_finite", self.non_finite),
            ("sent", self.sent),
            ("send_errors", self.send_errors),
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
}

/// Configuration of a [`UdpLink`].
#[derive(Debug, Clone, Copy)]
pub struct LinkConfig {
    /// Local address to bind.
    pub local: SocketAddr,
    /// The peer: packets go there, and only packets from there are accepted.
    pub peer: SocketAddr,
    /// Robot id carried by every packet, both ways.
    pub robot_id: u32,
    /// The kinds this end accepts from the peer.
    pub accept: &'static [PacketKind],
}

/// One end of the link.
pub struct UdpLink {
    socket: UdpSocket,
    cfg: LinkConfig,
    tx_seq: u64,
    rx_last_seq: u64,
    counters: LinkCounters,
    rx: [u8; 2048],
    tx: [u8; MAX_LEN],
}

impl UdpLink {
    /// Binds the local address (non-blocking socket).
    pub fn bind(cfg: LinkConfig) -> Result<Self, LinkError> {
        let socket = UdpSocket::bind(cfg.local).map_err(|source| LinkError::Bind {
            addr: cfg.local,
            source,
        })?;
        socket.set_nonblocking(true)?;
        Ok(Self {
            socket,
            cfg,
            tx_seq: 0,
            rx_last_seq: 0,
            counters: LinkCounters::default(),
            rx: [0; 2048],
            tx: [0; MAX_LEN],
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

    /// Changes the peer (a robot-emu told where the bridge is only once it is up).
    pub fn set_peer(&mut self, peer: SocketAddr) {
        self.cfg.peer = peer;
    }

    fn next_header(&mut self, kind: PacketKind, tick: u64) -> PacketHeader {
        self.tx_seq += 1;
        PacketHeader {
            kind,
            robot_id: self.cfg.robot_id,
            seq: self.tx_seq,
            tick,
            stamp_ns: cb_runtime::clock::monotonic_ns(),
        }
    }

    fn send(&mut self, len: usize) -> Result<(), LinkError> {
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

    /// Sends the sensor state of `tick`; returns the packet's send stamp (ns).
    pub fn send_sensor(&mut self, tick: u64, s: &SensorState) -> Result<u64, LinkError> {
        let h = self.next_header(PacketKind::Sensor, tick);
        let n = encode_sensor(&mut self.tx, &h, s);
        self.send(n)?;
        Ok(h.stamp_ns)
    }

    /// Sends a command.
    pub fn send_command(&mut self, c: &WireCommand) -> Result<(), LinkError> {
        let h = self.next_header(PacketKind::Command, c.tick);
        let n = encode_command(&mut self.tx, &h, c);
        self.send(n)
    }

    /// Sends a control request.
    pub fn send_control(&mut self, tick: u64, c: &SimControl) -> Result<(), LinkError> {
        let h = self.next_header(PacketKind::Control, tick);
        let n = encode_control(&mut self.tx, &h, c);
        self.send(n)
    }

    /// The next valid packet, waiting at most `timeout_ns` (0: only what is queued). Invalid
    /// datagrams are counted and skipped.
    pub fn recv(&mut self, timeout_ns: u64) -> Result<Option<Packet>, LinkError> {
        let t0 = if timeout_ns > 0 {
            cb_runtime::clock::monotonic_ns()
        } else {
            0
        };
        loop {
            match self.socket.recv_from(&mut self.rx) {
                Ok((n, src)) => {
                    if let Some(p) = self.check(n, src) {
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
                    self.poll_readable(timeout_ns - waited)?;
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

    fn check(&mut self, n: usize, src: SocketAddr) -> Option<Packet> {
        self.counters.received += 1;
        let p = match decode(&self.rx[..n]) {
            Ok(p) => p,
            Err(e) => {
                self.counters.count(&e);
                return None;
            }
        };
        let h = *p.header();
        if src != self.cfg.peer {
            self.counters.foreign_source += 1;
            return None;
        }
        if h.robot_id != self.cfg.robot_id {
            self.counters.wrong_robot += 1;
            return None;
        }
        if !self.cfg.accept.contains(&h.kind) {
            self.counters.wrong_kind += 1;
            return None;
        }
        if h.seq <= self.rx_last_seq {
            self.counters.out_of_order += 1;
            return None;
        }
        if let Packet::Sensor(_, s) = &p {
            if !sensor_is_finite(s) {
                // Its sequence number still counts: a replay of it is out of order.
                self.rx_last_seq = h.seq;
                self.counters.non_finite += 1;
                return None;
            }
        }
        self.rx_last_seq = h.seq;
        self.counters.accepted += 1;
        Some(p)
    }
}
