//! The live view serves the bytes the file holds: a recording made with a view attached, and a
//! WebSocket client subscribed to every channel, get the same bodies at the same log times.

use hmas_format::read::Recording;
use hmas_format::{RecordOptions, Recorder};
use hmas_recorder::view::{LiveView, TOPICS};
use std::collections::BTreeMap;
use std::net::TcpStream;
use std::path::Path;
use std::time::Duration;
use tungstenite::{ClientRequestBuilder, Message};

/// Ticks recorded: few enough that no client queue (1024 messages) can fill.
const TICKS: u64 = 200;

#[test]
fn the_view_serves_the_bytes_the_file_holds() {
    let scenario = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/paper-fig8.toml");
    let loaded = hmas_plumbing::load(&scenario).unwrap();
    let model = &loaded.model;
    let view = LiveView::serve("127.0.0.1:0".parse().unwrap(), "test", None, None, None).unwrap();

    let stream = TcpStream::connect(view.local_addr()).unwrap();
    stream
        .set_read_timeout(Some(Duration::from_secs(5)))
        .unwrap();
    let uri = format!("ws://{}/", view.local_addr()).parse().unwrap();
    let req = ClientRequestBuilder::new(uri).with_sub_protocol("foxglove.websocket.v1");
    let (mut ws, _) = tungstenite::client(req, stream).unwrap();
    // serverInfo, then advertise: subscribe to every channel, subscription id = channel id.
    let mut ids = BTreeMap::new();
    while ids.is_empty() {
        if let Message::Text(t) = ws.read().unwrap() {
            let v: serde_json::Value = serde_json::from_str(t.as_str()).unwrap();
            if v["op"] == "advertise" {
                for c in v["channels"].as_array().unwrap() {
                    let id = c["id"].as_u64().unwrap() as u32;
                    ids.insert(id, c["topic"].as_str().unwrap().to_owned());
                    let sub = format!(
                        r#"{{"op":"subscribe","subscriptions":[{{"id":{id},"channelId":{id}}}]}}"#
                    );
                    ws.send(Message::text(sub)).unwrap();
                }
            }
        }
    }
    assert_eq!(
        ids.values().collect::<Vec<_>>(),
        TOPICS.iter().collect::<Vec<_>>()
    );
    // The server reads in order: once it has said what is wrong with this, it has taken the
    // subscriptions before it.
    ws.send(Message::text("{")).unwrap();
    loop {
        if let Message::Text(t) = ws.read().unwrap() {
            if t.as_str().contains(r#""op":"status""#) {
                break;
            }
        }
    }

    let dir = std::env::temp_dir().join(format!("hmas-view-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("viewed.mcap");
    let rec = Recorder::create(&file, model, &loaded.text, RecordOptions::default()).unwrap();
    let mut rec = rec.with_tap(Box::new(view));
    hmas_model::Simulation::new(model).run(|v| {
        if v.k < TICKS {
            rec.tick(v).unwrap();
        }
    });
    let written = rec.finish().unwrap();
    let stats: hmas_view::Stats =
        serde_json::from_value(written.tap.expect("the view's figures")).unwrap();
    assert_eq!(stats.clients.len(), 1);
    assert_eq!(stats.dropped(), 0, "{stats}");

    // What the client got, per topic, in order: (log time, body).
    let mut served: BTreeMap<String, Vec<(u64, Vec<u8>)>> = BTreeMap::new();
    loop {
        match ws.read() {
            Ok(Message::Binary(b)) if b[0] == 0x01 => {
                let sub = u32::from_le_bytes(b[1..5].try_into().unwrap());
                let t = u64::from_le_bytes(b[5..13].try_into().unwrap());
                served
                    .entry(ids[&sub].clone())
                    .or_default()
                    .push((t, b[13..].to_vec()));
            }
            Ok(Message::Close(_)) | Err(_) => break,
            Ok(_) => {}
        }
    }
    // What the file holds.
    let mut stored: BTreeMap<String, Vec<(u64, Vec<u8>)>> = BTreeMap::new();
    Recording::open(&file)
        .unwrap()
        .scan(|m| {
            if TOPICS.contains(&m.channel.topic.as_str()) {
                let list = stored.entry(m.channel.topic.clone()).or_default();
                list.push((m.header.log_time, m.data.to_vec()));
            }
            Ok(())
        })
        .unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
    for topic in ["/hmas/state", "/hmas/metrics", "/foxglove/scene"] {
        assert!(!stored[topic].is_empty(), "{topic}");
    }
    assert_eq!(
        served.keys().collect::<Vec<_>>(),
        stored.keys().collect::<Vec<_>>()
    );
    for (topic, messages) in &stored {
        assert_eq!(served[topic].len(), messages.len(), "{topic}");
        assert!(served[topic] == *messages, "{topic}: the bodies differ");
    }
    assert_eq!(
        stats.clients[0].sent,
        stored.values().map(|v| v.len() as u64).sum::<u64>()
    );
}
