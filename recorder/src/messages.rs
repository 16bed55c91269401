//! The JSON bodies of the `hmas.*` channels, borrowed from the tick they describe so that
//! writing one costs no copy of the state.

use hmas_model::sim::AgentControl;
use hmas_model::Vec3;
use serde::ser::SerializeMap;
use serde::{Serialize, Serializer};

/// The first `dim` components of a vector, as a JSON array.
pub struct Components(pub Vec3, pub usize);

impl Serialize for Components {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(&self.0.as_slice()[..self.1])
    }
}

/// The agents of `hmas.State`: `[{id, x, u, w}]`, ids from 1. `u` is the agent's own control
/// (coupling plus the formation law (7)), `w` the obstacle term; the plant adds `c_i w_i`.
pub struct Agents<'a> {
    pub x: &'a [Vec3],
    pub controls: &'a [AgentControl],
    pub dim: usize,
}

impl Serialize for Agents<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let none = AgentControl::default();
        s.collect_seq(self.x.iter().enumerate().map(|(i, x)| {
            let c = self.controls.get(i).unwrap_or(&none);
            AgentEntry {
                id: i + 1,
                x: *x,
                u: c.coupling + c.u,
                w: c.w,
                dim: self.dim,
            }
        }))
    }
}

struct AgentEntry {
    id: usize,
    x: Vec3,
    u: Vec3,
    w: Vec3,
    dim: usize,
}

impl Serialize for AgentEntry {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut m = s.serialize_map(Some(4))?;
        m.serialize_entry("id", &self.id)?;
        m.serialize_entry("x", &Components(self.x, self.dim))?;
        m.serialize_entry("u", &Components(self.u, self.dim))?;
        m.serialize_entry("w", &Components(self.w, self.dim))?;
        m.end()
    }
}

/// `hmas.State`.
#[derive(Serialize)]
pub struct State<'a> {
    pub tick: u64,
    pub t: f64,
    pub formation: &'a str,
    pub coupling: &'a str,
    pub agents: Agents<'a>,
}
