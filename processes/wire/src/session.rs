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
//! Step 1 must be fresh. The responder answers an opening hello only when its `echo` carries a
//! **cookie** of this responder's: the first [`COOKIE`]-tick hello it sends back to an opening
//! hello without one is HMAC(a secret it draws at its start, [`COOKIE_LABEL`] ‖ `n_i` ‖ the
//! current [`COOKIE_BUCKET_NS`] bucket), and the initiator repeats its opening hello with that
//! cookie at once. A cookie reply keeps no state and costs no `getrandom`; a hello whose cookie
//! is not this responder's (one recorded in an earlier run) is refused as
//! [`Refusal::StaleHello`], one whose nonce it has answered already as
//! [`Refusal::ReplayedHello`], and neither spends the handshake's budget (one answer per
//! [`ANSWER_MIN_INTERVAL_NS`]), nor do opening hellos past [`OPENING_HELLOS_PER_MS`] in one
//! millisecond, which are counted before their tag is verified. A replayed step 2 or 3 matches
//! no nonce in use. So a recorded handshake opens nothing, and packets of an earlier session
//! are refused: counted `stale_session` when their tag verifies under one of the last
//! [`EARLIER_SESSIONS`] sessions' keys this end still holds, else `bad_mac`.
//!
//! Within a session each direction's sequence numbers start at 1 and rise by one per packet;
//! the receiver takes only packets above the highest it has accepted (the window is "newer than
//! everything seen": a control link wants no stale state). The check comes after the tag's and
//! the kind's, so neither a forged packet nor one of the wrong kind moves it.
//!
//! Every key is split by direction ([`DirectedKeys`]): the initiator's packets and the
//! responder's are tagged under different keys. A packet sent back to its own sender (a host
//! that reflects the robot's sensor states to it from the bridge's address) does not verify
//! under the key its receiver expects; it is refused as [`Refusal::Reflected`] and moves
//! nothing.

use crate::mac::{hello_key, DirectedKeys, MacKey, SessionKey};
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
/// The `tick` of a hello that carries a responder's cookie (its `nonce`) back to an initiator.
pub const COOKIE: u64 = u64::MAX;
/// A cookie is valid in the bucket of this length it was made in and the next, ns (chosen
/// here: an initiator answers a cookie within a round trip).
pub const COOKIE_BUCKET_NS: u64 = 1_000_000_000;
/// Domain label of a cookie.
pub const COOKIE_LABEL: &[u8] = b"cb-wire v2 cookie";
/// Opening hellos without a valid cookie that a responder looks at in one millisecond; the
/// rest are counted `hello_limited` before their tag is verified, and no more cookies than
/// this go out a millisecond (chosen here: the genuine initiator sends one hello per
/// [`HELLO_INTERVAL_NS`]; at a replay rate R per ms above this its cookie-less hello is looked
/// at with a chance of this / R per try). A hello that carries a valid cookie of this
/// responder's is always looked at: only a host that receives the bridge's packets has one.
pub const OPENING_HELLOS_PER_MS: u32 = 16;
/// Initiator nonces a responder remembers having answered (chosen here: more than a cookie's
/// lifetime of genuine handshakes).
const ANSWERED_NONCES: usize = 8;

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
    /// An opening hello within [`ANSWER_MIN_INTERVAL_NS`] of the last one answered, or one
    /// without a valid cookie past [`OPENING_HELLOS_PER_MS`] in its millisecond.
    HelloLimited,
    /// An opening hello whose cookie is not this responder's now (recorded in an earlier run,
    /// or older than two cookie buckets).
    StaleHello,
    /// An opening hello whose nonce this responder has answered already (a replay).
    ReplayedHello,
    /// Sequence number not above the highest accepted in the session.
    OutOfWindow,
    /// A packet this end sent itself, sent back (its tag verifies under this end's own
    /// sending key).
    Reflected,
    /// A verified packet of a kind the peer does not send (a sensor state sent to the robot).
    WrongKind,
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

// Held once per link, never moved in the loop: boxing the session keys would allocate in it.
#[allow(clippy::large_enum_variant)]
#[derive(Debug)]
enum Pending {
    /// Initiator: the hello it sent and waits an answer to, with the responder's cookie once
    /// one came.
    Opening { nonce: [u8; 32], cookie: [u8; 32] },
    /// Responder: the session it answered and waits to be confirmed.
    Answered { key: SessionKey },
}

