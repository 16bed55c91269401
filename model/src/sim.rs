//! The in-process reference simulator, built from the three pure steps that the multi-process
//! runtime calls too: the per-agent control ([`agent_control`], or [`controls_of`] for several
//! agents at once, [`controls`] for all), the coordinator step ([`coordinator_step`]) and the plant step ([`plant_step`]).
//! Tick k: every control is computed from State(k) and Mode(k); the coordinator decides
//! Mode(k+1) from State(k); the plant integrates `[t_k, t_k + dt)` with the controls held
//! (docs/model.md, "The sampled loop and its time"; docs/architecture.md, "One tick").

use crate::automaton::{EventRecord, ModeState};
use crate::coupling::{CouplingMatrix, CouplingVariant};
use crate::metrics::{tick_metrics, RunTotals, TickMetrics};
use crate::model::Model;
use crate::obstacle::avoidance;
use crate::scenario::FArgument;
use crate::Vec3;
use serde::Serialize;

pub use crate::control::AgentControl;
pub use crate::coordinator::step as coordinator_step;

/// A vector of the scenario's dimension `D` (2 or 3) in the pair loop. In 2D the third
/// component of every pair term is ±0.0 and every sum of them +0.0, so it is left out rather
/// than computed; each other component is the same IEEE operation as on a [`Vec3`].
type V<const D: usize> = [f64; D];

/// The first `D` components of `a`.
#[inline(always)]
fn v<const D: usize>(a: &Vec3) -> V<D> {
    std::array::from_fn(|k| a[k])
}

/// `a − b`, component by component.
#[inline(always)]
fn sub<const D: usize>(a: V<D>, b: V<D>) -> V<D> {
    std::array::from_fn(|k| a[k] - b[k])
}

/// `a · s`, component by component.
#[inline(always)]
fn scale<const D: usize>(a: V<D>, s: f64) -> V<D> {
    a.map(|c| c * s)
}

/// `‖a‖²` as `Vec3::norm_squared` sums it, `(x² + y²) + z²` (the fold's leading `0.0 + x²` is
/// exact); in 2D z² is +0.0 and adds nothing.
#[inline(always)]
fn norm2<const D: usize>(a: V<D>) -> f64 {
    a.iter().fold(0.0, |s, c| s + c * c)
}

/// The terms one pair (i, j) adds to agent i.
struct PairTerms<const D: usize> {
    phi_e: V<D>,
    /// The coupling term, +0.0 where `J_ij = 0`.
    j_d: V<D>,
    phi: f64,
}

/// A control before any pair: sums zero, φ_min ∞.
const NO_PAIRS: AgentControl = AgentControl {
    coupling: Vec3::new(0.0, 0.0, 0.0),
    u: Vec3::new(0.0, 0.0, 0.0),
    w: Vec3::new(0.0, 0.0, 0.0),
    phi_min: f64::INFINITY,
};

/// Adds the terms of a pair (i, j) to agent i's sums in `c` (`op` is `+=`), or to agent j's
/// (`op` is `-=`: their exact negatives), in `D` components.
///
/// Branch-free, and the same bits as skipping an uncoupled pair's coupling term and taking
/// `f64::min`: a sum that starts at +0.0 and only adds and subtracts is never −0.0, so ±0.0
/// leaves it as it is; and φ_min starts at ∞ (never NaN) and φ is never −0.0 (with
/// `S_a > 0`, which constraint (5) needs, `k_a e^{−a} − k_r e^{−r}` is +0.0 at worst, and
/// adding the third term keeps it so), so `φ < φ_min` picks what `min` does, NaN φ included.
#[inline(always)]
fn fold<const D: usize>(c: &mut AgentControl, p: &PairTerms<D>, op: impl Fn(&mut f64, f64)) {
    for k in 0..D {
        op(&mut c.u[k], p.phi_e[k]);
        op(&mut c.coupling[k], p.j_d[k]);
    }
    c.phi_min = if p.phi < c.phi_min { p.phi } else { c.phi_min };
}

/// Agent i's side of a pair's terms, for [`fold`].
#[inline(always)]
fn plus(s: &mut f64, a: f64) {
    *s += a;
}

/// Agent j's side of a pair's terms, for [`fold`].
#[inline(always)]
fn minus(s: &mut f64, a: f64) {
    *s -= a;
}

