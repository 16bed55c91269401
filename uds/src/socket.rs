//! One end of a connection and what every port does with it: wait for a frame, send a frame
//! whole, sleep in poll(2), and (a role's side) connect to the plant and say hello. It exists
//! so that the hub and the roles read, write and wait in one way.

use crate::wire::{self, BadHead, Filled, Frame, Hello, Inbox, Kind, Welcome};
use crate::{Role, UdsError};
use core::time::Duration;
use hmas_runtime::agent::hex;
use hmas_runtime::wait::WaitStrategy;
use hmas_runtime::wait::Waiting;
use hmas_runtime::LinkError;
use nix::errno::Errno;
use nix::poll::{PollFd, PollFlags, PollTimeout};
use nix::sys::socket::MsgFlags;
use std::io::ErrorKind;
use std::os::fd::{AsFd, AsRawFd, BorrowedFd};
use std::os::unix::net::UnixStream;
use std::path::Path;
use std::time::Instant;

/// The sockets a blocking wait polls without allocating its poll(2) set; above, it allocates
/// one per sleep.
pub const FDS_ON_STACK: usize = 32;

/// How long a role that finds no plant listening sleeps before it tries again.
const CONNECT_RETRY: Duration = Duration::from_millis(2);

/// Sleeps in poll(2) until one of `fds` is ready for `events` (or closed), at most `slice`
/// (a wait's [`slice`](hmas_runtime::wait::slice)); with no socket, just sleeps. A signal ends
/// the sleep early: the wait polls again.
pub(crate) fn block_on<F: AsFd>(
    fds: &[F],
    events: PollFlags,
    slice: Duration,
) -> Result<(), LinkError> {
    let Some(last) = fds.len().checked_sub(1) else {
        std::thread::sleep(slice);
        return Ok(());
    };
    // Whole milliseconds, rounded up: a sleep of 0 would spin.
    let ms = u16::try_from(slice.as_micros().div_ceil(1000)).unwrap_or(u16::MAX);
    let timeout = PollTimeout::from(ms);
    let polled = if fds.len() <= FDS_ON_STACK {
        let mut set: [PollFd; FDS_ON_STACK] =
            core::array::from_fn(|i| PollFd::new(fds[i.min(last)].as_fd(), events));
        nix::poll::poll(&mut set[..fds.len()], timeout)
    } else {
        let mut set: Vec<PollFd> = fds.iter().map(|f| PollFd::new(f.as_fd(), events)).collect();
        nix::poll::poll(&mut set, timeout)
    };
    match polled {
        Ok(_) | Err(Errno::EINTR) => Ok(()),
        Err(e) => Err(UdsError::Socket {
            what: "poll(2)",
            source: e.into(),
        }
        .into()),
    }
}

/// How a send ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Sent {
    /// Every byte is in the peer's socket.
    Delivered,
    /// The peer's end is closed.
    Gone,
}

/// Sends all of `bytes` on `stream`, waiting (as `w` says, at most its timeout) while the
/// socket is full; `what` names the wait. Never raises SIGPIPE.
pub(crate) fn send_all(
    w: &Waiting,
    stream: &UnixStream,
    bytes: &[u8],
    what: &'static str,
) -> Result<Sent, LinkError> {
    let fd = stream.as_raw_fd();
    let mut done = 0;
    let flags = MsgFlags::MSG_NOSIGNAL | MsgFlags::MSG_DONTWAIT;
    w.until(
        w.timeout,
        what,
        || loop {
            match nix::sys::socket::send(fd, &bytes[done..], flags) {
                Ok(n) => {
                    done += n;
                    if done == bytes.len() {
                        return Ok(Some(Sent::Delivered));
                    }
                }
                Err(Errno::EINTR) => {}
                Err(Errno::EAGAIN) => return Ok(None),
                Err(Errno::EPIPE | Errno::ECONNRESET) => return Ok(Some(Sent::Gone)),
                Err(e) => {
                    return Err(UdsError::Socket {
                        what: "send(2)",
                        source: e.into(),
                    }
                    .into())
                }
            }
        },
        |left| block_on(core::slice::from_ref(stream), PollFlags::POLLOUT, left),
    )
}

