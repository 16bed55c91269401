//! hmas-view — a small Foxglove WebSocket server, so that the Foxglove app and Lichtblick can
//! watch a running system live.
//!
//! Why it exists: the Foxglove SDK's own server (0.30) accepts only the subprotocols
//! `foxglove.sdk.v1` and `foxglove.sdk.v1.1`, and refuses a client that asks for
//! `foxglove.websocket.v1` — which is what `@foxglove/ws-protocol`'s `FoxgloveClient` asks for
//! by default, and Lichtblick first. It also brings tokio, which costs minutes of build time on
//! a 2-core machine. This crate speaks the server side of the protocol as its specification
//! describes it (github.com/foxglove/ws-protocol, `docs/spec.md`) on `tungstenite`, one plain
//! thread per client, and accepts all three subprotocols.
//!
//! What it serves:
//!
//! * channels ([`Channel`]): advertised on connection; a client subscribes, and every message
//!   [`Server::publish`]ed on a channel goes to its subscribers as Message Data;
//! * the server's time ([`Server::time`], capability `time`): the latest value goes to every
//!   client, never queued behind the data;
//! * services ([`Service`], capability `services`): a client's call goes to the service's
//!   handler with a [`Responder`] that answers it (a Service Call Response, or a Service Call
//!   Failure with the reason) from any thread;
//! * ranged playback ([`Playback`], capability `playbackControl`): the server info carries the
//!   data's first and last time; a client's Playback Control Request (play or pause, speed,
//!   seek) goes to the server's owner, who says where the playback is with
//!   [`Server::playback_state`] (to every client that may control it);
//! * a status message (level error) for anything a client says that it does not take:
//!   malformed JSON, an unknown op or opcode, an op of a capability it does not declare, a
//!   subscription to a channel that does not exist. Bad input never ends the server.
//!
//! A viewer never slows the producer: [`Server::publish`] never blocks. Each client has a
//! bounded queue ([`Options::queue`]); a message for a client whose queue is full is dropped
//! and counted for that client ([`ClientStats::dropped`]), and the client is told with a
//! warning status at most once a second.
//!
//! ```no_run
//! use hmas_view::{Channel, Options, Server};
//!
//! let channel = Channel {
//!     topic: "/hello".into(),
//!     encoding: "json".into(),
//!     schema_name: "Hello".into(),
//!     schema_encoding: "jsonschema".into(),
//!     schema: br#"{"type":"object","properties":{"n":{"type":"number"}}}"#.to_vec(),
//! };
//! let server = Server::bind("127.0.0.1:8765", Options::new("hello", vec![channel]))?;
//! for n in 0u64..1000 {
//!     let t = n * 10_000_000;
//!     server.publish(1, t, format!(r#"{{"n":{n}}}"#).as_bytes());
//!     server.time(t);
//!     std::thread::sleep(std::time::Duration::from_millis(10));
//! }
//! println!("{}", server.close());
//! # Ok::<(), std::io::Error>(())
//! ```

mod client;
pub mod protocol;

use crossbeam::channel::{Sender, TrySendError};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::io;
use std::net::{SocketAddr, TcpListener, TcpStream, ToSocketAddrs};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, RwLock};
use std::thread::JoinHandle;

/// A channel's id, as advertised: its position in [`Options::channels`], from 1.
pub type ChannelId = u32;
/// A service's id, as advertised: its position in [`Options::services`], from 1.
pub type ServiceId = u32;

/// The default address of a live view: loopback only, Foxglove's usual port.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";

/// A channel the server advertises.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Channel {
    /// Its topic (`/foxglove/scene`).
    pub topic: String,
    /// The encoding of its messages (`protobuf`, `json`).
    pub encoding: String,
    /// The name of its messages' schema (`foxglove.SceneUpdate`).
    pub schema_name: String,
    /// The encoding of the schema (`protobuf`, `jsonschema`).
    pub schema_encoding: String,
    /// The schema: for `protobuf` (a serialized FileDescriptorSet) and `flatbuffer` the bytes,
    /// which travel base64-encoded as the protocol says; for any other schema encoding UTF-8
    /// text, which travels as it is.
    pub schema: Vec<u8>,
}

/// The request or response side of a [`Service`].
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ServiceSchema {
    /// The encoding of the payload (`json`).
    pub encoding: String,
    /// The name of the schema.
    pub schema_name: String,
    /// The encoding of the schema (`jsonschema`).
    pub schema_encoding: String,
    /// The schema, as for [`Channel::schema`].
    pub schema: Vec<u8>,
}

