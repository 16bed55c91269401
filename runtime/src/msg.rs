//! The messages of the tick protocol: State(k) (a [`StateHeader`] and the N positions),
//! [`Control`], [`Mode`], [`EventFrame`], [`TriggerRequest`] and [`TriggerReply`]. Any link
//! carries them; each is plain old data — `#[repr(C)]`, fixed-size integers, `f64`s and byte
//! arrays, native byte order, no pointers, no implicit padding (the few padding bytes are
//! explicit `_pad` fields written as zero) — so a link may move them as bytes, and the
//! iceoryx2 link sends them in place under the wire names given on each type (a client in
//! another language mirrors the documented layout). The layouts are pinned when the crate
//! compiles (`size_of`, `align_of`, `offset_of!`).
//!
//! Text (event labels, formation names, reasons) travels as a fixed-size UTF-8 byte array plus a
//! length; [`put_str`] truncates at a character boundary, [`get_str`] reads back the longest
//! valid UTF-8 prefix.

use bytemuck::{Pod, Zeroable};
use hmas_model::automaton::{Cause, EventRecord, Outcome};
use hmas_model::sim::AgentControl;
use hmas_model::Vec3;

/// Capacity in bytes of an event label ([`EventFrame::label`], [`TriggerRequest::label`]):
/// the longest label a scenario may have ([`hmas_model::model::NAME_MAX`]).
pub const LABEL_CAP: usize = hmas_model::model::NAME_MAX;
/// Capacity in bytes of a formation name ([`EventFrame::from`], [`EventFrame::to`]).
pub const NAME_CAP: usize = hmas_model::model::NAME_MAX;
/// Capacity in bytes of a reason ([`EventFrame::reason`], [`TriggerReply::reason`]).
pub const REASON_CAP: usize = 192;

/// Writes `s` into `buf` (zero-filling the rest) and returns the number of bytes written: all
/// of `s` when it fits, else the longest prefix that ends on a character boundary.
pub fn put_str(buf: &mut [u8], s: &str) -> u32 {
    let mut n = s.len().min(buf.len());
    while !s.is_char_boundary(n) {
        n -= 1;
    }
    buf[..n].copy_from_slice(&s.as_bytes()[..n]);
    buf[n..].fill(0);
    n as u32
}

/// Reads the text of `len` bytes from `buf`: `len` is clamped to the buffer, and a frame from a
/// foreign writer that is not UTF-8 yields its longest valid prefix.
pub fn get_str(buf: &[u8], len: u32) -> &str {
    let bytes = &buf[..(len as usize).min(buf.len())];
    match core::str::from_utf8(bytes) {
        Ok(s) => s,
        // `valid_up_to` is a char boundary by definition, so this cannot fail.
        Err(e) => core::str::from_utf8(&bytes[..e.valid_up_to()]).unwrap_or(""),
    }
}

fn vec3(v: &Vec3) -> [f64; 3] {
    [v.x, v.y, v.z]
}

/// The time on `CLOCK_MONOTONIC` in ns: one clock for every process of the machine, so a
/// time stamped by one process and read by another gives a latency.
pub fn now_ns() -> u64 {
    nix::time::clock_gettime(nix::time::ClockId::CLOCK_MONOTONIC)
        .map(|t| t.tv_sec() as u64 * 1_000_000_000 + t.tv_nsec() as u64)
        .unwrap_or(0)
}

/// [`StateHeader::status`]: a state of a running run, to be acted on.
pub const STATUS_RUNNING: u32 = 0;
/// [`StateHeader::status`]: the run is over (the horizon was reached or the state diverged);
/// the slice repeats the last state and nobody acts on it. The tick is the one after the last
/// tick run, whose controls the plant all held.
pub const STATUS_STOPPED: u32 = 1;
/// [`StateHeader::status`]: the run was cut off (the plant was asked to stop, or failed) in
/// the middle of the tick before: its controls may never all come.
pub const STATUS_ABORTED: u32 = 2;

