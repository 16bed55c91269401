//! The JSON bodies of the per-tick channels `hmas.State` and `hmas.Metrics`, written by hand
//! straight into the message buffer. They are most of a recording's bytes and of its writer's
//! time: going through serde cost a small copy per token and a string escape per name, twice
//! per tick. The output is byte for byte what serde_json writes for the same message (the
//! tests hold it to that), so recordings did not change.

use hmas_model::metrics::TickMetrics;
use hmas_model::sim::AgentControl;
use hmas_model::{Model, Vec3};

/// Writes JSON tokens into a byte buffer, numbers as serde_json formats them.
struct Json<'a>(&'a mut Vec<u8>);

impl Json<'_> {
    fn raw(&mut self, s: &str) -> &mut Self {
        self.0.extend_from_slice(s.as_bytes());
        self
    }

    fn uint(&mut self, v: u64) -> &mut Self {
        self.raw(itoa::Buffer::new().format(v))
    }

    /// A finite number in its shortest round-trip form; NaN and ±∞ as `null`.
    fn float(&mut self, v: f64) -> &mut Self {
        if v.is_finite() {
            self.raw(zmij::Buffer::new().format_finite(v))
        } else {
            self.raw("null")
        }
    }

    /// The first `dim` components of `v` as an array.
    fn vector(&mut self, v: &Vec3, dim: usize) -> &mut Self {
        self.raw("[");
        for (i, c) in v.iter().take(dim).enumerate() {
            if i > 0 {
                self.raw(",");
            }
            self.float(*c);
        }
        self.raw("]")
    }
}

/// The names a state message quotes, escaped once per run rather than once per tick.
pub struct Names {
    formations: Vec<String>,
    couplings: Vec<String>,
    dim: usize,
}

impl Names {
    /// The JSON strings of `model`'s formation and coupling names.
    pub fn of(model: &Model) -> Self {
        let quote = |s: &String| serde_json::Value::from(s.as_str()).to_string();
        Names {
            formations: model
                .formations
                .iter()
                .map(|f| &f.name)
                .map(quote)
                .collect(),
            couplings: model
                .coupling
                .matrices
                .iter()
                .map(|m| &m.name)
                .map(quote)
                .collect(),
            dim: model.dim,
        }
    }
}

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

/// Writes `s` as `hmas.State` into `buf`: `{tick, t, formation, coupling, agents: [{id, x, u,
/// w}]}`, ids from 1. `u` is the agent's own control (coupling plus the formation law (7)),
/// `w` the obstacle term; the plant adds `c_i w_i`. An agent without a control shows zeros.
pub fn state(buf: &mut Vec<u8>, names: &Names, s: &State) {
    let mut j = Json(buf);
    j.raw("{\"tick\":").uint(s.tick).raw(",\"t\":").float(s.t);
    j.raw(",\"formation\":").raw(&names.formations[s.formation]);
    j.raw(",\"coupling\":").raw(&names.couplings[s.coupling]);
    j.raw(",\"agents\":[");
    let none = AgentControl::default();
    for (i, x) in s.x.iter().enumerate() {
        let c = s.controls.get(i).unwrap_or(&none);
        j.raw(if i > 0 { ",{\"id\":" } else { "{\"id\":" });
        j.uint(i as u64 + 1).raw(",\"x\":").vector(x, names.dim);
        j.raw(",\"u\":").vector(&(c.coupling + c.u), names.dim);
        j.raw(",\"w\":").vector(&c.w, names.dim).raw("}");
    }
    j.raw("]}");
}

/// Writes tick `tick` at `t` with metrics `m` as `hmas.Metrics` into `buf`: infinite figures
/// (no obstacle, one agent) are `null`.
pub fn metrics(buf: &mut Vec<u8>, tick: u64, t: f64, m: &TickMetrics) {
    let mut j = Json(buf);
    j.raw("{\"tick\":").uint(tick).raw(",\"t\":").float(t);
    j.raw(",\"phi\":").float(m.phi).raw(",\"e\":").float(m.e);
    j.raw(",\"e_abs\":").float(m.e_abs);
    j.raw(",\"min_clearance\":").float(m.min_clearance);
    j.raw(",\"min_separation\":").float(m.min_separation);
    j.raw(",\"penetrations\":")
        .uint(m.penetrations.into())
        .raw("}");
}

#[cfg(test)]
mod tests;
