//! The v2 session handshake and per-session receive state, without sockets.
//!
//! Three hellos open a session ([`crate::protocol::Hello`]; the bridge is the initiator, the
//! robot the responder):
//!
//! 1. initiator → responder: its fresh nonce `n_i`, echo 0, tagged with the hello key;
//! 2. responder → initiator: its fresh nonce `n_r`, echo `n_i`, tagged with the hello key. The
//!    responder derives the session ([`SessionKey::derive`] of the link key, the robot id,
//!    `n_i` and `n_r`) as *pending*: its current session, if any, goes on;
//! 3. initiator → responder: nonce `n_i`, echo `n_r`, tagged with the **session** key and
//!    carrying its id. The responder, finding it verifies under the pending key, makes that
//!    session current (so does any packet of the session that verifies). The initiator repeats
//!    it every [`HELLO_INTERVAL_NS`] until the responder's first packet of the session comes.
//!
//! A replayed hello of step 1 costs the responder one answer (at most one per
//! [`ANSWER_MIN_INTERVAL_NS`]) and replaces only the pending session; a replayed step 2 or 3
//! matches no nonce in use. So a recorded handshake opens nothing, and packets of an earlier
//! session are refused: counted `stale_session` when their tag verifies under one of the last
//! [`EARLIER_SESSIONS`] sessions' keys this end still holds, else `bad_mac`.
//!
//! Within a session each direction's sequence numbers start at 1 and rise by one per packet;
//! the receiver takes only packets above the highest it has accepted (the window is "newer than
//! everything seen": a control link wants no stale state). The check comes after the tag's, so
//! a forged packet never moves it.

use crate::mac::{hello_key, MacKey, SessionKey};
use crate::protocol::{encode_hello, Frame, Hello, Packet, PacketHeader, PacketKind};

/// An initiator repeats its hello (and its confirmation) this often until answered, ns
/// (chosen here: a lost datagram costs a lockstep start 50 ms, a realtime one 50 ticks of
/// passive hold).
pub const HELLO_INTERVAL_NS: u64 = 50_000_000;
/// A responder answers at most one opening hello per this interval, ns (chosen here: bounds
/// the work a flood of replayed hellos puts on the robot's loop to one key derivation and one
/// `getrandom` per 10 ms).
pub const ANSWER_MIN_INTERVAL_NS: u64 = 10_000_000;
/// An initiator whose session brought nothing for this long opens a new one, ns (chosen here:
/// the robot restarted and lost its session; a lockstep robot says its state every 100 ms).
pub const REOPEN_AFTER_NS: u64 = 1_000_000_000;
/// Earlier sessions whose keys are kept to tell their packets from forgeries (chosen here).
pub const EARLIER_SESSIONS: usize = 4;

/// Which side of the handshake this end is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// Opens sessions (the bridge).
    Initiator,
    /// Answers them (the robot's controller).
    Responder,
}

/// Why an authenticated link refused a datagram.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refusal {
    /// The tag does not verify under any key this end holds for the session it names.
    BadMac,
    /// A packet of an earlier session (its tag verifies under that session's key), or an
    /// answer to a hello that is no longer open.
    StaleSession,
    /// A hello that is not the step this end expects (an opening hello sent to an initiator).
    BadHello,
    /// An opening hello within [`ANSWER_MIN_INTERVAL_NS`] of the last one answered.
    HelloLimited,
    /// Sequence number not above the highest accepted in the session.
    OutOfWindow,
}

/// What [`Session::on_frame`] made of a datagram.
// Returned on the stack in the hard loop: boxing the packet would allocate per packet.
#[allow(clippy::large_enum_variant)]
#[derive(Debug)]
pub enum Outcome {
    /// A data packet of the current session, tag and window checked.
    Data(Packet),
    /// A handshake step, taken; `reply` bytes of the answer (if any) are in the caller's buffer.
    Handshake {
        /// Length of the hello to send back (in `out`), if any.
        reply: Option<usize>,
        /// Whether a session became current with it.
        opened: bool,
    },
    /// Refused, and why.
    Refused(Refusal),
}

#[derive(Debug)]
struct Live {
    key: SessionKey,
    rx_high: u64,
    tx_seq: u64,
    /// Initiator: the session's confirmation is still to be repeated (nothing came in it yet).
    confirming: bool,
    /// Initiator: the responder's nonce, for the confirmation.
    peer_nonce: [u8; 32],
}