/// The header of State(k); the N agents' positions follow it (on iceoryx2: the user header of
/// the `state` sample, whose payload is the slice of N `hmas_AgentState`, three `f64`s each).
///
/// Mode(k) rides in the header: the plant publishes State(k) only once it holds Mode(k), so
/// an agent wakes once per tick, for the state, rather than twice. The plant's figures of the
/// previous tick ride along too, for the recorder's `/hmas/latency` channel.
///
/// Wire name `hmas_StateHeader`. Layout (size 88, align 8):
///
/// | offset | size | field | type |
/// | --- | --- | --- | --- |
/// | 0 | 8 | `tick` | `u64` |
/// | 8 | 8 | `t` | `f64` |
/// | 16 | 4 | `formation` | `u32` |
/// | 20 | 4 | `coupling` | `u32` |
/// | 24 | 4 | `status` | `u32` ([`STATUS_RUNNING`], [`STATUS_STOPPED`], [`STATUS_ABORTED`]) |
/// | 28 | 4 | `missed` | `u32` |
/// | 32 | 4 | `rejected` | `u32` |
/// | 36 | 4 | `_pad` | `u32` (zero) |
/// | 40 | 8 | `loop_ns` | `u64` |
/// | 48 | 8 | `published_ns` | `u64` |
/// | 56 | 32 | `scenario_hash` | `u8[32]` |
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
#[repr(C)]
pub struct StateHeader {
    /// The tick k of this state.
    pub tick: u64,
    /// The simulated time `t_k = k · dt`, in seconds (bit-exact as in the reference simulator).
    pub t: f64,
    /// The index of the formation in force at tick k (0-based, in the model's order: names sorted, as `hmas_model::Model` holds them).
    pub formation: u32,
    /// The index of the coupling in force at tick k (0-based, in the model's order: names sorted, as `hmas_model::Model` holds them).
    pub coupling: u32,
    /// [`STATUS_RUNNING`], [`STATUS_STOPPED`] or [`STATUS_ABORTED`].
    pub status: u32,
    /// Controls the plant replaced by the agent's previous one so far (real time: missed the
    /// deadline; both modes: rejected).
    pub missed: u32,
    /// Controls the plant rejected so far: not finite, for another tick, or from an agent
    /// index ≥ N.
    pub rejected: u32,
    /// Padding, always zero.
    pub _pad: u32,
    /// The loop time of tick k − 1 in ns: State(k − 1) published → every Control(k − 1)
    /// held (0 at tick 0).
    pub loop_ns: u64,
    /// When the plant published this state: [`now_ns`] (`CLOCK_MONOTONIC`, one clock for
    /// every process of the machine), for the agents' wake-up latency.
    pub published_ns: u64,
    /// The SHA-256 of the scenario text the run executes; a process started with another
    /// scenario refuses the state.
    pub scenario_hash: [u8; 32],
}

impl StateHeader {
    /// Whether the run is over ([`STATUS_STOPPED`] or [`STATUS_ABORTED`]).
    pub fn stopped(&self) -> bool {
        self.status != STATUS_RUNNING
    }

    /// Whether the run was cut off in the middle of the tick before ([`STATUS_ABORTED`]).
    pub fn aborted(&self) -> bool {
        self.status == STATUS_ABORTED
    }
}

/// One agent's control for one tick, the payload of the `control` service; the wire form of
/// [`hmas_model::sim::AgentControl`].
///
/// Wire name `hmas_Control`. Layout (size 112, align 8):
///
/// | offset | size | field | type |
/// | --- | --- | --- | --- |
/// | 0 | 8 | `tick` | `u64` |
/// | 8 | 4 | `agent` | `u32` |
/// | 12 | 4 | `_pad` | `u32` (zero) |
/// | 16 | 24 | `coupling` | `f64[3]` |
/// | 40 | 24 | `u` | `f64[3]` |
/// | 64 | 24 | `w` | `f64[3]` |
/// | 88 | 8 | `phi_min` | `f64` |
/// | 96 | 8 | `woke_ns` | `u64` |
/// | 104 | 8 | `sent_ns` | `u64` |
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
#[repr(C)]
pub struct Control {
    /// The tick k whose state the control was computed from.
    pub tick: u64,
    /// The agent index i (0-based).
    pub agent: u32,
    /// Padding, always zero.
    pub _pad: u32,
    /// The coupling term `Σ_j J_ij (x_j − x_i)` ([`AgentControl::coupling`]).
    pub coupling: [f64; 3],
    /// The formation law `u_i^q` ([`AgentControl::u`]).
    pub u: [f64; 3],
    /// The obstacle-avoiding function `w_i` ([`AgentControl::w`]).
    pub w: [f64; 3],
    /// The least φ_ij this agent met, `+∞` with no neighbour ([`AgentControl::phi_min`]).
    pub phi_min: f64,
    /// When the agent had State(k) in hand ([`now_ns`]); 0 when not measured.
    pub woke_ns: u64,
    /// When the agent sent this control ([`now_ns`]); 0 when not measured.
    pub sent_ns: u64,
}

