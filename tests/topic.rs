//! `cb topic list|echo|hz` on a running realtime group (the stepping sim and servo), read from
//! shared memory by a separate process.

use cb_integration_tests::*;
use std::time::Duration;

/// A realtime stepping group (sim and servo, 30 s at most) launched for test `tag`, once both
/// members are up: its name, its state folder and the supervisor.
fn realtime_group(tag: &str) -> (String, std::path::PathBuf, std::process::Child) {
    let dir = temp_dir(tag);
    let group = unique_group(tag);
    let state_dir = dir.join("state");
    let sup = cb(&[
        "launch",
        "assets/launch/stepping-nominal.toml",
        "--mode",
        "realtime",
        "--group",
        &group,
        "--duration",
        "30",
        "--quiet",
        "--out",
        dir.join("run").to_str().unwrap(),
    ])
    .env("CB_STATE_DIR", &state_dir)
    .spawn()
    .unwrap();
    assert!(
        wait_members_alive(&group, &state_dir, 2, Duration::from_secs(10)),
        "the group never came up"
    );
    (group, state_dir, sup)
}

#[test]
fn topic_list_echo_and_hz_read_a_running_realtime_group() {
    let (group, state_dir, mut sup) = realtime_group("topic");
    let topic = |args: &[&str]| {
        let mut a = vec!["topic"];
        a.extend_from_slice(args);
        run(cb(&a).env("CB_STATE_DIR", &state_dir))
    };

    let o = topic(&["list", "--group", &group, "--json"]);
    assert!(o.status.success());
    let list: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let sensor = format!("cb/{group}/sensor");
    assert!(
        list.as_array()
            .unwrap()
            .iter()
            .any(|t| t["topic"] == sensor.as_str() && t["type"] == "cb.SensorState.v1"),
        "{list}"
    );

    // echo: decoded samples, one JSON object a line, ticks increasing.
    let o = topic(&["echo", "--group", &group, "sensor", "--count", "5"]);
    assert!(o.status.success());
    let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 5);
    for w in lines.windows(2) {
        assert!(w[1]["header"]["tick"].as_u64() > w[0]["header"]["tick"].as_u64());
    }
    assert_eq!(lines[0]["joint_pos"].as_array().unwrap().len(), 10);

    // hz: the sim's 1 kHz, from the publisher's stamps. Generous bounds: on a loaded 2-core
    // machine the realtime sim skips overrun periods and publishes nothing for them (one in
    // four was seen on a slow day), so the rate can fall well below 1 kHz without a fault.
    let o = topic(&[
        "hz",
        "--group",
        &group,
        "sensor",
        "--duration",
        "3",
        "--json",
    ]);
    assert!(o.status.success());
    let hz: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let rate = hz["rate_hz"].as_f64().unwrap();
    eprintln!("cb topic hz: {hz}");
    assert!((500.0..1200.0).contains(&rate), "{rate} Hz");
    assert!(hz["samples"].as_u64().unwrap() > 1000, "{hz}");

    // A topic the group does not have is a clear error naming the ones it has.
    let o = topic(&["hz", "--group", &group, "nosuch", "--duration", "1"]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("no topic") && err.contains(&sensor), "{err}");

    let o = run(cb(&["stop", "--group", &group]).env("CB_STATE_DIR", &state_dir));
    assert!(o.status.success());
    assert!(sup.wait().unwrap().success());
}

/// One string of a CDR message at `at` (u32 length with the NUL, the bytes, the NUL), and
/// where the next field starts.
fn cdr_string(b: &[u8], at: usize) -> (String, usize) {
    let at = at.next_multiple_of(4);
    let n = u32::from_le_bytes(b[at..at + 4].try_into().unwrap()) as usize;
    (
        String::from_utf8(b[at + 4..at + 4 + n - 1].to_vec()).unwrap(),
        at + 4 + n,
    )
}

