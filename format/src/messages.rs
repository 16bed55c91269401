//! The bodies of the deterministic channels: the model's values as the protobuf messages of
//! `proto/hmas.proto`. The per-tick messages — state and metrics, most of a recording's bytes
//! and of its encoding time — are written by hand into the message buffer: prost's generic
//! path needs the message built first and computes every nested length twice, and it cost a
//! third of the run's own time (BENCHMARKS.md). The tests hold the bytes to prost's encoding
//! of the same message.

use crate::proto;
use hmas_model::automaton::EventRecord;
use hmas_model::metrics::TickMetrics;
use hmas_model::sim::AgentControl;
use hmas_model::{Model, Vec3};
use prost::encoding::encoded_len_varint;

/// One tick as `hmas.State` sees it.
pub struct State<'a> {
    /// The tick.
    pub tick: u64,
    /// Its simulated time.
    pub t: f64,
    /// Index of the formation in force.
    pub formation: usize,
    /// Index of the coupling matrix in force.
    pub coupling: usize,
    /// The agents' positions.
    pub x: &'a [Vec3],
    /// Their controls of this tick (none on a run's final state).
    pub controls: &'a [AgentControl],
}

/// A field key: its number and wire type (0 varint, 1 fixed 64-bit, 2 length-delimited).
const fn key(field: u8, wire: u8) -> u8 {
    field << 3 | wire
}

/// Appends `s`, a state of `model`, as `hmas.State` to `buf`: ids from 1, then each agent's
/// position and its control's three terms as the plant sums them — `u` the formation law (7),
/// `w` the obstacle term, `coupling` the coupling term — and `phi_min`, absent when infinite
/// (no neighbour). So a Control frame can be rebuilt from a recording exactly. An agent
/// without a control (the final state) shows zeros and no `phi_min`. Fields equal to their
/// default are left out, as proto3 (and prost) does.
pub fn state(model: &Model, s: &State, buf: &mut Vec<u8>) {
    uint(buf, key(1, 0), s.tick);
    double(buf, key(2, 1), s.t);
    text(buf, key(3, 2), &model.formations[s.formation].name);
    text(buf, key(4, 2), &model.coupling.matrices[s.coupling].name);
    let dim = model.dim;
    let none = AgentControl::default();
    buf.reserve(s.x.len() * AGENT_MAX);
    for (i, x) in s.x.iter().enumerate() {
        let c = s.controls.get(i).unwrap_or(&none);
        let (id, vectors) = (i as u64 + 1, [x, &c.u, &c.w, &c.coupling]);
        let phi_min = (c.phi_min != f64::INFINITY).then_some(c.phi_min);
        match (u8::try_from(id), dim) {
            (Ok(id @ 0..0x80), 2) => small_agent::<2>(buf, id, vectors, phi_min),
            (Ok(id @ 0..0x80), 3) => small_agent::<3>(buf, id, vectors, phi_min),
            _ => agent(buf, id, vectors, phi_min, dim),
        }
    }
}

/// [`agent`] for an id below 128 (a varint of one byte) in `D` dimensions, the usual case:
/// every offset is a constant, so it compiles to stores with no bounds checks and no loop,
/// made in place in `buf` rather than in an array copied out afterwards. The state of
/// paper-fig3 went from 25.8 to 15.1 M instructions (callgrind, BENCHMARKS.md).
fn small_agent<const D: usize>(
    buf: &mut Vec<u8>,
    id: u8,
    vectors: [&Vec3; VECTORS],
    phi_min: Option<f64>,
) {
    let len = 4 + VECTORS * (2 + 8 * D) + if phi_min.is_some() { 9 } else { 0 };
    let start = buf.len();
    buf.resize(start + len, 0);
    let a = &mut buf[start..start + len];
    a[0] = key(5, 2);
    a[1] = (len - 2) as u8;
    a[2] = key(1, 0);
    a[3] = id;
    for (f, v) in vectors.iter().enumerate() {
        let at = 4 + f * (2 + 8 * D);
        a[at] = key(2 + f as u8, 2);
        a[at + 1] = (8 * D) as u8;
        for (k, c) in v.as_slice()[..D].iter().enumerate() {
            a[at + 2 + 8 * k..at + 10 + 8 * k].copy_from_slice(&c.to_le_bytes());
        }
    }
    if let Some(p) = phi_min {
        let at = 4 + VECTORS * (2 + 8 * D);
        a[at] = key(6, 1);
        a[at + 1..at + 9].copy_from_slice(&p.to_le_bytes());
    }
}

/// The vectors of an agent, fields 2 to 5 in order: `x`, `u`, `w`, `coupling`.
const VECTORS: usize = 4;

