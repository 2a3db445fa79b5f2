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
//! At most [`MAX_CONNECTIONS`] connections are spliced at once; one more is closed at once
//! and counted as refused.

use std::io::{Read, Write};
use std::net::{Shutdown, SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Connections spliced at once (chosen here: a robot has one workstation; a handful of
/// attempts at once are still counted, a flood does not exhaust threads).
pub const MAX_CONNECTIONS: usize = 16;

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

#[derive(Default)]
struct Shared {
    /// Connections not yet handed to [`Guard::take_closed`].
    live: Vec<Connection>,
    open: usize,
}

/// The guard of one listen endpoint (module docs).
pub struct Guard {
    public: SocketAddr,
    shared: Arc<Mutex<Shared>>,
    stop: Arc<AtomicBool>,
    accept: Option<std::thread::JoinHandle<()>>,
}

impl Guard {
    /// Listens on `public` and splices each connection to Zenoh's listener at `inner`.
    pub fn start(public: SocketAddr, inner: SocketAddr) -> std::io::Result<Self> {
        let listener = TcpListener::bind(public)?;
        let public = listener.local_addr()?;
        listener.set_nonblocking(true)?;
        let shared = Arc::new(Mutex::new(Shared::default()));
        let stop = Arc::new(AtomicBool::new(false));
        let (s, st) = (shared.clone(), stop.clone());
        let accept = std::thread::Builder::new()
            .name("zenoh-guard".into())
            .spawn(move || accept_loop(listener, inner, s, st))?;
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
    s.open -= 1;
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
    shared: Arc<Mutex<Shared>>,
    stop: Arc<AtomicBool>,
) {
    while !stop.load(Ordering::Relaxed) {
        let (client, peer) = match listener.accept() {
            Ok(c) => c,
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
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
        if lock(&shared).open >= MAX_CONNECTIONS {
            drop(client);
            closed_at_once(&shared);
            continue;
        }
        let Ok(upstream) = TcpStream::connect(inner) else {
            closed_at_once(&shared);
            continue;
        };
        let via = upstream.local_addr().map_or(0, |a| a.port());
        {
            let mut s = lock(&shared);
            s.open += 1;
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

    #[test]
    fn a_connection_over_the_cap_is_closed_at_once_and_reported() {
        // Zenoh's side accepts and holds every connection.
        let hold = TcpListener::bind("127.0.0.1:0").unwrap();
        let inner = hold.local_addr().unwrap();
        std::thread::spawn(move || {
            let mut kept = Vec::new();
            for c in hold.incoming().flatten() {
                kept.push(c);
            }
        });
        let g = Guard::start("127.0.0.1:0".parse().unwrap(), inner).unwrap();
        let held: Vec<_> = (0..MAX_CONNECTIONS)
            .map(|_| TcpStream::connect(g.public()).unwrap())
            .collect();
        std::thread::sleep(Duration::from_millis(200));
        let mut extra = TcpStream::connect(g.public()).unwrap();
        extra
            .set_read_timeout(Some(Duration::from_secs(2)))
            .unwrap();
        let mut b = [0u8; 1];
        assert!(matches!(extra.read(&mut b), Ok(0) | Err(_)), "closed");
        let closed = g.take_closed(Duration::ZERO);
        assert_eq!(closed.len(), 1, "{closed:?}");
        assert_eq!(closed[0].via, 0);
        drop(held);
    }
}
