//! The server over real loopback sockets, with tungstenite's client on the other side.

use super::*;
use crate::protocol::tests::playback_request;
use serde_json::Value;
use std::net::TcpStream;
use std::time::{Duration, Instant};
use tungstenite::{ClientRequestBuilder, Message, WebSocket};

fn channel(topic: &str) -> Channel {
    Channel {
        topic: topic.into(),
        encoding: "protobuf".into(),
        schema_name: "test.Thing".into(),
        schema_encoding: "protobuf".into(),
        schema: vec![0x0a, 0x01, 0x00],
    }
}

fn json_schema(name: &str) -> ServiceSchema {
    ServiceSchema {
        encoding: "json".into(),
        schema_name: name.into(),
        schema_encoding: "jsonschema".into(),
        schema: br#"{"type":"object"}"#.to_vec(),
    }
}

/// The service `/echo` answered by `handler`.
fn echo_service(handler: Handler) -> Service {
    Service {
        name: "/echo".into(),
        kind: "echo".into(),
        request: json_schema("Req"),
        response: json_schema("Resp"),
        handler,
    }
}

/// A server of two channels and one service that echoes, answering on another thread (the
/// request `drop` drops the responder unanswered, `fail` fails).
fn server(queue: usize) -> Server {
    let echo: Handler = Arc::new(|call: Call, r: Responder| {
        std::thread::spawn(move || match &call.payload[..] {
            b"drop" => drop(r),
            b"fail" => r.fail("asked to fail"),
            p => r.respond(p),
        });
    });
    let options = Options {
        services: vec![echo_service(echo)],
        queue,
        ..Options::new("test", vec![channel("/a"), channel("/b")])
    };
    Server::bind("127.0.0.1:0", options).unwrap()
}

type Ws = WebSocket<TcpStream>;

fn connect(s: &Server, subprotocol: &str) -> Result<Ws, tungstenite::Error> {
    let stream = TcpStream::connect(s.local_addr()).unwrap();
    stream
        .set_read_timeout(Some(Duration::from_secs(5)))
        .unwrap();
    let uri = format!("ws://{}/", s.local_addr()).parse().unwrap();
    let req = ClientRequestBuilder::new(uri).with_sub_protocol(subprotocol);
    match tungstenite::client(req, stream) {
        Ok((ws, resp)) => {
            let p = resp.headers().get("Sec-WebSocket-Protocol").unwrap();
            assert_eq!(p.to_str().unwrap(), subprotocol);
            Ok(ws)
        }
        Err(tungstenite::HandshakeError::Failure(e)) => Err(e),
        Err(_) => panic!("handshake interrupted"),
    }
}

/// The next text message, as JSON (binary messages before it are skipped).
fn next_json(ws: &mut Ws) -> Value {
    loop {
        match ws.read().unwrap() {
            Message::Text(t) => return serde_json::from_str(t.as_str()).unwrap(),
            Message::Binary(_) => continue,
            other => panic!("{other:?}"),
        }
    }
}

/// The next text message whose op is `op`.
fn next_op(ws: &mut Ws, op: &str) -> Value {
    loop {
        let v = next_json(ws);
        if v["op"] == op {
            return v;
        }
    }
}

/// The next binary message with opcode `opcode`.
fn next_binary(ws: &mut Ws, opcode: u8) -> Vec<u8> {
    loop {
        if let Message::Binary(b) = ws.read().unwrap() {
            if b[0] == opcode {
                return b.to_vec();
            }
        }
    }
}

fn send_text(ws: &mut Ws, t: &str) {
    ws.send(Message::text(t.to_string())).unwrap();
}

fn call(ws: &mut Ws, service: u32, id: u32, encoding: &str, payload: &[u8]) {
    let mut b = vec![protocol::OP_SERVICE_CALL_REQUEST];
    b.extend_from_slice(&service.to_le_bytes());
    b.extend_from_slice(&id.to_le_bytes());
    b.extend_from_slice(&(encoding.len() as u32).to_le_bytes());
    b.extend_from_slice(encoding.as_bytes());
    b.extend_from_slice(payload);
    ws.send(Message::binary(b)).unwrap();
}