impl Control {
    /// The frame of agent `agent`'s control `c` for tick `tick`.
    pub fn new(tick: u64, agent: u32, c: &AgentControl) -> Self {
        Self {
            tick,
            agent,
            _pad: 0,
            coupling: vec3(&c.coupling),
            u: vec3(&c.u),
            w: vec3(&c.w),
            phi_min: c.phi_min,
            woke_ns: 0,
            sent_ns: 0,
        }
    }

    /// The model's form of the control (bit for bit what was sent).
    pub fn agent_control(&self) -> AgentControl {
        let v = |a: [f64; 3]| Vec3::new(a[0], a[1], a[2]);
        AgentControl {
            coupling: v(self.coupling),
            u: v(self.u),
            w: v(self.w),
            phi_min: self.phi_min,
        }
    }
}

/// The mode the coordinator decided, the payload of the `mode` service. Published every tick,
/// so it doubles as the coordinator's heartbeat.
///
/// Wire name `hmas_Mode`. Layout (size 16, align 8):
///
/// | offset | size | field | type |
/// | --- | --- | --- | --- |
/// | 0 | 8 | `effective_tick` | `u64` |
/// | 8 | 4 | `formation` | `u32` |
/// | 12 | 4 | `coupling` | `u32` |
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
#[repr(C)]
pub struct Mode {
    /// The tick from which this mode is in force (a decision on `State(k)` has `k + 1`).
    pub effective_tick: u64,
    /// The formation index (0-based, in the model's order: names sorted, as `hmas_model::Model` holds them); it also fixes the groups.
    pub formation: u32,
    /// The coupling index (0-based, in the model's order: names sorted, as `hmas_model::Model` holds them).
    pub coupling: u32,
}

/// [`Outcome`] on the wire: `0` taken, `1` refused, `2` deferred, `3` noted.
pub fn outcome_code(o: Outcome) -> u8 {
    match o {
        Outcome::Taken => 0,
        Outcome::Refused => 1,
        Outcome::Deferred => 2,
        Outcome::Noted => 3,
    }
}

/// The [`Outcome`] of a wire code ([`outcome_code`]); `None` for an unknown code.
pub fn outcome_from_code(c: u8) -> Option<Outcome> {
    Some(match c {
        0 => Outcome::Taken,
        1 => Outcome::Refused,
        2 => Outcome::Deferred,
        3 => Outcome::Noted,
        _ => return None,
    })
}

/// [`Cause`] on the wire: `0` time, `1` guard, `2` external, `3` fault.
pub fn cause_code(c: Cause) -> u8 {
    match c {
        Cause::Time => 0,
        Cause::Guard => 1,
        Cause::External => 2,
        Cause::Fault => 3,
    }
}

/// The [`Cause`] of a wire code ([`cause_code`]); `None` for an unknown code.
pub fn cause_from_code(c: u8) -> Option<Cause> {
    Some(match c {
        0 => Cause::Time,
        1 => Cause::Guard,
        2 => Cause::External,
        3 => Cause::Fault,
        _ => return None,
    })
}

