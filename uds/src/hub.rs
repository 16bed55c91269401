//! The plant's ports: the hub every other role connects to. It listens on the run's socket,
//! admits each role after its hello (the start barrier), writes every state to every peer,
//! reads the agents' controls and the coordinator's events and mode, and forwards the
//! controls and events to the observers ahead of the next state.

use crate::socket::{block_on, role_of, send_all, Peer, Sent};
use crate::wire::{self, Filled, Hello, Kind, Welcome};
use crate::{Role, UdsError};
use core::cell::RefCell;
use core::time::Duration;
use hmas_model::Vec3;
use hmas_runtime::agent::hex;
use hmas_runtime::msg::{Control, EventFrame, Mode, StateHeader};
use hmas_runtime::ports::PlantPorts;
use hmas_runtime::wait::Waiting;
use hmas_runtime::LinkError;
use nix::poll::PollFlags;
use std::io::ErrorKind;
use std::os::fd::{AsFd, BorrowedFd};
use std::os::unix::fs::{FileTypeExt, MetadataExt};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};

/// An agent's connection.
#[derive(Debug)]
struct Agent {
    peer: Peer,
    index: u32,
    /// The tick of the last control it sent.
    last: Option<u64>,
}

impl AsFd for Agent {
    fn as_fd(&self) -> BorrowedFd<'_> {
        self.peer.as_fd()
    }
}

/// What a connection said so far.
enum Said {
    /// Not all of its hello yet.
    Nothing,
    /// It closed without a hello (someone looking whether a plant listens).
    Left,
    /// Its hello.
    Hello(Hello),
}

/// The plant's ports over Unix sockets: the listening socket and a connection per role.
#[derive(Debug)]
pub struct Hub {
    listener: UnixListener,
    path: PathBuf,
    /// The socket file's device and inode, so that only this hub's file is removed.
    file: (u64, u64),
    waiting: Waiting,
    agents: usize,
    hash: [u8; 32],
    /// Connected, no hello yet.
    pending: Vec<Peer>,
    connected: Vec<Agent>,
    coordinator: Option<Peer>,
    observers: Vec<UnixStream>,
    /// The tick of the last state published.
    tick: u64,
    /// The frame of that state.
    out: Vec<u8>,
    /// The controls and events for the observers since that state.
    fwd: Vec<u8>,
}

impl Hub {
    /// Listens on `path` for the roles of a run of `agents` agents on the scenario whose text
    /// hashes to `hash`. A socket left at `path` by a plant that is gone is replaced; anything
    /// else there is an error.
    pub fn bind(
        path: impl AsRef<Path>,
        agents: usize,
        hash: [u8; 32],
        waiting: Waiting,
    ) -> Result<Self, UdsError> {
        let path = path.as_ref().to_owned();
        let failed = |source| UdsError::Path {
            path: path.clone(),
            source,
        };
        match std::fs::symlink_metadata(&path) {
            Ok(m) if m.file_type().is_socket() => {
                if UnixStream::connect(&path).is_ok() {
                    return Err(UdsError::InUse { path });
                }
                std::fs::remove_file(&path).map_err(failed)?;
            }
            Ok(_) => return Err(UdsError::NotASocket { path }),
            Err(e) if e.kind() == ErrorKind::NotFound => {}
            Err(e) => return Err(failed(e)),
        }
        let listener = UnixListener::bind(&path).map_err(failed)?;
        listener.set_nonblocking(true).map_err(failed)?;
        let m = std::fs::symlink_metadata(&path).map_err(failed)?;
        Ok(Self {
            listener,
            file: (m.dev(), m.ino()),
            path,
            waiting,
            agents,
            hash,
            pending: Vec::new(),
            connected: Vec::new(),
            coordinator: None,
            observers: Vec::new(),
            tick: 0,
            out: Vec::new(),
            fwd: Vec::new(),
        })
    }

    /// The socket's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The peers that said hello.
    fn have(&self) -> usize {
        self.connected.len() + usize::from(self.coordinator.is_some()) + self.observers.len()
    }

    /// Accepts what connected, reads the hellos that came and admits their roles; `Some` once
    /// `readers` peers are in.
    fn admit(&mut self, readers: usize) -> Result<Option<()>, LinkError> {
        loop {
            match self.listener.accept() {
                Ok((stream, _)) => self
                    .pending
                    .push(Peer::new(stream, "a peer yet to say hello".to_owned())?),
                Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(source) => {
                    return Err(UdsError::Socket {
                        what: "accept(2)",
                        source,
                    }
                    .into())
                }
            }
        }
        let mut j = 0;
        while j < self.pending.len() {
            match said(&mut self.pending[j])? {
                Said::Nothing => j += 1,
                Said::Left => drop(self.pending.swap_remove(j)),
                Said::Hello(h) => {
                    let peer = self.pending.swap_remove(j);
                    self.welcome(peer, &h)?;
                }
            }
        }
        Ok((self.have() >= readers).then_some(()))
    }

