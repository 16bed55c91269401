//! The messages of the Foxglove WebSocket protocol (`foxglove.websocket.v1`) this server sends
//! and takes, as bytes and JSON, free of any socket: what the server says (server info,
//! advertisements, status, message data, time, service answers, playback state) and what a
//! client may say (subscribe, unsubscribe, a service call, a playback control request), with a
//! clear error for anything else.
//!
//! Every integer of a binary message is little-endian, as the protocol says. Playback control
//! (the capability `playbackControl`) is not in the protocol's last published specification
//! (github.com/foxglove/ws-protocol, `docs/spec.md`, since removed): its messages are laid out
//! as the Foxglove SDK lays them out (`rust/foxglove/src/protocol/common/client/
//! playback_control_request.rs` and `…/server/playback_state.rs`), the same in the SDK's `v1`
//! and `v2`.

use crate::{Channel, ChannelId, Service, ServiceId};
use base64::Engine as _;
use serde_json::{json, Value};

/// The subprotocols this server speaks, in the order it prefers them when a client offers
/// several: the protocol's own name, and the names the Foxglove SDK (0.30) servers use for the
/// same messages.
pub const SUBPROTOCOLS: [&str; 3] = [
    "foxglove.websocket.v1",
    "foxglove.sdk.v1",
    "foxglove.sdk.v1.1",
];

/// Opcode of a Message Data message (server to client).
pub const OP_MESSAGE_DATA: u8 = 0x01;
/// Opcode of a Time message (server to client).
pub const OP_TIME: u8 = 0x02;
/// Opcode of a Service Call Response (server to client).
pub const OP_SERVICE_CALL_RESPONSE: u8 = 0x03;
/// Opcode of a Playback State message (server to client).
pub const OP_PLAYBACK_STATE: u8 = 0x05;
/// Opcode of a Client Message Data message (client to server; not taken here).
pub const OP_CLIENT_MESSAGE_DATA: u8 = 0x01;
/// Opcode of a Service Call Request (client to server).
pub const OP_SERVICE_CALL_REQUEST: u8 = 0x02;
/// Opcode of a Playback Control Request (client to server).
pub const OP_PLAYBACK_CONTROL_REQUEST: u8 = 0x03;

/// The level of a status message.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Level {
    /// Informational.
    Info = 0,
    /// Something the client should know about (messages dropped).
    Warning = 1,
    /// Something the client asked that was wrong.
    Error = 2,
}

/// Whether a schema of this encoding is binary, so that it travels base64-encoded.
fn binary_schema(schema_encoding: &str) -> bool {
    matches!(schema_encoding, "protobuf" | "flatbuffer")
}

/// `schema` as the `schema` field of an advertisement: base64 for a binary schema encoding,
/// the text itself otherwise.
pub fn schema_text(schema_encoding: &str, schema: &[u8]) -> String {
    if binary_schema(schema_encoding) {
        base64::engine::general_purpose::STANDARD.encode(schema)
    } else {
        String::from_utf8_lossy(schema).into_owned()
    }
}

/// A time of the `serverInfo` message (`dataStartTime`, `dataEndTime`): `{"sec", "nsec"}`.
fn timestamp(ns: u64) -> Value {
    let sec = u32::try_from(ns / 1_000_000_000).unwrap_or(u32::MAX);
    json!({ "sec": sec, "nsec": ns % 1_000_000_000 })
}

/// The `serverInfo` message; with `playback`, the data's first and last time in ns, the
/// capability `playbackControl` and `dataStartTime`/`dataEndTime`.
pub fn server_info(
    name: &str,
    time: bool,
    services: &[Service],
    metadata: &std::collections::BTreeMap<String, String>,
    session: &str,
    playback: Option<(u64, u64)>,
) -> String {
    let mut capabilities = Vec::new();
    if time {
        capabilities.push("time");
    }
    if playback.is_some() {
        capabilities.push("playbackControl");
    }
    let mut info = json!({
        "op": "serverInfo",
        "name": name,
        "capabilities": capabilities,
        "metadata": metadata,
        "sessionId": session,
    });
    if !services.is_empty() {
        let mut encodings: Vec<&str> = services
            .iter()
            .map(|s| s.request.encoding.as_str())
            .collect();
        encodings.sort_unstable();
        encodings.dedup();
        info["capabilities"]
            .as_array_mut()
            .expect("an array")
            .push("services".into());
        info["supportedEncodings"] = json!(encodings);
    }
    if let Some((start, end)) = playback {
        info["dataStartTime"] = timestamp(start);
        info["dataEndTime"] = timestamp(end);
    }
    info.to_string()
}

