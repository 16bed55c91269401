//! The frames of the Unix-socket link, and the inbox a socket is read into. It exists so that
//! both ends share one definition of every byte, and so that a frame read off a stream can be
//! handed over in place.
//!
//! A frame is a [`Head`] (its [`Kind`] and the length of its body, 8 bytes) and the body: one
//! of the protocol's messages ([`hmas_runtime::msg`]) in its documented layout, or the
//! [`Hello`] and [`Welcome`] of a connection. Native byte order (both ends are on one machine),
//! no serialisation: the bytes of the `Pod` types as they are, so nothing is rounded and a run
//! stays bit for bit the simulator's. Every body is a multiple of 8 bytes, so a frame read into
//! an 8-aligned buffer from offset 0 leaves the next one 8-aligned too, and a state is read in
//! place as a [`StateHeader`] and a slice of [`Vec3`].
//!
//! | kind | body | from → to |
//! | --- | --- | --- |
//! | 1 [`Kind::Hello`] | [`Hello`], 56 bytes | a role → the plant, once, first |
//! | 2 [`Kind::Welcome`] | [`Welcome`], 56 bytes | the plant → a role, the answer to its hello |
//! | 3 [`Kind::State`] | [`StateHeader`] (88 bytes) and N × [`Vec3`] (24 bytes each) | the plant → every role |
//! | 4 [`Kind::Control`] | [`Control`], 112 bytes | an agent → the plant → every observer |
//! | 5 [`Kind::Mode`] | [`Mode`], 16 bytes | the coordinator → the plant |
//! | 6 [`Kind::Event`] | [`EventFrame`], 424 bytes | the coordinator → the plant → every observer |

use bytemuck::{Pod, Zeroable};
use hmas_model::Vec3;
use hmas_runtime::msg::{Control, EventFrame, Mode, StateHeader};
use hmas_runtime::ports::StateView;
use std::io::{ErrorKind, Read};
use std::ops::Range;
use std::os::unix::net::UnixStream;

/// The first bytes of a [`Hello`] and a [`Welcome`].
pub const MAGIC: [u8; 8] = *b"hmas-uds";
/// The version of this protocol, in the [`Hello`] and the [`Welcome`].
pub const VERSION: u32 = 1;
/// The largest body a frame may have (a state of some 700 000 agents): a longer one comes from
/// a peer that does not speak this protocol.
pub const MAX_BODY: usize = 16 << 20;

/// What a frame holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
pub enum Kind {
    /// A [`Hello`].
    Hello = 1,
    /// A [`Welcome`].
    Welcome = 2,
    /// State(k): a [`StateHeader`] and the N positions.
    State = 3,
    /// A [`Control`].
    Control = 4,
    /// A [`Mode`].
    Mode = 5,
    /// An [`EventFrame`].
    Event = 6,
}

impl Kind {
    /// The kind of code `c`, `None` for an unknown one.
    pub fn of(c: u32) -> Option<Self> {
        Some(match c {
            1 => Self::Hello,
            2 => Self::Welcome,
            3 => Self::State,
            4 => Self::Control,
            5 => Self::Mode,
            6 => Self::Event,
            _ => return None,
        })
    }
}

/// What every frame starts with.
///
/// Layout (size 8, align 4): 0: `kind` `u32` ([`Kind`]), 4: `len` `u32` (bytes of the body
/// that follows, a multiple of 8, at most [`MAX_BODY`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Pod, Zeroable)]
#[repr(C)]
pub struct Head {
    /// The [`Kind`], as its code.
    pub kind: u32,
    /// Bytes of the body.
    pub len: u32,
}

/// The bytes of a [`Head`].
pub const HEAD: usize = core::mem::size_of::<Head>();

/// [`Hello::role`]: an agent ([`Hello::index`] says which).
pub const ROLE_AGENT: u32 = 0;
/// [`Hello::role`]: the coordinator.
pub const ROLE_COORDINATOR: u32 = 1;
/// [`Hello::role`]: an observer.
pub const ROLE_OBSERVER: u32 = 2;

