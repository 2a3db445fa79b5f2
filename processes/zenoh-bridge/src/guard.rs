//! The front door of a listening bridge: it counts the connections that never become a
//! session.
//!
//! Zenoh drops a connection whose TLS handshake fails (plain TCP, no certificate, another CA)
//! inside its transport and tells the application nothing. So a bridge that listens on
//! `tls/HOST:PORT` listens there itself, with this guard, and has Zenoh listen on a private
//! loopback port behind it. Every accepted connection is spliced byte for byte to Zenoh (the
//! TLS stays end to end: the guard sees only ciphertext) and recorded with the local port of
//! the guard's own connection to Zenoh, which is the remote address of the Zenoh link it
//! becomes. The bridge ([`crate::Bridge`]) matches Zenoh's link events against those ports:
//! a connection that closes without ever having been a link was refused
//! (`refused_connections`), and a link whose certificate names someone other than the peer
//! is counted too (`foreign_peers`; the access control drops all it sends).
//!
//! Who gets a place: at most [`MAX_CONNECTIONS`] connections are spliced at once, at most
//! [`MAX_PER_SOURCE`] from one address (one more is closed at once and counted as refused).
//! A connection that has not become a Zenoh link within [`HANDSHAKE_BOUND`] (no certificate,
//! a TLS handshake that never ends, plain TCP held open) is closed by the guard itself. When
//! every place is taken, a new connection takes the place of the oldest one that is not yet a
//! link, so connections held open without a session cannot keep the genuine peer out; a
//! connection that is a link is never closed by the guard.

use std::io::{Read, Write};
use std::net::{Shutdown, SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Connections spliced at once (chosen here: a robot has one workstation; a handful of
/// attempts at once are still counted, a flood does not exhaust threads).
pub const MAX_CONNECTIONS: usize = 16;

/// Connections spliced at once from one source address (chosen here: a workstation opens one,
/// and a reconnect overlaps the old one for moments).
pub const MAX_PER_SOURCE: usize = 4;

/// Longest a connection may stay without becoming a Zenoh link, before the guard closes it
/// (chosen here: a TLS 1.3 handshake and Zenoh's open take a few ms on a lab network; 2 s
/// allows a slow link and a loaded robot computer).
pub const HANDSHAKE_BOUND: Duration = Duration::from_secs(2);

/// The places of a guard ([`Guard::start_with`]); [`Default`] is the constants above.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limits {
    /// Connections spliced at once.
    pub max_connections: usize,
    /// Connections spliced at once from one source address.
    pub per_source: usize,
    /// Longest a connection may stay without becoming a link.
    pub handshake_bound: Duration,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_connections: MAX_CONNECTIONS,
            per_source: MAX_PER_SOURCE,
            handshake_bound: HANDSHAKE_BOUND,
        }
    }
}

/// How often the accept loop looks at its stop flag (chosen here).
const ACCEPT_POLL: Duration = Duration::from_millis(10);

/// One connection through the guard.
#[derive(Debug, Clone)]
pub struct Connection {
    /// Who connected.
    pub peer: SocketAddr,
    /// The local port of the guard's connection to Zenoh: the remote port of the Zenoh link
    /// this connection became, if it became one. 0 when it was refused before reaching Zenoh.
    pub via: u16,
    /// When it closed (`None` while open).
    pub closed: Option<Instant>,
}

/// A connection being spliced now.
struct Open {
    peer: SocketAddr,
    via: u16,
    since: Instant,
    /// Zenoh made it a link ([`Guard::established`]).
    established: bool,
    /// A handle to close it with.
    client: TcpStream,
}

#[derive(Default)]
struct Shared {
    /// Connections not yet handed to [`Guard::take_closed`].
    live: Vec<Connection>,
    /// The connections being spliced.
    open: Vec<Open>,
}

/// The guard of one listen endpoint (module docs).
pub struct Guard {
    public: SocketAddr,
    shared: Arc<Mutex<Shared>>,
    stop: Arc<AtomicBool>,
    accept: Option<std::thread::JoinHandle<()>>,
}

impl Guard {
    /// Listens on `public` and splices each connection to Zenoh's listener at `inner`, with
    /// the default [`Limits`].
    pub fn start(public: SocketAddr, inner: SocketAddr) -> std::io::Result<Self> {
        Self::start_with(public, inner, Limits::default())
    }