/// What the automaton did with one event, and why: the payload of the `events` service (the
/// wire form of `hmas_model::automaton::EventRecord`).
///
/// Wire name `hmas_EventFrame`. Layout (size 424, align 8):
///
/// | offset | size | field | type |
/// | --- | --- | --- | --- |
/// | 0 | 8 | `tick` | `u64` |
/// | 8 | 8 | `t` | `f64` |
/// | 16 | 4 | `label_len` | `u32` |
/// | 20 | 4 | `from_len` | `u32` |
/// | 24 | 4 | `to_len` | `u32` |
/// | 28 | 4 | `reason_len` | `u32` |
/// | 32 | 1 | `outcome` | `u8` ([`outcome_code`]) |
/// | 33 | 1 | `cause` | `u8` ([`cause_code`]) |
/// | 34 | 6 | `_pad` | `u8[6]` (zero) |
/// | 40 | 64 | `label` | `u8[64]` UTF-8 |
/// | 104 | 64 | `from` | `u8[64]` UTF-8 |
/// | 168 | 64 | `to` | `u8[64]` UTF-8 |
/// | 232 | 192 | `reason` | `u8[192]` UTF-8 |
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
#[repr(C)]
pub struct EventFrame {
    /// The tick whose state the decision was made on (a taken switch is in force at tick + 1).
    pub tick: u64,
    /// `tick · dt`, in seconds.
    pub t: f64,
    /// Bytes used in `label`.
    pub label_len: u32,
    /// Bytes used in `from`.
    pub from_len: u32,
    /// Bytes used in `to`.
    pub to_len: u32,
    /// Bytes used in `reason`.
    pub reason_len: u32,
    /// What happened ([`outcome_code`]).
    pub outcome: u8,
    /// Where the event came from ([`cause_code`]).
    pub cause: u8,
    /// Padding, always zero.
    pub _pad: [u8; 6],
    /// The event label, UTF-8.
    pub label: [u8; LABEL_CAP],
    /// The formation the event was raised in, UTF-8.
    pub from: [u8; NAME_CAP],
    /// The formation it leads to (empty when refused), UTF-8.
    pub to: [u8; NAME_CAP],
    /// Why, in words, UTF-8.
    pub reason: [u8; REASON_CAP],
}

impl Default for EventFrame {
    fn default() -> Self {
        Self {
            tick: 0,
            t: 0.0,
            label_len: 0,
            from_len: 0,
            to_len: 0,
            reason_len: 0,
            outcome: 0,
            cause: 0,
            _pad: [0; 6],
            label: [0; LABEL_CAP],
            from: [0; NAME_CAP],
            to: [0; NAME_CAP],
            reason: [0; REASON_CAP],
        }
    }
}

impl EventFrame {
    /// The frame of one event; texts longer than their fields are truncated (at a character
    /// boundary).
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        tick: u64,
        t: f64,
        label: &str,
        from: &str,
        to: &str,
        cause: Cause,
        outcome: Outcome,
        reason: &str,
    ) -> Self {
        let mut f = Self {
            tick,
            t,
            outcome: outcome_code(outcome),
            cause: cause_code(cause),
            ..Self::default()
        };
        f.label_len = put_str(&mut f.label, label);
        f.from_len = put_str(&mut f.from, from);
        f.to_len = put_str(&mut f.to, to);
        f.reason_len = put_str(&mut f.reason, reason);
        f
    }

    /// The frame of a fault noted at `tick` (cause fault, outcome noted; RELIABILITY.md):
    /// `action` (stop, hold, resume, restart) as its label, the sentence `what` as its reason.
    pub fn fault(tick: u64, action: &str, what: &str) -> Self {
        Self::new(
            tick,
            0.0,
            action,
            "",
            "",
            Cause::Fault,
            Outcome::Noted,
            what,
        )
    }

    /// The frame of what the automaton did, `r`.
    pub fn of(r: &EventRecord) -> Self {
        Self::new(
            r.tick, r.t, &r.event, &r.from, &r.to, r.cause, r.outcome, &r.reason,
        )
    }

    /// The event label.
    pub fn label(&self) -> &str {
        get_str(&self.label, self.label_len)
    }

    /// The formation the event was raised in.
    pub fn from(&self) -> &str {
        get_str(&self.from, self.from_len)
    }

    /// The formation it leads to.
    pub fn to(&self) -> &str {
        get_str(&self.to, self.to_len)
    }

    /// Why, in words.
    pub fn reason(&self) -> &str {
        get_str(&self.reason, self.reason_len)
    }

    /// The outcome, `None` for an unknown code.
    pub fn outcome(&self) -> Option<Outcome> {
        outcome_from_code(self.outcome)
    }

    /// The cause, `None` for an unknown code.
    pub fn cause(&self) -> Option<Cause> {
        cause_from_code(self.cause)
    }
}

/// A request to raise an event from outside: the request of the `trigger` service.
///
/// Wire name `hmas_TriggerRequest`. Layout (size 68, align 4):
///
/// | offset | size | field | type |
/// | --- | --- | --- | --- |
/// | 0 | 64 | `label` | `u8[64]` UTF-8 |
/// | 64 | 4 | `len` | `u32` |
#[derive(Clone, Copy, Debug, PartialEq, Eq, Pod, Zeroable)]
#[repr(C)]
pub struct TriggerRequest {
    /// The event label, UTF-8.
    pub label: [u8; LABEL_CAP],
    /// Bytes used in `label`.
    pub len: u32,
}

