//! The bridge: local iceoryx2 ports on one side, a Zenoh session on the other.
//!
//! Every round ([`Bridge::step`]):
//! 1. the peer's liveliness: a bridge announces itself with the token `<link>/alive/<side>`
//!    once every topic it sends has a local publisher (its learner is up, say). When the last
//!    peer's token goes (the workstation killed, the cable pulled), the bridge closes the
//!    publishers of the topics it receives, so the group sees their publisher gone: the servo
//!    stops waiting for a learner and steps on its nominal pattern. They open again when a
//!    peer comes back.
//! 2. outbound: the local samples of each exported topic are taken in reverse list order and
//!    sent in list order, so samples a member publishes in list order (the learner's reset
//!    before its policy) arrive in that order;
//! 3. inbound: samples from the link are checked ([`crate::envelope`]) and published locally
//!    with their headers as sent (seq, stamps), in arrival order.
//!
//! With `section` sent and `policy` received, the bridge measures the section→policy latency
//! (the servo's section stamp → the answer's arrival here) for the link, and with
//! [`BridgeOptions::probe_local`] for a local learner's `policy` too, in the same run.

use crate::admission::Admission;
use crate::envelope::{decode, encode, EnvelopeError};
use crate::topics::Route;
use cb_runtime::clock::monotonic_ns;
use cb_runtime::histogram::Histogram;
use cb_runtime::ipc::{GroupContext, IpcError, Publisher, Subscriber};
use cb_shm_types::*;
use serde::Serialize;
use std::collections::{BTreeSet, VecDeque};
use zenoh::handlers::FifoChannelHandler;
use zenoh::sample::{Locality, Sample, SampleKind};
use zenoh::Wait;

/// How a bridge joins its link.
#[derive(Debug, Clone)]
pub struct BridgeOptions {
    /// The link's name: the first chunk of every key (`<link>/section`). Both ends use one.
    pub link: String,
    /// This end's name (`robot`, `workstation`): its liveliness token and its reports.
    pub side: String,
    /// Zenoh endpoints to listen on (`tcp/0.0.0.0:7447`).
    pub listen: Vec<String>,
    /// Zenoh endpoints to connect to (`tcp/robot.local:7447`).
    pub connect: Vec<String>,
    /// Topics sent, in the order their publisher sends them.
    pub exports: Vec<Route>,
    /// Topics received.
    pub imports: Vec<Route>,
    /// Also measure section→policy on the local `policy` topic (beside a received one that
    /// lands under another name).
    pub probe_local: bool,
    /// Mutual TLS and access control ([`crate::security`]); `None`: loopback `tcp/` only.
    pub tls: Option<crate::security::Tls>,
}