#[derive(Debug)]
enum Pending {
    /// Initiator: the hello it sent and waits an answer to.
    Opening { nonce: [u8; 32] },
    /// Responder: the session it answered and waits to be confirmed.
    Answered { key: SessionKey },
}

/// One end's sessions (see the module docs).
#[derive(Debug)]
pub struct Session {
    role: Role,
    link_key: [u8; 32],
    robot_id: u32,
    hello: MacKey,
    current: Option<Live>,
    pending: Option<Pending>,
    earlier: [Option<SessionKey>; EARLIER_SESSIONS],
    earlier_next: usize,
    last_hello_ns: u64,
    last_rx_ns: u64,
    /// Sessions made current.
    pub opened: u64,
}

fn fresh_nonce() -> Option<[u8; 32]> {
    let mut n = [0u8; 32];
    crate::key::random_bytes(&mut n).ok().map(|_| n)
}

impl Session {
    /// The sessions of one end of a link with `link_key` on `robot_id`.
    pub fn new(role: Role, link_key: &[u8; 32], robot_id: u32) -> Self {
        Self {
            role,
            link_key: *link_key,
            robot_id,
            hello: hello_key(link_key),
            current: None,
            pending: None,
            earlier: Default::default(),
            earlier_next: 0,
            last_hello_ns: 0,
            last_rx_ns: 0,
            opened: 0,
        }
    }

    /// The current session's id (0: none yet).
    pub fn current_id(&self) -> u64 {
        self.current.as_ref().map_or(0, |l| l.key.id)
    }

    /// Sealing for the next data packet: the session id, the sequence number and the key.
    /// `None` while no session is current (the packet is not sent).
    pub fn next_tx(&mut self) -> Option<(u64, u64, &MacKey)> {
        let l = self.current.as_mut()?;
        l.tx_seq += 1;
        Some((l.key.id, l.tx_seq, &l.key.key))
    }

    fn retire(&mut self, l: Live) {
        self.earlier[self.earlier_next] = Some(l.key);
        self.earlier_next = (self.earlier_next + 1) % EARLIER_SESSIONS;
    }

    fn make_current(&mut self, key: SessionKey, peer_nonce: [u8; 32]) {
        if let Some(old) = self.current.take() {
            self.retire(old);
        }
        self.current = Some(Live {
            key,
            rx_high: 0,
            tx_seq: 0,
            confirming: self.role == Role::Initiator,
            peer_nonce,
        });
        self.opened += 1;
    }

    fn hello_packet(
        &self,
        out: &mut [u8],
        session: u64,
        m: &Hello,
        key: &MacKey,
        now: u64,
    ) -> usize {
        let h = PacketHeader {
            kind: PacketKind::Hello,
            robot_id: self.robot_id,
            session,
            seq: 0,
            tick: 0,
            stamp_ns: now,
        };
        encode_hello(out, &h, m, key)
    }

    /// Initiator, on every turn of its loop: the hello or confirmation to send now, if any
    /// (its length in `out`). A responder never sends unasked.
    pub fn poll(&mut self, now: u64, out: &mut [u8]) -> Option<usize> {
        if self.role != Role::Initiator
            || (self.last_hello_ns != 0
                && now.saturating_sub(self.last_hello_ns) < HELLO_INTERVAL_NS)
        {
            return None;
        }
        if let Some(l) = &self.current {
            if l.confirming {
                self.last_hello_ns = now;
                let m = Hello {
                    nonce: [0; 32],
                    echo: l.peer_nonce,
                };
                return Some(self.hello_packet(out, l.key.id, &m, &l.key.key, now));
            }
            if now.saturating_sub(self.last_rx_ns) < REOPEN_AFTER_NS {
                return None;
            }
        }
        let nonce = match &self.pending {
            Some(Pending::Opening { nonce }) => *nonce,
            _ => {
                let n = fresh_nonce()?;
                self.pending = Some(Pending::Opening { nonce: n });
                n
            }
        };
        self.last_hello_ns = now;
        let m = Hello {
            nonce,
            echo: [0; 32],
        };
        Some(self.hello_packet(out, 0, &m, &self.hello, now))
    }