/// What a service does with a call: it gets the call and the [`Responder`] to answer it with.
/// It runs on the calling client's thread, so it must not wait long: hand the call to a thread
/// of yours and answer from there.
pub type Handler = Arc<dyn Fn(Call, Responder) + Send + Sync>;

/// A service clients may call.
#[derive(Clone)]
pub struct Service {
    /// Its name (`/hmas/event`).
    pub name: String,
    /// Its type (the protocol's `type`).
    pub kind: String,
    /// What a request is.
    pub request: ServiceSchema,
    /// What a response is.
    pub response: ServiceSchema,
    /// What it does.
    pub handler: Handler,
}

impl std::fmt::Debug for Service {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Service")
            .field("name", &self.name)
            .field("kind", &self.kind)
            .field("request", &self.request)
            .field("response", &self.response)
            .finish_non_exhaustive()
    }
}

/// A call of a service.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Call {
    /// The client's number for the call.
    pub call_id: u32,
    /// The client that called ([`ClientStats::id`]).
    pub client: u64,
    /// The request's payload, in the service's request encoding.
    pub payload: Vec<u8>,
}

/// Answers one service call, from any thread. A responder dropped without an answer answers
/// with a failure.
pub struct Responder {
    to_client: Sender<client::Out>,
    service: ServiceId,
    call: u32,
    encoding: String,
    answered: bool,
    in_flight: Arc<AtomicU64>,
}

impl Responder {
    /// Answers with `payload` (in the service's response encoding).
    pub fn respond(mut self, payload: &[u8]) {
        let m = protocol::service_call_response(self.service, self.call, &self.encoding, payload);
        self.send(client::Out::Binary(m));
    }

    /// Answers with a Service Call Failure saying `why`.
    pub fn fail(mut self, why: &str) {
        let m = protocol::service_call_failure(self.service, self.call, why);
        self.send(client::Out::Text(m));
    }

    fn send(&mut self, out: client::Out) {
        self.answered = true;
        self.in_flight.fetch_sub(1, Ordering::Relaxed);
        // A client gone has no use for the answer.
        let _ = self.to_client.send(out);
    }
}

impl Drop for Responder {
    fn drop(&mut self) {
        if !self.answered {
            let m = protocol::service_call_failure(
                self.service,
                self.call,
                "the service ended without answering the call",
            );
            self.send(client::Out::Text(m));
        }
    }
}

/// Ranged playback: the data's time range, and where the clients' Playback Control Requests
/// go. A seek outside the range is clamped to it (the client is told with a warning status);
/// a request with a speed that is no finite number above 0 is refused with an error status
/// and does not go on.
#[derive(Clone, Debug)]
pub struct Playback {
    /// The data's first time, in ns (the server info's `dataStartTime`).
    pub start_ns: u64,
    /// The data's last time, in ns (`dataEndTime`), at or after `start_ns`.
    pub end_ns: u64,
    /// Where the requests go, in the order they came.
    pub requests: std::sync::mpsc::Sender<protocol::PlaybackRequest>,
}

/// What the server serves.
#[derive(Clone, Debug)]
pub struct Options {
    /// The server's name (the protocol's `serverInfo.name`).
    pub name: String,
    /// The channels, advertised with ids 1, 2, … in this order.
    pub channels: Vec<Channel>,
    /// The services, advertised with ids 1, 2, … in this order.
    pub services: Vec<Service>,
    /// Whether the server publishes its time (the capability `time`).
    pub time: bool,
    /// The `serverInfo.metadata` key/value pairs.
    pub metadata: BTreeMap<String, String>,
    /// Messages that may wait for one client before the next one for it is dropped.
    pub queue: usize,
    /// Clients served at once; one more is refused at the handshake (HTTP 503).
    pub max_clients: usize,
    /// Connections that may be in their handshake at once (each has until [`HANDSHAKE`] to
    /// finish it); one more is closed at once, before any thread is spent on it.
    pub max_pending: usize,
    /// The secret a client must show to call a service: the query `token=SECRET` of the URL it
    /// connects to (`ws://host:port/?token=SECRET`). A client without it is served the
    /// channels and the time, and no service (none is advertised to it, and a call is
    /// refused). `None`: every client may call. The same holds for playback control.
    pub secret: Option<String>,
    /// Ranged playback, if the server offers it (to a client with the secret).
    pub playback: Option<Playback>,
}

/// The time a connection has for its whole handshake.
pub const HANDSHAKE: std::time::Duration = std::time::Duration::from_secs(5);