/// Partners are taken this many at a time: first the ‖e_ij‖² of the whole chunk, then every
/// φ (the `exp` calls, with next to nothing live across them), then the terms. Only when
/// each operation runs changes, not the operation, its operands or the order of the sums.
const CHUNK: usize = 128;

/// Room for one chunk: the partners that interact, their e_ij, and ‖e_ij‖², then φ_ij, of each.
struct Chunk<const D: usize> {
    j: [usize; CHUNK],
    e: [V<D>; CHUNK],
    phi: [f64; CHUNK],
}

impl<const D: usize> Chunk<D> {
    fn new() -> Self {
        Chunk {
            j: [0; CHUNK],
            e: [[0.0; D]; CHUNK],
            phi: [0.0; CHUNK],
        }
    }
}

/// What pair terms read, sliced to N once per call so the inner loops need no bounds checks.
struct Pairs<'a> {
    model: &'a Model,
    x: &'a [Vec3],
    offsets: &'a [Vec3],
    group_of: &'a [usize],
    jm: &'a CouplingMatrix,
}

impl<'a> Pairs<'a> {
    fn new(model: &'a Model, x: &'a [Vec3], formation: usize, coupling: usize) -> Self {
        let q = &model.formations[formation];
        let n = x.len();
        Pairs {
            model,
            x,
            offsets: &q.offsets[..n],
            group_of: &q.group_of[..n],
            jm: &model.coupling.matrices[coupling],
        }
    }

    /// The terms of agent i with each partner j in `partners` (ascending, i excluded) that
    /// interacts (same group, link within the range), handed to `sink` in the order of j.
    /// The only place any pair term is computed: [`agent_control`] and [`controls`] both
    /// call it, so both see the same bits. Antisymmetric to the last bit: with i and j
    /// swapped every difference is the exact negative (IEEE `a − b` is `a + (−b)`), φ_ij =
    /// φ_ji, and `J_ji = J_ij` bitwise, so each term for (j, i) is the exact negative of the
    /// one for (i, j), which lets [`controls`] compute each pair once.
    #[inline(always)]
    fn terms<const D: usize>(
        &self,
        i: usize,
        partners: std::ops::Range<usize>,
        chunk: &mut Chunk<D>,
        mut sink: impl FnMut(usize, &PairTerms<D>),
    ) {
        let (x, offsets) = (self.x, self.offsets);
        let row = &self.jm.entries[i * self.jm.n..][..x.len()];
        let (xi, gi) = (v::<D>(&x[i]), self.group_of[i]);
        let yi = sub(xi, v(&offsets[i]));
        let (law, range_sq, variant) = (
            &self.model.law,
            self.model.coupling.range_sq,
            self.model.coupling.variant,
        );
        let mut start = partners.start;
        while start < partners.end {
            let end = (start + CHUNK).min(partners.end);
            let mut m = 0;
            let candidates = x[start..end]
                .iter()
                .zip(&offsets[start..end])
                .zip(&self.group_of[start..end]);
            for (k, ((xj, oj), &gj)) in candidates.enumerate() {
                let xj = v::<D>(xj);
                if gj != gi || range_sq.is_some_and(|r2| norm2(sub(xj, xi)) > r2) {
                    continue;
                }
                let e = sub(sub(xj, v(oj)), yi);
                chunk.j[m] = start + k;
                chunk.e[m] = e;
                chunk.phi[m] = norm2(e);
                m += 1;
            }
            law.phi_each(&mut chunk.phi[..m]);
            for ((&j, &e), &phi) in chunk.j[..m].iter().zip(&chunk.e[..m]).zip(&chunk.phi[..m]) {
                let jij = row[j];
                let j_d = match variant {
                    _ if jij == 0.0 => [0.0; D],
                    CouplingVariant::RelativePosition => scale(sub(v(&x[j]), xi), jij),
                    CouplingVariant::FormationError => scale(e, jij),
                };
                sink(
                    j,
                    &PairTerms {
                        phi_e: scale(e, phi),
                        j_d,
                        phi,
                    },
                );
            }
            start = end;
        }
    }

    /// Agent i's sums over every partner, in the order j = 0, 1, … (its `w` left zero).
    fn control<const D: usize>(&self, i: usize) -> AgentControl {
        let mut chunk = Chunk::<D>::new();
        let mut out = NO_PAIRS;
        self.terms(i, 0..i, &mut chunk, |_, p| fold(&mut out, p, plus));
        self.terms(i, i + 1..self.x.len(), &mut chunk, |_, p| {
            fold(&mut out, p, plus)
        });
        out
    }
}

