//! The hand-written bodies against serde_json's rendering of the same messages.

use super::*;
use crate::read::MetricsMsg;
use proptest::prelude::*;
use serde::Serialize;

/// `hmas.State` as a serde type: what the hand-written body must equal byte for byte.
#[derive(Serialize)]
struct StateRef {
    tick: u64,
    t: f64,
    formation: String,
    coupling: String,
    agents: Vec<AgentRef>,
}

#[derive(Serialize)]
struct AgentRef {
    id: usize,
    x: Vec<f64>,
    u: Vec<f64>,
    w: Vec<f64>,
}

/// Any f64 at all, the special values often.
fn any_f64() -> impl Strategy<Value = f64> {
    prop_oneof![
        Just(0.0),
        Just(-0.0),
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(f64::NEG_INFINITY),
        Just(f64::MIN_POSITIVE / 3.0),
        Just(f64::MAX),
        any::<u64>().prop_map(f64::from_bits),
        -1e3..1e3f64,
    ]
}

fn vec3() -> impl Strategy<Value = Vec3> {
    (any_f64(), any_f64(), any_f64()).prop_map(|(a, b, c)| Vec3::new(a, b, c))
}

fn control() -> impl Strategy<Value = AgentControl> {
    (vec3(), vec3(), vec3()).prop_map(|(coupling, u, w)| AgentControl {
        coupling,
        u,
        w,
        phi_min: 0.0,
    })
}

fn names(formation: &str, coupling: &str, dim: usize) -> Names {
    let quote = |s: &str| serde_json::to_string(s).unwrap();
    Names {
        formations: vec![quote(formation)],
        couplings: vec![quote(coupling)],
        dim,
    }
}

proptest! {
    #[test]
    fn state_is_what_serde_writes(
        tick in any::<u64>(),
        t in any_f64(),
        formation in ".{0,12}",
        coupling in "[\"\\\\\u{1}a-z]{0,8}",
        dim in 2usize..=3,
        x in prop::collection::vec(vec3(), 0..5),
        controls in prop::collection::vec(control(), 0..5),
    ) {
        let mut buf = Vec::new();
        let s = State { tick, t, formation: 0, coupling: 0, x: &x, controls: &controls };
        state(&mut buf, &names(&formation, &coupling, dim), &s);
        let none = AgentControl::default();
        let part = |v: Vec3| v.as_slice()[..dim].to_vec();
        let reference = StateRef {
            tick,
            t,
            formation,
            coupling,
            agents: x.iter().enumerate().map(|(i, x)| {
                let c = controls.get(i).unwrap_or(&none);
                AgentRef { id: i + 1, x: part(*x), u: part(c.coupling + c.u), w: part(c.w) }
            }).collect(),
        };
        prop_assert_eq!(String::from_utf8(buf).unwrap(), serde_json::to_string(&reference).unwrap());
    }

    #[test]
    fn metrics_are_what_serde_writes(
        tick in any::<u64>(),
        t in any_f64(),
        (phi, e, e_abs) in (any_f64(), any_f64(), any_f64()),
        (min_clearance, min_separation) in (any_f64(), any_f64()),
        penetrations in any::<u32>(),
    ) {
        let m = TickMetrics { phi, e, e_abs, min_clearance, min_separation, penetrations };
        let mut buf = Vec::new();
        metrics(&mut buf, tick, t, &m);
        let reference = serde_json::to_string(&MetricsMsg::new(tick, t, &m)).unwrap();
        prop_assert_eq!(String::from_utf8(buf).unwrap(), reference);
    }
}