/// The most bytes one agent of a state takes: key and length, id (to 2^32), four vectors of
/// three doubles with their keys and lengths, `phi_min` with its key.
const AGENT_MAX: usize = 2 + 6 + VECTORS * (2 + 24) + 9;

/// Appends one agent of a state (field 5: `id`, then `x`, `u`, `w`, `coupling` packed and
/// `phi_min`), built in a small array and appended at once.
fn agent(buf: &mut Vec<u8>, id: u64, vectors: [&Vec3; VECTORS], phi_min: Option<f64>, dim: usize) {
    let mut a = [0u8; AGENT_MAX];
    let phi_len = if phi_min.is_some() { 9 } else { 0 };
    let body = 1 + encoded_len_varint(id) + VECTORS * (2 + 8 * dim) + phi_len;
    a[0] = key(5, 2);
    a[1] = body as u8;
    a[2] = key(1, 0);
    let mut n = 3 + put_varint(&mut a[3..], id);
    for (field, v) in (2u8..).zip(vectors) {
        a[n] = key(field, 2);
        a[n + 1] = 8 * dim as u8;
        n += 2;
        for c in &v.as_slice()[..dim] {
            a[n..n + 8].copy_from_slice(&c.to_le_bytes());
            n += 8;
        }
    }
    if let Some(p) = phi_min {
        a[n] = key(6, 1);
        a[n + 1..n + 9].copy_from_slice(&p.to_le_bytes());
        n += 9;
    }
    // A copy of the whole array is a few vector moves; one of `n` bytes, a call to memmove.
    buf.extend_from_slice(&a);
    buf.truncate(buf.len() - (AGENT_MAX - n));
}

/// Writes `v` as a varint at the start of `out`; returns its length.
fn put_varint(out: &mut [u8], mut v: u64) -> usize {
    let mut n = 0;
    while v >= 0x80 {
        out[n] = v as u8 | 0x80;
        v >>= 7;
        n += 1;
    }
    out[n] = v as u8;
    n + 1
}

/// A base-128 varint (the values here are mostly below 128: one byte).
fn varint(buf: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        buf.push(v as u8 | 0x80);
        v >>= 7;
    }
    buf.push(v as u8);
}

/// A varint field, left out when 0.
fn uint(buf: &mut Vec<u8>, key: u8, v: u64) {
    if v != 0 {
        buf.push(key);
        varint(buf, v);
    }
}

/// A double field, left out when 0 (±0: proto3 does not tell them apart).
fn double(buf: &mut Vec<u8>, key: u8, v: f64) {
    if v != 0.0 {
        buf.push(key);
        buf.extend_from_slice(&v.to_le_bytes());
    }
}

/// A string field, left out when empty.
fn text(buf: &mut Vec<u8>, key: u8, s: &str) {
    if !s.is_empty() {
        buf.push(key);
        varint(buf, s.len() as u64);
        buf.extend_from_slice(s.as_bytes());
    }
}

/// Appends tick `tick` at `t` with metrics `m` as `hmas.Metrics` to `buf`: figures that are
/// infinite (no obstacle, one agent) are absent.
pub fn metrics(buf: &mut Vec<u8>, tick: u64, t: f64, m: &TickMetrics) {
    buf.reserve(64);
    uint(buf, key(1, 0), tick);
    double(buf, key(2, 1), t);
    double(buf, key(3, 1), m.phi);
    double(buf, key(4, 1), m.e);
    double(buf, key(5, 1), m.e_abs);
    for (field, v) in [(6, m.min_clearance), (7, m.min_separation)] {
        if v.is_finite() {
            buf.push(key(field, 1));
            buf.extend_from_slice(&v.to_le_bytes());
        }
    }
    uint(buf, key(8, 0), m.penetrations.into());
}