/// A role's first frame on its connection: who it is and what it runs.
///
/// Layout (size 56, align 4): 0: `magic` `u8[8]` ([`MAGIC`]), 8: `version` `u32`
/// ([`VERSION`]), 12: `role` `u32` ([`ROLE_AGENT`], [`ROLE_COORDINATOR`], [`ROLE_OBSERVER`]),
/// 16: `index` `u32` (the agent's index, else 0), 20: `_pad` `u32` (zero), 24: `scenario_hash`
/// `u8[32]`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Pod, Zeroable)]
#[repr(C)]
pub struct Hello {
    /// [`MAGIC`].
    pub magic: [u8; 8],
    /// [`VERSION`].
    pub version: u32,
    /// The role's code.
    pub role: u32,
    /// The agent's index (0-based); 0 for the other roles.
    pub index: u32,
    /// Padding, always zero.
    pub _pad: u32,
    /// The SHA-256 of the scenario text the role loaded.
    pub scenario_hash: [u8; 32],
}

/// [`Welcome::verdict`]: the role is in the run.
pub const WELCOME: u32 = 0;
/// [`Welcome::verdict`]: refused, the role loaded another scenario.
pub const OTHER_SCENARIO: u32 = 1;
/// [`Welcome::verdict`]: refused, another peer has that role.
pub const TAKEN: u32 = 2;
/// [`Welcome::verdict`]: refused, the scenario has no agent of that index.
pub const NO_SUCH_AGENT: u32 = 3;

/// The plant's answer to a [`Hello`]; a refused role's connection is closed after it.
///
/// Layout (size 56, align 4): 0: `magic` `u8[8]` ([`MAGIC`]), 8: `version` `u32`
/// ([`VERSION`]), 12: `verdict` `u32` ([`WELCOME`], [`OTHER_SCENARIO`], [`TAKEN`],
/// [`NO_SUCH_AGENT`]), 16: `agents` `u32` (N), 20: `_pad` `u32` (zero), 24: `scenario_hash`
/// `u8[32]` (the plant's).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Pod, Zeroable)]
#[repr(C)]
pub struct Welcome {
    /// [`MAGIC`].
    pub magic: [u8; 8],
    /// [`VERSION`].
    pub version: u32,
    /// Welcome, or why not.
    pub verdict: u32,
    /// The agents of the plant's scenario, N.
    pub agents: u32,
    /// Padding, always zero.
    pub _pad: u32,
    /// The SHA-256 of the plant's scenario text.
    pub scenario_hash: [u8; 32],
}

const _: () = {
    use core::mem::size_of;
    assert!(size_of::<Hello>() == 56 && size_of::<Welcome>() == 56);
    assert!(size_of::<StateHeader>().is_multiple_of(8) && size_of::<Vec3>().is_multiple_of(8));
    assert!(size_of::<Control>().is_multiple_of(8) && size_of::<Mode>().is_multiple_of(8));
    assert!(size_of::<EventFrame>().is_multiple_of(8));
};

/// Appends the frame of `kind` whose body is `parts`, one after the other, to `out`.
pub(crate) fn put(out: &mut Vec<u8>, kind: Kind, parts: &[&[u8]]) {
    let len: usize = parts.iter().map(|p| p.len()).sum();
    let head = Head {
        kind: kind as u32,
        len: len as u32,
    };
    out.extend_from_slice(bytemuck::bytes_of(&head));
    for p in parts {
        out.extend_from_slice(p);
    }
}

/// A state's body, in place: `None` when its size is not that of a header and whole positions.
pub(crate) fn state(body: &[u8]) -> Option<StateView<'_>> {
    let split = core::mem::size_of::<StateHeader>();
    let header = bytemuck::try_from_bytes(body.get(..split)?).ok()?;
    let x = bytemuck::try_cast_slice(&body[split..]).ok()?;
    Some((header, x))
}