/// One end of a connection: the socket, what was read from it, and who is at the other end.
#[derive(Debug)]
pub(crate) struct Peer {
    pub(crate) stream: UnixStream,
    pub(crate) inbox: Inbox,
    /// Who is at the other end, for messages.
    pub(crate) who: String,
}

impl AsFd for Peer {
    fn as_fd(&self) -> BorrowedFd<'_> {
        self.stream.as_fd()
    }
}

impl Peer {
    /// The connected `stream` (made non-blocking), with `who` at the other end.
    pub(crate) fn new(stream: UnixStream, who: String) -> Result<Self, LinkError> {
        stream
            .set_nonblocking(true)
            .map_err(|source| UdsError::Socket {
                what: "a socket made non-blocking",
                source,
            })?;
        Ok(Self {
            stream,
            inbox: Inbox::new(),
            who,
        })
    }

    /// The error of a frame that has no place here.
    pub(crate) fn unexpected(&self, head: wire::Head) -> LinkError {
        UdsError::Frame {
            from: self.who.clone(),
            kind: head.kind,
            len: head.len,
        }
        .into()
    }

    /// The error of frame `f` of this inbox, which has no place here.
    pub(crate) fn misplaced(&self, f: &Frame) -> LinkError {
        self.unexpected(wire::Head {
            kind: f.kind as u32,
            len: self.inbox.body(f).len() as u32,
        })
    }

    /// The first frame, if all of it is in.
    pub(crate) fn front(&self) -> Result<Option<Frame>, LinkError> {
        self.inbox.front().map_err(|BadHead(h)| self.unexpected(h))
    }

    /// The frame after `f`, if all of it is in.
    pub(crate) fn after(&self, f: &Frame) -> Result<Option<Frame>, LinkError> {
        self.inbox.after(f).map_err(|BadHead(h)| self.unexpected(h))
    }

    /// One read from the socket, without waiting.
    pub(crate) fn fill(&mut self) -> Result<Filled, LinkError> {
        self.inbox.fill(&self.stream).map_err(|source| {
            UdsError::Socket {
                what: "read(2)",
                source,
            }
            .into()
        })
    }

    /// Waits (as `w` says, at most `timeout`) until `take` returns a value for the frame at
    /// the front, handing it every frame that comes; `take` pops what it consumes. The end of
    /// the other side is [`LinkError::PeerGone`] for `what`.
    pub(crate) fn wait_for<T>(
        &mut self,
        w: &Waiting,
        timeout: Duration,
        what: &'static str,
        mut take: impl FnMut(&mut Self, Frame) -> Result<Option<T>, LinkError>,
    ) -> Result<T, LinkError> {
        let this = core::cell::RefCell::new(self);
        w.until(
            timeout,
            what,
            || {
                let mut p = this.borrow_mut();
                loop {
                    match p.front()? {
                        Some(f) => {
                            if let Some(v) = take(&mut p, f)? {
                                return Ok(Some(v));
                            }
                        }
                        None => match p.fill()? {
                            Filled::More => {}
                            Filled::Empty => return Ok(None),
                            Filled::Closed => return Err(LinkError::PeerGone { what, who: None }),
                        },
                    }
                }
            },
            |left| block_on(&[&this.borrow().stream], PollFlags::POLLIN, left),
        )
    }

    /// Sends `bytes`; the other end closed is [`LinkError::PeerGone`] for `what`.
    pub(crate) fn send(
        &self,
        w: &Waiting,
        bytes: &[u8],
        what: &'static str,
    ) -> Result<(), LinkError> {
        match send_all(w, &self.stream, bytes, "room in the plant's socket")? {
            Sent::Delivered => Ok(()),
            Sent::Gone => Err(LinkError::PeerGone { what, who: None }),
        }
    }
}

