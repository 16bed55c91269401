//! One client: the handshake (the subprotocol chosen), then one thread that reads what the
//! client says, writes what the server has for it, and never waits on a socket. The data comes
//! through a bounded queue that [`crate::Server::publish`] fills without waiting (full: dropped
//! and counted); answers to service calls and playback states through an unbounded one (a
//! client has at most [`MAX_CALLS`] calls in flight), which goes first: whatever was put there
//! before a message of the data is written before it.

use crate::protocol::{self, ClientOp, Level, Refusal, SUBPROTOCOLS};
use crate::{Call, ChannelId, ClientStats, Responder, ServiceId, Shared as ServerShared};
use crossbeam::channel::{bounded, unbounded, Receiver, Select, Sender};
use std::collections::HashMap;
use std::io::ErrorKind;
use std::net::TcpStream;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tungstenite::handshake::server::{ErrorResponse, Request, Response};
use tungstenite::protocol::WebSocketConfig;
use tungstenite::{Error as WsError, Message, WebSocket};

/// Service calls of one client that may wait for their answer at once.
pub(crate) const MAX_CALLS: u64 = 16;
/// How long a client thread with nothing to do waits before it looks at the socket and the
/// time again.
const IDLE: Duration = Duration::from_millis(10);
/// How long it waits while the socket takes nothing more (the client reads slowly).
const CONGESTED: Duration = Duration::from_millis(5);
/// Messages taken from the queue between two looks at the socket.
const BUDGET: usize = 256;
/// Time for the last flush when the server closes.
const LAST_FLUSH: Duration = Duration::from_secs(1);
/// Bytes tungstenite may hold for a client whose socket is full, beyond which writing fails.
const WRITE_BUFFER_MAX: usize = 64 << 20;
/// The largest message a client may send (a service call).
const MAX_INCOMING: usize = 1 << 20;

/// Why a client's subscribe, unsubscribe or service call is not taken: what its status message
/// (or the service call failure) says.
#[derive(Debug)]
enum Refused {
    /// A subscription to a channel the server does not have (of `channels`, from 1).
    NoChannel { channel: ChannelId, channels: usize },
    /// A subscription under an id in use.
    IdInUse { id: u32 },
    /// A second subscription to a channel.
    Subscribed { channel: ChannelId },
    /// An unsubscribe of a subscription the client does not have.
    NoSubscription { id: u32 },
    /// A call of a service the server does not have (of `services`, from 1).
    NoService { service: ServiceId, services: usize },
    /// A request in another encoding than the service takes.
    Encoding {
        service: String,
        takes: String,
        given: String,
    },
    /// [`MAX_CALLS`] calls of the client are waiting for their answer.
    Busy,
    /// A client that did not show the server's secret.
    Untrusted,
    /// A playback control request to a server that offers none.
    NoPlayback,
    /// A playback control request of a client that did not show the server's secret.
    PlaybackUntrusted,
    /// A playback speed that is no finite number above 0.
    Speed { speed: f32 },
    /// A playback control request after the playback's owner has stopped taking them.
    PlayerGone,
}

impl std::fmt::Display for Refused {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::NoChannel { channel, channels } => write!(
                f,
                "subscribe: no channel {channel} (the channels are 1 to {channels})"
            ),
            Self::IdInUse { id } => write!(f, "subscribe: subscription id {id} is in use"),
            Self::Subscribed { channel } => {
                write!(f, "subscribe: already subscribed to channel {channel}")
            }
            Self::NoSubscription { id } => write!(f, "unsubscribe: no subscription {id}"),
            Self::NoService { service, services } => {
                write!(f, "no service {service} (the services are 1 to {services})")
            }
            Self::Encoding {
                service,
                takes,
                given,
            } => write!(f, "{service}: requests are `{takes}`, not `{given}`"),
            Self::Busy => write!(
                f,
                "{MAX_CALLS} calls of this client are still waiting for their answer"
            ),
            Self::Untrusted => f.write_str(
                "this connection may not call services: connect with the URL that started the \
                 server (it carries `?token=…`)",
            ),
            Self::NoPlayback => f.write_str(
                "playback control is not supported: this server does not declare the capability \
                 `playbackControl`",
            ),
            Self::PlaybackUntrusted => f.write_str(
                "this connection may not control the playback: connect with the URL that \
                 started the server (it carries `?token=…`)",
            ),
            Self::Speed { speed } => write!(
                f,
                "playback control request: speed {speed} is not a speed (a finite number above \
                 0, 1 being real time); the request is not taken"
            ),
            Self::PlayerGone => f.write_str("playback control request: the playback has ended"),
        }
    }
}