/// The `advertise` message of `channels`, numbered as `(id, channel)`.
pub fn advertise<'a>(channels: impl IntoIterator<Item = (ChannelId, &'a Channel)>) -> String {
    let channels: Vec<Value> = channels
        .into_iter()
        .map(|(id, c)| {
            json!({
                "id": id,
                "topic": c.topic,
                "encoding": c.encoding,
                "schemaName": c.schema_name,
                "schemaEncoding": c.schema_encoding,
                "schema": schema_text(&c.schema_encoding, &c.schema),
            })
        })
        .collect();
    json!({ "op": "advertise", "channels": channels }).to_string()
}

/// The `advertiseServices` message of `services`, numbered as `(id, service)`.
pub fn advertise_services<'a>(
    services: impl IntoIterator<Item = (ServiceId, &'a Service)>,
) -> String {
    let schema = |s: &crate::ServiceSchema| {
        json!({
            "encoding": s.encoding,
            "schemaName": s.schema_name,
            "schemaEncoding": s.schema_encoding,
            "schema": schema_text(&s.schema_encoding, &s.schema),
        })
    };
    let services: Vec<Value> = services
        .into_iter()
        .map(|(id, s)| {
            json!({
                "id": id,
                "name": s.name,
                "type": s.kind,
                "request": schema(&s.request),
                "response": schema(&s.response),
            })
        })
        .collect();
    json!({ "op": "advertiseServices", "services": services }).to_string()
}

/// A `status` message.
pub fn status(level: Level, message: &str, id: Option<&str>) -> String {
    let mut s = json!({ "op": "status", "level": level as u8, "message": message });
    if let Some(id) = id {
        s["id"] = id.into();
    }
    s.to_string()
}

/// A `serviceCallFailure` message.
pub fn service_call_failure(service: ServiceId, call: u32, message: &str) -> String {
    json!({
        "op": "serviceCallFailure",
        "serviceId": service,
        "callId": call,
        "message": message,
    })
    .to_string()
}

/// A Message Data message: `payload` for subscription `subscription`, logged at `log_time_ns`.
pub fn message_data(subscription: u32, log_time_ns: u64, payload: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(13 + payload.len());
    out.push(OP_MESSAGE_DATA);
    out.extend_from_slice(&subscription.to_le_bytes());
    out.extend_from_slice(&log_time_ns.to_le_bytes());
    out.extend_from_slice(payload);
    out
}

/// A Time message: the server's time is `ns`.
pub fn time(ns: u64) -> Vec<u8> {
    let mut out = Vec::with_capacity(9);
    out.push(OP_TIME);
    out.extend_from_slice(&ns.to_le_bytes());
    out
}

/// A Service Call Response: `payload`, in `encoding`, answers call `call` of service `service`.
pub fn service_call_response(
    service: ServiceId,
    call: u32,
    encoding: &str,
    payload: &[u8],
) -> Vec<u8> {
    let mut out = Vec::with_capacity(13 + encoding.len() + payload.len());
    out.push(OP_SERVICE_CALL_RESPONSE);
    out.extend_from_slice(&service.to_le_bytes());
    out.extend_from_slice(&call.to_le_bytes());
    out.extend_from_slice(&(encoding.len() as u32).to_le_bytes());
    out.extend_from_slice(encoding.as_bytes());
    out.extend_from_slice(payload);
    out
}

/// What a client asks of the playback: play or pause.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlaybackCommand {
    /// Play (0).
    Play,
    /// Pause (1).
    Pause,
}

/// A Playback Control Request, parsed: the viewer's play/pause, speed and seek.
#[derive(Clone, Debug, PartialEq)]
pub struct PlaybackRequest {
    /// Play or pause.
    pub command: PlaybackCommand,
    /// The speed, as a factor of real time.
    pub speed: f32,
    /// The time to seek to, in ns (as the data's times), when the viewer seeks.
    pub seek_ns: Option<u64>,
    /// The client's name for the request, which the Playback State answering it carries.
    pub request_id: String,
}