/// Errors of the bridge.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    /// Shared memory.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// The Zenoh session.
    #[error("zenoh: {0}")]
    Zenoh(String),
    /// A link or side name that cannot be a key chunk.
    #[error("`{0}`: a link or side name is 1-64 characters of [A-Za-z0-9_-]")]
    Name(String),
    /// Endpoints or TLS settings refused.
    #[error(transparent)]
    Security(#[from] crate::security::SecurityError),
    /// The guards of the listen endpoints.
    #[error(transparent)]
    Admission(#[from] crate::admission::AdmissionError),
}

fn z(e: impl std::fmt::Display) -> BridgeError {
    BridgeError::Zenoh(e.to_string())
}

/// A local topic whose samples go out.
trait Source {
    /// Takes the next local sample into `buf` as an envelope; its header.
    fn receive(&mut self, buf: &mut Vec<u8>) -> Result<Option<Header>, IpcError>;
    /// Publishers of the topic in this group.
    fn publishers(&self) -> usize;
}

struct TypedSource<T: Describe>(Subscriber<T>);

impl<T: Describe> Source for TypedSource<T> {
    fn receive(&mut self, buf: &mut Vec<u8>) -> Result<Option<Header>, IpcError> {
        Ok(self.0.receive()?.map(|v| {
            encode(&v, buf);
            *v.header()
        }))
    }
    fn publishers(&self) -> usize {
        self.0.publishers()
    }
}

/// Why a received sample was not published.
#[derive(Debug, thiserror::Error)]
enum SinkError {
    #[error(transparent)]
    Envelope(#[from] EnvelopeError),
    #[error(transparent)]
    Ipc(#[from] IpcError),
}

/// A local topic that received samples land on; its publisher exists only while the link is
/// up.
trait Sink {
    fn open(&mut self, ctx: &GroupContext) -> Result<(), IpcError>;
    fn close(&mut self);
    fn is_open(&self) -> bool;
    /// Checks and publishes one envelope; its header.
    fn publish(&mut self, bytes: &[u8]) -> Result<Header, SinkError>;
}

struct TypedSink<T: Describe> {
    local: String,
    publisher: Option<Publisher<T>>,
}

impl<T: Describe> Sink for TypedSink<T> {
    fn open(&mut self, ctx: &GroupContext) -> Result<(), IpcError> {
        if self.publisher.is_none() {
            self.publisher = Some(ctx.publisher_on::<T>(&self.local)?);
        }
        Ok(())
    }
    fn close(&mut self) {
        self.publisher = None;
    }
    fn is_open(&self) -> bool {
        self.publisher.is_some()
    }
    fn publish(&mut self, bytes: &[u8]) -> Result<Header, SinkError> {
        let v = decode::<T>(bytes)?;
        if let Some(p) = self.publisher.as_mut() {
            p.publish_raw(v)?;
        }
        Ok(*v.header())
    }
}

fn source(ctx: &GroupContext, r: &Route) -> Result<Box<dyn Source>, IpcError> {
    macro_rules! by_name {
        ($($t:ty),*) => {
            $(if r.type_name == <$t as Payload>::TYPE_NAME {
                return Ok(Box::new(TypedSource::<$t>(
                    ctx.subscriber_on::<$t>(&r.local, <$t as Payload>::BUFFER)?,
                )));
            })*
        };
    }
    cb_shm_types::for_each_payload!(by_name);
    unreachable!("routes name known payload types only")
}

fn sink(r: &Route) -> Box<dyn Sink> {
    macro_rules! by_name {
        ($($t:ty),*) => {
            $(if r.type_name == <$t as Payload>::TYPE_NAME {
                return Box::new(TypedSink::<$t> { local: r.local.clone(), publisher: None });
            })*
        };
    }
    cb_shm_types::for_each_payload!(by_name);
    unreachable!("routes name known payload types only")
}

struct Outbound {
    route: Route,
    port: Box<dyn Source>,
    publisher: zenoh::pubsub::Publisher<'static>,
    /// Samples taken this round, as envelopes.
    batch: Vec<Vec<u8>>,
    sent: u64,
}

struct Inbound {
    route: Route,
    key: String,
    port: Box<dyn Sink>,
    received: u64,
    rejected: u64,
}

/// One change of the link, as the report lists it.
#[derive(Debug, Clone, Serialize)]
pub struct LinkEvent {
    /// Seconds since the bridge started.
    pub at_s: f64,
    /// `up` (a peer's token came), `lost` (the last peer's token went) or `ended` (a peer
    /// said goodbye: its group ended cleanly).
    pub what: &'static str,
    /// The peer's side name.
    pub peer: String,
}

/// Sections sent whose answer has not come: (tick, the servo's stamp), oldest first.
const PENDING_SECTIONS: usize = 64;

/// The section→policy probe.
struct Probe {
    pending: VecDeque<(u64, u64)>,
    pending_local: VecDeque<(u64, u64)>,
    link: Histogram,
    local: Histogram,
    local_sub: Option<Subscriber<PolicyCommand>>,
}

impl Probe {
    fn answer(pending: &mut VecDeque<(u64, u64)>, h: &mut Histogram, tick: u64, now: u64) {
        while let Some(&(t, stamp)) = pending.front() {
            if t > tick {
                break;
            }
            pending.pop_front();
            if t == tick {
                h.record(now.saturating_sub(stamp));
                break;
            }
        }
    }
}

fn push_bounded(q: &mut VecDeque<(u64, u64)>, v: (u64, u64)) {
    if q.len() == PENDING_SECTIONS {
        q.pop_front();
    }
    q.push_back(v);
}

/// A bridge between a group and a Zenoh link.
pub struct Bridge {
    opts: BridgeOptions,
    ctx: GroupContext,
    session: zenoh::Session,
    outbound: Vec<Outbound>,
    inbound: Vec<Inbound>,
    data: zenoh::pubsub::Subscriber<FifoChannelHandler<Sample>>,
    peers_sub: zenoh::pubsub::Subscriber<FifoChannelHandler<Sample>>,
    token: Option<zenoh::liveliness::LivelinessToken>,
    peers: BTreeSet<String>,
    events: Vec<LinkEvent>,
    probe: Option<Probe>,
    t0: u64,
    /// First rejection of each received topic, logged once.
    warned: BTreeSet<String>,
    /// The peer that said goodbye (its group ended cleanly), if one did.
    ended: Option<String>,
    /// With TLS: the guards of the listen endpoints and what they let in.
    admission: Option<Admission>,
}

fn check_chunk(s: &str) -> Result<(), BridgeError> {
    let ok = !s.is_empty()
        && s.len() <= 64
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
    if ok {
        Ok(())
    } else {
        Err(BridgeError::Name(s.to_string()))
    }
}

/// The Zenoh configuration of a bridge: peer mode, the given endpoints, no scouting (a bridge
/// talks to the host it is told, not whatever answers on the LAN or whoever its peer knows), and with
/// TLS, mutual authentication and the access control of [`crate::security`].
pub fn zenoh_config(opts: &BridgeOptions) -> Result<zenoh::Config, BridgeError> {
    let (listen, connect) = (&opts.listen, &opts.connect);
    let all: Vec<String> = listen.iter().chain(connect).cloned().collect();
    crate::security::check_endpoints(&all, opts.tls.as_ref())?;
    let mut c = zenoh::Config::default();
    if let Some(t) = &opts.tls {
        for (k, v) in crate::security::tls_json(t) {
            c.insert_json5(k, &v).map_err(z)?;
        }
        let acl = crate::security::acl_json(
            &opts.link,
            &opts.side,
            &opts.exports,
            &opts.imports,
            &t.peer_name,
        );
        c.insert_json5("access_control", &acl).map_err(z)?;
    }
    let list = |v: &[String]| serde_json::to_string(v).unwrap_or_else(|_| "[]".into());
    c.insert_json5("mode", "\"peer\"").map_err(z)?;
    c.insert_json5("scouting/multicast/enabled", "false")
        .map_err(z)?;
    // Nor does it connect to the peers its peer tells it of: gossip made a workstation open a
    // plain-TCP session to a client that had a session with the robot.
    c.insert_json5("scouting/gossip/enabled", "false")
        .map_err(z)?;
    c.insert_json5("listen/endpoints", &list(listen))
        .map_err(z)?;
    c.insert_json5("connect/endpoints", &list(connect))
        .map_err(z)?;
    // Keep trying a peer that is not up yet (the other group starts later), every 0.5 s.
    c.insert_json5("connect/timeout_ms", "-1").map_err(z)?;
    c.insert_json5("connect/exit_on_failure", "false")
        .map_err(z)?;
    Ok(c)
}

impl Bridge {
    /// Opens the Zenoh session and the local ports. Received topics get their local
    /// publishers when a peer is up.
    pub fn open(ctx: GroupContext, opts: BridgeOptions) -> Result<Self, BridgeError> {
        check_chunk(&opts.link)?;
        check_chunk(&opts.side)?;
        // With TLS, Zenoh listens behind a guard that counts who never got a session. The
        // endpoints are checked on the rewritten options: only `tls/` ones move, and only with
        // TLS settings, so every refusal of the original ones stands.
        let mut behind = opts.clone();
        let fronts = match &opts.tls {
            Some(_) => Admission::front(&mut behind.listen)?,
            None => Vec::new(),
        };
        let session = zenoh::open(zenoh_config(&behind)?).wait().map_err(z)?;
        let admission = match &opts.tls {
            Some(t) => Some(Admission::open(&session, &fronts, &t.peer_name)?),
            None => None,
        };
        let mut outbound = Vec::new();
        for r in &opts.exports {
            let key = format!("{}/{}", opts.link, r.wire);
            let publisher = session
                .declare_publisher(key)
                .allowed_destination(Locality::Remote)
                .congestion_control(zenoh::qos::CongestionControl::Block)
                // Not batched: a section or an answer goes out at once (a few a second).
                .express(true)
                .wait()
                .map_err(z)?;
            outbound.push(Outbound {
                route: r.clone(),
                port: source(&ctx, r)?,
                publisher,
                batch: Vec::new(),
                sent: 0,
            });
        }
        let inbound = opts
            .imports
            .iter()
            .map(|r| Inbound {
                route: r.clone(),
                key: format!("{}/{}", opts.link, r.wire),
                port: sink(r),
                received: 0,
                rejected: 0,
            })
            .collect();
        // One subscriber for everything the link brings, so samples are handed on in the order
        // they came.
        let data = session
            .declare_subscriber(format!("{}/**", opts.link))
            .allowed_origin(Locality::Remote)
            .wait()
            .map_err(z)?;
        let peers_sub = session
            .liveliness()
            .declare_subscriber(format!("{}/alive/*", opts.link))
            .history(true)
            .wait()
            .map_err(z)?;
        let sends_section = opts.exports.iter().any(|r| r.wire == SectionSample::TOPIC);
        let gets_policy = opts.imports.iter().any(|r| r.wire == PolicyCommand::TOPIC);
        let probe = if sends_section && gets_policy {
            let local_sub = if opts.probe_local {
                Some(ctx.subscriber::<PolicyCommand>(PolicyCommand::BUFFER)?)
            } else {
                None
            };
            Some(Probe {
                pending: VecDeque::with_capacity(PENDING_SECTIONS),
                pending_local: VecDeque::with_capacity(PENDING_SECTIONS),
                link: Histogram::new(),
                local: Histogram::new(),
                local_sub,
            })
        } else {
            None
        };
        Ok(Self {
            opts,
            ctx,
            session,
            outbound,
            inbound,
            data,
            peers_sub,
            token: None,
            peers: BTreeSet::new(),
            events: Vec::new(),
            probe,
            t0: monotonic_ns(),
            warned: BTreeSet::new(),
            ended: None,
            admission,
        })
    }

    /// Whether a peer's token is here.
    pub fn peer_up(&self) -> bool {
        !self.peers.is_empty()
    }

    /// Whether this end has announced itself (every sent topic has a local publisher).
    pub fn announced(&self) -> bool {
        self.token.is_some()
    }

    /// The peer that said goodbye ([`Bridge::goodbye`]): its group ended cleanly.
    pub fn peer_ended(&self) -> Option<&str> {
        self.ended.as_deref()
    }

    /// Sends what is left, then tells the peers this end is closing cleanly (its group
    /// ended), as opposed to a link that is cut. Waits `linger` for it to go out.
    pub fn goodbye(&mut self, linger: std::time::Duration) -> Result<(), BridgeError> {
        self.send()?;
        self.session
            .put(
                format!("{}/bye/{}", self.opts.link, self.opts.side),
                Vec::<u8>::new(),
            )
            .allowed_destination(Locality::Remote)
            .congestion_control(zenoh::qos::CongestionControl::Block)
            .wait()
            .map_err(z)?;
        std::thread::sleep(linger);
        Ok(())
    }

    /// The link's changes so far.
    pub fn events(&self) -> &[LinkEvent] {
        &self.events
    }

    fn at_s(&self) -> f64 {
        (monotonic_ns() - self.t0) as f64 * 1e-9
    }

    /// One round (see the module docs). Returns whether anything moved.
    pub fn step(&mut self) -> Result<bool, BridgeError> {
        // Data first: a peer's goodbye is seen before its token goes.
        let mut moved = self.receive()?;
        moved |= self.watch_peers()?;
        if let Some(a) = self.admission.as_mut() {
            moved |= a.poll();
        }
        if self.token.is_none() && self.outbound.iter().all(|o| o.port.publishers() > 0) {
            let key = format!("{}/alive/{}", self.opts.link, self.opts.side);
            self.token = Some(
                self.session
                    .liveliness()
                    .declare_token(key)
                    .wait()
                    .map_err(z)?,
            );
            tracing::info!(
                "link `{}`: `{}` announced (every sent topic has a publisher here)",
                self.opts.link,
                self.opts.side
            );
        }
        moved |= self.send()?;
        if let Some(p) = self.probe.as_mut() {
            if let Some(sub) = p.local_sub.as_mut() {
                while let Some(c) = sub.receive()? {
                    let now = monotonic_ns();
                    Probe::answer(&mut p.pending_local, &mut p.local, c.header.tick, now);
                    moved = true;
                }
            }
        }
        Ok(moved)
    }

    fn watch_peers(&mut self) -> Result<bool, BridgeError> {
        let mut moved = false;
        while let Some(s) = self.peers_sub.try_recv().map_err(z)? {
            moved = true;
            let peer = s
                .key_expr()
                .as_str()
                .rsplit('/')
                .next()
                .unwrap_or("")
                .to_string();
            if peer == self.opts.side {
                continue;
            }
            let was_up = self.peer_up();
            match s.kind() {
                SampleKind::Put => {
                    if self.ended.as_deref() == Some(peer.as_str()) {
                        // Back after a clean end: a new run of that peer.
                        self.ended = None;
                    }
                    self.peers.insert(peer.clone());
                    if !was_up {
                        for i in &mut self.inbound {
                            i.port.open(&self.ctx)?;
                        }
                        self.events.push(LinkEvent {
                            at_s: self.at_s(),
                            what: "up",
                            peer: peer.clone(),
                        });
                        tracing::info!("link `{}`: peer `{peer}` is up", self.opts.link);
                    }
                }
                SampleKind::Delete => {
                    self.peers.remove(&peer);
                    if !was_up || self.peer_up() {
                        continue;
                    }
                    for i in &mut self.inbound {
                        i.port.close();
                    }
                    if self.ended.as_deref() == Some(peer.as_str()) {
                        // It said goodbye first: a clean end, not a cut.
                        tracing::info!("link `{}`: peer `{peer}` closed", self.opts.link);
                        continue;
                    }
                    self.events.push(LinkEvent {
                        at_s: self.at_s(),
                        what: "lost",
                        peer: peer.clone(),
                    });
                    let topics: Vec<&str> = self
                        .inbound
                        .iter()
                        .map(|i| i.route.local.as_str())
                        .collect();
                    tracing::warn!(
                        "link `{}`: peer `{peer}` lost; {} closed here until it comes back",
                        self.opts.link,
                        if topics.is_empty() {
                            "nothing".to_string()
                        } else {
                            topics.join(", ")
                        }
                    );
                }
            }
        }
        Ok(moved)
    }

    fn send(&mut self) -> Result<bool, BridgeError> {
        let mut moved = false;
        // Taken in reverse order: a sample of a later topic implies its publisher's earlier
        // samples of earlier topics are already queued, so they go out first.
        for o in self.outbound.iter_mut().rev() {
            loop {
                let mut buf = Vec::new();
                match o.port.receive(&mut buf)? {
                    Some(h) => {
                        if o.route.wire == SectionSample::TOPIC {
                            if let Some(p) = self.probe.as_mut() {
                                push_bounded(&mut p.pending, (h.tick, h.stamp_ns));
                                if p.local_sub.is_some() {
                                    push_bounded(&mut p.pending_local, (h.tick, h.stamp_ns));
                                }
                            }
                        }
                        o.batch.push(buf);
                    }
                    None => break,
                }
            }
        }
        for o in &mut self.outbound {
            for buf in o.batch.drain(..) {
                o.publisher.put(buf).wait().map_err(z)?;
                o.sent += 1;
                moved = true;
            }
        }
        Ok(moved)
    }

    fn receive(&mut self) -> Result<bool, BridgeError> {
        let mut moved = false;
        while let Some(s) = self.data.try_recv().map_err(z)? {
            moved = true;
            let key = s.key_expr().as_str();
            if let Some(peer) = key
                .strip_prefix(self.opts.link.as_str())
                .and_then(|k| k.strip_prefix("/bye/"))
            {
                self.events.push(LinkEvent {
                    at_s: self.at_s(),
                    what: "ended",
                    peer: peer.to_string(),
                });
                tracing::info!("link `{}`: peer `{peer}` ended its run", self.opts.link);
                self.ended = Some(peer.to_string());
                continue;
            }
            let Some(i) = self.inbound.iter_mut().find(|i| i.key == key) else {
                // Another topic of the link (one this end sends, or one not asked for).
                continue;
            };
            if !i.port.is_open() {
                // The peer's token is gone but its samples still come: the link is back.
                i.port.open(&self.ctx)?;
            }
            let bytes = s.payload().to_bytes();
            match i.port.publish(&bytes) {
                Ok(h) => {
                    i.received += 1;
                    if i.route.wire == PolicyCommand::TOPIC {
                        if let Some(p) = self.probe.as_mut() {
                            Probe::answer(&mut p.pending, &mut p.link, h.tick, monotonic_ns());
                        }
                    }
                }
                Err(SinkError::Envelope(e)) => {
                    i.rejected += 1;
                    if self.warned.insert(i.route.local.clone()) {
                        tracing::warn!(
                            "link `{}`: a sample for `{}` refused: {e} (further refusals are counted in the report)",
                            self.opts.link,
                            i.route.local
                        );
                    }
                }
                Err(SinkError::Ipc(e)) => return Err(e.into()),
            }
        }
        Ok(moved)
    }

    /// Counts and latencies so far, for the report.
    pub fn report(&self) -> BridgeReport {
        let h = |h: &Histogram| {
            (h.count() > 0).then(|| LatencySummary {
                n: h.count(),
                p50_us: h.percentile(50.0) as f64 * 1e-3,
                p99_us: h.percentile(99.0) as f64 * 1e-3,
                p999_us: h.percentile(99.9) as f64 * 1e-3,
                max_us: h.max() as f64 * 1e-3,
            })
        };
        let [refused, foreign] = self.alarms();
        BridgeReport {
            link: self.opts.link.clone(),
            side: self.opts.side.clone(),
            peer_up: self.peer_up(),
            events: self.events.clone(),
            sent: self
                .outbound
                .iter()
                .map(|o| (o.route.wire.to_string(), o.sent))
                .collect(),
            received: self
                .inbound
                .iter()
                .map(|i| (i.route.local.clone(), i.received))
                .collect(),
            rejected: self
                .inbound
                .iter()
                .map(|i| (i.route.local.clone(), i.rejected))
                .collect(),
            section_to_policy_link: self.probe.as_ref().and_then(|p| h(&p.link)),
            section_to_policy_local: self
                .probe
                .as_ref()
                .filter(|p| p.local_sub.is_some())
                .and_then(|p| h(&p.local)),
            refused_connections: refused.1,
            foreign_peers: foreign.1,
        }
    }

    /// The counters that must stay zero ([`crate::admission`]): connections to this end's
    /// listen endpoints that closed before they were a session, and sessions under another
    /// certificate name. A run with one ends `degraded`.
    pub fn alarms(&self) -> [(&'static str, u64); 2] {
        let a = self.admission.as_ref();
        [
            (
                "refused_connections",
                a.map_or(0, Admission::refused_connections),
            ),
            ("foreign_peers", a.map_or(0, Admission::foreign_peers)),
        ]
    }

    /// The probe's histograms (link, local), for `latency-<member>.json`.
    pub fn histograms(&self) -> Vec<(&'static str, &Histogram)> {
        let mut v = Vec::new();
        if let Some(p) = &self.probe {
            v.push(("section_to_policy_zenoh", &p.link));
            if p.local_sub.is_some() {
                v.push(("section_to_policy_local", &p.local));
            }
        }
        v
    }
}

/// A latency's percentiles, µs.
#[derive(Debug, Clone, Serialize)]
pub struct LatencySummary {
    /// Samples.
    pub n: u64,
    /// Median, µs.
    pub p50_us: f64,
    /// 99th percentile, µs.
    pub p99_us: f64,
    /// 99.9th percentile, µs.
    pub p999_us: f64,
    /// Largest, µs.
    pub max_us: f64,
}

/// What a bridge did, written as `link-<member>.json` into the run folder at its end.
#[derive(Debug, Clone, Serialize)]
pub struct BridgeReport {
    /// The link's name.
    pub link: String,
    /// This end.
    pub side: String,
    /// Whether a peer was up at the end.
    pub peer_up: bool,
    /// Every change of the link.
    pub events: Vec<LinkEvent>,
    /// Samples sent, per topic.
    pub sent: std::collections::BTreeMap<String, u64>,
    /// Samples received and published, per local topic.
    pub received: std::collections::BTreeMap<String, u64>,
    /// Samples refused (foreign, another type, version or layout), per local topic.
    pub rejected: std::collections::BTreeMap<String, u64>,
    /// Section (the servo's stamp) → the policy received over the link, µs.
    pub section_to_policy_link: Option<LatencySummary>,
    /// Section → the local `policy`, µs (with `--probe-local`).
    pub section_to_policy_local: Option<LatencySummary>,
    /// Connections to the listen endpoints that closed before they were a session.
    pub refused_connections: u64,
    /// Sessions under a certificate name other than the peer's (their samples refused).
    pub foreign_peers: u64,
}