/// A message's body, in place: `None` when its size is not the message's.
pub(crate) fn message<T: Pod>(body: &[u8]) -> Option<&T> {
    bytemuck::try_from_bytes(body).ok()
}

/// A frame complete in an [`Inbox`]: its kind and where its body is, counted from the front of
/// the inbox (so it stays valid while the inbox reads more, until a frame is consumed).
#[derive(Clone, Debug)]
pub(crate) struct Frame {
    pub(crate) kind: Kind,
    body: Range<usize>,
}

/// A frame head that no frame of this protocol has: its kind and length as they came.
#[derive(Clone, Copy, Debug)]
pub(crate) struct BadHead(pub(crate) Head);

/// What one read from a socket brought.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Filled {
    /// Bytes.
    More,
    /// Nothing yet (the read would block).
    Empty,
    /// The other end is closed (end of file, or reset).
    Closed,
}

/// The bytes an inbox starts with (a state of 2 500 agents), doubled when a frame needs more.
const INBOX: usize = 64 << 10;

/// The bytes read from one socket and not consumed yet, `start..end` of an 8-aligned buffer.
/// Frames are consumed from the front; what is left moves to the buffer's start when the buffer
/// is full, so a frame always starts at a multiple of 8.
#[derive(Debug)]
pub(crate) struct Inbox {
    buf: Vec<u64>,
    start: usize,
    end: usize,
}

impl Inbox {
    pub(crate) fn new() -> Self {
        Self {
            buf: vec![0; INBOX / 8],
            start: 0,
            end: 0,
        }
    }

    /// The bytes not consumed yet.
    fn held(&self) -> &[u8] {
        &bytemuck::cast_slice(&self.buf)[self.start..self.end]
    }

    /// The frame `at` bytes from the front, if all of it is in.
    fn frame_at(&self, at: usize) -> Result<Option<Frame>, BadHead> {
        let held = self.held();
        let Some(head) = held.get(at..at + HEAD) else {
            return Ok(None);
        };
        let head: Head = bytemuck::pod_read_unaligned(head);
        let len = head.len as usize;
        let kind = Kind::of(head.kind)
            .filter(|_| len.is_multiple_of(8) && len <= MAX_BODY)
            .ok_or(BadHead(head))?;
        let body = at + HEAD..at + HEAD + len;
        Ok((body.end <= held.len()).then_some(Frame { kind, body }))
    }

    /// The first frame, if all of it is in.
    pub(crate) fn front(&self) -> Result<Option<Frame>, BadHead> {
        self.frame_at(0)
    }

    /// The frame after `f`, if all of it is in.
    pub(crate) fn after(&self, f: &Frame) -> Result<Option<Frame>, BadHead> {
        self.frame_at(f.body.end)
    }

    /// The body of `f`.
    pub(crate) fn body(&self, f: &Frame) -> &[u8] {
        &self.held()[f.body.clone()]
    }

    /// The whole of `f`, its head included.
    pub(crate) fn whole(&self, f: &Frame) -> &[u8] {
        &self.held()[f.body.start - HEAD..f.body.end]
    }

    /// Consumes the first frame, `f`.
    pub(crate) fn pop(&mut self, f: &Frame) {
        debug_assert_eq!(f.body.start, HEAD, "frames are consumed from the front");
        self.start += f.body.end;
        if self.start == self.end {
            (self.start, self.end) = (0, 0);
        }
    }

    /// Consumes the first frame, `f`, and returns `next`, the frame after it, now the first.
    pub(crate) fn pop_to(&mut self, f: &Frame, next: Frame) -> Frame {
        self.pop(f);
        let by = f.body.end;
        Frame {
            kind: next.kind,
            body: next.body.start - by..next.body.end - by,
        }
    }