/// The status of a playback, as a Playback State says it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlaybackStatus {
    /// Playing at the speed said (0).
    Playing = 0,
    /// Paused (1).
    Paused = 1,
    /// Not playing yet, for a reason of the server's (2).
    Buffering = 2,
    /// At the end of the data (3).
    Ended = 3,
}

/// A Playback State: where the playback is and how it goes.
#[derive(Clone, Debug, PartialEq)]
pub struct PlaybackState {
    /// Playing, paused, ended.
    pub status: PlaybackStatus,
    /// The playback's time, in ns (as the data's times).
    pub current_ns: u64,
    /// The speed, as a factor of real time.
    pub speed: f32,
    /// Whether the playback jumped (a seek, a loop back to the start), so that a viewer drops
    /// what it holds.
    pub did_seek: bool,
    /// The request this answers, if it answers one.
    pub request_id: Option<String>,
}

/// A Playback State message: opcode, status (u8), time (u64 ns), speed (f32), did seek (u8),
/// the request id's length (u32) and the id.
pub fn playback_state(s: &PlaybackState) -> Vec<u8> {
    let id = s.request_id.as_deref().unwrap_or_default();
    let mut out = Vec::with_capacity(19 + id.len());
    out.push(OP_PLAYBACK_STATE);
    out.push(s.status as u8);
    out.extend_from_slice(&s.current_ns.to_le_bytes());
    out.extend_from_slice(&s.speed.to_le_bytes());
    out.push(u8::from(s.did_seek));
    out.extend_from_slice(&(id.len() as u32).to_le_bytes());
    out.extend_from_slice(id.as_bytes());
    out
}

/// A Service Call Request, parsed.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CallRequest {
    /// The service called.
    pub service: ServiceId,
    /// The client's number for the call, which the answer carries.
    pub call: u32,
    /// The encoding of the payload.
    pub encoding: String,
    /// The request.
    pub payload: Vec<u8>,
}

/// What a client may say, parsed.
#[derive(Clone, Debug, PartialEq)]
pub enum ClientOp {
    /// Subscribe: `(subscription id, channel id)` pairs.
    Subscribe(Vec<(u32, ChannelId)>),
    /// Unsubscribe these subscription ids.
    Unsubscribe(Vec<u32>),
    /// Call a service.
    Call(CallRequest),
    /// Control the playback.
    Playback(PlaybackRequest),
}

/// Why a client's message was not taken: the sentence the status message (or the service
/// call failure, when it names a call) carries.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Refusal {
    /// A message that is not one of the protocol's, or is malformed.
    Status(String),
    /// A service call that cannot be made: which, and why.
    Call {
        /// The service named.
        service: ServiceId,
        /// The call.
        call: u32,
        /// Why.
        why: String,
    },
}

/// The capability an op of the protocol needs that this server does not declare, if it is one
/// of the protocol's client ops.
fn capability_of(op: &str) -> Option<&'static str> {
    Some(match op {
        "advertise" | "unadvertise" => "clientPublish",
        "getParameters" | "setParameters" => "parameters",
        "subscribeParameterUpdates" | "unsubscribeParameterUpdates" => "parametersSubscribe",
        "subscribeConnectionGraph" | "unsubscribeConnectionGraph" => "connectionGraph",
        "fetchAsset" => "assets",
        _ => return None,
    })
}

/// A field of a client's message that is missing or not what the protocol says; `what` names
/// the object it is a field of (`subscribe: subscriptions[0]`), `key` the field.
#[derive(Clone, Debug, PartialEq, Eq)]
enum BadField {
    /// It is missing.
    Missing { what: String, key: &'static str },
    /// It is no unsigned 32-bit integer.
    NotU32 {
        what: String,
        key: &'static str,
        found: Value,
    },
    /// It is no array.
    NotArray { what: String, key: &'static str },
}

impl std::fmt::Display for BadField {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Missing { what, key } => write!(f, "{what}: `{key}` is missing"),
            Self::NotU32 { what, key, found } => write!(
                f,
                "{what}: `{key}` must be an integer from 0 to 2^32 - 1, not {found}"
            ),
            Self::NotArray { what, key } => write!(f, "{what}: `{key}` must be an array"),
        }
    }
}

impl std::error::Error for BadField {}

