//! `cb view --group G`: a running group's topics served live over the Foxglove WebSocket
//! protocol (`foxglove.websocket.v1`), so that Foxglove or Lichtblick ("Open connection" →
//! "Foxglove WebSocket", `ws://localhost:8765`) shows the robot moving while it runs.
//!
//! The same channels as a log: every payload topic in ROS 2 CDR (`cb_msgs/msg/X`),
//! `/robot_description`, `/tf` with every link by forward kinematics, and `joint_states`. It
//! joins the group as one more subscriber (publishers never wait for it); the 1 kHz topics and
//! the channels derived from the sensor state are sent at every `--decimate`-th tick. Each
//! channel's newest message is kept and sent to a client when it subscribes, so the robot
//! description reaches a client that connects late.
//!
//! Who may connect: only a client that presents this run's token, 128 random bits that
//! `cb view` makes at its start, prints in its URL (`ws://127.0.0.1:8765/?token=…`, as notebook
//! servers do; Foxglove keeps the query when it connects) and writes to
//! `<state dir>/<group>.view-token` (mode 0600, removed at the end); any other is refused
//! with 401 (docs/DECISIONS.md, "Who may open cb view"). At most [`MAX_CLIENTS`] clients are
//! served; at most [`MAX_PENDING`] handshakes are under way at once, [`MAX_PENDING_PER_SOURCE`]
//! of them from one address, each on a thread of its own with a [`HANDSHAKE_TIMEOUT`], so a
//! client that never finishes it delays nobody and strangers cannot fill the served clients'
//! places. A served client whose messages have not drained for [`STALL_TIMEOUT`] (it does not
//! read) is dropped; a client's message is at most [`MAX_CLIENT_MESSAGE`] bytes, and one
//! `subscribe` sends each channel's newest message once, however many entries name it. A
//! browser page whose `Origin` is not local (`http(s)://localhost`, `127.0.0.1`, `[::1]`, any
//! port) is refused with 403 unless `--allow-origin` names it exactly (a page on another site
//! must not read the robot's telemetry through the user's browser).
//!
//! Protocol: <https://github.com/foxglove/ws-protocol> (v1): `serverInfo` and `advertise` as
//! text frames, `subscribe`/`unsubscribe` from the client, messages as binary frames of opcode
//! 0x01, the subscription id (u32 LE), the time (u64 LE, ns of robot time) and the CDR bytes.

use anyhow::{bail, Context, Result};
use cb_logger::kinematics::{Kinematics, LinkTransform};
use cb_logger::{cdr, foxglove, Recorder};
use cb_runtime::clock::{monotonic_ns, sleep_ns};
use cb_runtime::signals;
use cb_shm_types::describe::{fields_of, from_bytes, topic_of};
use cb_shm_types::{
    service_name, JointCommand, OscillatorState, Payload, SensorState, ALL_TYPE_NAMES, TICK_NS,
};
use serde_json::{json, Value};
use std::collections::HashMap;
use std::io::ErrorKind;
use std::net::{TcpListener, TcpStream};
use tungstenite::handshake::server::{Request, Response};
use tungstenite::protocol::WebSocketConfig;
use tungstenite::{Message, WebSocket};

/// `cb view`'s arguments.
#[derive(clap::Args)]
pub struct ViewArgs {
    /// The group.
    #[arg(long)]
    pub group: String,
    /// Address to listen on.
    #[arg(long, default_value = "127.0.0.1:8765")]
    pub bind: String,
    /// Stop after this many seconds (default: at Ctrl-C).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Send the 1 kHz topics and the robot model channels at every Nth tick.
    #[arg(long, default_value_t = 20)]
    pub decimate: u64,
    /// A browser origin to serve besides the local ones, exactly as the browser sends it
    /// (e.g. `https://app.foxglove.dev`); repeatable.
    #[arg(long = "allow-origin")]
    pub allow_origins: Vec<String>,
}

/// `cb view`.
pub fn main(a: ViewArgs) -> Result<()> {
    view(&ViewOptions {
        group: a.group,
        bind: a.bind,
        duration: a.duration,
        decimate: a.decimate,
        allow_origins: a.allow_origins,
    })
}