/// Subscribes with id `sub` to `channel` and waits until publishing reaches the client (the
/// newest one: earlier clients may still be leaving).
fn subscribe(s: &Server, ws: &mut Ws, sub: u32, channel: u32) {
    send_text(
        ws,
        &format!(r#"{{"op":"subscribe","subscriptions":[{{"id":{sub},"channelId":{channel}}}]}}"#),
    );
    let subscribed = || {
        let clients = s.shared.clients.read().unwrap();
        let newest = s.shared.next_id.load(Ordering::Relaxed);
        let client = clients.iter().find(|c| c.id == newest);
        client.is_some_and(|c| c.subscription(channel as usize - 1) == Some(sub))
    };
    let start = Instant::now();
    while !subscribed() {
        assert!(
            start.elapsed() < Duration::from_secs(5),
            "the subscription never arrived"
        );
        std::thread::sleep(Duration::from_millis(1));
    }
}

#[test]
fn every_subprotocol_gets_info_advertisements_data_and_time() {
    let s = server(64);
    for (i, p) in protocol::SUBPROTOCOLS.into_iter().enumerate() {
        // Later clients get the latest time on connection; each turn sets a later one.
        let now = 1_500_000_000 + i as u64;
        let mut ws = connect(&s, p).unwrap();
        let info = next_json(&mut ws);
        assert_eq!(info["op"], "serverInfo");
        assert_eq!(info["name"], "test");
        assert_eq!(
            info["capabilities"],
            serde_json::json!(["time", "services"])
        );
        assert_eq!(info["supportedEncodings"], serde_json::json!(["json"]));
        let adv = next_json(&mut ws);
        assert_eq!(adv["op"], "advertise");
        let channels = adv["channels"].as_array().unwrap();
        assert_eq!(channels.len(), 2);
        assert_eq!(channels[0]["id"], 1);
        assert_eq!(channels[1]["topic"], "/b");
        assert_eq!(channels[0]["schemaEncoding"], "protobuf");
        assert_eq!(
            channels[0]["schema"], "CgEA",
            "the FileDescriptorSet, base64"
        );
        let services = next_json(&mut ws);
        assert_eq!(services["op"], "advertiseServices");
        assert_eq!(services["services"][0]["name"], "/echo");
        assert_eq!(services["services"][0]["request"]["encoding"], "json");

        subscribe(&s, &mut ws, 7, 2);
        s.publish(1, 10, b"not subscribed");
        s.publish(2, now, b"hello");
        s.time(now);
        let m = next_binary(&mut ws, protocol::OP_MESSAGE_DATA);
        assert_eq!(m, protocol::message_data(7, now, b"hello"));
        let t = next_binary(&mut ws, protocol::OP_TIME);
        assert_eq!(t, protocol::time(now));
        ws.close(None).unwrap();
    }
    let stats = s.close();
    assert_eq!(stats.clients.len(), 3);
    assert!(
        stats.clients.iter().all(|c| c.sent == 1 && c.dropped == 0),
        "{stats:?}"
    );
    assert_eq!(
        stats
            .clients
            .iter()
            .map(|c| c.subprotocol.as_str())
            .collect::<Vec<_>>(),
        protocol::SUBPROTOCOLS
    );
}

#[test]
fn a_client_without_a_common_subprotocol_is_told_why() {
    let s = server(4);
    match connect(&s, "foxglove.websocket.v2") {
        Err(tungstenite::Error::Http(resp)) => {
            assert_eq!(resp.status(), 400);
            let body = String::from_utf8(resp.body().clone().unwrap()).unwrap();
            assert!(
                body.contains("foxglove.websocket.v1") && body.contains("v2"),
                "{body}"
            );
        }
        other => panic!("{:?}", other.map(|_| ())),
    }
}

#[test]
fn bad_input_gets_an_error_status_and_the_connection_goes_on() {
    let s = server(64);
    let mut ws = connect(&s, "foxglove.websocket.v1").unwrap();
    let cases: [(&str, &str); 6] = [
        ("{not json", "JSON object"),
        (r#"{"op":"dance"}"#, "unknown op `dance`"),
        (
            r#"{"op":"getParameters","parameterNames":[]}"#,
            "`parameters`",
        ),
        (
            r#"{"op":"subscribe","subscriptions":[{"id":1,"channelId":9}]}"#,
            "no channel 9",
        ),
        (
            r#"{"op":"subscribe","subscriptions":"all"}"#,
            "must be an array",
        ),
        (
            r#"{"op":"unsubscribe","subscriptionIds":[5]}"#,
            "no subscription 5",
        ),
    ];
    for (text, says) in cases {
        send_text(&mut ws, text);
        let status = next_op(&mut ws, "status");
        assert!(
            status["message"].as_str().unwrap().contains(says),
            "{text}: {status}"
        );
    }
    for (bytes, says) in [
        (&[][..], "empty"),
        (&[0x09, 1, 2][..], "0x09"),
        (&[0x01, 0, 0, 0, 0][..], "clientPublish"),
    ] {
        ws.send(Message::binary(bytes.to_vec())).unwrap();
        let status = next_op(&mut ws, "status");
        assert_eq!(status["level"], 2);
        assert!(
            status["message"].as_str().unwrap().contains(says),
            "{status}"
        );
    }
    // Subscribing twice to one channel, or with an id in use, is refused; the first stands.
    subscribe(&s, &mut ws, 1, 1);
    send_text(
        &mut ws,
        r#"{"op":"subscribe","subscriptions":[{"id":2,"channelId":1}]}"#,
    );
    assert!(next_op(&mut ws, "status")["message"]
        .as_str()
        .unwrap()
        .contains("already subscribed"));
    send_text(
        &mut ws,
        r#"{"op":"subscribe","subscriptions":[{"id":1,"channelId":2}]}"#,
    );
    assert!(next_op(&mut ws, "status")["message"]
        .as_str()
        .unwrap()
        .contains("in use"));
    s.publish(1, 5, b"still here");
    assert_eq!(
        next_binary(&mut ws, protocol::OP_MESSAGE_DATA),
        protocol::message_data(1, 5, b"still here")
    );
}

#[test]
fn service_calls_are_answered_or_fail_with_the_reason() {
    let s = server(64);
    let mut ws = connect(&s, "foxglove.sdk.v1").unwrap();
    call(&mut ws, 1, 11, "json", br#"{"x":1}"#);
    let r = next_binary(&mut ws, protocol::OP_SERVICE_CALL_RESPONSE);
    assert_eq!(
        r,
        protocol::service_call_response(1, 11, "json", br#"{"x":1}"#)
    );
    let failure = |ws: &mut Ws| next_op(ws, "serviceCallFailure");
    call(&mut ws, 1, 12, "json", b"fail");
    let f = failure(&mut ws);
    assert_eq!(
        (f["serviceId"].as_u64(), f["callId"].as_u64()),
        (Some(1), Some(12))
    );
    assert_eq!(f["message"], "asked to fail");
    call(&mut ws, 1, 13, "json", b"drop");
    assert!(failure(&mut ws)["message"]
        .as_str()
        .unwrap()
        .contains("without answering"));
    call(&mut ws, 4, 14, "json", b"{}");
    assert!(failure(&mut ws)["message"]
        .as_str()
        .unwrap()
        .contains("no service 4"));
    call(&mut ws, 1, 15, "cdr", b"{}");
    assert!(failure(&mut ws)["message"]
        .as_str()
        .unwrap()
        .contains("not `cdr`"));
    // A header that claims more bytes than follow: a failure for that call.
    let mut short = vec![protocol::OP_SERVICE_CALL_REQUEST];
    for v in [1u32, 16, 99] {
        short.extend_from_slice(&v.to_le_bytes());
    }
    ws.send(Message::binary(short)).unwrap();
    let f = failure(&mut ws);
    assert_eq!(f["callId"], 16);
}

#[test]
fn a_client_that_never_reads_does_not_hold_the_producer_and_its_drops_are_counted() {
    let s = server(32);
    let mut slow = connect(&s, "foxglove.websocket.v1").unwrap();
    subscribe(&s, &mut slow, 0, 1);
    let mut reader = connect(&s, "foxglove.websocket.v1").unwrap();
    subscribe(&s, &mut reader, 3, 2);
    // `slow` reads nothing from here on: its socket fills, then its queue.
    let payload = vec![0x5a; 64 * 1024];
    let start = Instant::now();
    let mut worst = Duration::ZERO;
    let messages = 4000u64;
    for i in 0..messages {
        let t = Instant::now();
        s.publish(1, i, &payload);
        worst = worst.max(t.elapsed());
    }
    let took = start.elapsed();
    // 250 MB for a client that takes nothing: publishing went on regardless.
    assert!(took < Duration::from_secs(20), "publishing took {took:?}");
    assert!(
        worst < Duration::from_millis(200),
        "one publish took {worst:?}"
    );
    let first = s.stats().clients[0].dropped;
    assert!(first > 0, "{:?}", s.stats());
    for i in 0..100 {
        s.publish(1, messages + i, &payload);
    }
    let stats = s.stats();
    let c = &stats.clients[0];
    assert!(
        c.dropped >= first + 100 - 32,
        "the count grows: {first} then {}",
        c.dropped
    );
    assert!(c.sent + c.dropped <= messages + 100);
    // The other client, subscribed to the other channel, lost nothing and still gets data.
    assert_eq!(stats.clients[1].dropped, 0);
    s.publish(2, 1, b"for the reader");
    assert_eq!(
        next_binary(&mut reader, protocol::OP_MESSAGE_DATA),
        protocol::message_data(3, 1, b"for the reader")
    );
    // The slow client, once it reads, is told how many it missed.
    let status = next_op(&mut slow, "status");
    assert_eq!(status["level"], 1);
    assert!(
        status["message"].as_str().unwrap().contains("dropped"),
        "{status}"
    );
    // Closing does not hang on the slow client.
    let start = Instant::now();
    let end = s.close();
    assert!(start.elapsed() < Duration::from_secs(5));
    assert!(end.dropped() >= c.dropped);
}

#[test]
fn publishing_with_nobody_connected_is_free_and_stats_say_so() {
    let s = server(4);
    s.publish(1, 0, b"x");
    s.publish(99, 0, b"x");
    s.publish(0, 0, b"x");
    s.time(5);
    let stats = s.close();
    assert_eq!(stats.clients, vec![]);
    assert!(stats.to_string().contains("no client connected"), "{stats}");
}

/// `connect` to the URL path-and-query `at` (e.g. `/?token=…`).
fn connect_at(s: &Server, at: &str) -> Ws {
    let stream = TcpStream::connect(s.local_addr()).unwrap();
    stream
        .set_read_timeout(Some(Duration::from_secs(5)))
        .unwrap();
    let uri = format!("ws://{}{at}", s.local_addr()).parse().unwrap();
    let req = ClientRequestBuilder::new(uri).with_sub_protocol("foxglove.websocket.v1");
    tungstenite::client(req, stream).map(|(ws, _)| ws).unwrap()
}

/// With a secret, only a client whose URL carries it is offered and may call the services;
/// every client gets the channels.
#[test]
fn only_a_client_with_the_secret_may_call_a_service() {
    let echo: Handler = Arc::new(|call: Call, r: Responder| r.respond(&call.payload));
    let options = Options {
        services: vec![echo_service(echo)],
        secret: Some("s3cret".into()),
        ..Options::new("test", vec![channel("/a")])
    };
    let s = Server::bind("127.0.0.1:0", options).unwrap();
    for (at, trusted) in [
        ("/?token=s3cret", true),
        ("/?token=guess", false),
        ("/", false),
    ] {
        let mut ws = connect_at(&s, at);
        let info = next_op(&mut ws, "serverInfo");
        let caps = info["capabilities"].as_array().unwrap();
        assert_eq!(caps.contains(&"services".into()), trusted, "{at}: {info}");
        assert_eq!(next_op(&mut ws, "advertise")["channels"][0]["topic"], "/a");
        call(&mut ws, 1, 7, "json", br#"{"x":1}"#);
        if trusted {
            let r = next_binary(&mut ws, protocol::OP_SERVICE_CALL_RESPONSE);
            assert_eq!(
                r,
                protocol::service_call_response(1, 7, "json", br#"{"x":1}"#)
            );
        } else {
            let f = next_op(&mut ws, "serviceCallFailure");
            let why = f["message"].as_str().unwrap();
            assert!(why.contains("may not call services"), "{at}: {why}");
        }
    }
}

/// The threads of this process.
fn threads() -> usize {
    std::fs::read_dir("/proc/self/task").unwrap().count()
}

/// 300 connections that never say a word cost at most `max_pending` threads, each for at
/// most the handshake's time; the rest are closed at once and counted (a local user who keeps
/// opening them can keep viewers waiting, never take the recorder's threads or descriptors).
/// A client that sends its request a byte at a time is cut off once the handshake's time is
/// up.
#[test]
fn half_open_connections_hold_few_threads_for_a_bounded_time() {
    let s = server(64);
    let before = threads();
    let idle: Vec<TcpStream> = (0..300)
        .filter_map(|_| TcpStream::connect(s.local_addr()).ok())
        .collect();
    std::thread::sleep(Duration::from_millis(300));
    let during = threads();
    assert!(
        during <= before + s.shared.options.max_pending + 2,
        "{during} threads with 300 half-open connections, {before} before"
    );
    assert!(s.stats().turned_away > 0, "{:?}", s.stats());
    // Once the handshake's time is up, the silent ones are cut off and a client is served.
    std::thread::sleep(HANDSHAKE + Duration::from_millis(500));
    assert!(
        threads() <= before + 1,
        "{} threads after the handshakes' time",
        threads()
    );
    let mut ws = connect(&s, "foxglove.sdk.v1").unwrap();
    assert_eq!(next_op(&mut ws, "serverInfo")["name"], "test");
    // A byte every 400 ms: cut off once the handshake's 5 s are up, not served forever.
    let mut slow = TcpStream::connect(s.local_addr()).unwrap();
    let start = Instant::now();
    let request = b"GET / HTTP/1.1\r\nHost: x\r\n";
    let cut = request.iter().cycle().take(100).any(|b| {
        std::thread::sleep(Duration::from_millis(400));
        std::io::Write::write_all(&mut slow, &[*b]).is_err()
    });
    assert!(cut, "a client trickling its handshake was never cut off");
    assert!(
        start.elapsed() < HANDSHAKE + Duration::from_secs(3),
        "{:?}",
        start.elapsed()
    );
    drop(idle);
}

/// Playback control: the range in the server info, requests to the owner (a seek outside the
/// range clamped, with a warning), bad ones refused with an error status, the owner's states
/// to every trusted client ahead of the data published after them, a time that goes back sent.
#[test]
fn playback_requests_reach_the_owner_and_states_reach_the_clients() {
    use protocol::{PlaybackCommand, PlaybackState, PlaybackStatus};
    let (tx, rx) = std::sync::mpsc::channel();
    let options = Options {
        secret: Some("s3cret".into()),
        playback: Some(Playback {
            start_ns: 1_000_000_000,
            end_ns: 9_000_000_000,
            requests: tx,
        }),
        ..Options::new("test", vec![channel("/a")])
    };
    let s = Server::bind("127.0.0.1:0", options).unwrap();
    let mut ws = connect_at(&s, "/?token=s3cret");
    let info = next_op(&mut ws, "serverInfo");
    assert_eq!(
        info["capabilities"],
        serde_json::json!(["time", "playbackControl"])
    );
    assert_eq!(
        info["dataStartTime"],
        serde_json::json!({"sec": 1, "nsec": 0})
    );
    assert_eq!(
        info["dataEndTime"],
        serde_json::json!({"sec": 9, "nsec": 0})
    );

    let got = || rx.recv_timeout(Duration::from_secs(5)).unwrap();
    ws.send(Message::binary(playback_request(
        1,
        2.0,
        Some(5_000_000_000),
        "a",
    )))
    .unwrap();
    let r = got();
    assert_eq!(
        (r.command, r.speed, r.seek_ns, r.request_id.as_str()),
        (PlaybackCommand::Pause, 2.0, Some(5_000_000_000), "a")
    );
    // Beyond the end: clamped, and said so with the value and the range.
    ws.send(Message::binary(playback_request(
        0,
        1.0,
        Some(20_000_000_000),
        "b",
    )))
    .unwrap();
    let status = next_op(&mut ws, "status");
    let m = status["message"].as_str().unwrap();
    assert_eq!(status["level"], 1, "{m}");
    assert!(
        m.contains("20000000000 ns (20 s)")
            && m.contains("1000000000 ns (1 s) to 9000000000 ns (9 s)"),
        "{m}"
    );
    assert_eq!(got().seek_ns, Some(9_000_000_000));
    ws.send(Message::binary(playback_request(0, 1.0, Some(0), "c")))
        .unwrap();
    assert_eq!(got().seek_ns, Some(1_000_000_000));
    let status = next_op(&mut ws, "status");
    assert!(
        status["message"].as_str().unwrap().contains("seek to 0 ns"),
        "{status}"
    );
    // Refused: a speed that is none, a short request, an untrusted client.
    for (bytes, says) in [
        (playback_request(0, f32::NAN, None, "d"), "speed NaN"),
        (playback_request(0, -1.0, None, "e"), "speed -1"),
        (playback_request(0, 0.0, None, "f"), "speed 0"),
        (
            playback_request(0, 1.0, None, "g")[..12].to_vec(),
            "too short",
        ),
        (playback_request(7, 1.0, None, "h"), "command 7"),
    ] {
        ws.send(Message::binary(bytes)).unwrap();
        let status = next_op(&mut ws, "status");
        assert_eq!(status["level"], 2);
        assert!(
            status["message"].as_str().unwrap().contains(says),
            "{status}"
        );
    }
    assert!(rx.try_recv().is_err(), "nothing refused reaches the owner");

    // The owner's state goes before the data published after it.
    subscribe(&s, &mut ws, 1, 1);
    let state = PlaybackState {
        status: PlaybackStatus::Playing,
        current_ns: 2_000_000_000,
        speed: 1.0,
        did_seek: true,
        request_id: Some("c".into()),
    };
    s.playback_state(&state);
    s.publish(1, 2_000_000_000, b"after");
    s.time(8_000_000_000);
    let next = |ws: &mut Ws| loop {
        if let Message::Binary(b) = ws.read().unwrap() {
            return b.to_vec();
        }
    };
    assert_eq!(next(&mut ws), protocol::playback_state(&state));
    assert_eq!(
        next(&mut ws),
        protocol::message_data(1, 2_000_000_000, b"after")
    );
    assert_eq!(next(&mut ws), protocol::time(8_000_000_000));
    // A time that goes back (a seek back) is sent as well.
    s.time(2_000_000_000);
    assert_eq!(next(&mut ws), protocol::time(2_000_000_000));
    let mut stranger = connect_at(&s, "/");
    let info = next_op(&mut stranger, "serverInfo");
    assert_eq!(info["capabilities"], serde_json::json!(["time"]), "{info}");
    stranger
        .send(Message::binary(playback_request(0, 1.0, None, "i")))
        .unwrap();
    let status = next_op(&mut stranger, "status");
    assert!(
        status["message"]
            .as_str()
            .unwrap()
            .contains("may not control the playback"),
        "{status}"
    );
    assert!(rx.try_recv().is_err(), "nothing refused reaches the owner");
    drop(rx);
    ws.send(Message::binary(playback_request(0, 1.0, None, "j")))
        .unwrap();
    let status = next_op(&mut ws, "status");
    assert!(
        status["message"].as_str().unwrap().contains("ended"),
        "{status}"
    );
}

/// A server without playback says so when asked for it.
#[test]
fn playback_control_without_the_capability_is_refused() {
    let s = server(4);
    let mut ws = connect(&s, "foxglove.sdk.v1").unwrap();
    let info = next_op(&mut ws, "serverInfo");
    assert!(info.get("dataStartTime").is_none());
    ws.send(Message::binary(playback_request(0, 1.0, None, "x")))
        .unwrap();
    let status = next_op(&mut ws, "status");
    assert!(
        status["message"]
            .as_str()
            .unwrap()
            .contains("`playbackControl`"),
        "{status}"
    );
}