impl TriggerRequest {
    /// A request for the event `label` (truncated to [`LABEL_CAP`] bytes).
    pub fn new(label: &str) -> Self {
        let mut r = Self {
            label: [0; LABEL_CAP],
            len: 0,
        };
        r.len = put_str(&mut r.label, label);
        r
    }

    /// The event label.
    pub fn label(&self) -> &str {
        get_str(&self.label, self.len)
    }
}

/// The coordinator's answer to a [`TriggerRequest`]: the response of the `trigger` service.
///
/// Wire name `hmas_TriggerReply`. Layout (size 208, align 8):
///
/// | offset | size | field | type |
/// | --- | --- | --- | --- |
/// | 0 | 8 | `tick` | `u64` |
/// | 8 | 4 | `len` | `u32` |
/// | 12 | 1 | `outcome` | `u8` ([`outcome_code`]) |
/// | 13 | 3 | `_pad` | `u8[3]` (zero) |
/// | 16 | 192 | `reason` | `u8[192]` UTF-8 |
#[derive(Clone, Copy, Debug, PartialEq, Eq, Pod, Zeroable)]
#[repr(C)]
pub struct TriggerReply {
    /// The tick whose state the event was decided on.
    pub tick: u64,
    /// Bytes used in `reason`.
    pub len: u32,
    /// Taken, refused or deferred ([`outcome_code`]).
    pub outcome: u8,
    /// Padding, always zero.
    pub _pad: [u8; 3],
    /// Why, in words, UTF-8.
    pub reason: [u8; REASON_CAP],
}

impl TriggerReply {
    /// The reply `outcome` on tick `tick`, with `reason` (truncated to [`REASON_CAP`] bytes).
    pub fn new(tick: u64, outcome: Outcome, reason: &str) -> Self {
        let mut r = Self {
            tick,
            len: 0,
            outcome: outcome_code(outcome),
            _pad: [0; 3],
            reason: [0; REASON_CAP],
        };
        r.len = put_str(&mut r.reason, reason);
        r
    }

    /// The outcome, `None` for an unknown code.
    pub fn outcome(&self) -> Option<Outcome> {
        outcome_from_code(self.outcome)
    }

    /// Why, in words.
    pub fn reason(&self) -> &str {
        get_str(&self.reason, self.len)
    }
}