impl std::error::Error for Refused {}

/// A message for one subscription.
pub(crate) struct Data {
    pub(crate) subscription: u32,
    pub(crate) log_time_ns: u64,
    pub(crate) payload: Arc<[u8]>,
}

/// A message the client thread is handed to write as it is.
pub(crate) enum Out {
    Text(String),
    Binary(Vec<u8>),
}

/// What the server and the producer know of one client.
pub(crate) struct Shared {
    pub(crate) id: u64,
    peer: String,
    subprotocol: String,
    /// Per channel (index = id - 1): the subscription id plus one, 0 when not subscribed.
    subscriptions: Vec<AtomicU64>,
    pub(crate) data: Sender<Data>,
    /// What goes to it before any data: answers to its service calls, playback states.
    pub(crate) out: Sender<Out>,
    pub(crate) dropped: AtomicU64,
    sent: AtomicU64,
    /// Whether it showed the server's secret ([`crate::Options::secret`]): only then is it
    /// offered the services and playback control.
    pub(crate) trusted: bool,
}

impl Shared {
    /// The client's subscription to the channel at `index`, if it has one.
    pub(crate) fn subscription(&self, index: usize) -> Option<u32> {
        let s = self.subscriptions.get(index)?.load(Ordering::Acquire);
        s.checked_sub(1).map(|s| s as u32)
    }

    pub(crate) fn stats(&self, ended: Option<String>) -> ClientStats {
        ClientStats {
            id: self.id,
            peer: self.peer.clone(),
            subprotocol: self.subprotocol.clone(),
            sent: self.sent.load(Ordering::Relaxed),
            dropped: self.dropped.load(Ordering::Relaxed),
            ended,
        }
    }
}

/// The subprotocol to speak with a client that offers `offered` (the values of its
/// `Sec-WebSocket-Protocol` headers): the first it offers that this server speaks.
pub(crate) fn choose(offered: &[&str]) -> Option<&'static str> {
    offered
        .iter()
        .flat_map(|h| h.split(','))
        .map(str::trim)
        .find_map(|p| SUBPROTOCOLS.iter().find(|s| **s == p).copied())
}

/// An HTTP error response with `body`.
fn refuse(status: u16, body: String) -> ErrorResponse {
    let mut r = ErrorResponse::new(Some(body));
    *r.status_mut() = tungstenite::http::StatusCode::from_u16(status)
        .unwrap_or(tungstenite::http::StatusCode::BAD_REQUEST);
    r
}

/// A client's socket, which during the handshake gives every read and write only the time
/// left of [`crate::HANDSHAKE`] (a client that sends its request a byte at a time cannot hold
/// a thread longer), and after it none: the client thread never waits on the socket.
pub(crate) struct Timed {
    stream: TcpStream,
    deadline: Option<Instant>,
}

impl Timed {
    /// The time left, set on the socket; an error once it is up.
    fn left(&self) -> std::io::Result<()> {
        let Some(d) = self.deadline else {
            return Ok(());
        };
        let left = d.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return Err(std::io::Error::new(
                ErrorKind::TimedOut,
                "handshake too slow",
            ));
        }
        self.stream.set_read_timeout(Some(left))?;
        self.stream.set_write_timeout(Some(left))
    }
}

impl std::io::Read for Timed {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        self.left()?;
        self.stream.read(buf)
    }
}

impl std::io::Write for Timed {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.left()?;
        self.stream.write(buf)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.stream.flush()
    }
}

/// Counts a connection out of the handshake when dropped.
struct Pending<'a>(&'a ServerShared);

impl Drop for Pending<'_> {
    fn drop(&mut self) {
        self.0.pending.fetch_sub(1, Ordering::AcqRel);
    }
}