    fn earlier_verifies(&self, f: &Frame<'_>) -> bool {
        let id = f.session();
        self.earlier
            .iter()
            .flatten()
            .any(|k| k.id == id && f.check_tag(&k.key))
    }

    /// Takes one datagram whose framing checked; a hello's answer goes into `out`.
    pub fn on_frame(&mut self, f: &Frame<'_>, now: u64, out: &mut [u8]) -> Outcome {
        let id = f.session();
        // The key the header's session id asks for; nothing of the packet is believed before
        // its tag verifies under it.
        let current = self
            .current
            .as_ref()
            .is_some_and(|l| l.key.id == id && id != 0);
        let verified_current = current
            && self
                .current
                .as_ref()
                .is_some_and(|l| f.check_tag(&l.key.key));
        if current && !verified_current {
            return Outcome::Refused(Refusal::BadMac);
        }
        if f.kind() == PacketKind::Hello {
            return self.on_hello(f, verified_current, now, out);
        }
        if !verified_current {
            // A data packet of the pending session confirms it (the confirmation was lost).
            let promoted = match &self.pending {
                Some(Pending::Answered { key }) if key.id == id && f.check_tag(&key.key) => {
                    if let Some(Pending::Answered { key }) = self.pending.take() {
                        self.make_current(key, [0; 32]);
                    }
                    true
                }
                _ => false,
            };
            if !promoted {
                return Outcome::Refused(if id != 0 && self.earlier_verifies(f) {
                    Refusal::StaleSession
                } else {
                    Refusal::BadMac
                });
            }
        }
        let p = f.parse();
        let Some(l) = self.current.as_mut() else {
            return Outcome::Refused(Refusal::BadMac);
        };
        if p.header().seq <= l.rx_high {
            return Outcome::Refused(Refusal::OutOfWindow);
        }
        l.rx_high = p.header().seq;
        l.confirming = false;
        self.last_rx_ns = now;
        Outcome::Data(p)
    }

