//! Who got in: a listening bridge's [`Guard`]s matched against Zenoh's link events.
//!
//! With TLS, each `tls/HOST:PORT` listen endpoint is served by a guard on HOST:PORT, with
//! Zenoh's listener moved behind it to a private loopback port ([`Admission::front`]). Each
//! round ([`Admission::poll`]) the bridge reads Zenoh's link events (a link's remote port is
//! the guard's connection to Zenoh) and the guard's closed connections:
//! * a connection that closed without ever being a link was refused by the TLS handshake (or
//!   spoke no Zenoh): `refused_connections`;
//! * a link whose certificate's name is not the peer's got a session from the lab's CA under
//!   another name; the access control drops everything it sends: `foreign_peers`.
//!
//! Both are alarms: a run with either ends `degraded` (docs/SECURITY.md).

use crate::guard::{free_loopback_port, Guard};
use std::collections::BTreeSet;
use std::net::{SocketAddr, ToSocketAddrs};
use std::time::Duration;
use zenoh::handlers::FifoChannelHandler;
use zenoh::sample::SampleKind;
use zenoh::session::{LinkEvent, LinkEventsListener};
use zenoh::Wait;

/// How long after a connection closes its fate is decided, so that Zenoh's event of the link
/// it became has come (chosen here: events come within microseconds).
const SETTLED: Duration = Duration::from_millis(100);

/// Refused connections logged one by one before the rest are only counted (chosen here).
const LOGGED: u64 = 10;

/// Errors of the guarded listen endpoints.
#[derive(Debug, thiserror::Error)]
pub enum AdmissionError {
    /// The address of a listen endpoint.
    #[error("listen endpoint `{0}`: not HOST:PORT that resolves here")]
    Address(String),
    /// Binding the guard or finding Zenoh's private port.
    #[error("listening on {addr}: {source}")]
    Listen {
        /// The address.
        addr: String,
        /// Why.
        source: std::io::Error,
    },
    /// Zenoh's link events.
    #[error("zenoh link events: {0}")]
    Zenoh(String),
}

/// The guards of one bridge and what they let in (module docs).
pub struct Admission {
    guards: Vec<Guard>,
    links: LinkEventsListener<FifoChannelHandler<LinkEvent>>,
    /// Remote ports of the Zenoh links seen and not yet matched with a closed connection.
    linked: BTreeSet<u16>,
    peer_name: String,
    refused: u64,
    foreign: u64,
}

/// A public address and the private loopback one Zenoh listens on behind its guard.
pub type Front = (SocketAddr, SocketAddr);

impl Admission {
    /// Rewrites each `tls/HOST:PORT` endpoint of `listen` to a private loopback port for
    /// Zenoh; the pairs of public and private addresses, for [`Admission::open`].
    pub fn front(listen: &mut [String]) -> Result<Vec<Front>, AdmissionError> {
        let mut fronts = Vec::new();
        for e in listen.iter_mut() {
            let Some(rest) = e.strip_prefix("tls/") else {
                continue;
            };
            let addr = rest.split('#').next().unwrap_or(rest);
            let public = addr
                .to_socket_addrs()
                .ok()
                .and_then(|mut a| a.next())
                .ok_or_else(|| AdmissionError::Address(e.clone()))?;
            let port = free_loopback_port().map_err(|source| AdmissionError::Listen {
                addr: "127.0.0.1:0".into(),
                source,
            })?;
            let inner: SocketAddr = ([127, 0, 0, 1], port).into();
            *e = format!("tls/{inner}");
            fronts.push((public, inner));
        }
        Ok(fronts)
    }

    /// Starts a guard for each front (after `session` listens behind them) and follows the
    /// session's links; `peer_name` is the certificate name the peer must carry.
    pub fn open(
        session: &zenoh::Session,
        fronts: &[Front],
        peer_name: &str,
    ) -> Result<Self, AdmissionError> {
        let links = session
            .info()
            .link_events_listener()
            .history(true)
            .wait()
            .map_err(|e| AdmissionError::Zenoh(e.to_string()))?;
        let guards = fronts
            .iter()
            .map(|&(public, inner)| {
                Guard::start(public, inner).map_err(|source| AdmissionError::Listen {
                    addr: public.to_string(),
                    source,
                })
            })
            .collect::<Result<_, _>>()?;
        Ok(Self {
            guards,
            links,
            linked: BTreeSet::new(),
            peer_name: peer_name.to_string(),
            refused: 0,
            foreign: 0,
        })
    }

    /// Reads the link events and the closed connections (module docs). Returns whether
    /// anything happened.
    pub fn poll(&mut self) -> bool {
        let mut moved = false;
        while let Ok(Some(ev)) = self.links.try_recv() {
            moved = true;
            if ev.kind() != SampleKind::Put {
                continue;
            }
            let l = ev.link();
            for loc in [l.src(), l.dst()] {
                if let Some(p) = port_of(loc.as_str()) {
                    self.linked.insert(p);
                    for g in &self.guards {
                        g.established(p);
                    }
                }
            }
            if l.auth_identifier() != Some(self.peer_name.as_str()) {
                self.foreign += 1;
                tracing::warn!(
                    "a session from {} under the certificate name {:?}, not the peer's `{}`: everything it sends is refused",
                    l.dst(),
                    l.auth_identifier(),
                    self.peer_name
                );
            }
        }
        for g in &self.guards {
            for c in g.take_closed(SETTLED) {
                moved = true;
                if c.via != 0 && self.linked.remove(&c.via) {
                    continue;
                }
                self.refused += 1;
                if self.refused <= LOGGED {
                    tracing::warn!(
                        "a connection from {} to {} closed before it was a session (refused by mutual TLS){}",
                        c.peer,
                        g.public(),
                        if self.refused == LOGGED {
                            "; further ones are only counted"
                        } else {
                            ""
                        }
                    );
                }
            }
        }
        moved
    }

    /// Connections that closed before they were a session.
    pub fn refused_connections(&self) -> u64 {
        self.refused
    }

    /// Sessions under a certificate name other than the peer's.
    pub fn foreign_peers(&self) -> u64 {
        self.foreign
    }
}

/// The port of a locator such as `tls/127.0.0.1:7447` or `tls/[::1]:7447#iface=lo`.
fn port_of(locator: &str) -> Option<u16> {
    let addr = locator.split('#').next()?;
    addr.rsplit_once(':')?.1.parse().ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tls_listen_endpoints_move_behind_a_guard_and_others_stay() {
        let mut listen = vec![
            "tls/127.0.0.1:7447".to_string(),
            "tcp/127.0.0.1:7448".to_string(),
        ];
        let fronts = Admission::front(&mut listen).unwrap();
        assert_eq!(fronts.len(), 1);
        assert_eq!(fronts[0].0, "127.0.0.1:7447".parse().unwrap());
        assert_eq!(listen[0], format!("tls/{}", fronts[0].1));
        assert!(fronts[0].1.ip().is_loopback());
        assert_ne!(fronts[0].1.port(), 7447);
        assert_eq!(listen[1], "tcp/127.0.0.1:7448");
        assert!(matches!(
            Admission::front(&mut ["tls/127.0.0.1".to_string()]),
            Err(AdmissionError::Address(_))
        ));
    }

    #[test]
    fn a_locator_gives_its_port() {
        assert_eq!(port_of("tls/127.0.0.1:7447"), Some(7447));
        assert_eq!(port_of("tls/[::1]:80#iface=lo"), Some(80));
        assert_eq!(port_of("tls/host"), None);
    }
}