/// What the automaton did, as `hmas.Event`.
pub fn event(e: &EventRecord) -> proto::Event {
    proto::Event {
        tick: e.tick,
        t: e.t,
        event: e.event.clone(),
        from: e.from.clone(),
        to: e.to.clone(),
        cause: e.cause.as_str().into(),
        outcome: e.outcome.as_str().into(),
        reason: e.reason.clone(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use prost::Message;

    /// Any f64 at all, the special values often.
    fn any_f64() -> impl Strategy<Value = f64> {
        prop_oneof![
            Just(0.0),
            Just(-0.0),
            Just(f64::NAN),
            Just(f64::INFINITY),
            Just(f64::MIN_POSITIVE / 3.0),
            any::<u64>().prop_map(f64::from_bits),
            -1e3..1e3f64,
        ]
    }

    fn vec3() -> impl Strategy<Value = Vec3> {
        (any_f64(), any_f64(), any_f64()).prop_map(|(a, b, c)| Vec3::new(a, b, c))
    }

    fn model(dim: usize) -> Model {
        let text = std::fs::read_to_string(if dim == 2 {
            "../scenarios/paper-fig1.toml"
        } else {
            "../scenarios/octahedron-box.toml"
        })
        .unwrap();
        Model::load(&text, "scenario").unwrap()
    }

    /// What prost writes for the same state: the bytes [`state`] must equal.
    fn reference(model: &Model, s: &State) -> Vec<u8> {
        let dim = model.dim;
        let none = AgentControl::default();
        let msg = proto::State {
            tick: s.tick,
            t: s.t,
            formation: model.formations[s.formation].name.clone(),
            coupling: model.coupling.matrices[s.coupling].name.clone(),
            agents: s
                .x
                .iter()
                .enumerate()
                .map(|(i, x)| {
                    let c = s.controls.get(i).unwrap_or(&none);
                    proto::Agent {
                        id: i as u32 + 1,
                        x: x.as_slice()[..dim].to_vec(),
                        u: c.u.as_slice()[..dim].to_vec(),
                        w: c.w.as_slice()[..dim].to_vec(),
                        coupling: c.coupling.as_slice()[..dim].to_vec(),
                        phi_min: (c.phi_min != f64::INFINITY).then_some(c.phi_min),
                    }
                })
                .collect(),
        };
        msg.encode_to_vec()
    }

    proptest! {
        /// The hand-written state is byte for byte what prost writes for the same message:
        /// any f64 (NaN, ±0, subnormals), any tick, final states without controls, 2D and 3D.
        #[test]
        fn the_state_body_is_what_prost_writes(
            dim in 2usize..=3,
            tick in prop_oneof![Just(0u64), any::<u64>()],
            t in any_f64(),
            agents in prop::collection::vec(
                (vec3(), vec3(), vec3(), vec3(), prop_oneof![Just(f64::INFINITY), any_f64()]),
                0..130,
            ),
            with_controls in any::<bool>(),
        ) {
            let m = model(dim);
            let x: Vec<Vec3> = agents.iter().map(|a| a.0).collect();
            let controls: Vec<AgentControl> = agents
                .iter()
                .map(|&(_, coupling, u, w, phi_min)| AgentControl { coupling, u, w, phi_min })
                .collect();
            let s = State {
                tick,
                t,
                formation: tick as usize % m.formations.len(),
                coupling: tick as usize % m.coupling.matrices.len(),
                x: &x,
                controls: if with_controls { &controls } else { &[] },
            };
            let mut buf = vec![7u8];
            state(&m, &s, &mut buf);
            prop_assert_eq!(&buf[1..], &reference(&m, &s)[..]);
        }
    }

    /// What prost writes for the same metrics: the bytes [`metrics`] must equal.
    fn metrics_reference(tick: u64, t: f64, m: &TickMetrics) -> Vec<u8> {
        let finite = |v: f64| v.is_finite().then_some(v);
        proto::Metrics {
            tick,
            t,
            phi: m.phi,
            e: m.e,
            e_abs: m.e_abs,
            min_clearance: finite(m.min_clearance),
            min_separation: finite(m.min_separation),
            penetrations: m.penetrations,
        }
        .encode_to_vec()
    }

    proptest! {
        /// The hand-written metrics are byte for byte what prost writes: any f64, an absent
        /// clearance or separation (infinite), a present 0.
        #[test]
        fn the_metrics_body_is_what_prost_writes(
            tick in prop_oneof![Just(0u64), any::<u64>()],
            v in prop::collection::vec(prop_oneof![any_f64(), Just(f64::INFINITY)], 6),
            penetrations in prop_oneof![Just(0u32), any::<u32>()],
        ) {
            let m = TickMetrics {
                phi: v[1],
                e: v[2],
                e_abs: v[3],
                min_clearance: v[4],
                min_separation: v[5],
                penetrations,
            };
            let mut buf = vec![7u8];
            metrics(&mut buf, tick, v[0], &m);
            prop_assert_eq!(&buf[1..], &metrics_reference(tick, v[0], &m)[..]);
        }
    }

    #[test]
    fn infinite_metrics_are_absent_not_sentinels() {
        let m = TickMetrics {
            phi: 1.0,
            e: -0.5,
            e_abs: 0.5,
            min_clearance: f64::INFINITY,
            min_separation: 0.25,
            penetrations: 2,
        };
        let mut buf = Vec::new();
        metrics(&mut buf, 7, 0.007, &m);
        let back = proto::Metrics::decode(&buf[..]).unwrap();
        assert_eq!(back.min_clearance, None);
        assert_eq!(back.min_separation, Some(0.25));
        assert_eq!(back.penetrations, 2);
    }
}