    fn on_hello(
        &mut self,
        f: &Frame<'_>,
        verified_current: bool,
        now: u64,
        out: &mut [u8],
    ) -> Outcome {
        let id = f.session();
        if verified_current {
            // A repeated confirmation of the current session: nothing to do.
            return Outcome::Handshake {
                reply: None,
                opened: false,
            };
        }
        match self.role {
            Role::Responder if id != 0 => {
                // Step 3: the confirmation of the pending session.
                let ok = matches!(&self.pending, Some(Pending::Answered { key }) if key.id == id && f.check_tag(&key.key));
                if !ok {
                    return Outcome::Refused(if self.earlier_verifies(f) {
                        Refusal::StaleSession
                    } else {
                        Refusal::BadMac
                    });
                }
                if let Some(Pending::Answered { key }) = self.pending.take() {
                    self.make_current(key, [0; 32]);
                }
                self.last_rx_ns = now;
                Outcome::Handshake {
                    reply: None,
                    opened: true,
                }
            }
            Role::Responder => {
                // Step 1: an opening hello.
                if !f.check_tag(&self.hello) {
                    return Outcome::Refused(Refusal::BadMac);
                }
                let Packet::Hello(h, m) = f.parse() else {
                    return Outcome::Refused(Refusal::BadHello);
                };
                if m.echo != [0; 32] || h.robot_id != self.robot_id {
                    return Outcome::Refused(Refusal::BadHello);
                }
                if self.last_hello_ns != 0
                    && now.saturating_sub(self.last_hello_ns) < ANSWER_MIN_INTERVAL_NS
                {
                    return Outcome::Refused(Refusal::HelloLimited);
                }
                let Some(n_r) = fresh_nonce() else {
                    return Outcome::Refused(Refusal::HelloLimited);
                };
                self.last_hello_ns = now;
                let key = SessionKey::derive(&self.link_key, self.robot_id, &m.nonce, &n_r);
                self.pending = Some(Pending::Answered { key });
                let answer = Hello {
                    nonce: n_r,
                    echo: m.nonce,
                };
                let n = self.hello_packet(out, 0, &answer, &self.hello, now);
                Outcome::Handshake {
                    reply: Some(n),
                    opened: false,
                }
            }
            Role::Initiator => {
                // Step 2: the answer to our opening hello.
                if id != 0 || !f.check_tag(&self.hello) {
                    return Outcome::Refused(if id != 0 && self.earlier_verifies(f) {
                        Refusal::StaleSession
                    } else {
                        Refusal::BadMac
                    });
                }
                let Packet::Hello(h, m) = f.parse() else {
                    return Outcome::Refused(Refusal::BadHello);
                };
                let open = match &self.pending {
                    Some(Pending::Opening { nonce }) => Some(*nonce),
                    _ => None,
                };
                if m.echo == [0; 32] || h.robot_id != self.robot_id {
                    return Outcome::Refused(Refusal::BadHello);
                }
                let Some(n_i) = open.filter(|n| *n == m.echo) else {
                    // An answer to a hello no longer open (late, or replayed).
                    return Outcome::Refused(Refusal::StaleSession);
                };
                self.pending = None;
                let key = SessionKey::derive(&self.link_key, self.robot_id, &n_i, &m.nonce);
                self.make_current(key, m.nonce);
                self.last_rx_ns = now;
                // Confirm at once.
                self.last_hello_ns = 0;
                let reply = self.poll(now, out);
                Outcome::Handshake {
                    reply,
                    opened: true,
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::{encode_command_sealed, open, Framing, Seal, WireCommand, MAX_LEN};

    const MS: u64 = 1_000_000;

    fn pair() -> (Session, Session) {
        let k = [5u8; 32];
        (
            Session::new(Role::Initiator, &k, 1),
            Session::new(Role::Responder, &k, 1),
        )
    }

    /// Runs the three hellos; returns the time after.
    fn handshake(i: &mut Session, r: &mut Session, now: u64) -> u64 {
        let mut a = [0u8; MAX_LEN];
        let mut b = [0u8; MAX_LEN];
        let n = i.poll(now, &mut a).expect("opening hello");
        let Outcome::Handshake { reply: Some(m), .. } =
            r.on_frame(&open(&a[..n], Framing::Mac).unwrap(), now, &mut b)
        else {
            panic!("no answer")
        };
        let Outcome::Handshake {
            reply: Some(c),
            opened: true,
        } = i.on_frame(&open(&b[..m], Framing::Mac).unwrap(), now, &mut a)
        else {
            panic!("answer not taken")
        };
        let Outcome::Handshake { opened: true, .. } =
            r.on_frame(&open(&a[..c], Framing::Mac).unwrap(), now, &mut b)
        else {
            panic!("confirmation not taken")
        };
        assert_eq!(i.current_id(), r.current_id());
        now + MS
    }

    fn command(s: &mut Session, buf: &mut [u8]) -> usize {
        let (session, seq, key) = s.next_tx().expect("a session");
        let h = PacketHeader {
            kind: PacketKind::Command,
            robot_id: 1,
            session,
            seq,
            tick: seq,
            stamp_ns: 0,
        };
        let c = WireCommand {
            tick: seq,
            sensor_stamp_ns: 0,
            torque: [1.0; 10],
            mode: 0,
            flags: 0,
        };
        encode_command_sealed(buf, &h, &c, Seal::Mac(key))
    }

    fn feed(s: &mut Session, d: &[u8], now: u64) -> Outcome {
        let mut out = [0u8; MAX_LEN];
        s.on_frame(&open(d, Framing::Mac).unwrap(), now, &mut out)
    }

    #[test]
    fn three_hellos_open_a_session_and_its_packets_pass_in_order() {
        let (mut i, mut r) = pair();
        assert!(i.next_tx().is_none(), "nothing is sent before a session");
        let now = handshake(&mut i, &mut r, MS);
        let mut buf = [0u8; MAX_LEN];
        let n = command(&mut i, &mut buf);
        let first = buf[..n].to_vec();
        assert!(matches!(feed(&mut r, &first, now), Outcome::Data(_)));
        assert!(matches!(
            feed(&mut r, &first, now),
            Outcome::Refused(Refusal::OutOfWindow)
        ));
        let n = command(&mut i, &mut buf);
        assert!(matches!(feed(&mut r, &buf[..n], now), Outcome::Data(_)));
    }

    #[test]
    fn a_forged_packet_moves_nothing_and_an_earlier_sessions_packet_is_stale() {
        let (mut i, mut r) = pair();
        let now = handshake(&mut i, &mut r, MS);
        let mut buf = [0u8; MAX_LEN];
        let n = command(&mut i, &mut buf);
        let old = buf[..n].to_vec();
        // A forgery of the current session with seq near u64::MAX: refused, window unmoved.
        let mut forged = old.clone();
        forged[24..32].copy_from_slice(&(u64::MAX - 1).to_le_bytes());
        assert!(matches!(
            feed(&mut r, &forged, now),
            Outcome::Refused(Refusal::BadMac)
        ));
        assert!(
            matches!(feed(&mut r, &old, now), Outcome::Data(_)),
            "the genuine one passes"
        );
        // Another key entirely.
        let mut other = Session::new(Role::Initiator, &[6; 32], 1);
        let mut rr = Session::new(Role::Responder, &[6; 32], 1);
        handshake(&mut other, &mut rr, now);
        let n = command(&mut other, &mut buf);
        assert!(matches!(
            feed(&mut r, &buf[..n], now),
            Outcome::Refused(Refusal::BadMac)
        ));
        // A new session (the bridge restarted); the old session's packets are stale.
        let mut i2 = Session::new(Role::Initiator, &[5; 32], 1);
        let now = handshake(&mut i2, &mut r, now + 2 * HELLO_INTERVAL_NS);
        assert_eq!(r.opened, 2);
        assert!(matches!(
            feed(&mut r, &old, now),
            Outcome::Refused(Refusal::StaleSession)
        ));
        let n = command(&mut i2, &mut buf);
        assert!(matches!(feed(&mut r, &buf[..n], now), Outcome::Data(_)));
    }

    #[test]
    fn a_replayed_handshake_opens_nothing() {
        let (mut i, mut r) = pair();
        let mut a = [0u8; MAX_LEN];
        let mut b = [0u8; MAX_LEN];
        let n = i.poll(MS, &mut a).unwrap();
        let hello1 = a[..n].to_vec();
        let now = handshake(&mut i, &mut r, 2 * MS + HELLO_INTERVAL_NS);
        let live = r.current_id();
        // The recorded opening hello, replayed later: answered (pending only), current unchanged.
        let t = now + ANSWER_MIN_INTERVAL_NS;
        let Outcome::Handshake { reply: Some(m), .. } =
            r.on_frame(&open(&hello1, Framing::Mac).unwrap(), t, &mut b)
        else {
            panic!()
        };
        assert_eq!(r.current_id(), live);
        // Its answer reaches the initiator, which has no hello open with that nonce.
        assert!(matches!(
            feed(&mut i, &b[..m], t),
            Outcome::Refused(Refusal::StaleSession)
        ));
        // A flood of opening hellos is answered once per interval.
        assert!(matches!(
            feed(&mut r, &hello1, t + 1),
            Outcome::Refused(Refusal::HelloLimited)
        ));
        let n = command(&mut i, &mut a);
        assert!(
            matches!(feed(&mut r, &a[..n], t + 2), Outcome::Data(_)),
            "the live session goes on"
        );
        // A hello under another link key is a bad tag.
        let mut stranger = Session::new(Role::Initiator, &[9; 32], 1);
        let n = stranger.poll(t, &mut a).unwrap();
        assert!(matches!(
            feed(&mut r, &a[..n], t + 20 * MS),
            Outcome::Refused(Refusal::BadMac)
        ));
    }

    #[test]
    fn a_lost_confirmation_is_repeated_and_a_data_packet_also_confirms() {
        let (mut i, mut r) = pair();
        let mut a = [0u8; MAX_LEN];
        let mut b = [0u8; MAX_LEN];
        let n = i.poll(MS, &mut a).unwrap();
        let Outcome::Handshake { reply: Some(m), .. } = feed_out(&mut r, &a[..n], MS, &mut b)
        else {
            panic!()
        };
        let Outcome::Handshake {
            reply: Some(_lost),
            opened: true,
        } = feed_out(&mut i, &b[..m], MS, &mut a)
        else {
            panic!()
        };
        // The confirmation was lost; the initiator repeats it after the interval.
        assert!(i.poll(MS + 1, &mut a).is_none());
        let c = i.poll(MS + HELLO_INTERVAL_NS, &mut a).expect("repeated");
        assert_eq!(a[16..24], i.current_id().to_le_bytes());
        let _ = c;
        // Or a data packet of the session confirms it.
        let n = command(&mut i, &mut a);
        assert!(matches!(feed(&mut r, &a[..n], 2 * MS), Outcome::Data(_)));
        assert_eq!(r.current_id(), i.current_id());
    }

    fn feed_out(s: &mut Session, d: &[u8], now: u64, out: &mut [u8]) -> Outcome {
        s.on_frame(&open(d, Framing::Mac).unwrap(), now, out)
    }
}

#[cfg(test)]
mod fuzz {
    use super::*;
    use crate::protocol::{encode_command_sealed, open, Framing, Seal, WireCommand, MAX_LEN};
    use proptest::prelude::*;

    /// An initiator and a responder with an open session, and one sealed command of it.
    fn live() -> (Session, Session, Vec<u8>) {
        let k = [5u8; 32];
        let (mut i, mut r) = (
            Session::new(Role::Initiator, &k, 1),
            Session::new(Role::Responder, &k, 1),
        );
        let (mut a, mut b) = ([0u8; MAX_LEN], [0u8; MAX_LEN]);
        let n = i.poll(1, &mut a).unwrap();
        let Outcome::Handshake { reply: Some(m), .. } =
            r.on_frame(&open(&a[..n], Framing::Mac).unwrap(), 1, &mut b)
        else {
            panic!()
        };
        let Outcome::Handshake { reply: Some(c), .. } =
            i.on_frame(&open(&b[..m], Framing::Mac).unwrap(), 1, &mut a)
        else {
            panic!()
        };
        let _ = r.on_frame(&open(&a[..c], Framing::Mac).unwrap(), 1, &mut b);
        let (session, seq, key) = i.next_tx().unwrap();
        let h = PacketHeader {
            kind: PacketKind::Command,
            robot_id: 1,
            session,
            seq,
            tick: 9,
            stamp_ns: 0,
        };
        let c = WireCommand {
            tick: 9,
            sensor_stamp_ns: 0,
            torque: [2.0; 10],
            mode: 0,
            flags: 0,
        };
        let n = encode_command_sealed(&mut a, &h, &c, Seal::Mac(key));
        (i, r, a[..n].to_vec())
    }

    proptest! {
        #![proptest_config(ProptestConfig {
            rng_seed: proptest::test_runner::RngSeed::Fixed(cb_runtime::fuzz::seed()),
            cases: cb_runtime::fuzz::cases(5_000),
            failure_persistence: None,
            ..ProptestConfig::default()
        })]

        #[test]
        fn any_datagram_into_either_end_is_refused_or_taken_never_a_panic(
            bytes in prop::collection::vec(any::<u8>(), 0..700),
            responder in any::<bool>(),
        ) {
            let (mut i, mut r, _) = live();
            let s = if responder { &mut r } else { &mut i };
            let mut out = [0u8; MAX_LEN];
            if let Ok(f) = open(&bytes, Framing::Mac) {
                let got = s.on_frame(&f, 2, &mut out);
                prop_assert!(!matches!(got, Outcome::Data(_)), "random bytes taken as data");
            }
        }

        #[test]
        fn a_mangled_packet_of_the_live_session_is_never_taken(
            edits in prop::collection::vec((any::<usize>(), 0u8..6, any::<u8>()), 1..8),
            seq_edge in prop::sample::select(vec![0u64, 1, 2, u64::MAX - 1, u64::MAX, 1 << 63]),
            set_seq in any::<bool>(),
        ) {
            let (_i, mut r, packet) = live();
            let mut p = cb_runtime::fuzz::mutate(&packet, &edits);
            if set_seq && p.len() >= 32 {
                p[24..32].copy_from_slice(&seq_edge.to_le_bytes());
            }
            let mut out = [0u8; MAX_LEN];
            if p != packet {
                if let Ok(f) = open(&p, Framing::Mac) {
                    let got = r.on_frame(&f, 2, &mut out);
                    prop_assert!(!matches!(got, Outcome::Data(_)), "a mangled packet taken");
                }
            }
            // The genuine packet still passes: nothing the forgeries did moved the window.
            let got = r.on_frame(&open(&packet, Framing::Mac).unwrap(), 3, &mut out);
            prop_assert!(matches!(got, Outcome::Data(_)));
        }
    }
}