    /// [`Guard::start`] with `limits`.
    pub fn start_with(
        public: SocketAddr,
        inner: SocketAddr,
        limits: Limits,
    ) -> std::io::Result<Self> {
        let listener = TcpListener::bind(public)?;
        let public = listener.local_addr()?;
        listener.set_nonblocking(true)?;
        let shared = Arc::new(Mutex::new(Shared::default()));
        let stop = Arc::new(AtomicBool::new(false));
        let (s, st) = (shared.clone(), stop.clone());
        let accept = std::thread::Builder::new()
            .name("zenoh-guard".into())
            .spawn(move || accept_loop(listener, inner, limits, s, st))?;
        Ok(Self {
            public,
            shared,
            stop,
            accept: Some(accept),
        })
    }

    /// The address it listens on.
    pub fn public(&self) -> SocketAddr {
        self.public
    }

    /// Zenoh made the connection through its port `via` a link: the guard no longer closes it
    /// for its handshake's time, nor to make room.
    pub fn established(&self, via: u16) {
        let mut s = lock(&self.shared);
        if let Some(o) = s.open.iter_mut().find(|o| o.via == via) {
            o.established = true;
        }
    }

    /// The Zenoh-side port of the open connection from `peer`, if there is one.
    pub fn via_of(&self, peer: SocketAddr) -> Option<u16> {
        lock(&self.shared)
            .open
            .iter()
            .find(|o| o.peer == peer)
            .map(|o| o.via)
    }

    /// The connections that closed at least `settled` ago (so Zenoh's event of a link they
    /// became has surely come), oldest first; each is returned once.
    pub fn take_closed(&self, settled: Duration) -> Vec<Connection> {
        let mut s = lock(&self.shared);
        let now = Instant::now();
        let (done, live): (Vec<_>, Vec<_>) = s
            .live
            .drain(..)
            .partition(|c| c.closed.is_some_and(|t| now.duration_since(t) >= settled));
        s.live = live;
        done
    }
}

impl Drop for Guard {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.accept.take() {
            let _ = t.join();
        }
    }
}

fn lock(s: &Mutex<Shared>) -> std::sync::MutexGuard<'_, Shared> {
    s.lock().unwrap_or_else(|e| e.into_inner())
}

/// The spliced connection through Zenoh's port `via` has closed.
fn closed(shared: &Mutex<Shared>, via: u16) {
    let mut s = lock(shared);
    s.open.retain(|o| o.via != via);
    if let Some(c) = s
        .live
        .iter_mut()
        .find(|c| c.via == via && c.closed.is_none())
    {
        c.closed = Some(Instant::now());
    }
}

fn accept_loop(
    listener: TcpListener,
    inner: SocketAddr,
    limits: Limits,
    shared: Arc<Mutex<Shared>>,
    stop: Arc<AtomicBool>,
) {
    while !stop.load(Ordering::Relaxed) {
        let (client, peer) = match listener.accept() {
            Ok(c) => c,
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                close_overdue(&shared, limits.handshake_bound);
                std::thread::sleep(ACCEPT_POLL);
                continue;
            }
            Err(e) => {
                tracing::warn!("zenoh guard: accept failed: {e}");
                std::thread::sleep(ACCEPT_POLL);
                continue;
            }
        };
        let closed_at_once = |shared: &Mutex<Shared>| {
            lock(shared).live.push(Connection {
                peer,
                via: 0,
                closed: Some(Instant::now()),
            })
        };
        close_overdue(&shared, limits.handshake_bound);
        let admitted = {
            let s = lock(&shared);
            let from_peer = s.open.iter().filter(|o| o.peer.ip() == peer.ip()).count();
            if from_peer >= limits.per_source {
                false
            } else if s.open.len() >= limits.max_connections {
                // Full: the oldest connection that is not a link makes room, if there is one.
                let oldest = s
                    .open
                    .iter()
                    .filter(|o| !o.established)
                    .min_by_key(|o| o.since);
                match oldest {
                    Some(o) => {
                        let _ = o.client.shutdown(Shutdown::Both);
                        true
                    }
                    None => false,
                }
            } else {
                true
            }
        };
        if !admitted {
            drop(client);
            closed_at_once(&shared);
            continue;
        }
        let Ok(upstream) = TcpStream::connect(inner) else {
            closed_at_once(&shared);
            continue;
        };
        let via = upstream.local_addr().map_or(0, |a| a.port());
        let Ok(handle) = client.try_clone() else {
            closed_at_once(&shared);
            continue;
        };
        {
            let mut s = lock(&shared);
            s.open.push(Open {
                peer,
                via,
                since: Instant::now(),
                established: false,
                client: handle,
            });
            s.live.push(Connection {
                peer,
                via,
                closed: None,
            });
        }
        let s = shared.clone();
        let spawned = std::thread::Builder::new()
            .name("zenoh-guard-conn".into())
            .spawn(move || {
                splice(client, upstream);
                closed(&s, via);
            });
        if spawned.is_err() {
            closed(&shared, via);
        }
    }
}