/// The WebSocket subprotocol of the Foxglove protocol.
pub const SUBPROTOCOL: &str = "foxglove.websocket.v1";
/// Opcode of a binary message-data frame (server → client).
const OP_MESSAGE_DATA: u8 = 0x01;
/// How often the loop drains the group and serves its clients, ns (chosen here: 1 ms).
const POLL_NS: u64 = 1_000_000;
/// Most bytes queued for one client before its messages are dropped (chosen here: 8 MiB, a
/// few seconds of the decimated channels): a slow client loses messages, never the server.
const MAX_QUEUED_BYTES: usize = 8 << 20;

/// Most clients served at once (chosen here: a lab's screens; each costs the loop a copy of
/// every message).
pub const MAX_CLIENTS: usize = 8;
/// Most handshakes under way at once (chosen here: each is a thread for at most
/// [`HANDSHAKE_TIMEOUT`]).
pub const MAX_PENDING: usize = 32;
/// Most handshakes under way from one address (chosen here).
pub const MAX_PENDING_PER_SOURCE: usize = 16;
/// Longest a client may take to finish its WebSocket handshake (chosen here).
pub const HANDSHAKE_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(2);
/// Longest a served client's messages may stay undrained before it is dropped (chosen here: a
/// few times a slow network's hiccup).
pub const STALL_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(5);
/// Largest message (and frame) a client may send, bytes (chosen here: a `subscribe` to every
/// channel is about 2 KiB).
pub const MAX_CLIENT_MESSAGE: usize = 64 << 10;
/// Random bytes in a run's token (128 bits; chosen here).
const TOKEN_BYTES: usize = 16;

/// What `cb view` serves.
#[derive(Debug, Clone)]
pub struct ViewOptions {
    /// The group.
    pub group: String,
    /// Address to listen on (`127.0.0.1:8765`).
    pub bind: String,
    /// Stop after this many seconds (default: at Ctrl-C).
    pub duration: Option<f64>,
    /// Send the 1 kHz topics and the derived channels at every Nth tick.
    pub decimate: u64,
    /// Browser origins served besides the local ones, exactly as the browser sends them
    /// (`https://app.foxglove.dev`).
    pub allow_origins: Vec<String>,
}