/// Whether request `uri` carries the query `token=SECRET` of `secret` (none needed: yes).
fn trusted(uri: &tungstenite::http::Uri, secret: Option<&str>) -> bool {
    let Some(secret) = secret else {
        return true;
    };
    let query = uri.query().unwrap_or_default();
    query
        .split('&')
        .any(|kv| kv.strip_prefix("token=").is_some_and(|t| t == secret))
}

/// Serves the client on `stream` until it leaves or the server closes.
pub(crate) fn serve(stream: TcpStream, server: Arc<ServerShared>) {
    let pending = Pending(&server);
    let peer = stream
        .peer_addr()
        .map_or_else(|_| "?".into(), |a| a.to_string());
    let _ = stream.set_nodelay(true);
    let stream = Timed {
        stream,
        deadline: Some(Instant::now() + crate::HANDSHAKE),
    };
    let chosen: Mutex<Option<(&'static str, bool)>> = Mutex::new(None);
    let full = server.clients.read().map_or(0, |c| c.len()) >= server.options.max_clients;
    let callback = |req: &Request, mut resp: Response| {
        let offered: Vec<&str> = req
            .headers()
            .get_all("Sec-WebSocket-Protocol")
            .iter()
            .filter_map(|v| v.to_str().ok())
            .collect();
        if full {
            return Err(refuse(
                503,
                format!(
                    "this server serves at most {} clients at once",
                    server.options.max_clients
                ),
            ));
        }
        let Some(p) = choose(&offered) else {
            return Err(refuse(
                400,
                format!(
                    "no subprotocol in common: this server speaks {}; the client offered {}",
                    SUBPROTOCOLS.join(", "),
                    if offered.is_empty() {
                        "none".to_string()
                    } else {
                        offered.join(", ")
                    }
                ),
            ));
        };
        let trusted = trusted(req.uri(), server.options.secret.as_deref());
        *chosen.lock().unwrap_or_else(|e| e.into_inner()) = Some((p, trusted));
        resp.headers_mut().insert(
            "Sec-WebSocket-Protocol",
            tungstenite::http::HeaderValue::from_static(p),
        );
        Ok(resp)
    };
    let config = WebSocketConfig::default()
        .max_write_buffer_size(WRITE_BUFFER_MAX)
        .max_message_size(Some(MAX_INCOMING))
        .max_frame_size(Some(MAX_INCOMING));
    let Ok(mut ws) = tungstenite::accept_hdr_with_config(stream, callback, Some(config)) else {
        // Not a WebSocket client, or refused above (it got the HTTP answer saying why).
        return;
    };
    drop(pending);
    let Some((subprotocol, trusted)) = *chosen.lock().unwrap_or_else(|e| e.into_inner()) else {
        return;
    };
    ws.get_mut().deadline = None;
    if ws.get_ref().stream.set_nonblocking(true).is_err() {
        return;
    }
    // Numbered once it is a client: a probe that never completes the handshake is none.
    let id = server.next_id.fetch_add(1, Ordering::Relaxed) + 1;
    let (data_tx, data_rx) = bounded(server.options.queue.max(1));
    let (out_tx, out_rx) = unbounded();
    let shared = Arc::new(Shared {
        id,
        peer,
        subprotocol: subprotocol.into(),
        subscriptions: (0..server.options.channels.len())
            .map(|_| AtomicU64::new(0))
            .collect(),
        data: data_tx,
        out: out_tx.clone(),
        dropped: AtomicU64::new(0),
        sent: AtomicU64::new(0),
        trusted,
    });
    server
        .clients
        .write()
        .unwrap_or_else(|e| e.into_inner())
        .push(shared.clone());
    let mut c = Client {
        server: &server,
        shared: &shared,
        subscriptions: HashMap::new(),
        out: out_tx,
        in_flight: Arc::new(AtomicU64::new(0)),
        time_sent: None,
        dropped_told: 0,
        told_at: None,
    };
    let ended = c.run(&mut ws, &data_rx, &out_rx);
    // The producer stops seeing this client; its figures stay with the server.
    let mut clients = server.clients.write().unwrap_or_else(|e| e.into_inner());
    clients.retain(|x| !Arc::ptr_eq(x, &shared));
    drop(clients);
    server
        .ended
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .push(shared.stats(Some(ended)));
}

/// The client thread's own state.
struct Client<'a> {
    server: &'a ServerShared,
    shared: &'a Shared,
    /// Subscription id → channel index.
    subscriptions: HashMap<u32, usize>,
    /// Where the answers to this client's service calls go.
    out: Sender<Out>,
    in_flight: Arc<AtomicU64>,
    time_sent: Option<u64>,
    /// Drops the client was last told of, and when.
    dropped_told: u64,
    told_at: Option<Instant>,
}