/// The obstacle term of agent i at time t.
#[inline]
fn obstacle_term(model: &Model, xi: &Vec3, t: f64) -> Vec3 {
    if model.avoidance.enabled && !model.obstacles.is_empty() {
        avoidance(
            &model.obstacles,
            xi,
            t,
            model.avoidance.rho,
            model.avoidance.delta,
        )
    } else {
        Vec3::zeros()
    }
}

/// The control of agent `i` from State(k) (`x` at time `t`) and Mode(k) (`formation`,
/// `coupling`), reading nothing but the shared state: what an agent process computes.
pub fn agent_control(
    model: &Model,
    i: usize,
    x: &[Vec3],
    t: f64,
    formation: usize,
    coupling: usize,
) -> AgentControl {
    let pairs = Pairs::new(model, x, formation, coupling);
    let mut out = match model.dim {
        2 => pairs.control::<2>(i),
        _ => pairs.control::<3>(i),
    };
    out.w = obstacle_term(model, &x[i], t);
    out
}

/// Every agent's control at once, each pair computed once (φ_ij = φ_ji): [`controls_of`]
/// every agent.
pub fn controls(
    model: &Model,
    x: &[Vec3],
    t: f64,
    formation: usize,
    coupling: usize,
    out: &mut [AgentControl],
) {
    controls_of(model, x, t, formation, coupling, 0..x.len(), out);
}

/// The controls of agents `agents` (`out[k]` is agent `agents.start + k`'s), each pair of
/// them computed once (φ_ij = φ_ji): what a host of several agents computes. Bit for bit
/// equal to calling [`agent_control`] for each: agent i receives its pair terms in the same
/// order j = 0, 1, … — first those with the agents before the range, then those of its hosts'
/// earlier rows, then its own row — and a pair's terms for j are the exact negatives of those
/// for i.
pub fn controls_of(
    model: &Model,
    x: &[Vec3],
    t: f64,
    formation: usize,
    coupling: usize,
    agents: std::ops::Range<usize>,
    out: &mut [AgentControl],
) {
    let pairs = Pairs::new(model, x, formation, coupling);
    let out = &mut out[..agents.len()];
    match model.dim {
        2 => host_sums::<2>(&pairs, agents.clone(), out),
        _ => host_sums::<3>(&pairs, agents.clone(), out),
    }
    for (i, me) in agents.zip(out.iter_mut()) {
        me.w = obstacle_term(model, &x[i], t);
    }
}

/// [`controls_of`]'s pair sums in dimension `D`, into `out` (their `w` left zero).
fn host_sums<const D: usize>(
    pairs: &Pairs,
    agents: std::ops::Range<usize>,
    out: &mut [AgentControl],
) {
    let mut chunk = Chunk::<D>::new();
    let (n, first) = (pairs.x.len(), agents.start);
    out.fill(NO_PAIRS);
    for (i, me) in agents.clone().zip(out.iter_mut()) {
        pairs.terms(i, 0..first, &mut chunk, |_, p| fold(me, p, plus));
    }
    for i in agents {
        let (head, tail) = out.split_at_mut(i - first + 1);
        // Agent i's sums stay in registers over its row; the pairs (i', i) of earlier rows are
        // already in them, so the order of the additions is unchanged.
        let mut me = head[i - first];
        pairs.terms(i, i + 1..n, &mut chunk, |j, p| {
            fold(&mut me, p, plus);
            if let Some(other) = tail.get_mut(j - i - 1) {
                fold(other, p, minus);
            }
        });
        head[i - first] = me;
    }
}

