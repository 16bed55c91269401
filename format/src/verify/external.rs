//! `replay verify` on a run with external agents (docs/protocol.md): their controls are the
//! run's inputs, not something a re-simulation can compute. So the re-simulation takes each
//! external agent's control of tick k from the recorded State(k) — in hand when the
//! re-simulation runs tick k, since the file holds tick k's state before anything else of the
//! tick — and re-derives every other role from it, bit for bit. Beside that, for information,
//! each external agent's controls are held against the paper's law at the same state
//! ([`AgainstLaw`]).

use crate::external::Declared;
use crate::proto;
use hmas_model::sim::{agent_control, AgentControl, Simulation, TickView};
use hmas_model::{Model, Vec3};

/// An agent of the run that was a process of the user's own: what the recording declares of
/// it, and how its controls compare with the paper's law.
#[derive(Clone, Debug, PartialEq)]
pub struct ExternalAgent {
    /// Its declaration, as the metadata record `hmas.external` holds it.
    pub declared: Declared,
    /// Its controls against the paper's law; none when the run was not re-simulated (a
    /// real-time run, a decimated one).
    pub law: Option<AgainstLaw>,
}

/// An external agent's recorded controls against what the paper's law
/// ([`hmas_model::sim::agent_control`]) gives on the same recorded state, tick by tick.
///
/// A tick *differs* when any component of the recorded `coupling`, `u` or `w`, or its
/// `phi_min`, is not equal as a number (so +0 = −0) to the law's. The *largest difference* is
/// the largest absolute difference of a component of the command the plant holds,
/// `coupling + u + c_i w` ([`AgentControl::input`]), over every tick: 0 for an agent whose
/// terms differ but whose command does not (a law that sends its whole command in `u`).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct AgainstLaw {
    /// Ticks compared: every recorded state (each carries the control of its tick).
    pub ticks: u64,
    /// Ticks whose control differs from the law's.
    pub differing: u64,
    /// The first such tick.
    pub first: Option<u64>,
    /// The largest absolute difference of a component of the command.
    pub largest: f64,
}

impl AgainstLaw {
    /// Notes tick `k`: the recorded control `got` against the law's `law`, agent gain `c`.
    fn note(&mut self, k: u64, got: &AgentControl, law: &AgentControl, c: f64) {
        self.ticks += 1;
        let terms = |a: &AgentControl| [a.coupling, a.u, a.w];
        let same = terms(got) == terms(law) && got.phi_min == law.phi_min;
        if !same {
            self.differing += 1;
            self.first.get_or_insert(k);
        }
        let d = (got.input(c) - law.input(c)).amax();
        self.largest = self.largest.max(d);
    }

    /// Whether the agent followed the law at every tick compared.
    pub fn follows(&self) -> bool {
        self.differing == 0
    }
}

/// The external agents' recorded controls as the re-simulation's inputs, and their
/// comparison with the law.
pub(crate) struct Inputs {
    /// The agents' indices (from 0), ascending.
    agents: Vec<usize>,
    /// The recorded controls of the tick the last state read holds, agent by agent.
    pending: Option<(u64, Vec<AgentControl>)>,
    /// Whether the tick being run got its recorded controls.
    applied: bool,
    /// Per agent, the comparison so far.
    law: Vec<AgainstLaw>,
}

impl Inputs {
    /// The inputs of the agents `declared`.
    pub(crate) fn new(declared: &[Declared]) -> Self {
        Inputs {
            agents: declared.iter().map(|d| d.index).collect(),
            pending: None,
            applied: false,
            law: vec![AgainstLaw::default(); declared.len()],
        }
    }

    /// Whether the run has external agents.
    pub(crate) fn any(&self) -> bool {
        !self.agents.is_empty()
    }

    /// A recorded state: its external agents' controls become the inputs of its tick. A state
    /// that does not hold them whole (an agent missing, a vector of another length than the
    /// scenario's `dim`) gives none: the re-simulation then computes them, and the state is
    /// named as differing.
    pub(crate) fn state(&mut self, model: &Model, s: &proto::State) {
        let controls = self.agents.iter().map(|&i| {
            let a = s.agents.get(i)?;
            Some(AgentControl {
                coupling: vector(model.dim, &a.coupling)?,
                u: vector(model.dim, &a.u)?,
                w: vector(model.dim, &a.w)?,
                phi_min: a.phi_min.unwrap_or(f64::INFINITY),
            })
        });
        self.pending = controls.collect::<Option<Vec<_>>>().map(|c| (s.tick, c));
    }

    /// Before the re-simulation runs its current tick: the recorded controls of that tick
    /// replace the law's, when the state of that tick was read.
    pub(crate) fn apply(&mut self, sim: &mut Simulation) {
        let k = sim.tick();
        self.applied = false;
        if let Some((_, controls)) = self.pending.take_if(|(tick, _)| *tick == k) {
            for (&i, c) in self.agents.iter().zip(controls) {
                sim.replace_control(i, c);
            }
            self.applied = true;
        }
    }

    /// The tick the re-simulation ran: the recorded controls against the law's on its state.
    pub(crate) fn observe(&mut self, model: &Model, v: &TickView) {
        if !self.applied {
            return;
        }
        let (f, q) = (v.mode.formation, v.mode.coupling);
        for (&i, law) in self.agents.iter().zip(&mut self.law) {
            let paper = agent_control(model, i, v.x, v.t, f, q);
            law.note(v.k, &v.controls[i], &paper, model.c[i]);
        }
    }

    /// Each agent declared, with its comparison.
    pub(crate) fn finish(self, declared: Vec<Declared>) -> Vec<ExternalAgent> {
        let law = self.law.into_iter().map(Some);
        declared
            .into_iter()
            .zip(law)
            .map(|(declared, law)| ExternalAgent { declared, law })
            .collect()
    }
}

/// `values` as a vector of a scenario of dimension `dim`, if it has `dim` components.
fn vector(dim: usize, values: &[f64]) -> Option<Vec3> {
    let mut out = Vec3::zeros();
    (values.len() == dim).then(|| out.as_mut_slice()[..dim].copy_from_slice(values))?;
    Some(out)
}