/// What ended a connection, in words.
fn ended_by(e: &WsError) -> String {
    match e {
        WsError::ConnectionClosed | WsError::AlreadyClosed => "closed by the client".into(),
        WsError::Io(io) if io.kind() == ErrorKind::ConnectionReset => {
            "connection reset by the client".into()
        }
        other => format!("connection error: {other}"),
    }
}

fn would_block(e: &WsError) -> bool {
    matches!(e, WsError::Io(io) if matches!(io.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut))
}

impl Client<'_> {
    /// The services this client is offered: every one when it is trusted, none otherwise.
    fn services(&self) -> &[crate::Service] {
        match self.shared.trusted {
            true => &self.server.options.services,
            false => &[],
        }
    }

    /// The playback this client is offered: the server's, when it is trusted.
    fn playback(&self) -> Option<&crate::Playback> {
        (self.server.options.playback.as_ref()).filter(|_| self.shared.trusted)
    }

    /// Serves the connection; why it ended.
    fn run(
        &mut self,
        ws: &mut WebSocket<Timed>,
        data: &Receiver<Data>,
        out: &Receiver<Out>,
    ) -> String {
        let options = &self.server.options;
        let services = self.services();
        let hello = [
            Some(protocol::server_info(
                &options.name,
                options.time,
                services,
                &options.metadata,
                &self.server.session,
                self.playback().map(|p| (p.start_ns, p.end_ns)),
            )),
            Some(protocol::advertise((1..).zip(options.channels.iter()))),
            (!services.is_empty())
                .then(|| protocol::advertise_services((1..).zip(services.iter()))),
        ];
        for m in hello.into_iter().flatten() {
            if let Err(e) = write(ws, Message::text(m)) {
                return ended_by(&e);
            }
        }
        let mut congested = false;
        loop {
            if self.server.closing.load(Ordering::Acquire) {
                return self.close(ws, data);
            }
            // What the client said.
            loop {
                match ws.read() {
                    Ok(Message::Text(t)) => self.take(ws, protocol::parse_text(t.as_str())),
                    Ok(Message::Binary(b)) => self.take(ws, protocol::parse_binary(&b)),
                    Ok(_) => {} // ping, pong (tungstenite answers pings), close (answered too)
                    Err(e) if would_block(&e) => break,
                    Err(e) => return ended_by(&e),
                }
            }
            let mut wrote = false;
            // Answers to service calls, playback states.
            if let Err(e) = drain(ws, out, &mut wrote) {
                return ended_by(&e);
            }
            // Data, unless the socket is still full.
            let time = self.server.time();
            if !congested {
                for m in data.try_iter().take(BUDGET) {
                    wrote = true;
                    // What was put out before this message goes before it.
                    if let Err(e) = drain(ws, out, &mut wrote) {
                        return ended_by(&e);
                    }
                    let frame = protocol::message_data(m.subscription, m.log_time_ns, &m.payload);
                    if let Err(e) = write(ws, Message::binary(frame)) {
                        return ended_by(&e);
                    }
                    self.shared.sent.fetch_add(1, Ordering::Relaxed);
                }
                if let (true, Some(t)) = (options.time, time) {
                    // A time that goes back (a seek) is sent too.
                    if self.time_sent != Some(t) {
                        wrote = true;
                        self.time_sent = Some(t);
                        if let Err(e) = write(ws, Message::binary(protocol::time(t))) {
                            return ended_by(&e);
                        }
                    }
                }
                if let Err(e) = self.tell_drops(ws) {
                    return ended_by(&e);
                }
            }
            match ws.flush() {
                Ok(()) => congested = false,
                Err(e) if would_block(&e) => congested = true,
                Err(e) => return ended_by(&e),
            }
            if congested {
                std::thread::sleep(CONGESTED);
            } else if !wrote {
                let mut sel = Select::new();
                sel.recv(data);
                sel.recv(out);
                let _ = sel.ready_timeout(IDLE);
            }
        }
    }

    /// Tells the client, at most once a second, how many of its messages were dropped.
    fn tell_drops(&mut self, ws: &mut WebSocket<Timed>) -> Result<(), WsError> {
        let dropped = self.shared.dropped.load(Ordering::Relaxed);
        if dropped == self.dropped_told
            || self
                .told_at
                .is_some_and(|t| t.elapsed() < Duration::from_secs(1))
        {
            return Ok(());
        }
        self.dropped_told = dropped;
        self.told_at = Some(Instant::now());
        let m = format!(
            "{dropped} messages dropped so far: this client reads more slowly than the server \
             publishes (its queue holds {})",
            self.server.options.queue
        );
        write(
            ws,
            Message::text(protocol::status(Level::Warning, &m, Some("dropped"))),
        )
    }

    /// Acts on what the client said, or tells it why not.
    fn take(&mut self, ws: &mut WebSocket<Timed>, op: Result<ClientOp, Refusal>) {
        let said = match op {
            Ok(ClientOp::Subscribe(subs)) => subs
                .into_iter()
                .filter_map(|(id, channel)| self.subscribe(id, channel).err())
                .map(|why| protocol::status(Level::Error, &why.to_string(), None))
                .collect(),
            Ok(ClientOp::Unsubscribe(ids)) => ids
                .into_iter()
                .filter_map(|id| self.unsubscribe(id).err())
                .map(|why| protocol::status(Level::Warning, &why.to_string(), None))
                .collect(),
            Ok(ClientOp::Call(call)) => {
                let (service, id) = (call.service, call.call);
                (self.call(call).err().into_iter())
                    .map(|why| protocol::service_call_failure(service, id, &why.to_string()))
                    .collect()
            }
            Ok(ClientOp::Playback(request)) => self.control(request),
            Err(Refusal::Status(why)) => vec![protocol::status(Level::Error, &why, None)],
            Err(Refusal::Call { service, call, why }) => {
                vec![protocol::service_call_failure(service, call, &why)]
            }
        };
        for m in said {
            // A failure to write shows at the next read or flush.
            let _ = write(ws, Message::text(m));
        }
    }

    /// Hands a playback control request to the playback's owner, its seek clamped to the
    /// data's range; the status messages to send the client (why it was refused, or that its
    /// seek was clamped).
    fn control(&self, mut request: protocol::PlaybackRequest) -> Vec<String> {
        let error = |why: Refused| vec![protocol::status(Level::Error, &why.to_string(), None)];
        let Some(playback) = self.playback() else {
            return error(match self.server.options.playback {
                Some(_) => Refused::PlaybackUntrusted,
                None => Refused::NoPlayback,
            });
        };
        if !(request.speed.is_finite() && request.speed > 0.0) {
            return error(Refused::Speed {
                speed: request.speed,
            });
        }
        let mut said = Vec::new();
        if let Some(seek) = request.seek_ns {
            let (start, end) = (playback.start_ns, playback.end_ns);
            let clamped = seek.clamp(start, end.max(start));
            if clamped != seek {
                let s = |ns: u64| ns as f64 / 1e9;
                let m = format!(
                    "playback control request: seek to {seek} ns ({} s) is outside the data, \
                     {start} ns ({} s) to {end} ns ({} s): sought {clamped} ns ({} s) instead",
                    s(seek),
                    s(start),
                    s(end),
                    s(clamped)
                );
                said.push(protocol::status(Level::Warning, &m, None));
                request.seek_ns = Some(clamped);
            }
        }
        if playback.requests.send(request).is_err() {
            return error(Refused::PlayerGone);
        }
        said
    }

    fn subscribe(&mut self, id: u32, channel: ChannelId) -> Result<(), Refused> {
        let channels = self.shared.subscriptions.len();
        let Some(index) = (channel as usize).checked_sub(1).filter(|&i| i < channels) else {
            return Err(Refused::NoChannel { channel, channels });
        };
        if self.subscriptions.contains_key(&id) {
            return Err(Refused::IdInUse { id });
        }
        let slot = &self.shared.subscriptions[index];
        if slot.load(Ordering::Acquire) != 0 {
            return Err(Refused::Subscribed { channel });
        }
        self.subscriptions.insert(id, index);
        slot.store(u64::from(id) + 1, Ordering::Release);
        Ok(())
    }

    fn unsubscribe(&mut self, id: u32) -> Result<(), Refused> {
        let index = (self.subscriptions.remove(&id)).ok_or(Refused::NoSubscription { id })?;
        self.shared.subscriptions[index].store(0, Ordering::Release);
        Ok(())
    }

    /// Hands a service call to its service; why not, when it cannot be made.
    fn call(&mut self, c: protocol::CallRequest) -> Result<(), Refused> {
        if !self.shared.trusted {
            return Err(Refused::Untrusted);
        }
        let services = &self.server.options.services;
        let Some(service) = (c.service as usize)
            .checked_sub(1)
            .and_then(|i| services.get(i))
        else {
            return Err(Refused::NoService {
                service: c.service,
                services: services.len(),
            });
        };
        if c.encoding != service.request.encoding {
            return Err(Refused::Encoding {
                service: service.name.clone(),
                takes: service.request.encoding.clone(),
                given: c.encoding,
            });
        }
        if self.in_flight.load(Ordering::Relaxed) >= MAX_CALLS {
            return Err(Refused::Busy);
        }
        self.in_flight.fetch_add(1, Ordering::Relaxed);
        let responder = Responder {
            to_client: self.out.clone(),
            service: c.service,
            call: c.call,
            encoding: service.response.encoding.clone(),
            answered: false,
            in_flight: self.in_flight.clone(),
        };
        let call = Call {
            call_id: c.call,
            client: self.shared.id,
            payload: c.payload,
        };
        (service.handler)(call, responder);
        Ok(())
    }

    /// The server is closing: what the queue holds goes out (for at most [`LAST_FLUSH`]), then
    /// the close handshake.
    fn close(&mut self, ws: &mut WebSocket<Timed>, data: &Receiver<Data>) -> String {
        let start = Instant::now();
        let mut pending = data.try_iter();
        loop {
            match ws.flush() {
                Ok(()) => match pending.next() {
                    Some(m) => {
                        let frame =
                            protocol::message_data(m.subscription, m.log_time_ns, &m.payload);
                        if write(ws, Message::binary(frame)).is_err() {
                            break;
                        }
                        self.shared.sent.fetch_add(1, Ordering::Relaxed);
                        continue;
                    }
                    None => break,
                },
                Err(e) if would_block(&e) => {}
                Err(_) => break,
            }
            if start.elapsed() > LAST_FLUSH {
                break;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        let _ = ws.close(None);
        while start.elapsed() < LAST_FLUSH {
            match ws.read() {
                Err(e) if would_block(&e) => std::thread::sleep(Duration::from_millis(1)),
                Err(_) => break,
                Ok(_) => {}
            }
        }
        "the server closed".into()
    }
}

/// Writes everything waiting in `out`, noting in `wrote` that something was.
fn drain(ws: &mut WebSocket<Timed>, out: &Receiver<Out>, wrote: &mut bool) -> Result<(), WsError> {
    while let Ok(m) = out.try_recv() {
        *wrote = true;
        write(ws, m.into())?;
    }
    Ok(())
}

/// Writes `m` (a socket that takes nothing more keeps it in tungstenite's buffer, which the
/// next flush sends).
fn write(ws: &mut WebSocket<Timed>, m: Message) -> Result<(), WsError> {
    match ws.write(m) {
        Err(e) if would_block(&e) => Ok(()),
        r => r,
    }
}

impl From<Out> for Message {
    fn from(o: Out) -> Self {
        match o {
            Out::Text(t) => Message::text(t),
            Out::Binary(b) => Message::binary(b),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_subprotocol_offered_that_we_speak_is_chosen() {
        assert_eq!(
            choose(&["foxglove.websocket.v1"]),
            Some("foxglove.websocket.v1")
        );
        assert_eq!(
            choose(&["foxglove.sdk.v1, foxglove.websocket.v1"]),
            Some("foxglove.sdk.v1")
        );
        assert_eq!(
            choose(&["x", "foxglove.sdk.v1.1"]),
            Some("foxglove.sdk.v1.1")
        );
        assert_eq!(choose(&["foxglove.websocket.v2"]), None);
        assert_eq!(choose(&[]), None);
    }
}