impl Options {
    /// `channels` under `name`, with the server's time, no service, a queue of 1024 messages
    /// per client and at most 16 clients.
    pub fn new(name: &str, channels: Vec<Channel>) -> Self {
        Options {
            name: name.into(),
            channels,
            services: Vec::new(),
            time: true,
            metadata: BTreeMap::new(),
            queue: 1024,
            max_clients: 16,
            max_pending: 8,
            secret: None,
            playback: None,
        }
    }
}

/// One client's figures.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ClientStats {
    /// The client's number on this server, from 1 in order of connection.
    pub id: u64,
    /// Its address.
    pub peer: String,
    /// The subprotocol it speaks.
    pub subprotocol: String,
    /// Messages sent to it (Message Data).
    pub sent: u64,
    /// Messages for it dropped because its queue was full.
    pub dropped: u64,
    /// Why it is no longer served, once it is not (`closed by the client`, an error).
    pub ended: Option<String>,
}

/// The server's figures: every client it has served.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Stats {
    /// The address it listened on.
    pub address: String,
    /// Every client, in order of connection.
    pub clients: Vec<ClientStats>,
    /// Connections closed before their handshake because [`Options::max_pending`] were in
    /// theirs.
    #[serde(default)]
    pub turned_away: u64,
}

impl Stats {
    /// Messages dropped, over every client.
    pub fn dropped(&self) -> u64 {
        self.clients.iter().map(|c| c.dropped).sum()
    }
}

impl std::fmt::Display for Stats {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "live view on ws://{}: ", self.address)?;
        if self.clients.is_empty() {
            return f.write_str("no client connected");
        }
        write!(f, "{} client(s)", self.clients.len())?;
        for c in &self.clients {
            write!(
                f,
                "; #{} {} ({}): {} sent, {} dropped",
                c.id, c.peer, c.subprotocol, c.sent, c.dropped
            )?;
        }
        Ok(())
    }
}

/// What the server and its client threads share.
struct Shared {
    options: Options,
    /// Every client being served.
    clients: RwLock<Vec<Arc<client::Shared>>>,
    /// The clients that ended, with their figures.
    ended: Mutex<Vec<ClientStats>>,
    /// The latest time plus one (0: none yet).
    time: AtomicU64,
    /// Clients served so far (connections that completed the handshake).
    next_id: AtomicU64,
    /// Set by [`Server::close`].
    closing: AtomicBool,
    /// The client threads.
    threads: Mutex<Vec<JoinHandle<()>>>,
    /// Connections in their handshake.
    pending: std::sync::atomic::AtomicUsize,
    /// Connections closed at once because [`Options::max_pending`] were in their handshake.
    turned_away: AtomicU64,
    /// `serverInfo.sessionId`.
    session: String,
}

/// A Foxglove WebSocket server: one thread accepts, one thread per client serves it.
pub struct Server {
    shared: Arc<Shared>,
    local: SocketAddr,
    accept: Option<JoinHandle<()>>,
}