    /// Answers the hello `h` of `peer`: admits its role, or refuses it and fails the start.
    fn welcome(&mut self, mut peer: Peer, h: &Hello) -> Result<(), LinkError> {
        let startup = |e: UdsError| LinkError::Startup(e.to_string());
        let role = role_of(h).ok_or_else(|| {
            startup(UdsError::Stranger {
                from: peer.who.clone(),
            })
        })?;
        let refusal = if h.scenario_hash != self.hash {
            Some((
                wire::OTHER_SCENARIO,
                UdsError::OtherScenario {
                    role,
                    own: hex(&h.scenario_hash),
                    plant: hex(&self.hash),
                },
            ))
        } else {
            match role {
                Role::Agent(i) if i as usize >= self.agents => Some((
                    wire::NO_SUCH_AGENT,
                    UdsError::NoSuchAgent {
                        role,
                        agents: self.agents as u32,
                    },
                )),
                Role::Agent(i) if self.connected.iter().any(|a| a.index == i) => {
                    Some((wire::TAKEN, UdsError::Taken { role }))
                }
                Role::Coordinator if self.coordinator.is_some() => {
                    Some((wire::TAKEN, UdsError::Taken { role }))
                }
                _ => None,
            }
        };
        let welcome = Welcome {
            magic: wire::MAGIC,
            version: wire::VERSION,
            verdict: refusal.as_ref().map_or(wire::WELCOME, |(v, _)| *v),
            agents: self.agents as u32,
            _pad: 0,
            scenario_hash: self.hash,
        };
        let mut frame = Vec::with_capacity(wire::HEAD + core::mem::size_of::<Welcome>());
        wire::put(&mut frame, Kind::Welcome, &[bytemuck::bytes_of(&welcome)]);
        let sent = send_all(
            &self.waiting,
            &peer.stream,
            &frame,
            "a peer to take its welcome",
        )?;
        if let Some((_, e)) = refusal {
            return Err(startup(e));
        }
        if sent == Sent::Gone {
            return Ok(());
        }
        peer.who = role.to_string();
        match role {
            Role::Agent(index) => self.connected.push(Agent {
                peer,
                index,
                last: None,
            }),
            Role::Coordinator => self.coordinator = Some(peer),
            Role::Observer => self.observers.push(peer.stream),
        }
        Ok(())
    }

    /// Why the start barrier for `readers` failed after `timeout`: who is in, who is missing.
    fn missing(&self, readers: usize, timeout: Duration) -> String {
        let agents = (0..self.agents as u32)
            .filter(|i| !self.connected.iter().any(|a| a.index == *i))
            .map(|i| Role::Agent(i).to_string());
        let coordinator = self
            .coordinator
            .is_none()
            .then(|| Role::Coordinator.to_string());
        let missing: Vec<String> = agents.chain(coordinator).collect();
        let missing = if missing.is_empty() {
            "no agent, not the coordinator".to_owned()
        } else {
            missing.join(", ")
        };
        format!(
            "after {timeout:?}: {} of {readers} peers said hello on {} (missing: {missing}; \
             observers: {})",
            self.have(),
            self.path.display(),
            self.observers.len()
        )
    }
}

/// Reads what `peer` has sent of its hello.
fn said(peer: &mut Peer) -> Result<Said, LinkError> {
    loop {
        if let Some(f) = peer.front()? {
            let hello = match f.kind {
                Kind::Hello => wire::message::<Hello>(peer.inbox.body(&f)).copied(),
                _ => None,
            };
            let hello = hello.ok_or_else(|| peer.misplaced(&f))?;
            peer.inbox.pop(&f);
            return Ok(Said::Hello(hello));
        }
        match peer.fill()? {
            Filled::More => {}
            Filled::Empty => return Ok(Said::Nothing),
            Filled::Closed => return Ok(Said::Left),
        }
    }
}

