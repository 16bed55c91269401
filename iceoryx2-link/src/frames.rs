//! The messages on iceoryx2. Each message of the tick protocol ([`hmas_runtime::msg`]) travels
//! in place inside a wire type of the same size and alignment that gives it its iceoryx2 type
//! name (`#[type_name("hmas_…")]`), so that a client in another language (iceoryx2's Python
//! bindings with `ctypes`) can open the services and mirror the layout documented on the
//! message; the positions travel as a slice of [`AgentState`]. Only this crate knows of these
//! types: the tasks see the messages.
//!
//! A `ctypes` mirror of, for example, [`Control`](hmas_runtime::msg::Control):
//!
//! ```text
//! class Control(ctypes.Structure):
//!     _fields_ = [("tick", ctypes.c_uint64), ("agent", ctypes.c_uint32),
//!                 ("_pad", ctypes.c_uint32), ("coupling", ctypes.c_double * 3),
//!                 ("u", ctypes.c_double * 3), ("w", ctypes.c_double * 3),
//!                 ("phi_min", ctypes.c_double), ("woke_ns", ctypes.c_uint64),
//!                 ("sent_ns", ctypes.c_uint64)]
//!     @staticmethod
//!     def type_name(): return "hmas_Control"
//! ```

use bytemuck::{Pod, Zeroable};
use hmas_model::Vec3;
use hmas_runtime::msg::{Control, EventFrame, Mode, StateHeader, TriggerReply, TriggerRequest};
use iceoryx2::prelude::ZeroCopySend;

fn vec3(v: &Vec3) -> [f64; 3] {
    [v.x, v.y, v.z]
}

/// One agent's state, an element of the `state` service's slice payload (agent `i` at index
/// `i`, 0-based).
///
/// Type name `hmas_AgentState`. Layout (size 24, align 8):
///
/// | offset | size | field | type |
/// | --- | --- | --- | --- |
/// | 0 | 24 | `x` | `f64[3]` |
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend, Pod, Zeroable)]
#[type_name("hmas_AgentState")]
#[repr(C)]
pub struct AgentState {
    /// The position `x_i` (x, y, z).
    pub x: [f64; 3],
}

impl AgentState {
    /// The state of an agent at `x`.
    pub fn new(x: &Vec3) -> Self {
        Self { x: vec3(x) }
    }

    /// The position as a vector.
    pub fn position(&self) -> Vec3 {
        Vec3::new(self.x[0], self.x[1], self.x[2])
    }
}

/// The agents' states as the model's vectors, in place: zero-copy on a received sample (an
/// [`AgentState`] and a [`Vec3`] are both three `f64`s, `repr(C)`).
pub fn positions(states: &[AgentState]) -> &[Vec3] {
    bytemuck::cast_slice(states)
}

/// [`positions`], writable: the plant integrates straight into a loaned sample.
pub fn positions_mut(states: &mut [AgentState]) -> &mut [Vec3] {
    bytemuck::cast_slice_mut(states)
}

/// One agent's part of a `record` sample (agent `i` at index `i`): its position in State(k)
/// and the control the plant saw from it for tick k − 1 (the first one that came for that
/// tick; an older one when none came in time, in real time; zeros at State(0)).
///
/// Type name `hmas_AgentRecord`. Layout (size 136, align 8):
///
/// | offset | size | field | type |
/// | --- | --- | --- | --- |
/// | 0 | 24 | `x` | [`AgentState`] |
/// | 24 | 112 | `control` | [`ControlWire`] |
#[derive(Clone, Copy, Debug, Default, ZeroCopySend)]
#[type_name("hmas_AgentRecord")]
#[repr(C)]
pub struct AgentRecord {
    /// The agent's position.
    pub x: AgentState,
    /// Its control of the tick before.
    pub control: ControlWire,
}

const _: () = assert!(
    core::mem::size_of::<AgentRecord>() == 136 && core::mem::align_of::<AgentRecord>() == 8
);

/// A wire type: the message `$msg` as `$word`s (its alignment), under the type name `$name`.
macro_rules! wire {
    ($wire:ident, $msg:ty, $word:ty, $name:literal) => {
        #[doc = concat!("[`", stringify!($msg), "`] on iceoryx2, type name `", $name, "`.")]
        #[derive(Clone, Copy, Debug, ZeroCopySend)]
        #[type_name($name)]
        #[repr(C)]
        pub struct $wire {
            words: [$word; core::mem::size_of::<$msg>() / core::mem::size_of::<$word>()],
        }

        impl $wire {
            /// The wire form of `m`: its bytes.
            pub fn new(m: &$msg) -> Self {
                Self {
                    words: bytemuck::cast(*m),
                }
            }

            /// The message, in place.
            pub fn get(&self) -> &$msg {
                bytemuck::cast_ref(&self.words)
            }

            /// The message, in place, writable.
            pub fn get_mut(&mut self) -> &mut $msg {
                bytemuck::cast_mut(&mut self.words)
            }
        }

        impl Default for $wire {
            fn default() -> Self {
                Self {
                    words: Zeroable::zeroed(),
                }
            }
        }

        const _: () = assert!(
            core::mem::size_of::<$wire>() == core::mem::size_of::<$msg>()
                && core::mem::align_of::<$wire>() == core::mem::align_of::<$msg>()
        );
    };
}

wire!(StateHeaderWire, StateHeader, u64, "hmas_StateHeader");
wire!(ControlWire, Control, u64, "hmas_Control");
wire!(ModeWire, Mode, u64, "hmas_Mode");
wire!(EventWire, EventFrame, u64, "hmas_EventFrame");
wire!(
    TriggerRequestWire,
    TriggerRequest,
    u32,
    "hmas_TriggerRequest"
);
wire!(TriggerReplyWire, TriggerReply, u64, "hmas_TriggerReply");

const _: () =
    assert!(core::mem::size_of::<AgentState>() == 24 && core::mem::align_of::<AgentState>() == 8);

#[cfg(test)]
mod tests {
    use super::*;

    /// The type names a foreign client must use; changing one breaks every client.
    #[test]
    #[allow(unsafe_code)]
    fn type_names() {
        // SAFETY: `type_name` is only unsafe to implement, calling it has no precondition.
        let names = unsafe {
            [
                AgentState::type_name(),
                StateHeaderWire::type_name(),
                ControlWire::type_name(),
                ModeWire::type_name(),
                EventWire::type_name(),
                TriggerRequestWire::type_name(),
                TriggerReplyWire::type_name(),
                AgentRecord::type_name(),
            ]
        };
        assert_eq!(
            names,
            [
                "hmas_AgentState",
                "hmas_StateHeader",
                "hmas_Control",
                "hmas_Mode",
                "hmas_EventFrame",
                "hmas_TriggerRequest",
                "hmas_TriggerReply",
                "hmas_AgentRecord",
            ]
        );
    }

    #[test]
    fn a_message_reads_back_from_its_wire_form() {
        let r = TriggerRequest::new("transform1");
        assert_eq!(TriggerRequestWire::new(&r).get(), &r);
        let c = Control {
            tick: 7,
            ..Control::default()
        };
        let w = ControlWire::new(&c);
        assert_eq!(w.get().tick, 7);
    }
}