/// A bad field refuses the message it is in.
impl From<BadField> for Refusal {
    fn from(e: BadField) -> Self {
        Refusal::Status(e.to_string())
    }
}

/// An unsigned 32-bit integer field `key` of `v`, `what` naming `v` in errors.
fn u32_field(v: &Value, key: &'static str, what: &str) -> Result<u32, BadField> {
    let what = || what.to_owned();
    let x = v
        .get(key)
        .ok_or_else(|| BadField::Missing { what: what(), key })?;
    (x.as_u64().and_then(|n| u32::try_from(n).ok())).ok_or_else(|| BadField::NotU32 {
        what: what(),
        key,
        found: x.clone(),
    })
}

/// An array field `key` of `v`, the message of op `op`.
fn array_field<'a>(v: &'a Value, key: &'static str, op: &str) -> Result<&'a Vec<Value>, BadField> {
    (v.get(key).and_then(Value::as_array)).ok_or_else(|| BadField::NotArray {
        what: op.to_owned(),
        key,
    })
}

/// Parses a text message from a client.
pub fn parse_text(text: &str) -> Result<ClientOp, Refusal> {
    let refuse = |s: String| Refusal::Status(s);
    let v: Value = serde_json::from_str(text).map_err(|e| {
        refuse(format!(
            "a text message must be a JSON object with an `op`: {e}"
        ))
    })?;
    let op = v
        .get("op")
        .and_then(Value::as_str)
        .ok_or_else(|| refuse("a text message must be a JSON object with a string `op`".into()))?;
    match op {
        "subscribe" => {
            let subs = array_field(&v, "subscriptions", op)?;
            let mut out = Vec::with_capacity(subs.len());
            for (i, s) in subs.iter().enumerate() {
                let what = format!("subscribe: subscriptions[{i}]");
                let id = u32_field(s, "id", &what)?;
                let channel = u32_field(s, "channelId", &what)?;
                out.push((id, channel));
            }
            Ok(ClientOp::Subscribe(out))
        }
        "unsubscribe" => {
            let ids = array_field(&v, "subscriptionIds", op)?;
            ids.iter()
                .enumerate()
                .map(|(i, x)| {
                    x.as_u64().and_then(|n| u32::try_from(n).ok()).ok_or_else(|| {
                        refuse(format!(
                            "unsubscribe: subscriptionIds[{i}] must be an integer from 0 to 2^32 - 1, not {x}"
                        ))
                    })
                })
                .collect::<Result<_, _>>()
                .map(ClientOp::Unsubscribe)
        }
        other => Err(refuse(match capability_of(other) {
            Some(cap) => format!(
                "`{other}` is not supported: this server does not declare the capability `{cap}`"
            ),
            None => format!("unknown op `{other}`"),
        })),
    }
}

/// Reads a little-endian u32 at `at` of `b`, if it is there.
fn le_u32(b: &[u8], at: usize) -> Option<u32> {
    let bytes = b.get(at..at.checked_add(4)?)?;
    Some(u32::from_le_bytes(bytes.try_into().ok()?))
}

/// The length of a Playback Control Request without its request id: opcode, command (u8),
/// speed (f32), had seek (u8), seek time (u64), the id's length (u32).
const PLAYBACK_HEADER: usize = 1 + 1 + 4 + 1 + 8 + 4;

/// Parses a Playback Control Request (`b` starts with its opcode). Bytes after the request id
/// are ignored, as the SDK ignores them.
fn parse_playback(b: &[u8]) -> Result<PlaybackRequest, Refusal> {
    let refuse = |s: String| Refusal::Status(s);
    if b.len() < PLAYBACK_HEADER {
        return Err(refuse(format!(
            "a playback control request of {} bytes is too short: its header is {PLAYBACK_HEADER} bytes",
            b.len()
        )));
    }
    let command = match b[1] {
        0 => PlaybackCommand::Play,
        1 => PlaybackCommand::Pause,
        other => {
            return Err(refuse(format!(
                "playback control request: command {other} is neither 0 (play) nor 1 (pause)"
            )))
        }
    };
    let speed = f32::from_le_bytes([b[2], b[3], b[4], b[5]]);
    let seek_ns = match b[6] {
        0 => None,
        _ => Some(u64::from_le_bytes(b[7..15].try_into().unwrap_or_default())),
    };
    let len = le_u32(b, 15).unwrap_or_default() as usize;
    let id = b
        .get(PLAYBACK_HEADER..PLAYBACK_HEADER.saturating_add(len))
        .ok_or_else(|| {
            refuse(format!(
                "playback control request: its request id is {len} bytes long, but only {} bytes follow",
                b.len() - PLAYBACK_HEADER
            ))
        })?;
    let request_id = std::str::from_utf8(id)
        .map_err(|_| refuse("playback control request: its request id is not UTF-8".into()))?
        .to_owned();
    Ok(PlaybackRequest {
        command,
        speed,
        seek_ns,
        request_id,
    })
}