/// The plant: integrates `ẋ_i = f(t, ·) + input_i` over `[t_k, t_k + dt)` with classic RK4,
/// inputs held (zero-order hold), writing State(k+1) into `out`. `formation` is Mode(k), whose
/// groups decide which path each agent follows and, with a centroid path, whose centroid.
pub fn plant_step(
    model: &Model,
    x: &[Vec3],
    k: u64,
    formation: usize,
    controls: &[AgentControl],
    out: &mut [Vec3],
) {
    let (h, t) = (model.dt, model.time(k));
    let q = &model.formations[formation];
    for g in &q.groups {
        let path = &model.paths[g.path];
        let (b1, b2, b4) = (path.drift(t), path.drift(t + 0.5 * h), path.drift(t + h));
        let centroid_f = (model.f_argument == FArgument::Centroid).then(|| {
            let m = g.members.len() as f64;
            let c = g.members.iter().map(|&i| x[i]).sum::<Vec3>() / m;
            let v = g
                .members
                .iter()
                .map(|&i| controls[i].input(model.c[i]))
                .sum::<Vec3>()
                / m;
            let g1 = path.f(&c, &b1);
            let g2 = path.f(&(c + (g1 + v) * (0.5 * h)), &b2);
            let g3 = path.f(&(c + (g2 + v) * (0.5 * h)), &b2);
            let g4 = path.f(&(c + (g3 + v) * h), &b4);
            [g1, g2, g3, g4]
        });
        for &i in &g.members {
            let v = controls[i].input(model.c[i]);
            let xi = x[i];
            let [k1, k2, k3, k4] = match centroid_f {
                Some([g1, g2, g3, g4]) => [g1 + v, g2 + v, g3 + v, g4 + v],
                None => {
                    let k1 = path.f(&xi, &b1) + v;
                    let k2 = path.f(&(xi + k1 * (0.5 * h)), &b2) + v;
                    let k3 = path.f(&(xi + k2 * (0.5 * h)), &b2) + v;
                    let k4 = path.f(&(xi + k3 * h), &b4) + v;
                    [k1, k2, k3, k4]
                }
            };
            out[i] = xi + (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
        }
    }
}

/// One tick as the simulator saw it, handed to observers (recorders, progress bars).
#[derive(Debug)]
pub struct TickView<'a> {
    /// k.
    pub k: u64,
    /// t_k.
    pub t: f64,
    /// State(k).
    pub x: &'a [Vec3],
    /// The controls of tick k (for the final state K: what they would be; never applied).
    pub controls: &'a [AgentControl],
    /// Mode(k).
    pub mode: &'a ModeState,
    /// Metrics of State(k).
    pub metrics: TickMetrics,
    /// What the coordinator did on State(k).
    pub events: &'a [EventRecord],
}

/// The in-process simulation of a model.
pub struct Simulation<'m> {
    model: &'m Model,
    k: u64,
    x: Vec<Vec3>,
    next: Vec<Vec3>,
    mode: ModeState,
    controls: Vec<AgentControl>,
    external: Vec<String>,
    /// Controls that stand in for the law's on the current tick ([`Simulation::replace_control`]).
    replaced: Vec<(usize, AgentControl)>,
    totals: RunTotals,
    events: Vec<EventRecord>,
    diverged: Option<u64>,
}

impl<'m> Simulation<'m> {
    /// A simulation at tick 0.
    pub fn new(model: &'m Model) -> Self {
        let mode = ModeState::initial(model);
        let m0 = tick_metrics(model, &model.formations[mode.formation], &model.x0, 0.0);
        Simulation {
            model,
            k: 0,
            x: model.x0.clone(),
            next: model.x0.clone(),
            mode,
            controls: vec![AgentControl::default(); model.agents()],
            external: Vec::new(),
            replaced: Vec::new(),
            totals: RunTotals::new(m0.phi, model.agents()),
            events: Vec::new(),
            diverged: None,
        }
    }

    /// Queues an event from outside; the coordinator decides it on the next tick's state.
    pub fn inject(&mut self, label: &str) {
        self.external.push(label.to_string());
    }

    /// Makes `control` agent `i`'s control of the current tick (from 0), in place of the one
    /// the law computes: the next [`Simulation::advance`] shows it, the plant holds it and the
    /// totals count it, then forgets it. It is how a run whose agent was a process of the
    /// user's own (docs/protocol.md) is re-derived from its recorded inputs (`replay verify`).
    /// The law's controls are computed as ever, so a run that replaces none is unchanged.
    ///
    /// # Panics
    ///
    /// If `i` is not an agent of the model.
    pub fn replace_control(&mut self, i: usize, control: AgentControl) {
        assert!(
            i < self.model.agents(),
            "agent index {i} of {}",
            self.model.agents()
        );
        self.replaced.push((i, control));
    }

    /// The current tick.
    pub fn tick(&self) -> u64 {
        self.k
    }