/// `cb view` serves a running realtime group over the Foxglove WebSocket protocol: a client
/// (tungstenite, offering `foxglove.websocket.v1`) gets the server info and the channels,
/// subscribes, and decodes one message of each kind: a cb payload, `/tf`, `joint_states` and
/// `/robot_description`. A silent connection delays no one, a foreign browser origin is
/// refused, and clients are capped.
#[test]
fn cb_view_serves_the_robot_model_and_every_topic_over_the_foxglove_websocket_protocol() {
    use tungstenite::client::IntoClientRequest;
    use tungstenite::Message;
    let (group, state_dir, mut sup) = realtime_group("view");
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let bind = format!("127.0.0.1:{port}");
    let mut view = cb(&[
        "view",
        "--group",
        &group,
        "--bind",
        &bind,
        "--duration",
        "20",
    ])
    .env("CB_STATE_DIR", &state_dir)
    .spawn()
    .unwrap();
    // The run's token, in the private state directory once cb view is up.
    let token_file = state_dir.join(format!("{group}.view-token"));
    let t0 = std::time::Instant::now();
    let token = loop {
        match std::fs::read_to_string(&token_file) {
            Ok(t) if t.len() == 32 => break t,
            _ if t0.elapsed() < Duration::from_secs(10) => {
                std::thread::sleep(Duration::from_millis(50))
            }
            _ => panic!("cb view wrote no token to {}", token_file.display()),
        }
    };
    let request = |url: String| {
        let mut r = url.into_client_request().unwrap();
        r.headers_mut().insert(
            "Sec-WebSocket-Protocol",
            "foxglove.websocket.v1".parse().unwrap(),
        );
        r
    };
    let req = request(format!("ws://{bind}/?token={token}"));
    let t0 = std::time::Instant::now();
    let (mut ws, resp) = loop {
        match tungstenite::connect(req.clone()) {
            Ok(c) => break c,
            Err(e) if t0.elapsed() < Duration::from_secs(10) => {
                let _ = e;
                std::thread::sleep(Duration::from_millis(100));
            }
            Err(e) => panic!("cb view never answered on {bind}: {e}"),
        }
    };
    assert_eq!(
        resp.headers()["Sec-WebSocket-Protocol"],
        "foxglove.websocket.v1"
    );
    let text = |ws: &mut tungstenite::WebSocket<_>| -> serde_json::Value {
        match ws.read().unwrap() {
            Message::Text(t) => serde_json::from_str(&t).unwrap(),
            other => panic!("expected a text frame, got {other:?}"),
        }
    };
    let info = text(&mut ws);
    assert_eq!(info["op"], "serverInfo");
    let adv = text(&mut ws);
    assert_eq!(adv["op"], "advertise");
    let chans = adv["channels"].as_array().unwrap();
    let id_of = |topic: &str| {
        chans
            .iter()
            .find(|c| c["topic"] == topic)
            .unwrap_or_else(|| panic!("{topic} not advertised: {adv}"))["id"]
            .as_u64()
            .unwrap()
    };
    let sensor = format!("cb/{group}/sensor");
    let joints = format!("cb/{group}/joint_states");
    let wanted = [
        (sensor.as_str(), 10u64),
        ("/tf", 11),
        (joints.as_str(), 12),
        ("/robot_description", 13),
    ];
    for c in chans {
        assert_eq!(c["encoding"], "cdr");
        assert_eq!(c["schemaEncoding"], "ros2msg");
    }
    let subs: Vec<serde_json::Value> = wanted
        .iter()
        .map(|(t, sub)| serde_json::json!({"id": sub, "channelId": id_of(t)}))
        .collect();
    ws.send(Message::Text(
        serde_json::json!({"op": "subscribe", "subscriptions": subs}).to_string(),
    ))
    .unwrap();
    let mut got: std::collections::BTreeMap<u32, (u64, Vec<u8>)> = Default::default();
    let t0 = std::time::Instant::now();
    while got.len() < wanted.len() && t0.elapsed() < Duration::from_secs(10) {
        if let Message::Binary(b) = ws.read().unwrap() {
            assert_eq!(b[0], 0x01, "a message-data frame");
            let sub = u32::from_le_bytes(b[1..5].try_into().unwrap());
            let t = u64::from_le_bytes(b[5..13].try_into().unwrap());
            got.entry(sub).or_insert((t, b[13..].to_vec()));
        }
    }
    assert_eq!(
        got.len(),
        wanted.len(),
        "messages of subscriptions {:?} only",
        got.keys()
    );
    // The sensor state: CDR of the payload, decoded by the logger's own decoder.
    let (fields, size) = cb_shm_types::describe::fields_of("cb.SensorState.v1").unwrap();
    let (t, data) = &got[&10];
    let s: cb_shm_types::SensorState =
        cb_shm_types::describe::from_bytes(&cb_logger::cdr::decode(data, fields, size).unwrap())
            .unwrap();
    assert_eq!(*t, s.header.tick * 1_000_000, "robot time");
    assert!(s.base_pos[2] > 0.5, "a standing robot: {:?}", s.base_pos);
    // /tf: a sequence of 11 transforms, the first world -> torso.
    let tf = &got[&11].1;
    assert_eq!(&tf[..4], &[0, 1, 0, 0]);
    assert_eq!(u32::from_le_bytes(tf[4..8].try_into().unwrap()), 11);
    let (parent, at) = cdr_string(&tf[4..], 4 + 8);
    let (child, _) = cdr_string(&tf[4..], at);
    assert_eq!((parent.as_str(), child.as_str()), ("world", "torso"));
    // joint_states: stamp, frame, then the 10 joint names.
    let js = &got[&12].1;
    let (frame, at) = cdr_string(&js[4..], 8);
    assert_eq!(frame, "torso");
    let at = 4 + at.next_multiple_of(4);
    assert_eq!(u32::from_le_bytes(js[at..at + 4].try_into().unwrap()), 10);
    // The robot description: the URDF, sent on subscription though published once.
    let (urdf, _) = cdr_string(&got[&13].1[4..], 0);
    assert!(urdf.contains("<robot") && urdf.contains("r_ankle_roll"));

    // A client that opens a connection and never finishes its handshake delays nobody: the
    // sensor messages (every 20th tick: 20 ms apart) keep coming; a handshake done on the
    // serving loop would stall it for the 2 s timeout.
    let gaps = |ws: &mut tungstenite::WebSocket<_>| {
        let t0 = std::time::Instant::now();
        let (mut last, mut worst, mut n) = (std::time::Instant::now(), Duration::ZERO, 0);
        while t0.elapsed() < Duration::from_millis(1500) {
            if let Message::Binary(b) = ws.read().unwrap() {
                if u32::from_le_bytes(b[1..5].try_into().unwrap()) == 10 {
                    worst = worst.max(last.elapsed());
                    last = std::time::Instant::now();
                    n += 1;
                }
            }
        }
        (worst, n)
    };
    let (alone, _) = gaps(&mut ws);
    let silent = std::net::TcpStream::connect(&bind).unwrap();
    let (worst, n) = gaps(&mut ws);
    eprintln!(
        "largest gap between sensor messages: {:.1} ms with a silent client pending, {:.1} ms \
         without, in the 1.5 s before ({n} messages; nominal 20 ms)",
        worst.as_secs_f64() * 1e3,
        alone.as_secs_f64() * 1e3
    );
    assert!(n >= 20, "{n} sensor messages in 1.5 s");
    assert!(
        worst < Duration::from_millis(150),
        "a silent client stalled the others: {worst:?}"
    );
    // Its handshake slot frees as soon as it goes.
    drop(silent);
    std::thread::sleep(Duration::from_millis(300));
    // Another local user has no token: refused with 401, whether it finishes its handshake or
    // holds eight connections open without a word; neither takes a served client's place.
    match tungstenite::connect(request(format!("ws://{bind}/"))) {
        Err(tungstenite::Error::Http(resp)) => assert_eq!(resp.status(), 401),
        Err(e) => panic!("refused, but not with 401: {e}"),
        Ok(_) => panic!("a client without the token was served"),
    }
    match tungstenite::connect(request(format!("ws://{bind}/?token={}", "0".repeat(32)))) {
        Err(tungstenite::Error::Http(resp)) => assert_eq!(resp.status(), 401),
        Err(e) => panic!("refused, but not with 401: {e}"),
        Ok(_) => panic!("a client with a wrong token was served"),
    }
    let idle: Vec<std::net::TcpStream> = (0..8)
        .map(|_| std::net::TcpStream::connect(&bind).unwrap())
        .collect();
    std::thread::sleep(Duration::from_millis(100));
    let (mut ninth, _) =
        tungstenite::connect(req.clone()).expect("served beside eight idle strangers");
    assert_eq!(text(&mut ninth)["op"], "serverInfo");
    drop(ninth);
    drop(idle);
    std::thread::sleep(Duration::from_millis(300));
    // A page of another site, through the user's browser, is refused; a local one is served.
    let with_origin = |origin: &str| {
        let mut r = req.clone();
        r.headers_mut().insert("Origin", origin.parse().unwrap());
        tungstenite::connect(r)
    };
    match with_origin("http://evil.example") {
        Err(tungstenite::Error::Http(resp)) => assert_eq!(resp.status(), 403),
        Err(e) => panic!("refused, but not with 403: {e}"),
        Ok(_) => panic!("a foreign origin was served"),
    }
    let mut kept = vec![
        with_origin("http://localhost:3000")
            .expect("a local page is served")
            .0,
    ];
    // At most 8 clients: ws, the local page, 6 more; the 9th is closed at once.
    for _ in 0..6 {
        kept.push(tungstenite::connect(req.clone()).expect("within the cap").0);
    }
    // Once the eight are served (their handshakes are off the serving loop), a 9th is closed
    // at once.
    std::thread::sleep(Duration::from_millis(300));
    assert!(
        tungstenite::connect(req.clone()).is_err(),
        "a 9th client was served"
    );
    drop(kept);
    let _ = ws.close(None);
    let _ = view.kill();
    let _ = view.wait();
    let o = run(cb(&["stop", "--group", &group]).env("CB_STATE_DIR", &state_dir));
    assert!(o.status.success());
    assert!(sup.wait().unwrap().success());
}