/// Parses a binary message from a client.
pub fn parse_binary(b: &[u8]) -> Result<ClientOp, Refusal> {
    let refuse = |s: String| Refusal::Status(s);
    let Some(&op) = b.first() else {
        return Err(refuse(
            "an empty binary message (it must start with an opcode)".into(),
        ));
    };
    match op {
        OP_SERVICE_CALL_REQUEST => {
            let short = || refuse(format!("a service call request of {} bytes is too short for its header", b.len()));
            let service = le_u32(b, 1).ok_or_else(short)?;
            let call = le_u32(b, 5).ok_or_else(short)?;
            let len = le_u32(b, 9).ok_or_else(short)? as usize;
            let encoding = b.get(13..13usize.saturating_add(len)).ok_or_else(|| Refusal::Call {
                service,
                call,
                why: format!(
                    "the request says its encoding is {len} bytes long, but only {} bytes follow",
                    b.len() - 13
                ),
            })?;
            let encoding = std::str::from_utf8(encoding)
                .map_err(|_| Refusal::Call {
                    service,
                    call,
                    why: "the request's encoding is not UTF-8".into(),
                })?
                .to_owned();
            Ok(ClientOp::Call(CallRequest {
                service,
                call,
                encoding,
                payload: b[13 + len..].to_vec(),
            }))
        }
        OP_PLAYBACK_CONTROL_REQUEST => parse_playback(b).map(ClientOp::Playback),
        OP_CLIENT_MESSAGE_DATA => Err(refuse(
            "client message data is not supported: this server does not declare the capability `clientPublish`".into(),
        )),
        other => Err(refuse(format!("unknown binary opcode 0x{other:02x}"))),
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    #[test]
    fn message_data_is_opcode_subscription_time_payload() {
        let b = message_data(7, 0x0102_0304_0506_0708, b"hi");
        assert_eq!(b[0], 0x01);
        assert_eq!(&b[1..5], &7u32.to_le_bytes());
        assert_eq!(&b[5..13], &[8, 7, 6, 5, 4, 3, 2, 1]);
        assert_eq!(&b[13..], b"hi");
    }

    #[test]
    fn time_is_opcode_and_nanoseconds() {
        assert_eq!(
            time(1_000_000_001),
            [&[0x02][..], &1_000_000_001u64.to_le_bytes()].concat()
        );
    }

    #[test]
    fn service_call_response_layout() {
        let b = service_call_response(3, 9, "json", b"{}");
        assert_eq!(b[0], 0x03);
        assert_eq!(le_u32(&b, 1), Some(3));
        assert_eq!(le_u32(&b, 5), Some(9));
        assert_eq!(le_u32(&b, 9), Some(4));
        assert_eq!(&b[13..17], b"json");
        assert_eq!(&b[17..], b"{}");
    }

    #[test]
    fn service_call_request_round_trips() {
        let mut b = vec![OP_SERVICE_CALL_REQUEST];
        b.extend_from_slice(&1u32.to_le_bytes());
        b.extend_from_slice(&42u32.to_le_bytes());
        b.extend_from_slice(&4u32.to_le_bytes());
        b.extend_from_slice(b"json");
        b.extend_from_slice(br#"{"event":"go"}"#);
        assert_eq!(
            parse_binary(&b),
            Ok(ClientOp::Call(CallRequest {
                service: 1,
                call: 42,
                encoding: "json".into(),
                payload: br#"{"event":"go"}"#.to_vec(),
            }))
        );
    }

    #[test]
    fn truncated_service_calls_are_refused_not_panics() {
        let mut full = vec![OP_SERVICE_CALL_REQUEST];
        full.extend_from_slice(&1u32.to_le_bytes());
        full.extend_from_slice(&2u32.to_le_bytes());
        full.extend_from_slice(&100u32.to_le_bytes());
        full.extend_from_slice(b"json");
        for cut in 0..full.len() {
            let r = parse_binary(&full[..cut]);
            assert!(r.is_err(), "{cut}: {r:?}");
        }
        // The header is whole: the refusal names the call, so the client gets a failure for it.
        match parse_binary(&full) {
            Err(Refusal::Call {
                service: 1,
                call: 2,
                why,
            }) => assert!(why.contains("100 bytes"), "{why}"),
            other => panic!("{other:?}"),
        }
        // A huge length must not overflow.
        let mut huge = full[..9].to_vec();
        huge.extend_from_slice(&u32::MAX.to_le_bytes());
        assert!(matches!(parse_binary(&huge), Err(Refusal::Call { .. })));
    }

    #[test]
    fn bad_text_gets_a_sentence() {
        let why = |t: &str| match parse_text(t) {
            Err(Refusal::Status(s)) => s,
            other => panic!("{t}: {other:?}"),
        };
        assert!(why("not json").contains("JSON object"));
        assert!(why("[1, 2]").contains("string `op`"));
        assert!(why(r#"{"op": 3}"#).contains("string `op`"));
        assert!(why(r#"{"op": "dance"}"#).contains("unknown op `dance`"));
        assert!(why(r#"{"op": "getParameters", "parameterNames": []}"#).contains("`parameters`"));
        assert!(why(r#"{"op": "advertise", "channels": []}"#).contains("`clientPublish`"));
        assert!(why(r#"{"op": "subscribe"}"#).contains("`subscriptions` must be an array"));
        assert!(
            why(r#"{"op": "subscribe", "subscriptions": [{"id": -1, "channelId": 1}]}"#)
                .contains("subscriptions[0]: `id`")
        );
        assert!(why(r#"{"op": "subscribe", "subscriptions": [{"id": 1}]}"#)
            .contains("`channelId` is missing"));
        assert!(why(r#"{"op": "unsubscribe", "subscriptionIds": ["a"]}"#)
            .contains("subscriptionIds[0]"));
    }

    #[test]
    fn subscribe_and_unsubscribe_parse() {
        assert_eq!(
            parse_text(
                r#"{"op":"subscribe","subscriptions":[{"id":0,"channelId":3},{"id":1,"channelId":5}]}"#
            ),
            Ok(ClientOp::Subscribe(vec![(0, 3), (1, 5)]))
        );
        assert_eq!(
            parse_text(r#"{"op":"unsubscribe","subscriptionIds":[0,1]}"#),
            Ok(ClientOp::Unsubscribe(vec![0, 1]))
        );
    }

    #[test]
    fn bad_binary_gets_a_sentence() {
        assert!(matches!(parse_binary(&[]), Err(Refusal::Status(s)) if s.contains("empty")));
        assert!(
            matches!(parse_binary(&[0x01, 0, 0]), Err(Refusal::Status(s)) if s.contains("clientPublish"))
        );
        assert!(matches!(parse_binary(&[0x7f]), Err(Refusal::Status(s)) if s.contains("0x7f")));
    }

    /// A Playback Control Request as the Foxglove SDK writes one.
    pub(crate) fn playback_request(
        command: u8,
        speed: f32,
        seek: Option<u64>,
        id: &str,
    ) -> Vec<u8> {
        let mut b = vec![OP_PLAYBACK_CONTROL_REQUEST, command];
        b.extend_from_slice(&speed.to_le_bytes());
        b.push(u8::from(seek.is_some()));
        b.extend_from_slice(&seek.unwrap_or(0).to_le_bytes());
        b.extend_from_slice(&(id.len() as u32).to_le_bytes());
        b.extend_from_slice(id.as_bytes());
        b
    }

    #[test]
    fn playback_control_requests_parse() {
        // The SDK's own snapshot of "play, speed 1, seek to 123456789 ns, id some-id".
        let sdk: Vec<u8> = [
            0x03, 0x00, 0x00, 0x00, 0x80, 0x3f, 0x01, 0x15, 0xcd, 0x5b, 0x07, 0x00, 0x00, 0x00,
            0x00, 0x07, 0x00, 0x00, 0x00,
        ]
        .into_iter()
        .chain(*b"some-id")
        .collect();
        assert_eq!(sdk, playback_request(0, 1.0, Some(123_456_789), "some-id"));
        assert_eq!(
            parse_binary(&sdk),
            Ok(ClientOp::Playback(PlaybackRequest {
                command: PlaybackCommand::Play,
                speed: 1.0,
                seek_ns: Some(123_456_789),
                request_id: "some-id".into(),
            }))
        );
        // No seek: the seek time's bytes are there and ignored.
        let mut b = playback_request(1, 0.5, None, "");
        b[7] = 0xff;
        assert_eq!(
            parse_binary(&b),
            Ok(ClientOp::Playback(PlaybackRequest {
                command: PlaybackCommand::Pause,
                speed: 0.5,
                seek_ns: None,
                request_id: String::new(),
            }))
        );
    }

    #[test]
    fn short_or_garbled_playback_requests_get_a_sentence_never_a_panic() {
        let why = |b: &[u8]| match parse_binary(b) {
            Err(Refusal::Status(s)) => s,
            other => panic!("{b:?}: {other:?}"),
        };
        let full = playback_request(0, 2.0, Some(5), "abc");
        for cut in 1..PLAYBACK_HEADER {
            assert!(why(&full[..cut]).contains("too short"), "{cut}");
        }
        for cut in PLAYBACK_HEADER..full.len() {
            let w = why(&full[..cut]);
            assert!(
                w.contains("3 bytes long") && w.contains("request id"),
                "{w}"
            );
        }
        assert!(why(&playback_request(2, 1.0, None, "x")).contains("command 2"));
        let mut huge = playback_request(0, 1.0, None, "");
        huge[15..19].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(why(&huge).contains("4294967295 bytes long"));
        let mut bad = playback_request(0, 1.0, None, "ab");
        bad[PLAYBACK_HEADER] = 0xff;
        assert!(why(&bad).contains("not UTF-8"));
        // Any bytes at all: an answer, never a panic.
        let mut x: u64 = 0x9e37_79b9_7f4a_7c15;
        for n in 0..2000usize {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let len = n % 40;
            let mut b: Vec<u8> = (0..len).map(|i| (x >> (i % 8 * 8)) as u8).collect();
            if let Some(first) = b.first_mut() {
                *first = OP_PLAYBACK_CONTROL_REQUEST;
            }
            let _ = parse_binary(&b);
        }
    }

    #[test]
    fn playback_state_layout_and_server_info_range() {
        let s = PlaybackState {
            status: PlaybackStatus::Ended,
            current_ns: 12_345,
            speed: 1.0,
            did_seek: true,
            request_id: Some("r1".into()),
        };
        let b = playback_state(&s);
        assert_eq!(b[0], 0x05);
        assert_eq!(b[1], 3);
        assert_eq!(&b[2..10], &12_345u64.to_le_bytes());
        assert_eq!(&b[10..14], &1.0f32.to_le_bytes());
        assert_eq!(b[14], 1);
        assert_eq!(le_u32(&b, 15), Some(2));
        assert_eq!(&b[19..], b"r1");
        let none = playback_state(&PlaybackState {
            request_id: None,
            ..s
        });
        assert_eq!((none.len(), le_u32(&none, 15)), (19, Some(0)));
        let info: Value = serde_json::from_str(&server_info(
            "x",
            true,
            &[],
            &Default::default(),
            "s",
            Some((1_000_000, 18_500_000_000)),
        ))
        .unwrap();
        assert_eq!(info["capabilities"], json!(["time", "playbackControl"]));
        assert_eq!(info["dataStartTime"], json!({"sec": 0, "nsec": 1_000_000}));
        assert_eq!(info["dataEndTime"], json!({"sec": 18, "nsec": 500_000_000}));
        let plain: Value =
            serde_json::from_str(&server_info("x", true, &[], &Default::default(), "s", None))
                .unwrap();
        assert!(plain.get("dataStartTime").is_none());
    }

    #[test]
    fn protobuf_schemas_go_base64_text_schemas_as_they_are() {
        assert_eq!(schema_text("protobuf", b"\x0a\x01"), "CgE=");
        assert_eq!(
            schema_text("jsonschema", br#"{"type":"object"}"#),
            r#"{"type":"object"}"#
        );
    }
}