/// Closes every connection that has not become a link within `bound` (its splice then ends,
/// and it is reported closed).
fn close_overdue(shared: &Mutex<Shared>, bound: Duration) {
    let s = lock(shared);
    for o in s
        .open
        .iter()
        .filter(|o| !o.established && o.since.elapsed() > bound)
    {
        let _ = o.client.shutdown(Shutdown::Both);
    }
}

/// Copies both ways until either side closes, then closes both.
fn splice(client: TcpStream, upstream: TcpStream) {
    let _ = client.set_nodelay(true);
    let _ = upstream.set_nodelay(true);
    let (Ok(c2), Ok(u2)) = (client.try_clone(), upstream.try_clone()) else {
        return;
    };
    let back = std::thread::Builder::new()
        .name("zenoh-guard-back".into())
        .spawn(move || copy(u2, c2));
    copy(client, upstream);
    if let Ok(t) = back {
        let _ = t.join();
    }
}

fn copy(mut from: TcpStream, mut to: TcpStream) {
    let mut buf = [0u8; 16 * 1024];
    loop {
        match from.read(&mut buf) {
            Ok(0) | Err(_) => break,
            Ok(n) => {
                if to.write_all(&buf[..n]).is_err() {
                    break;
                }
            }
        }
    }
    let _ = to.shutdown(Shutdown::Both);
    let _ = from.shutdown(Shutdown::Both);
}