    /// Reads what `stream` holds (one read, without waiting) after the bytes already in; room
    /// is made first when the buffer is full. The frames found before stay where they are.
    pub(crate) fn fill(&mut self, mut stream: &UnixStream) -> std::io::Result<Filled> {
        if self.end == self.buf.len() * 8 {
            if self.start > 0 {
                let (start, end) = (self.start, self.end);
                bytemuck::cast_slice_mut::<u64, u8>(&mut self.buf).copy_within(start..end, 0);
                (self.start, self.end) = (0, end - start);
            } else {
                self.buf.resize(self.buf.len() * 2, 0);
            }
        }
        loop {
            let room = &mut bytemuck::cast_slice_mut::<u64, u8>(&mut self.buf)[self.end..];
            match stream.read(room) {
                Ok(0) => return Ok(Filled::Closed),
                Ok(n) => {
                    self.end += n;
                    return Ok(Filled::More);
                }
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) if e.kind() == ErrorKind::WouldBlock => return Ok(Filled::Empty),
                Err(e) if e.kind() == ErrorKind::ConnectionReset => return Ok(Filled::Closed),
                Err(e) => return Err(e),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    #[test]
    fn frames_come_out_as_they_went_in_whatever_the_reads() {
        let (mut a, b) = UnixStream::pair().unwrap();
        b.set_nonblocking(true).unwrap();
        let header = StateHeader {
            tick: 7,
            t: 0.7,
            ..StateHeader::default()
        };
        let x = [
            Vec3::new(1.0, -2.0, f64::MIN_POSITIVE),
            Vec3::new(0.5, 0.25, -0.0),
        ];
        let mode = Mode {
            effective_tick: 8,
            formation: 1,
            coupling: 2,
        };
        let mut out = Vec::new();
        put(
            &mut out,
            Kind::State,
            &[bytemuck::bytes_of(&header), bytemuck::cast_slice(&x)],
        );
        put(&mut out, Kind::Mode, &[bytemuck::bytes_of(&mode)]);
        let mut inbox = Inbox::new();
        // Byte by byte: every frame is whole only once its last byte is in.
        for (i, byte) in out.iter().enumerate() {
            assert!(inbox.front().unwrap().is_none_or(|f| f.kind == Kind::State));
            a.write_all(&[*byte]).unwrap();
            assert_eq!(inbox.fill(&b).unwrap(), Filled::More, "byte {i}");
        }
        let f = inbox.front().unwrap().unwrap();
        assert_eq!(f.kind, Kind::State);
        let (h, got) = state(inbox.body(&f)).unwrap();
        assert_eq!((h, got), (&header, &x[..]));
        let next = inbox.after(&f).unwrap().unwrap();
        let next = inbox.pop_to(&f, next);
        assert_eq!(message::<Mode>(inbox.body(&next)), Some(&mode));
        inbox.pop(&next);
        assert_eq!(inbox.fill(&b).unwrap(), Filled::Empty);
        drop(a);
        assert_eq!(inbox.fill(&b).unwrap(), Filled::Closed);
    }

    #[test]
    fn a_frame_larger_than_the_inbox_grows_it_and_a_bad_head_is_refused() {
        let (mut a, b) = UnixStream::pair().unwrap();
        b.set_nonblocking(true).unwrap();
        let n = 3 * INBOX / 24;
        let x = vec![Vec3::new(1.0, 2.0, 3.0); n];
        let mut out = Vec::new();
        put(
            &mut out,
            Kind::State,
            &[
                bytemuck::bytes_of(&StateHeader::default()),
                bytemuck::cast_slice(&x),
            ],
        );
        let writer = std::thread::spawn(move || a.write_all(&out).map(|()| a));
        let mut inbox = Inbox::new();
        let f = loop {
            if let Some(f) = inbox.front().unwrap() {
                break f;
            }
            if inbox.fill(&b).unwrap() == Filled::Empty {
                std::thread::yield_now();
            }
        };
        assert_eq!(state(inbox.body(&f)).unwrap().1.len(), n);
        inbox.pop(&f);
        let mut a = writer.join().unwrap().unwrap();
        a.write_all(bytemuck::bytes_of(&Head { kind: 99, len: 8 }))
            .unwrap();
        assert_eq!(inbox.fill(&b).unwrap(), Filled::More);
        assert!(inbox.front().is_err());
    }
}