impl Drop for Hub {
    fn drop(&mut self) {
        let ours =
            std::fs::symlink_metadata(&self.path).is_ok_and(|m| (m.dev(), m.ino()) == self.file);
        if ours {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}

impl PlantPorts for Hub {
    fn await_peers(&mut self, readers: usize) -> Result<(), LinkError> {
        let w = self.waiting.clone();
        let this = RefCell::new(&mut *self);
        let admitted = w.until(
            w.timeout,
            "peers",
            || this.borrow_mut().admit(readers),
            |left| {
                let hub = this.borrow();
                let mut fds = vec![hub.listener.as_fd()];
                fds.extend(hub.pending.iter().map(AsFd::as_fd));
                block_on(&fds, PollFlags::POLLIN, left)
            },
        );
        match admitted {
            Err(LinkError::Timeout { after, .. }) => {
                Err(LinkError::Startup(self.missing(readers, after)))
            }
            r => r,
        }
    }

    fn publish(&mut self, header: &StateHeader, x: &[Vec3]) -> Result<(), LinkError> {
        self.tick = header.tick;
        self.out.clear();
        wire::put(
            &mut self.out,
            Kind::State,
            &[bytemuck::bytes_of(header), bytemuck::cast_slice(x)],
        );
        let (w, out) = (&self.waiting, &self.out);
        // Every peer gets the state whatever happened to the others (the frame that ends a run
        // must reach the observers); the first failure is the answer. A peer that failed (gone,
        // or full until the wait ended) is dropped: part of the frame may be out, so its
        // stream could not be read any further.
        let mut first = None;
        let mut keep = |sent: Result<Sent, LinkError>, gone: Option<LinkError>| match sent {
            Ok(Sent::Delivered) => true,
            Ok(Sent::Gone) => {
                first = first.take().or(gone);
                false
            }
            Err(e) => {
                first = first.take().or(Some(e));
                false
            }
        };
        let gone = |what| Some(LinkError::PeerGone { what, who: None });
        self.connected.retain(|a| {
            let sent = send_all(w, &a.peer.stream, out, "an agent to take the state");
            keep(sent, gone("controls"))
        });
        if let Some(c) = &self.coordinator {
            let sent = send_all(w, &c.stream, out, "the coordinator to take the state");
            if !keep(sent, gone("mode")) {
                self.coordinator = None;
            }
        }
        if !self.observers.is_empty() {
            self.fwd.extend_from_slice(out);
            let fwd = &self.fwd;
            // An observer that left is no failure of the run.
            self.observers.retain(|o| {
                let sent = send_all(w, o, fwd, "an observer to take the state");
                keep(sent, None)
            });
        }
        self.fwd.clear();
        first.map_or(Ok(()), Err)
    }

    fn controls(
        &mut self,
        bound: Duration,
        mut take: impl FnMut(Result<&Control, hmas_runtime::plant::Rejection>) -> bool,
    ) -> Result<(), LinkError> {
        let tick = self.tick;
        let forward = !self.observers.is_empty();
        let (w, fwd) = (&self.waiting, &mut self.fwd);
        let agents = RefCell::new(&mut self.connected);
        let mut complete = false;
        w.until(
            bound,
            "controls",
            || {
                let mut agents = agents.borrow_mut();
                let mut j = 0;
                'agents: while j < agents.len() {
                    let a = &mut agents[j];
                    loop {
                        if let Some(f) = a.peer.front()? {
                            let c = match f.kind {
                                Kind::Control => {
                                    wire::message::<Control>(a.peer.inbox.body(&f)).copied()
                                }
                                _ => None,
                            };
                            let c = c.ok_or_else(|| a.peer.misplaced(&f))?;
                            if forward {
                                fwd.extend_from_slice(a.peer.inbox.whole(&f));
                            }
                            a.peer.inbox.pop(&f);
                            a.last = Some(c.tick);
                            complete |= take(Ok(&c));
                            continue;
                        }
                        if complete {
                            // What else came is taken too (a duplicate); no more is read.
                            break;
                        }
                        match a.peer.fill()? {
                            Filled::More => {}
                            Filled::Empty => break,
                            // Done: its control of this tick is in (the horizon).
                            Filled::Closed if a.last == Some(tick) => {
                                agents.swap_remove(j);
                                continue 'agents;
                            }
                            Filled::Closed => {
                                return Err(LinkError::PeerGone {
                                    what: "controls",
                                    who: None,
                                })
                            }
                        }
                    }
                    j += 1;
                }
                Ok(complete.then_some(()))
            },
            |left| block_on(&agents.borrow()[..], PollFlags::POLLIN, left),
        )
    }

    fn mode(&mut self, effective_tick: u64) -> Result<Mode, LinkError> {
        let forward = !self.observers.is_empty();
        let (w, fwd) = (&self.waiting, &mut self.fwd);
        let Some(coordinator) = &mut self.coordinator else {
            let none: [UnixStream; 0] = [];
            return w.until(
                w.timeout,
                "mode",
                || Ok(None),
                |left| block_on(&none, PollFlags::POLLIN, left),
            );
        };
        coordinator.wait_for(w, w.timeout, "mode", |p, f| match f.kind {
            Kind::Event if wire::message::<EventFrame>(p.inbox.body(&f)).is_some() => {
                if forward {
                    fwd.extend_from_slice(p.inbox.whole(&f));
                }
                p.inbox.pop(&f);
                Ok(None)
            }
            Kind::Mode => {
                let m = *wire::message::<Mode>(p.inbox.body(&f)).ok_or_else(|| p.misplaced(&f))?;
                p.inbox.pop(&f);
                Ok((m.effective_tick == effective_tick).then_some(m))
            }
            _ => Err(p.misplaced(&f)),
        })
    }
}