/// Whether a browser `Origin` may connect: a local one, or one `allowed` names exactly.
pub fn origin_allowed(origin: &str, allowed: &[String]) -> bool {
    if allowed.iter().any(|a| a == origin) {
        return true;
    }
    let Some(rest) = origin
        .strip_prefix("http://")
        .or_else(|| origin.strip_prefix("https://"))
    else {
        return false;
    };
    let host = if let Some(v6) = rest.strip_prefix('[') {
        v6.split(']').next().map(|h| format!("[{h}]"))
    } else {
        rest.split(':').next().map(str::to_string)
    };
    let tail_ok = |h: &str| {
        let t = &rest[h.len()..];
        t.is_empty() || (t.starts_with(':') && t[1..].chars().all(|c| c.is_ascii_digit()))
    };
    matches!(host.as_deref(), Some(h @ ("localhost" | "127.0.0.1" | "[::1]")) if tail_ok(h))
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Kind {
    Payload(&'static str),
    Tf,
    JointStates,
    RobotDescription,
}

struct Channel {
    topic: String,
    schema_name: String,
    schema: String,
    kind: Kind,
}

struct Client {
    ws: WebSocket<TcpStream>,
    /// Channel id → subscription id.
    subs: HashMap<u32, u32>,
    dropped: u64,
    /// Since when its messages have not drained (`CLOCK_MONOTONIC` ns), if they have not.
    stalled_since: Option<u64>,
}

fn channels(group: &str, urdf: bool) -> Vec<Channel> {
    let mut out = Vec::new();
    for t in ALL_TYPE_NAMES {
        let (Some(topic), Some((fields, _)), Some(schema_name)) =
            (topic_of(t), fields_of(t), cdr::ros_type(t))
        else {
            continue;
        };
        out.push(Channel {
            topic: service_name(group, topic),
            schema_name,
            schema: cdr::schema(t, fields),
            kind: Kind::Payload(t),
        });
    }
    out.push(Channel {
        topic: format!("cb/{group}/joint_states"),
        schema_name: foxglove::JOINT_STATE.into(),
        schema: foxglove::joint_state_msg(),
        kind: Kind::JointStates,
    });
    if urdf {
        out.push(Channel {
            topic: foxglove::TF_TOPIC.into(),
            schema_name: foxglove::TF_MESSAGE.into(),
            schema: foxglove::tf_message_msg(),
            kind: Kind::Tf,
        });
        out.push(Channel {
            topic: foxglove::ROBOT_DESCRIPTION_TOPIC.into(),
            schema_name: foxglove::STRING.into(),
            schema: foxglove::string_msg(),
            kind: Kind::RobotDescription,
        });
    }
    out
}

fn advertise(channels: &[Channel]) -> String {
    let list: Vec<Value> = channels
        .iter()
        .enumerate()
        .map(|(i, c)| {
            json!({
                "id": i as u32 + 1,
                "topic": c.topic,
                "encoding": cdr::MESSAGE_ENCODING,
                "schemaName": c.schema_name,
                "schema": c.schema,
                "schemaEncoding": cdr::SCHEMA_ENCODING,
            })
        })
        .collect();
    json!({"op": "advertise", "channels": list}).to_string()
}

/// A message-data frame.
fn frame(sub: u32, time_ns: u64, data: &[u8]) -> Vec<u8> {
    let mut f = Vec::with_capacity(13 + data.len());
    f.push(OP_MESSAGE_DATA);
    f.extend_from_slice(&sub.to_le_bytes());
    f.extend_from_slice(&time_ns.to_le_bytes());
    f.extend_from_slice(data);
    f
}

/// Queues `msg` for `c`; `false` when the client is gone.
fn send(c: &mut Client, msg: Message) -> bool {
    match c.ws.write(msg) {
        Ok(()) => true,
        Err(tungstenite::Error::WriteBufferFull(_)) => {
            c.dropped += 1;
            true
        }
        Err(tungstenite::Error::Io(e)) if e.kind() == ErrorKind::WouldBlock => true,
        Err(_) => false,
    }
}

/// Handles what a client sent; `false` when it is gone.
fn read_client(c: &mut Client, latest: &HashMap<u32, (u64, Vec<u8>)>, n_channels: u32) -> bool {
    loop {
        match c.ws.read() {
            Ok(Message::Text(t)) => {
                let Ok(v) = serde_json::from_str::<Value>(&t) else {
                    continue; // not JSON: ignored, as the protocol has no error reply for it
                };
                match v["op"].as_str() {
                    Some("subscribe") => {
                        // Each channel's newest message goes once per message, however many
                        // entries name it; entries past one per channel are not read.
                        let mut sent = std::collections::HashSet::new();
                        let entries = v["subscriptions"].as_array().into_iter().flatten();
                        for s in entries.take(n_channels as usize) {
                            let (Some(id), Some(ch)) = (s["id"].as_u64(), s["channelId"].as_u64())
                            else {
                                continue;
                            };
                            let ch = ch as u32;
                            if ch == 0 || ch > n_channels {
                                continue;
                            }
                            c.subs.insert(ch, id as u32);
                            if !sent.insert(ch) {
                                continue;
                            }
                            if let Some((t, data)) = latest.get(&ch) {
                                if !send(c, Message::Binary(frame(id as u32, *t, data))) {
                                    return false;
                                }
                            }
                        }
                    }
                    Some("unsubscribe") => {
                        for id in v["subscriptionIds"].as_array().into_iter().flatten() {
                            c.subs.retain(|_, s| Some(u64::from(*s)) != id.as_u64());
                        }
                    }
                    _ => {}
                }
            }
            Ok(Message::Close(_)) => return false,
            Ok(_) => {}
            Err(tungstenite::Error::Io(e)) if e.kind() == ErrorKind::WouldBlock => return true,
            Err(_) => return false,
        }
    }
}

/// The WebSocket handshake of one connection, on its own thread: blocking, with
/// [`HANDSHAKE_TIMEOUT`] on reads and writes.
fn handshake(stream: TcpStream, allowed: &[String], token: &str) -> Result<WebSocket<TcpStream>> {
    stream.set_nonblocking(false)?;
    stream.set_read_timeout(Some(HANDSHAKE_TIMEOUT))?;
    stream.set_write_timeout(Some(HANDSHAKE_TIMEOUT))?;
    let config = WebSocketConfig {
        max_write_buffer_size: MAX_QUEUED_BYTES,
        max_message_size: Some(MAX_CLIENT_MESSAGE),
        max_frame_size: Some(MAX_CLIENT_MESSAGE),
        ..Default::default()
    };
    let callback = |req: &Request, mut resp: Response| {
        if !token_presented(req.uri().query().unwrap_or(""), token) {
            let mut r = tungstenite::http::Response::new(Some(
                "cb view serves the clients that present its token: connect to the URL it \
                 printed (ws://HOST:PORT/?token=...)"
                    .to_string(),
            ));
            *r.status_mut() = tungstenite::http::StatusCode::UNAUTHORIZED;
            return Err(r);
        }
        if let Some(origin) = req.headers().get("Origin") {
            let o = origin.to_str().unwrap_or("");
            if !origin_allowed(o, allowed) {
                let mut r = tungstenite::http::Response::new(Some(format!(
                    "origin {o} is not served: cb view serves local pages, and those --allow-origin names"
                )));
                *r.status_mut() = tungstenite::http::StatusCode::FORBIDDEN;
                return Err(r);
            }
        }
        let offered = req
            .headers()
            .get_all("Sec-WebSocket-Protocol")
            .iter()
            .filter_map(|h| h.to_str().ok())
            .any(|h| h.split(',').any(|p| p.trim() == SUBPROTOCOL));
        if offered {
            resp.headers_mut().insert(
                "Sec-WebSocket-Protocol",
                tungstenite::http::HeaderValue::from_static(SUBPROTOCOL),
            );
        }
        Ok(resp)
    };
    let ws = tungstenite::accept_hdr_with_config(stream, callback, Some(config))
        .map_err(|e| anyhow::anyhow!("WebSocket handshake: {e}"))?;
    ws.get_ref().set_nonblocking(true)?;
    Ok(ws)
}

/// A client whose handshake finished: greeted, ready for the loop.
fn greet(ws: WebSocket<TcpStream>, hello: &[String]) -> Result<Client> {
    let mut c = Client {
        ws,
        subs: HashMap::new(),
        dropped: 0,
        stalled_since: None,
    };
    for h in hello {
        if !send(&mut c, Message::Text(h.clone())) {
            bail!("the client left during the greeting");
        }
    }
    Ok(c)
}

/// Whether the URL's query `query` carries `token=<token>` (compared in constant time).
pub fn token_presented(query: &str, token: &str) -> bool {
    query.split('&').any(|kv| {
        kv.strip_prefix("token=").is_some_and(|t| {
            t.len() == token.len()
                && t.bytes()
                    .zip(token.bytes())
                    .fold(0u8, |acc, (a, b)| acc | (a ^ b))
                    == 0
        })
    })
}

/// The token's file, removed when `cb view` ends however it ends.
struct TokenFile(std::path::PathBuf);

impl Drop for TokenFile {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

/// A fresh token for this run, written to the private state directory as
/// `<group>.view-token` (mode 0600); returns it and the file.
fn new_token(group: &str) -> Result<(String, TokenFile)> {
    let mut b = [0u8; TOKEN_BYTES];
    cb_runtime::domain::random_bytes(&mut b).context("drawing cb view's token")?;
    let token: String = b.iter().map(|x| format!("{x:02x}")).collect();
    let dir = cb_runtime::state_dir::state_dir();
    cb_runtime::state_dir::ensure_private(&dir)?;
    let name = format!("{group}.view-token");
    cb_runtime::state_dir::write_file(&dir, &name, token.as_bytes())
        .with_context(|| format!("writing {}", dir.join(&name).display()))?;
    Ok((token, TokenFile(dir.join(name))))
}

/// `cb view`: serves the group until Ctrl-C or `--duration`.
pub fn view(o: &ViewOptions) -> Result<()> {
    if let Some(d) = o.duration {
        if !(d.is_finite() && d > 0.0) {
            bail!("--duration {d}: must be a positive number of seconds");
        }
    }
    if o.decimate == 0 {
        bail!("--decimate 0: must be at least 1");
    }
    signals::install();
    let group = &o.group;
    let (_, domain) = crate::attach::running(group)?;
    crate::attach::probe(group, &domain)?;
    let urdf = cb_logger::DEFAULT_URDF;
    let kin = Kinematics::from_urdf(urdf).context("the robot model")?;
    let chans = channels(group, true);
    let by_topic: HashMap<String, u32> = chans
        .iter()
        .enumerate()
        .map(|(i, c)| (c.topic.clone(), i as u32 + 1))
        .collect();
    let id_of = |k: Kind| {
        chans
            .iter()
            .position(|c| c.kind == k)
            .map_or(0, |i| i as u32 + 1)
    };
    let (tf_id, js_id, rd_id) = (
        id_of(Kind::Tf),
        id_of(Kind::JointStates),
        id_of(Kind::RobotDescription),
    );
    let mut recorder = Recorder::attach(group, &format!("cbview{}", std::process::id()), &domain)
        .with_context(|| format!("joining group `{group}`"))?;
    let listener =
        TcpListener::bind(&o.bind).with_context(|| format!("listening on {}", o.bind))?;
    let (token, _token_file) = new_token(group)?;
    listener.set_nonblocking(true)?;
    let addr = listener.local_addr()?;
    let hello = vec![
        json!({
            "op": "serverInfo",
            "name": format!("cb view {group}"),
            "capabilities": [],
            "supportedEncodings": [],
            "metadata": {"group": group, "time": "robot time, ns (tick x 1 ms)"},
            "sessionId": format!("{}-{}", std::process::id(), monotonic_ns()),
        })
        .to_string(),
        advertise(&chans),
    ];
    println!(
        "cb view: ws://{addr}/?token={token} (Foxglove: Open connection → Foxglove WebSocket), group `{group}`, {} channels; Ctrl-C to stop",
        chans.len()
    );
    let mut latest: HashMap<u32, (u64, Vec<u8>)> = HashMap::new();
    let mut buf = Vec::with_capacity(16 << 10);
    cdr::Writer::new(&mut buf).string(urdf);
    latest.insert(rd_id, (0, buf.clone()));
    let mut clients: Vec<Client> = Vec::new();
    let start = monotonic_ns();
    let end = o.duration.map(|d| start + (d * 1e9) as u64);
    let mut next_scan = start;
    let mut robot_ns = 0u64;
    let mut ts: Vec<LinkTransform<'_>> = Vec::with_capacity(kin.transform_count());
    let every_tick = [
        SensorState::TYPE_NAME,
        JointCommand::TYPE_NAME,
        OscillatorState::TYPE_NAME,
    ];
    type Shaken = (std::net::SocketAddr, Result<WebSocket<TcpStream>>);
    let (done_tx, done_rx) = std::sync::mpsc::channel::<Shaken>();
    // Handshakes under way, by source address.
    let mut shaking: HashMap<std::net::IpAddr, usize> = HashMap::new();
    while !signals::terminate_requested() && end.is_none_or(|e| monotonic_ns() < e) {
        loop {
            match listener.accept() {
                Ok((stream, peer)) => {
                    let pending: usize = shaking.values().sum();
                    let from_peer = shaking.get(&peer.ip()).copied().unwrap_or(0);
                    if clients.len() >= MAX_CLIENTS {
                        eprintln!("[view] client {peer} refused: {MAX_CLIENTS} clients already");
                        drop(stream);
                        continue;
                    }
                    if pending >= MAX_PENDING || from_peer >= MAX_PENDING_PER_SOURCE {
                        eprintln!("[view] client {peer} refused: too many handshakes under way");
                        drop(stream);
                        continue;
                    }
                    *shaking.entry(peer.ip()).or_default() += 1;
                    let (tx, allowed, token) =
                        (done_tx.clone(), o.allow_origins.clone(), token.clone());
                    std::thread::spawn(move || {
                        let _ = tx.send((peer, handshake(stream, &allowed, &token)));
                    });
                }
                Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                Err(e) => return Err(e).context("accepting a client"),
            }
        }
        while let Ok((peer, r)) = done_rx.try_recv() {
            if let Some(n) = shaking.get_mut(&peer.ip()) {
                *n = n.saturating_sub(1);
                if *n == 0 {
                    shaking.remove(&peer.ip());
                }
            }
            if r.is_ok() && clients.len() >= MAX_CLIENTS {
                eprintln!("[view] client {peer} refused: {MAX_CLIENTS} clients already");
                continue;
            }
            match r.and_then(|ws| greet(ws, &hello)) {
                Ok(c) => {
                    eprintln!("[view] client {peer} connected");
                    clients.push(c);
                }
                Err(e) => eprintln!("[view] client {peer}: {e:#}"),
            }
        }
        let n = chans.len() as u32;
        clients.retain_mut(|c| read_client(c, &latest, n));
        if monotonic_ns() >= next_scan {
            recorder.rescan()?;
            next_scan = monotonic_ns() + 1_000_000_000;
        }
        let mut out: Vec<(u32, u64, Vec<u8>)> = Vec::new();
        recorder.poll_with(&mut |topic, type_name, bytes, _| {
            let Some(&id) = by_topic.get(topic) else {
                return Ok(());
            };
            let Some((fields, _)) = fields_of(type_name) else {
                return Ok(());
            };
            let tick = u64::from_ne_bytes(bytes[..8].try_into().unwrap_or([0; 8]));
            if every_tick.contains(&type_name) {
                robot_ns = tick.saturating_mul(TICK_NS);
                if !tick.is_multiple_of(o.decimate) {
                    return Ok(());
                }
            }
            let mut data = Vec::with_capacity(bytes.len() + 64);
            cdr::encode(bytes, fields, &mut data);
            out.push((id, robot_ns, data));
            if let Some(s) =
                from_bytes::<SensorState>(bytes).filter(|_| type_name == SensorState::TYPE_NAME)
            {
                let mut js = Vec::with_capacity(1024);
                foxglove::joint_state_cdr(&s, robot_ns, kin.root(), &mut js);
                out.push((js_id, robot_ns, js));
                kin.transforms(&s, &mut ts);
                let mut tf = Vec::with_capacity(2048);
                foxglove::tf_message_cdr(&ts, robot_ns, &mut tf);
                out.push((tf_id, robot_ns, tf));
            }
            Ok(())
        })?;
        for (id, t, data) in out {
            clients.retain_mut(|c| match c.subs.get(&id) {
                Some(&sub) => send(c, Message::Binary(frame(sub, t, &data))),
                None => true,
            });
            latest.insert(id, (t, data));
        }
        let now = monotonic_ns();
        clients.retain_mut(|c| match c.ws.flush() {
            Ok(()) => {
                c.stalled_since = None;
                true
            }
            Err(tungstenite::Error::Io(e)) if e.kind() == ErrorKind::WouldBlock => {
                // A client that does not read is dropped once its queue has not drained for
                // STALL_TIMEOUT.
                let since = *c.stalled_since.get_or_insert(now);
                let stalled = now - since > STALL_TIMEOUT.as_nanos() as u64;
                if stalled {
                    eprintln!("[view] a client that stopped reading was dropped");
                }
                !stalled
            }
            Err(_) => false,
        });
        sleep_ns(POLL_NS);
    }
    for mut c in clients {
        if c.dropped > 0 {
            eprintln!(
                "[view] a client too slow for the group lost {} messages",
                c.dropped
            );
        }
        let _ = c.ws.close(None);
        let _ = c.ws.flush();
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::{origin_allowed, token_presented};

    #[test]
    fn only_the_exact_token_in_the_query_opens_the_viewer() {
        let t = "00112233445566778899aabbccddeeff";
        assert!(token_presented(&format!("token={t}"), t));
        assert!(token_presented(&format!("a=1&token={t}&b=2"), t));
        for q in [
            "",
            "token=",
            "token=00112233445566778899aabbccddeefe",
            "token=00112233445566778899aabbccddeeff00",
            "token=0011223344556677",
            "xtoken=00112233445566778899aabbccddeeff",
        ] {
            assert!(!token_presented(q, t), "{q}");
        }
    }

    #[test]
    fn local_origins_pass_and_others_only_when_named() {
        let none: Vec<String> = Vec::new();
        for o in [
            "http://localhost",
            "http://localhost:3000",
            "https://127.0.0.1:8080",
            "http://[::1]:5173",
        ] {
            assert!(origin_allowed(o, &none), "{o}");
        }
        for o in [
            "http://evil.example",
            "http://localhost.evil.example",
            "http://127.0.0.1.evil.example:80",
            "http://localhost:80@evil.example",
            "null",
            "file://",
            "https://app.foxglove.dev",
        ] {
            assert!(!origin_allowed(o, &none), "{o}");
        }
        let named = vec!["https://app.foxglove.dev".to_string()];
        assert!(origin_allowed("https://app.foxglove.dev", &named));
        assert!(!origin_allowed(
            "https://app.foxglove.dev.evil.example",
            &named
        ));
    }
}