impl Server {
    /// Listens on `addr` and serves `options` until [`Server::close`] (or drop).
    pub fn bind(addr: impl ToSocketAddrs, options: Options) -> io::Result<Server> {
        let listener = TcpListener::bind(addr)?;
        let local = listener.local_addr()?;
        let session = format!(
            "{}-{}",
            std::process::id(),
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_nanos())
        );
        let shared = Arc::new(Shared {
            options,
            clients: RwLock::new(Vec::new()),
            ended: Mutex::new(Vec::new()),
            time: AtomicU64::new(0),
            next_id: AtomicU64::new(0),
            closing: AtomicBool::new(false),
            threads: Mutex::new(Vec::new()),
            pending: Default::default(),
            turned_away: AtomicU64::new(0),
            session,
        });
        let accepting = shared.clone();
        let accept = std::thread::Builder::new()
            .name("view-accept".into())
            .spawn(move || accept_loop(listener, accepting))?;
        Ok(Server {
            shared,
            local,
            accept: Some(accept),
        })
    }

    /// The address it listens on (the port, when bound to port 0).
    pub fn local_addr(&self) -> SocketAddr {
        self.local
    }

    /// Sends `payload`, logged at `log_time_ns`, to every client subscribed to `channel`.
    /// Never blocks: a client whose queue is full misses it, and it is counted as dropped
    /// for that client. A channel id that is not advertised is ignored.
    pub fn publish(&self, channel: ChannelId, log_time_ns: u64, payload: &[u8]) {
        let Some(index) = (channel as usize).checked_sub(1) else {
            return;
        };
        let clients = self
            .shared
            .clients
            .read()
            .unwrap_or_else(|e| e.into_inner());
        let mut shared: Option<Arc<[u8]>> = None;
        for c in clients.iter() {
            let Some(subscription) = c.subscription(index) else {
                continue;
            };
            let payload = shared.get_or_insert_with(|| payload.into()).clone();
            let m = client::Data {
                subscription,
                log_time_ns,
                payload,
            };
            match c.data.try_send(m) {
                Ok(()) => {}
                Err(TrySendError::Full(_)) => {
                    c.dropped.fetch_add(1, Ordering::Relaxed);
                }
                Err(TrySendError::Disconnected(_)) => {}
            }
        }
    }

    /// Sets the server's time to `ns`: the latest value goes to every client (capability
    /// `time`; ignored when [`Options::time`] is off). Never blocks.
    pub fn time(&self, ns: u64) {
        self.shared
            .time
            .store(ns.saturating_add(1), Ordering::Release);
        // Waking the clients is left to the data: a client with nothing to send looks at the
        // time every few milliseconds.
    }

    /// Tells every client that may control the playback ([`Options::playback`]) where it is:
    /// an answer to a request (with its id), or a change of the server's own (the end, a
    /// pause from elsewhere). It goes before any message published after it, and is never
    /// dropped.
    pub fn playback_state(&self, state: &protocol::PlaybackState) {
        if self.shared.options.playback.is_none() {
            return;
        }
        let m = protocol::playback_state(state);
        let clients = self
            .shared
            .clients
            .read()
            .unwrap_or_else(|e| e.into_inner());
        for c in clients.iter().filter(|c| c.trusted) {
            // A client gone has no use for it.
            let _ = c.out.send(client::Out::Binary(m.clone()));
        }
    }

    /// The figures so far: every client served, those that left included.
    pub fn stats(&self) -> Stats {
        self.shared.stats(self.local)
    }

    /// Stops accepting, sends every client what its queue holds (for at most a second),
    /// closes every connection and waits for the client threads; the final figures.
    pub fn close(mut self) -> Stats {
        self.stop();
        self.stats()
    }

    fn stop(&mut self) {
        self.shared.closing.store(true, Ordering::Release);
        if let Some(accept) = self.accept.take() {
            // The accept thread blocks in accept(): a connection of our own wakes it.
            let mut wake = self.local;
            if wake.ip().is_unspecified() {
                wake.set_ip(std::net::Ipv4Addr::LOCALHOST.into());
            }
            let _ = TcpStream::connect_timeout(&wake, std::time::Duration::from_secs(1));
            let _ = accept.join();
        }
        let threads = std::mem::take(
            &mut *self
                .shared
                .threads
                .lock()
                .unwrap_or_else(|e| e.into_inner()),
        );
        for t in threads {
            let _ = t.join();
        }
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        self.stop();
    }
}

impl Shared {
    fn stats(&self, local: SocketAddr) -> Stats {
        let mut clients = self.ended.lock().unwrap_or_else(|e| e.into_inner()).clone();
        let live = self.clients.read().unwrap_or_else(|e| e.into_inner());
        clients.extend(live.iter().map(|c| c.stats(None)));
        clients.sort_by_key(|c| c.id);
        Stats {
            address: local.to_string(),
            clients,
            turned_away: self.turned_away.load(Ordering::Relaxed),
        }
    }

    /// The latest time, if any.
    fn time(&self) -> Option<u64> {
        self.time.load(Ordering::Acquire).checked_sub(1)
    }
}

/// Accepts connections until the server closes; each gets a thread of its own, unless
/// [`Options::max_pending`] are in their handshake already: then it is closed at once.
fn accept_loop(listener: TcpListener, shared: Arc<Shared>) {
    for (n, stream) in listener.incoming().enumerate() {
        if shared.closing.load(Ordering::Acquire) {
            return;
        }
        let Ok(stream) = stream else {
            // Out of descriptors, a connection reset before it was accepted: wait a little.
            std::thread::sleep(std::time::Duration::from_millis(10));
            continue;
        };
        if shared.pending.load(Ordering::Acquire) >= shared.options.max_pending {
            shared.turned_away.fetch_add(1, Ordering::Relaxed);
            drop(stream);
            continue;
        }
        shared.pending.fetch_add(1, Ordering::AcqRel);
        let serving = shared.clone();
        let spawned = std::thread::Builder::new()
            .name(format!("view-conn-{n}"))
            .spawn(move || client::serve(stream, serving));
        if let Ok(handle) = spawned {
            let mut threads = shared.threads.lock().unwrap_or_else(|e| e.into_inner());
            threads.retain(|t| !t.is_finished());
            threads.push(handle);
        }
    }
}

#[cfg(test)]
mod tests;
