//! The coupling configuration `J(t)` of (2)–(3) and (39): named symmetric matrices, the rule
//! that switches between them on tick arithmetic, and the communication range.

pub use crate::scenario::CouplingVariant;

/// One coupling matrix `J`, N × N, row-major, exactly symmetric.
#[derive(Clone, Debug, PartialEq)]
pub struct CouplingMatrix {
    /// Its name in the scenario (`J1`, `J2`, …).
    pub name: String,
    /// Number of agents.
    pub n: usize,
    /// Entries, row-major.
    pub entries: Vec<f64>,
}

impl CouplingMatrix {
    /// `J_ij` (0-based).
    #[inline]
    pub fn get(&self, i: usize, j: usize) -> f64 {
        self.entries[i * self.n + j]
    }

    /// The Laplacian `L_J = −J` as a dense nalgebra matrix (for eigenvalues).
    pub fn laplacian(&self) -> nalgebra::DMatrix<f64> {
        nalgebra::DMatrix::from_fn(self.n, self.n, |i, j| -self.get(i, j))
    }
}

/// How the active coupling matrix changes over the run.
#[derive(Clone, Debug, PartialEq)]
pub enum Switching {
    /// `sequence[(k / period) mod len]` at tick k.
    Periodic {
        /// Ticks per entry (≥ 1).
        period: u64,
        /// Matrix indices, in order.
        sequence: Vec<usize>,
    },
    /// Set by the automaton's edges; `initial` at t = 0.
    ByEvent {
        /// The matrix in force at t = 0.
        initial: usize,
    },
}

impl Switching {
    /// The matrix in force at tick `k` under periodic switching; `None` when events decide.
    pub fn scheduled(&self, k: u64) -> Option<usize> {
        match self {
            Switching::Periodic { period, sequence } => {
                Some(sequence[((k / period) % sequence.len() as u64) as usize])
            }
            Switching::ByEvent { .. } => None,
        }
    }

    /// The matrix in force at tick 0.
    pub fn initial(&self) -> usize {
        match self {
            Switching::Periodic { sequence, .. } => sequence[0],
            Switching::ByEvent { initial } => *initial,
        }
    }
}

/// Everything about coupling a model needs.
#[derive(Clone, Debug, PartialEq)]
pub struct Coupling {
    /// Relative-position (paper) or formation-error coupling.
    pub variant: CouplingVariant,
    /// The matrices.
    pub matrices: Vec<CouplingMatrix>,
    /// The switching rule.
    pub switching: Switching,
    /// Squared communication range `R²`; links longer than `R` are broken.
    pub range_sq: Option<f64>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn periodic_schedule_cycles_on_tick_arithmetic() {
        let s = Switching::Periodic {
            period: 3,
            sequence: vec![1, 0],
        };
        let got: Vec<usize> = (0..8).map(|k| s.scheduled(k).unwrap()).collect();
        assert_eq!(got, vec![1, 1, 1, 0, 0, 0, 1, 1]);
    }
}