/// The hello of `role` that loaded a scenario hashing to `hash`.
fn hello(role: Role, hash: [u8; 32]) -> Hello {
    let (role, index) = match role {
        Role::Agent(i) => (wire::ROLE_AGENT, i),
        Role::Coordinator => (wire::ROLE_COORDINATOR, 0),
        Role::Observer => (wire::ROLE_OBSERVER, 0),
    };
    Hello {
        magic: wire::MAGIC,
        version: wire::VERSION,
        role,
        index,
        _pad: 0,
        scenario_hash: hash,
    }
}

/// The role of a hello, `None` when it is none of this protocol's.
pub(crate) fn role_of(h: &Hello) -> Option<Role> {
    if h.magic != wire::MAGIC || h.version != wire::VERSION {
        return None;
    }
    match h.role {
        wire::ROLE_AGENT => Some(Role::Agent(h.index)),
        wire::ROLE_COORDINATOR => Some(Role::Coordinator),
        wire::ROLE_OBSERVER => Some(Role::Observer),
        _ => None,
    }
}

/// Connects to the plant listening on `path` as `role`, whose scenario hashes to `hash`: tries
/// until the plant listens, says hello and waits for the welcome, all within `w`'s timeout.
pub(crate) fn connect(
    path: &Path,
    role: Role,
    hash: [u8; 32],
    w: &Waiting,
) -> Result<Peer, LinkError> {
    let start = Instant::now();
    // Busy-polling a path would only take the CPU from the processes still starting up.
    let blocking = Waiting {
        strategy: WaitStrategy::Block,
        ..w.clone()
    };
    let stream = blocking.until(
        w.timeout,
        "the plant to listen",
        || match UnixStream::connect(path) {
            Ok(s) => Ok(Some(s)),
            // No socket yet, or a socket nobody listens on yet (a plant that left one behind).
            Err(e) if matches!(e.kind(), ErrorKind::NotFound | ErrorKind::ConnectionRefused) => {
                Ok(None)
            }
            Err(source) => Err(UdsError::Path {
                path: path.to_owned(),
                source,
            }
            .into()),
        },
        |left| {
            std::thread::sleep(left.min(CONNECT_RETRY));
            Ok(())
        },
    )?;
    let mut plant = Peer::new(stream, "the plant".to_owned())?;
    let mut frame = Vec::with_capacity(wire::HEAD + core::mem::size_of::<Hello>());
    wire::put(
        &mut frame,
        Kind::Hello,
        &[bytemuck::bytes_of(&hello(role, hash))],
    );
    plant.send(w, &frame, "the welcome")?;
    let left = w.timeout.saturating_sub(start.elapsed());
    let welcome = plant.wait_for(w, left, "the welcome", |p, f| {
        let got = match f.kind {
            Kind::Welcome => wire::message::<Welcome>(p.inbox.body(&f)).copied(),
            _ => None,
        };
        let welcome = got.ok_or_else(|| p.misplaced(&f))?;
        p.inbox.pop(&f);
        Ok(Some(welcome))
    })?;
    if welcome.magic != wire::MAGIC || welcome.version != wire::VERSION {
        return Err(UdsError::Stranger { from: plant.who }.into());
    }
    let refused = match welcome.verdict {
        wire::WELCOME => return Ok(plant),
        wire::OTHER_SCENARIO => UdsError::OtherScenario {
            role,
            own: hex(&hash),
            plant: hex(&welcome.scenario_hash),
        },
        wire::TAKEN => UdsError::Taken { role },
        wire::NO_SUCH_AGENT => UdsError::NoSuchAgent {
            role,
            agents: welcome.agents,
        },
        _ => UdsError::Stranger { from: plant.who },
    };
    Err(refused.into())
}
