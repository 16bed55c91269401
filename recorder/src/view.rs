//! The live view: a run served over the Foxglove WebSocket protocol ([`hmas_view`]) while it
//! goes, so that the Foxglove app or Lichtblick can watch it. It serves the recording's
//! channels `/foxglove/scene`, `/hmas/state`, `/hmas/metrics` and `/hmas/events` with the
//! recording's own schemas and bodies — the bytes the [`hmas_format::Encoder`] made for the file, not a
//! second encoding — and the simulated time of the latest tick as the server's time. With an
//! [`Events`] raiser it offers the service `/hmas/event`: a request names an event label, the
//! response says taken, refused or deferred, from which tick, and why, as `hmas event` prints.
//!
//! It never holds the run back: every client has a bounded queue, and what does not fit is
//! dropped and counted for that client ([`hmas_view::Stats`]).
//!
//! Two ways in: [`LiveView::encoded`] serves what an encoder made (the recorder process does
//! this on its writer thread, after writing the file), and [`LiveView::message`] serves a
//! message as stored in a recording (a caller with ticks and no file makes a
//! [`hmas_format::Recorder::tap_only`]). It is the recorder's [`Tap`]. A player of a recording
//! (`hmas replay play --live`) serves with [`hmas_view::Playback`] too, so that a viewer's
//! timeline drives it ([`LiveView::playback_state`] says where it is).

use crossbeam::channel::{unbounded, Sender};
use hmas_format::schemas::{self, TOPIC_EVENTS, TOPIC_METRICS, TOPIC_SCENE, TOPIC_STATE};
use hmas_format::{Encoded, Tap};
use hmas_view::{Call, ChannelId, Options, Responder, Server, Service, ServiceSchema, Stats};
use serde_json::json;
use std::net::SocketAddr;
use std::sync::Arc;

/// The topics a live view serves, in the order they are advertised (ids 1 to 4).
pub const TOPICS: [&str; 4] = [TOPIC_SCENE, TOPIC_STATE, TOPIC_METRICS, TOPIC_EVENTS];

/// The name of the event service.
pub const EVENT_SERVICE: &str = "/hmas/event";

/// The JSON Schema of a request of [`EVENT_SERVICE`].
const EVENT_REQUEST: &str = r#"{"type":"object","properties":{"event":{"type":"string","description":"the event label (an edge label of the scenario's automaton)"}},"required":["event"]}"#;
/// The JSON Schema of a response of [`EVENT_SERVICE`].
const EVENT_RESPONSE: &str = r#"{"type":"object","properties":{"event":{"type":"string"},"outcome":{"type":"string","enum":["taken","refused","deferred"]},"tick":{"type":"integer"},"reason":{"type":"string"},"message":{"type":"string","description":"what `hmas event` prints"}}}"#;

/// What the coordinator said of an event raised through the live view.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct EventAnswer {
    /// `taken`, `refused` or `deferred`.
    pub outcome: String,
    /// The tick it was decided on.
    pub tick: u64,
    /// Why, in words.
    pub reason: String,
}

/// Raises events in the run being viewed. It lives on a thread of the live view's own (made
/// there by the function given to [`LiveView::serve`], so it need not be `Send`), and may wait
/// for the run's answer.
pub trait Events {
    /// Raises `label`; the run's answer, or why there is none.
    fn raise(&mut self, label: &str) -> Result<EventAnswer, RaiseError>;
}