    /// State(k) of the current tick k: the positions its controls are computed from (what a
    /// law of its own, [`Simulation::replace_control`], reads).
    pub fn positions(&self) -> &[Vec3] {
        &self.x
    }

    /// The automaton's state before the current tick: the formation in force, the events
    /// waiting for the dwell time.
    pub fn mode(&self) -> &ModeState {
        &self.mode
    }

    /// Whether every tick of the horizon has run, or the state has diverged.
    pub fn done(&self) -> bool {
        self.k >= self.model.ticks || self.diverged.is_some()
    }

    /// The first tick whose state would not be finite (the run stopped at the tick before),
    /// if the scenario diverged — an unstable path `A`, say, over a long horizon.
    pub fn diverged(&self) -> Option<u64> {
        self.diverged
    }

    /// Runs tick k (controls, coordinator, plant), showing it to `observe`, and moves to k+1.
    /// At the horizon it shows the final state (with the controls it would get) and stops.
    /// A state that would leave the finite numbers is never taken: the run stops at tick k
    /// and [`Simulation::diverged`] says so.
    pub fn advance(&mut self, observe: &mut impl FnMut(&TickView)) {
        if self.diverged.is_some() {
            return;
        }
        let m = self.model;
        let (k, t) = (self.k, m.time(self.k));
        let metrics = tick_metrics(m, &m.formations[self.mode.formation], &self.x, t);
        controls(
            m,
            &self.x,
            t,
            self.mode.formation,
            self.mode.coupling,
            &mut self.controls,
        );
        for (i, c) in self.replaced.drain(..) {
            self.controls[i] = c;
        }
        if self.done() {
            self.totals.add(&metrics, &self.controls, m.dt, false);
            observe(&TickView {
                k,
                t,
                x: &self.x,
                controls: &self.controls,
                mode: &self.mode,
                metrics,
                events: &[],
            });
            return;
        }
        let step = coordinator_step(m, &self.mode, k, &self.x, &self.external);
        self.external.clear();
        plant_step(
            m,
            &self.x,
            k,
            self.mode.formation,
            &self.controls,
            &mut self.next,
        );
        self.totals.add(&metrics, &self.controls, m.dt, true);
        observe(&TickView {
            k,
            t,
            x: &self.x,
            controls: &self.controls,
            mode: &self.mode,
            metrics,
            events: &step.records,
        });
        self.events.extend(step.records);
        self.mode = step.next;
        if self.next.iter().any(|p| !p.iter().all(|c| c.is_finite())) {
            self.diverged = Some(k + 1);
            return;
        }
        std::mem::swap(&mut self.x, &mut self.next);
        self.k += 1;
    }

    /// Runs to the horizon, showing every tick (and the final state) to `observe`.
    pub fn run(mut self, mut observe: impl FnMut(&TickView)) -> Summary {
        while !self.done() {
            self.advance(&mut observe);
        }
        self.advance(&mut observe);
        self.summary()
    }

    /// The summary of the run so far.
    pub fn summary(&self) -> Summary {
        let dim = self.model.dim;
        Summary {
            name: self.model.name.clone(),
            ticks: self.k,
            t_end: self.model.time(self.k),
            final_positions: self
                .x
                .iter()
                .map(|p| p.as_slice()[..dim].to_vec())
                .collect(),
            gamma: self.totals.gamma(),
            min_clearance: self.totals.min_clearance,
            min_separation: self.totals.min_separation,
            penetrations: self.totals.penetrations,
            phi_bar: self.totals.phi_bar,
            events: self.events.clone(),
            diverged_at: self.diverged,
        }
    }
}

/// What `hmas sim` prints.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Summary {
    /// Scenario name.
    pub name: String,
    /// Ticks run.
    pub ticks: u64,
    /// Final time.
    pub t_end: f64,
    /// Final positions, agent order.
    pub final_positions: Vec<Vec<f64>>,
    /// γ_T.
    pub gamma: f64,
    /// Least agent–obstacle distance (null without obstacles).
    pub min_clearance: f64,
    /// Least inter-agent distance.
    pub min_separation: f64,
    /// Agent-ticks in penetration.
    pub penetrations: u64,
    /// φ̄ (8).
    pub phi_bar: f64,
    /// Every event, with its tick and outcome.
    pub events: Vec<EventRecord>,
    /// The first tick whose state would not have been finite, if the run diverged.
    pub diverged_at: Option<u64>,
}