/// A free port on loopback for Zenoh's listener behind a guard (bound, read, released).
pub fn free_loopback_port() -> std::io::Result<u16> {
    Ok(TcpListener::bind("127.0.0.1:0")?.local_addr()?.port())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_connection_is_spliced_both_ways_and_reported_once_after_it_closes() {
        let echo = TcpListener::bind("127.0.0.1:0").unwrap();
        let inner = echo.local_addr().unwrap();
        std::thread::spawn(move || {
            for c in echo.incoming().flatten() {
                let mut r = c.try_clone().unwrap();
                let mut w = c;
                std::thread::spawn(move || {
                    let mut b = [0u8; 64];
                    while let Ok(n) = r.read(&mut b) {
                        if n == 0 || w.write_all(&b[..n]).is_err() {
                            break;
                        }
                    }
                });
            }
        });
        let g = Guard::start("127.0.0.1:0".parse().unwrap(), inner).unwrap();
        let mut c = TcpStream::connect(g.public()).unwrap();
        c.write_all(b"hello").unwrap();
        let mut got = [0u8; 5];
        c.read_exact(&mut got).unwrap();
        assert_eq!(&got, b"hello");
        let me = c.local_addr().unwrap();
        assert!(g.take_closed(Duration::ZERO).is_empty(), "still open");
        drop(c);
        let t0 = Instant::now();
        let closed = loop {
            let v = g.take_closed(Duration::ZERO);
            if !v.is_empty() || t0.elapsed() > Duration::from_secs(5) {
                break v;
            }
            std::thread::sleep(Duration::from_millis(10));
        };
        assert_eq!(closed.len(), 1, "{closed:?}");
        assert_eq!(closed[0].peer, me);
        assert_ne!(closed[0].via, 0);
        assert!(g.take_closed(Duration::ZERO).is_empty(), "reported once");
    }

    /// A listener standing for Zenoh's: it accepts and echoes every connection.
    fn echo_server() -> SocketAddr {
        let echo = TcpListener::bind("127.0.0.1:0").unwrap();
        let inner = echo.local_addr().unwrap();
        std::thread::spawn(move || {
            for c in echo.incoming().flatten() {
                let mut r = c.try_clone().unwrap();
                let mut w = c;
                std::thread::spawn(move || {
                    let mut b = [0u8; 64];
                    while let Ok(n) = r.read(&mut b) {
                        if n == 0 || w.write_all(&b[..n]).is_err() {
                            break;
                        }
                    }
                });
            }
        });
        inner
    }

    /// A connection to `to` from the loopback address `from` (127.0.0.X: a host of its own).
    fn connect_from(from: [u8; 4], to: SocketAddr) -> TcpStream {
        use std::os::fd::FromRawFd;
        // SAFETY: plain socket calls on a socket this function owns until it hands it over.
        unsafe {
            let fd = libc::socket(libc::AF_INET, libc::SOCK_STREAM, 0);
            assert!(fd >= 0);
            let sa = |ip: [u8; 4], port: u16| libc::sockaddr_in {
                sin_family: libc::AF_INET as libc::sa_family_t,
                sin_port: port.to_be(),
                sin_addr: libc::in_addr {
                    s_addr: u32::from_ne_bytes(ip),
                },
                sin_zero: [0; 8],
            };
            let len = std::mem::size_of::<libc::sockaddr_in>() as u32;
            let local = sa(from, 0);
            assert_eq!(
                libc::bind(fd, (&local as *const libc::sockaddr_in).cast(), len),
                0
            );
            let std::net::IpAddr::V4(v4) = to.ip() else {
                panic!("an IPv4 guard")
            };
            let remote = sa(v4.octets(), to.port());
            assert_eq!(
                libc::connect(fd, (&remote as *const libc::sockaddr_in).cast(), len),
                0
            );
            TcpStream::from_raw_fd(fd)
        }
    }

    /// Whether `c` is still spliced (an echo comes back) rather than closed by the guard.
    fn spliced(c: &mut TcpStream) -> bool {
        c.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
        let mut b = [0u8; 1];
        c.write_all(b"x").is_ok() && matches!(c.read(&mut b), Ok(1))
    }

    #[test]
    fn one_source_gets_its_share_of_places_and_another_source_still_gets_in() {
        let g = Guard::start("127.0.0.1:0".parse().unwrap(), echo_server()).unwrap();
        let mut held: Vec<_> = (0..MAX_PER_SOURCE)
            .map(|_| connect_from([127, 0, 0, 2], g.public()))
            .collect();
        for c in &mut held {
            assert!(spliced(c));
        }
        let mut extra = connect_from([127, 0, 0, 2], g.public());
        assert!(
            !spliced(&mut extra),
            "a fifth connection of one source was spliced"
        );
        let mut other = connect_from([127, 0, 0, 3], g.public());
        assert!(spliced(&mut other), "another source was kept out");
        let closed = g.take_closed(Duration::ZERO);
        assert_eq!(closed.len(), 1, "{closed:?}");
        assert_eq!(closed[0].via, 0);
    }

    #[test]
    fn a_connection_that_never_becomes_a_link_is_closed_after_the_bound_and_a_link_is_kept() {
        let limits = Limits {
            handshake_bound: Duration::from_millis(300),
            ..Limits::default()
        };
        let g = Guard::start_with("127.0.0.1:0".parse().unwrap(), echo_server(), limits).unwrap();
        let mut silent = TcpStream::connect(g.public()).unwrap();
        let mut link = TcpStream::connect(g.public()).unwrap();
        assert!(spliced(&mut link));
        let via = g.via_of(link.local_addr().unwrap()).expect("spliced");
        g.established(via);
        std::thread::sleep(Duration::from_millis(600));
        assert!(
            !spliced(&mut silent),
            "a connection without a session was kept"
        );
        assert!(spliced(&mut link), "a link was closed");
    }

    #[test]
    fn a_full_guard_makes_room_by_closing_the_oldest_connection_that_is_not_a_link() {
        let limits = Limits {
            max_connections: 4,
            per_source: 4,
            ..Limits::default()
        };
        let g = Guard::start_with("127.0.0.1:0".parse().unwrap(), echo_server(), limits).unwrap();
        let mut link = connect_from([127, 0, 0, 4], g.public());
        assert!(spliced(&mut link));
        g.established(g.via_of(link.local_addr().unwrap()).unwrap());
        let mut squatters: Vec<_> = (0..3)
            .map(|_| {
                let mut c = connect_from([127, 0, 0, 5], g.public());
                assert!(spliced(&mut c));
                std::thread::sleep(Duration::from_millis(20));
                c
            })
            .collect();
        // Full: the newcomer gets the oldest squatter's place, never the link's.
        let mut newcomer = connect_from([127, 0, 0, 6], g.public());
        assert!(spliced(&mut newcomer), "the newcomer was kept out");
        assert!(
            !spliced(&mut squatters[0]),
            "the oldest squatter kept its place"
        );
        assert!(spliced(&mut squatters[1]) && spliced(&mut squatters[2]));
        assert!(spliced(&mut link), "the link lost its place");
    }
}