/// The layout of every frame, checked when the crate compiles.
const _: () = {
    use core::mem::{align_of, offset_of, size_of};
    assert!(size_of::<StateHeader>() == 88 && align_of::<StateHeader>() == 8);
    assert!(offset_of!(StateHeader, tick) == 0);
    assert!(offset_of!(StateHeader, t) == 8);
    assert!(offset_of!(StateHeader, formation) == 16);
    assert!(offset_of!(StateHeader, coupling) == 20);
    assert!(offset_of!(StateHeader, status) == 24);
    assert!(offset_of!(StateHeader, missed) == 28);
    assert!(offset_of!(StateHeader, rejected) == 32);
    assert!(offset_of!(StateHeader, _pad) == 36);
    assert!(offset_of!(StateHeader, loop_ns) == 40);
    assert!(offset_of!(StateHeader, published_ns) == 48);
    assert!(offset_of!(StateHeader, scenario_hash) == 56);
    assert!(size_of::<Control>() == 112 && align_of::<Control>() == 8);
    assert!(offset_of!(Control, tick) == 0);
    assert!(offset_of!(Control, agent) == 8);
    assert!(offset_of!(Control, _pad) == 12);
    assert!(offset_of!(Control, coupling) == 16);
    assert!(offset_of!(Control, u) == 40);
    assert!(offset_of!(Control, w) == 64);
    assert!(offset_of!(Control, phi_min) == 88);
    assert!(offset_of!(Control, woke_ns) == 96);
    assert!(offset_of!(Control, sent_ns) == 104);
    assert!(size_of::<Mode>() == 16 && align_of::<Mode>() == 8);
    assert!(offset_of!(Mode, effective_tick) == 0);
    assert!(offset_of!(Mode, formation) == 8);
    assert!(offset_of!(Mode, coupling) == 12);
    assert!(size_of::<EventFrame>() == 424 && align_of::<EventFrame>() == 8);
    assert!(offset_of!(EventFrame, tick) == 0);
    assert!(offset_of!(EventFrame, t) == 8);
    assert!(offset_of!(EventFrame, label_len) == 16);
    assert!(offset_of!(EventFrame, from_len) == 20);
    assert!(offset_of!(EventFrame, to_len) == 24);
    assert!(offset_of!(EventFrame, reason_len) == 28);
    assert!(offset_of!(EventFrame, outcome) == 32);
    assert!(offset_of!(EventFrame, cause) == 33);
    assert!(offset_of!(EventFrame, _pad) == 34);
    assert!(offset_of!(EventFrame, label) == 40);
    assert!(offset_of!(EventFrame, from) == 104);
    assert!(offset_of!(EventFrame, to) == 168);
    assert!(offset_of!(EventFrame, reason) == 232);
    assert!(size_of::<TriggerRequest>() == 68 && align_of::<TriggerRequest>() == 4);
    assert!(offset_of!(TriggerRequest, label) == 0);
    assert!(offset_of!(TriggerRequest, len) == 64);
    assert!(size_of::<TriggerReply>() == 208 && align_of::<TriggerReply>() == 8);
    assert!(offset_of!(TriggerReply, tick) == 0);
    assert!(offset_of!(TriggerReply, len) == 8);
    assert!(offset_of!(TriggerReply, outcome) == 12);
    assert!(offset_of!(TriggerReply, _pad) == 13);
    assert!(offset_of!(TriggerReply, reason) == 16);
};

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_sums_have_no_hidden_padding() {
        use core::mem::size_of;
        // Sum of the field sizes equals the size: nothing is implicit.
        assert_eq!(8 + 4 + 4 + 3 * 24 + 8 + 8 + 8, size_of::<Control>());
        assert_eq!(
            8 + 8 + 4 * 4 + 1 + 1 + 6 + 64 * 3 + 192,
            size_of::<EventFrame>()
        );
        assert_eq!(8 + 4 + 1 + 3 + 192, size_of::<TriggerReply>());
        assert_eq!(8 + 8 + 4 * 6 + 8 + 8 + 32, size_of::<StateHeader>());
        assert_eq!(64 + 4, size_of::<TriggerRequest>());
    }

    #[test]
    fn text_truncates_on_char_boundaries() {
        let mut buf = [0u8; 4];
        assert_eq!(put_str(&mut buf, "ab"), 2);
        assert_eq!(get_str(&buf, 2), "ab");
        // "é" is two bytes: "abcé" is 5 bytes, the 4-byte prefix would split it.
        assert_eq!(put_str(&mut buf, "abcé"), 3);
        assert_eq!(get_str(&buf, 3), "abc");
        // The length is authoritative, clamped to the buffer (the zero fill is text then).
        assert_eq!(get_str(&buf, 99), "abc\0");
        assert_eq!(get_str(&[b'a', 0xff, b'b'], 3), "a");
    }

    #[test]
    fn frames_round_trip() {
        let c = AgentControl {
            coupling: Vec3::new(1.0, -2.0, 3.5),
            u: Vec3::new(0.1, 0.2, 0.3),
            w: Vec3::new(-0.0, f64::MIN_POSITIVE, 7.0),
            phi_min: f64::INFINITY,
        };
        let f = Control::new(7, 3, &c);
        assert_eq!(f.agent_control(), c);
        let e = EventFrame::new(
            4,
            0.4,
            "split",
            "square",
            "",
            Cause::External,
            Outcome::Refused,
            "no edge",
        );
        assert_eq!(
            (e.label(), e.from(), e.to(), e.reason()),
            ("split", "square", "", "no edge")
        );
        assert_eq!(e.outcome(), Some(Outcome::Refused));
        assert_eq!(e.cause(), Some(Cause::External));
        assert_eq!(TriggerRequest::new("form").label(), "form");
        let r = TriggerReply::new(9, Outcome::Deferred, "dwell");
        assert_eq!(
            (r.outcome(), r.reason()),
            (Some(Outcome::Deferred), "dwell")
        );
        for o in [
            Outcome::Taken,
            Outcome::Refused,
            Outcome::Deferred,
            Outcome::Noted,
        ] {
            assert_eq!(outcome_from_code(outcome_code(o)), Some(o));
        }
        for c in [Cause::Time, Cause::Guard, Cause::External, Cause::Fault] {
            assert_eq!(cause_from_code(cause_code(c)), Some(c));
        }
    }
}