/// One end's sessions (see the module docs).
#[derive(Debug)]
pub struct Session {
    role: Role,
    link_key: [u8; 32],
    robot_id: u32,
    hello: DirectedKeys,
    current: Option<Live>,
    pending: Option<Pending>,
    earlier: [Option<SessionKey>; EARLIER_SESSIONS],
    earlier_next: usize,
    last_hello_ns: u64,
    last_rx_ns: u64,
    /// Responder: the secret its cookies are made with (drawn at its start).
    cookie_secret: [u8; 32],
    /// Responder: the millisecond its opening hellos are counted in, and how many came.
    hello_ms: u64,
    hellos_this_ms: u32,
    /// Responder: the initiator nonces it answered last (a ring).
    answered: [[u8; 32]; ANSWERED_NONCES],
    answered_next: usize,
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
            // Without the kernel's randomness the secret still differs per process and link.
            cookie_secret: fresh_nonce().unwrap_or_else(|| {
                crate::mac::hash(&[
                    link_key,
                    &cb_runtime::clock::monotonic_ns().to_le_bytes(),
                    &std::process::id().to_le_bytes(),
                ])
            }),
            hello_ms: 0,
            hellos_this_ms: 0,
            answered: [[0; 32]; ANSWERED_NONCES],
            answered_next: 0,
            opened: 0,
        }
    }

    /// The cookie of initiator nonce `n_i` in cookie bucket `bucket`.
    fn cookie(&self, n_i: &[u8; 32], bucket: u64) -> [u8; 32] {
        crate::mac::keyed(
            &self.cookie_secret,
            &[COOKIE_LABEL, n_i, &bucket.to_le_bytes()],
        )
    }

    /// Whether `cookie` is this responder's for `n_i`, made in this bucket or the last.
    fn cookie_ok(&self, n_i: &[u8; 32], cookie: &[u8; 32], now: u64) -> bool {
        let b = now / COOKIE_BUCKET_NS;
        let eq = |a: &[u8; 32]| a.iter().zip(cookie).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0;
        eq(&self.cookie(n_i, b)) || (b > 0 && eq(&self.cookie(n_i, b - 1)))
    }

    fn initiator(&self) -> bool {
        self.role == Role::Initiator
    }

    /// Whether the peer sends data packets of `kind`: the robot's controller takes commands
    /// and control requests, the bridge sensor states.
    fn peer_sends(&self, kind: PacketKind) -> bool {
        match self.role {
            Role::Responder => matches!(kind, PacketKind::Command | PacketKind::Control),
            Role::Initiator => kind == PacketKind::Sensor,
        }
    }

    /// The current session's id (0: none yet).
    pub fn current_id(&self) -> u64 {
        self.current.as_ref().map_or(0, |l| l.key.id)
    }

    /// Sealing for the next data packet: the session id, the sequence number and the key.
    /// `None` while no session is current (the packet is not sent).
    pub fn next_tx(&mut self) -> Option<(u64, u64, &MacKey)> {
        let initiator = self.initiator();
        let l = self.current.as_mut()?;
        l.tx_seq += 1;
        Some((l.key.id, l.tx_seq, l.key.keys.sending(initiator)))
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

    #[allow(clippy::too_many_arguments)]
    fn hello_packet(
        &self,
        out: &mut [u8],
        session: u64,
        tick: u64,
        m: &Hello,
        key: &MacKey,
        now: u64,
    ) -> usize {
        let h = PacketHeader {
            kind: PacketKind::Hello,
            robot_id: self.robot_id,
            session,
            seq: 0,
            tick,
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
                let key = l.key.keys.sending(true);
                return Some(self.hello_packet(out, l.key.id, 0, &m, key, now));
            }
            if now.saturating_sub(self.last_rx_ns) < REOPEN_AFTER_NS {
                return None;
            }
        }
        let (nonce, cookie) = match &self.pending {
            Some(Pending::Opening { nonce, cookie }) => (*nonce, *cookie),
            _ => {
                let n = fresh_nonce()?;
                self.pending = Some(Pending::Opening {
                    nonce: n,
                    cookie: [0; 32],
                });
                (n, [0; 32])
            }
        };
        self.last_hello_ns = now;
        // A cookie is used once: if this hello is lost, the next goes without one and fetches
        // a fresh cookie (the responder may have restarted meanwhile).
        if let Some(Pending::Opening { cookie, .. }) = &mut self.pending {
            *cookie = [0; 32];
        }
        let m = Hello {
            nonce,
            echo: cookie,
        };
        Some(self.hello_packet(out, 0, 0, &m, self.hello.sending(true), now))
    }

    fn earlier_verifies(&self, f: &Frame<'_>) -> bool {
        let id = f.session();
        let initiator = self.initiator();
        self.earlier
            .iter()
            .flatten()
            .any(|k| k.id == id && f.check_tag(k.keys.receiving(initiator)))
    }

    /// Why a frame whose tag did not verify is refused: this end's own packet sent back
    /// (`own`, the key it would have been sent under, verifies it), one of an earlier session,
    /// or a forgery.
    fn unverified(&self, f: &Frame<'_>, own: Option<&MacKey>) -> Refusal {
        if own.is_some_and(|k| f.check_tag(k)) {
            Refusal::Reflected
        } else if f.session() != 0 && self.earlier_verifies(f) {
            Refusal::StaleSession
        } else {
            Refusal::BadMac
        }
    }

    /// Takes one datagram whose framing checked; a hello's answer goes into `out`.
    pub fn on_frame(&mut self, f: &Frame<'_>, now: u64, out: &mut [u8]) -> Outcome {
        let id = f.session();
        let initiator = self.initiator();
        // The key the header's session id asks for; nothing of the packet is believed before
        // its tag verifies under it.
        let current = self.current.as_ref().filter(|l| l.key.id == id && id != 0);
        let verified_current =
            current.is_some_and(|l| f.check_tag(l.key.keys.receiving(initiator)));
        if let (Some(l), false) = (current, verified_current) {
            return Outcome::Refused(self.unverified(f, Some(l.key.keys.sending(initiator))));
        }
        if f.kind() == PacketKind::Hello {
            return self.on_hello(f, verified_current, now, out);
        }
        if !verified_current {
            // A data packet of the pending session confirms it (the confirmation was lost).
            let pending_verifies = matches!(&self.pending,
                Some(Pending::Answered { key }) if key.id == id && f.check_tag(key.keys.receiving(initiator)));
            if !pending_verifies {
                let own = match &self.pending {
                    Some(Pending::Answered { key }) if key.id == id => {
                        Some(key.keys.sending(initiator))
                    }
                    _ => None,
                };
                return Outcome::Refused(self.unverified(f, own));
            }
            if !self.peer_sends(f.kind()) {
                return Outcome::Refused(Refusal::WrongKind);
            }
            if let Some(Pending::Answered { key }) = self.pending.take() {
                self.make_current(key, [0; 32]);
            }
        } else if !self.peer_sends(f.kind()) {
            // Verified, but not what the peer sends: it moves nothing.
            return Outcome::Refused(Refusal::WrongKind);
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
                let ok = matches!(&self.pending, Some(Pending::Answered { key }) if key.id == id && f.check_tag(&key.keys.i2r));
                if !ok {
                    return Outcome::Refused(self.unverified(f, None));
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
                // Step 1: an opening hello. Its cookie, if it carries one, is checked first (an
                // HMAC, and nothing believed yet); one without a valid cookie is counted per
                // millisecond before its tag is checked.
                let Packet::Hello(h, m) = f.parse() else {
                    return Outcome::Refused(Refusal::BadHello);
                };
                let has_cookie = m.echo != [0; 32] && self.cookie_ok(&m.nonce, &m.echo, now);
                if !has_cookie {
                    let ms = now / 1_000_000;
                    if ms != self.hello_ms {
                        self.hello_ms = ms;
                        self.hellos_this_ms = 0;
                    }
                    self.hellos_this_ms += 1;
                    if self.hellos_this_ms > OPENING_HELLOS_PER_MS {
                        return Outcome::Refused(Refusal::HelloLimited);
                    }
                }
                if !f.check_tag(&self.hello.i2r) {
                    return Outcome::Refused(self.unverified(f, Some(&self.hello.r2i)));
                }
                if h.robot_id != self.robot_id || h.tick != 0 {
                    return Outcome::Refused(Refusal::BadHello);
                }
                if m.echo == [0; 32] {
                    // No cookie yet: send one, keeping nothing.
                    let c = Hello {
                        nonce: self.cookie(&m.nonce, now / COOKIE_BUCKET_NS),
                        echo: m.nonce,
                    };
                    let n = self.hello_packet(out, 0, COOKIE, &c, &self.hello.r2i, now);
                    return Outcome::Handshake {
                        reply: Some(n),
                        opened: false,
                    };
                }
                if !has_cookie {
                    return Outcome::Refused(Refusal::StaleHello);
                }
                if self.answered.contains(&m.nonce) {
                    return Outcome::Refused(Refusal::ReplayedHello);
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
                self.answered[self.answered_next] = m.nonce;
                self.answered_next = (self.answered_next + 1) % ANSWERED_NONCES;
                let key = SessionKey::derive(&self.link_key, self.robot_id, &m.nonce, &n_r);
                self.pending = Some(Pending::Answered { key });
                let answer = Hello {
                    nonce: n_r,
                    echo: m.nonce,
                };
                let n = self.hello_packet(out, 0, 0, &answer, &self.hello.r2i, now);
                Outcome::Handshake {
                    reply: Some(n),
                    opened: false,
                }
            }
            Role::Initiator => {
                // Step 2: the answer to our opening hello.
                if id != 0 || !f.check_tag(&self.hello.r2i) {
                    let own = (id == 0).then_some(&self.hello.i2r);
                    return Outcome::Refused(self.unverified(f, own));
                }
                let Packet::Hello(h, m) = f.parse() else {
                    return Outcome::Refused(Refusal::BadHello);
                };
                let open = match &self.pending {
                    Some(Pending::Opening { nonce, .. }) => Some(*nonce),
                    _ => None,
                };
                if m.echo == [0; 32] || h.robot_id != self.robot_id {
                    return Outcome::Refused(Refusal::BadHello);
                }
                let Some(n_i) = open.filter(|n| *n == m.echo) else {
                    // An answer to a hello no longer open (late, or replayed).
                    return Outcome::Refused(Refusal::StaleSession);
                };
                if h.tick == COOKIE {
                    // The responder's cookie: the opening hello again, with it, at once.
                    self.pending = Some(Pending::Opening {
                        nonce: n_i,
                        cookie: m.nonce,
                    });
                    self.last_hello_ns = 0;
                    let reply = self.poll(now, out);
                    return Outcome::Handshake {
                        reply,
                        opened: false,
                    };
                }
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

    /// The initiator's opening hello with the responder's cookie: the cookie-less hello, the
    /// cookie, and the hello again (its bytes).
    fn opening_with_cookie(i: &mut Session, r: &mut Session, now: u64) -> Vec<u8> {
        let mut a = [0u8; MAX_LEN];
        let mut b = [0u8; MAX_LEN];
        let n = i.poll(now, &mut a).expect("opening hello");
        let Outcome::Handshake { reply: Some(c), .. } =
            r.on_frame(&open(&a[..n], Framing::Mac).unwrap(), now, &mut b)
        else {
            panic!("no cookie")
        };
        let Outcome::Handshake {
            reply: Some(again),
            opened: false,
        } = i.on_frame(&open(&b[..c], Framing::Mac).unwrap(), now, &mut a)
        else {
            panic!("the cookie was not taken")
        };
        a[..again].to_vec()
    }

    /// Runs the handshake (hello, cookie, hello with it, answer, confirmation); returns the
    /// time after.
    fn handshake(i: &mut Session, r: &mut Session, now: u64) -> u64 {
        let mut a = [0u8; MAX_LEN];
        let mut b = [0u8; MAX_LEN];
        let hello = opening_with_cookie(i, r, now);
        let Outcome::Handshake { reply: Some(m), .. } =
            r.on_frame(&open(&hello, Framing::Mac).unwrap(), now, &mut b)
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
    fn a_replayed_hello_opens_nothing_and_spends_no_answer_in_this_run_or_the_next() {
        let (mut i, mut r) = pair();
        let mut a = [0u8; MAX_LEN];
        let t0 = MS;
        let hello = opening_with_cookie(&mut i, &mut r, t0);
        let now = {
            // The genuine handshake goes on from that hello.
            let mut b = [0u8; MAX_LEN];
            let Outcome::Handshake { reply: Some(m), .. } = feed_out(&mut r, &hello, t0, &mut b)
            else {
                panic!()
            };
            let Outcome::Handshake {
                reply: Some(c),
                opened: true,
            } = feed_out(&mut i, &b[..m], t0, &mut a)
            else {
                panic!()
            };
            assert!(matches!(
                feed(&mut r, &a[..c], t0),
                Outcome::Handshake { opened: true, .. }
            ));
            t0 + ANSWER_MIN_INTERVAL_NS
        };
        let live = r.current_id();
        // The recorded hello (with its cookie), replayed in the same run: its nonce was
        // answered, so it is refused without an answer.
        assert!(matches!(
            feed(&mut r, &hello, now),
            Outcome::Refused(Refusal::ReplayedHello)
        ));
        assert_eq!(r.current_id(), live);
        let t = now + 10 * MS;
        let n = command(&mut i, &mut a);
        assert!(
            matches!(feed(&mut r, &a[..n], t + 20), Outcome::Data(_)),
            "the live session goes on"
        );
        // In a later run (a new responder, a new cookie secret) the same hello is stale: no
        // answer, no pending session, and the genuine bridge opens one.
        let mut r2 = Session::new(Role::Responder, &[5; 32], 1);
        assert!(matches!(
            feed(&mut r2, &hello, now),
            Outcome::Refused(Refusal::StaleHello)
        ));
        // Past OPENING_HELLOS_PER_MS such hellos in one millisecond the rest are not even
        // verified.
        let ms = now + 5 * MS;
        for k in 0..2 * u64::from(OPENING_HELLOS_PER_MS) {
            let got = feed(&mut r2, &hello, ms + k);
            if k < u64::from(OPENING_HELLOS_PER_MS) {
                assert!(matches!(got, Outcome::Refused(Refusal::StaleHello)), "{k}");
            } else {
                assert!(
                    matches!(got, Outcome::Refused(Refusal::HelloLimited)),
                    "{k}"
                );
            }
        }
        let mut i2 = Session::new(Role::Initiator, &[5; 32], 1);
        handshake(&mut i2, &mut r2, now + 20 * MS);
        assert_eq!(r2.opened, 1);
        // A hello under another link key is a bad tag.
        let mut stranger = Session::new(Role::Initiator, &[9; 32], 1);
        let n = stranger.poll(t, &mut a).unwrap();
        assert!(matches!(
            feed(&mut r, &a[..n], t + 40 * MS),
            Outcome::Refused(Refusal::BadMac)
        ));
    }

    #[test]
    fn a_reflected_packet_and_one_of_the_wrong_kind_move_nothing() {
        let (mut i, mut r) = pair();
        let now = handshake(&mut i, &mut r, MS);
        let mut buf = [0u8; MAX_LEN];
        // The robot's own packet of its session, seq 1000, sent back to it (a command-kind
        // body under the robot's sending key: the tag decides, before the kind).
        let id = r.current_id();
        let (_, _, key) = r.next_tx().unwrap();
        let h = PacketHeader {
            kind: PacketKind::Command,
            robot_id: 1,
            session: id,
            seq: 1000,
            tick: 1000,
            stamp_ns: 0,
        };
        let c = WireCommand {
            tick: 1000,
            sensor_stamp_ns: 0,
            torque: [0.0; 10],
            mode: 0,
            flags: 0,
        };
        let n = encode_command_sealed(&mut buf, &h, &c, Seal::Mac(key));
        assert!(matches!(
            feed(&mut r, &buf[..n], now),
            Outcome::Refused(Refusal::Reflected)
        ));
        // The bridge's commands, with seq far below 1000, still pass: the window did not move.
        let n = command(&mut i, &mut buf);
        assert!(matches!(feed(&mut r, &buf[..n], now), Outcome::Data(_)));
        // A verified packet of a kind the bridge does not send (a sensor state) moves nothing.
        let (session, seq, key) = i.next_tx().unwrap();
        let h = PacketHeader {
            kind: PacketKind::Sensor,
            robot_id: 1,
            session,
            seq: seq + 500,
            tick: 0,
            stamp_ns: 0,
        };
        let n = crate::protocol::encode_sensor_sealed(
            &mut buf,
            &h,
            &cb_shm_types::SensorState::default(),
            Seal::Mac(key),
        );
        assert!(matches!(
            feed(&mut r, &buf[..n], now),
            Outcome::Refused(Refusal::WrongKind)
        ));
        let n = command(&mut i, &mut buf);
        assert!(matches!(feed(&mut r, &buf[..n], now), Outcome::Data(_)));
    }

    #[test]
    fn a_lost_confirmation_is_repeated_and_a_data_packet_also_confirms() {
        let (mut i, mut r) = pair();
        let mut a = [0u8; MAX_LEN];
        let mut b = [0u8; MAX_LEN];
        let hello = opening_with_cookie(&mut i, &mut r, MS);
        let Outcome::Handshake { reply: Some(m), .. } = feed_out(&mut r, &hello, MS, &mut b) else {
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
        let Outcome::Handshake { reply: Some(k), .. } =
            r.on_frame(&open(&a[..n], Framing::Mac).unwrap(), 1, &mut b)
        else {
            panic!()
        };
        let Outcome::Handshake { reply: Some(n), .. } =
            i.on_frame(&open(&b[..k], Framing::Mac).unwrap(), 1, &mut a)
        else {
            panic!()
        };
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