/// Why an event raised through the live view has no answer (the call's failure says it after
/// the label).
#[derive(Debug, thiserror::Error)]
pub enum RaiseError {
    /// The view could not join the run.
    #[error("cannot reach the run: {0}")]
    Unreachable(#[source] std::sync::Arc<hmas_plumbing::RunError>),
    /// The run could not be asked, or did not answer.
    #[error(transparent)]
    Outside(#[from] hmas_links::OutsideError),
    /// The coordinator answered without an outcome.
    #[error("the coordinator's answer has no outcome")]
    NoOutcome,
}

/// A call of `/hmas/event` that names no event label it can take.
#[derive(Debug, thiserror::Error)]
enum BadRequest {
    /// The payload is no JSON.
    #[error("a request is a JSON object {{\"event\": LABEL}}: {0}")]
    NotJson(#[source] serde_json::Error),
    /// No string `event`.
    #[error("a request is a JSON object {{\"event\": LABEL}}: `event` is missing or not a string")]
    NoEvent,
    /// A label too short or too long for the run's frames.
    #[error("event label `{label}`: must be 1 to {LABEL_MAX} bytes long (it is {})", label.len())]
    Length {
        /// The label.
        label: String,
    },
}

/// Makes the [`Events`] raiser on the live view's event thread.
pub type MakeEvents = Box<dyn FnOnce() -> Box<dyn Events> + Send>;

/// The longest event label (the run's frames carry labels of at most this many bytes).
const LABEL_MAX: usize = hmas_runtime::msg::LABEL_CAP;

/// A run served live over the Foxglove WebSocket protocol.
pub struct LiveView {
    server: Server,
    /// The channel id of each of [`TOPICS`].
    ids: [ChannelId; 4],
    /// The event thread, and its queue (which ends it when dropped).
    events: Option<(Sender<EventCall>, std::thread::JoinHandle<()>)>,
}

/// A call of `/hmas/event` on its way to the event thread: the label, and who to answer.
type EventCall = (String, Responder);

impl LiveView {
    /// Serves on `addr` (port 0: any free port, see [`LiveView::local_addr`]) under the name
    /// `name`; with `events`, the service `/hmas/event` too.
    /// A viewer may call `/hmas/event` (and control the `playback`, when there is one) only
    /// with `secret` in its URL (`?token=SECRET`), when there is one; every viewer is served
    /// the channels.
    pub fn serve(
        addr: SocketAddr,
        name: &str,
        events: Option<MakeEvents>,
        secret: Option<String>,
        playback: Option<hmas_view::Playback>,
    ) -> std::io::Result<Self> {
        let channels = TOPICS
            .iter()
            .map(|topic| {
                let s = schemas::schema(topic).expect("every served topic has a schema");
                hmas_view::Channel {
                    topic: (*topic).into(),
                    encoding: schemas::ENCODING.into(),
                    schema_name: s.name.into(),
                    schema_encoding: schemas::ENCODING.into(),
                    schema: s.data.into_owned(),
                }
            })
            .collect();
        let mut options = Options::new(name, channels);
        options.secret = secret;
        options.playback = playback;
        options
            .metadata
            .insert("hmas".into(), env!("CARGO_PKG_VERSION").into());
        let events = events.map(|make| {
            let (tx, rx) = unbounded::<EventCall>();
            std::thread::Builder::new()
                .name("view-events".into())
                .spawn(move || {
                    let mut events = make();
                    for (label, responder) in rx {
                        answer(events.as_mut(), &label, responder);
                    }
                })
                .map(|thread| (tx, thread))
        });
        let events = events.transpose()?;
        if let Some((tx, _)) = &events {
            options.services.push(event_service(tx.clone()));
        }
        let server = Server::bind(addr, options)?;
        Ok(LiveView {
            server,
            ids: [1, 2, 3, 4],
            events,
        })
    }

    /// The address it listens on.
    pub fn local_addr(&self) -> SocketAddr {
        self.server.local_addr()
    }

    /// The channel id of `topic`, if it is served.
    fn id(&self, topic: &str) -> Option<ChannelId> {
        TOPICS.iter().position(|t| *t == topic).map(|i| self.ids[i])
    }

    /// Serves one message as a recording stores it: `body` on `topic` at `t_ns` (a topic not
    /// served, such as `/hmas/latency`, is skipped). The time is left as it is.
    pub fn message(&self, topic: &str, t_ns: u64, body: &[u8]) {
        if let Some(id) = self.id(topic) {
            self.server.publish(id, t_ns, body);
        }
    }

    /// Sets the server's time (the simulated time of the latest tick served), in ns.
    pub fn time(&self, t_ns: u64) {
        self.server.time(t_ns);
    }

    /// Tells every viewer that may control the playback where it is (see
    /// [`hmas_view::Server::playback_state`]).
    pub fn playback_state(&self, state: &hmas_view::protocol::PlaybackState) {
        self.server.playback_state(state);
    }

    /// Serves every message of `e`, then sets the time to the last one's.
    pub fn encoded(&self, e: &Encoded) {
        let mut last = None;
        for (topic, t_ns, body) in e.messages() {
            self.message(topic, t_ns, body);
            last = Some(t_ns);
        }
        if let Some(t) = last {
            self.time(t);
        }
    }

    /// Sends every client what waits for it, closes the connections, ends the event thread
    /// (once it has answered the call it may be making); the final figures.
    pub fn close(self) -> Stats {
        let stats = self.server.close();
        if let Some((tx, thread)) = self.events {
            drop(tx);
            let _ = thread.join();
        }
        stats
    }
}

/// The service `/hmas/event`, whose calls go to the event thread through `tx`.
fn event_service(tx: Sender<EventCall>) -> Service {
    let schema = |name: &str, schema: &str| ServiceSchema {
        encoding: "json".into(),
        schema_name: name.into(),
        schema_encoding: "jsonschema".into(),
        schema: schema.as_bytes().to_vec(),
    };
    Service {
        name: EVENT_SERVICE.into(),
        kind: "hmas.Event".into(),
        request: schema("hmas.EventRequest", EVENT_REQUEST),
        response: schema("hmas.EventResponse", EVENT_RESPONSE),
        handler: Arc::new(move |call: Call, r: Responder| match label(&call.payload) {
            Ok(label) => {
                if let Err(e) = tx.send((label, r)) {
                    e.into_inner().1.fail("the live view is closing");
                }
            }
            Err(why) => r.fail(&why.to_string()),
        }),
    }
}

/// The event label a request names, or why it names none.
fn label(payload: &[u8]) -> Result<String, BadRequest> {
    let v: serde_json::Value = serde_json::from_slice(payload).map_err(BadRequest::NotJson)?;
    let label = (v.get("event").and_then(|e| e.as_str())).ok_or(BadRequest::NoEvent)?;
    if label.is_empty() || label.len() > LABEL_MAX {
        let label = label.to_owned();
        return Err(BadRequest::Length { label });
    }
    Ok(label.to_owned())
}

/// Raises `label` with `events` and answers the call.
fn answer(events: &mut dyn Events, label: &str, r: Responder) {
    match events.raise(label) {
        Ok(a) => {
            let message = format!("{label}: {} at tick {}: {}", a.outcome, a.tick, a.reason);
            let body = json!({
                "event": label,
                "outcome": a.outcome,
                "tick": a.tick,
                "reason": a.reason,
                "message": message,
            });
            r.respond(body.to_string().as_bytes());
        }
        Err(why) => r.fail(&format!("{label}: {why}")),
    }
}

/// The live view serves every body a recorder writes; its figures, when it closes, are its
/// [`Stats`] as JSON.
impl Tap for LiveView {
    fn encoded(&self, e: &Encoded) {
        LiveView::encoded(self, e);
    }

    fn close(self: Box<Self>) -> Option<serde_json::Value> {
        serde_json::to_value(LiveView::close(*self)).ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_are_checked_as_hmas_event_checks_them() {
        let why = |payload: &[u8]| label(payload).unwrap_err().to_string();
        assert_eq!(label(br#"{"event":"transform1"}"#).unwrap(), "transform1");
        assert!(why(b"transform1").contains("JSON object"));
        assert!(why(br#"{"label":"x"}"#).contains("`event` is missing"));
        assert!(why(br#"{"event":""}"#).contains("1 to 64 bytes"));
        let long = format!(r#"{{"event":"{}"}}"#, "x".repeat(65));
        assert!(why(long.as_bytes()).contains("it is 65"));
    }
}
