//! Formations `Δ^q` (docs/model.md, "Formations"): offsets, groups and the paths the groups
//! follow. Every formation is stored as offsets `p_i` (`Δ_ij = p_j − p_i`), which is what
//! explicit pairs reduce to once their consistency is checked, and which lets the law use
//! `y_i = x_i − p_i`.

use crate::Vec3;

/// One formation shape, with its split into groups.
#[derive(Clone, Debug, PartialEq)]
pub struct Formation {
    /// Its name in the scenario (the automaton's vertex).
    pub name: String,
    /// Offsets `p_i`, one per agent; `Δ_ij = p_j − p_i` within a group.
    pub offsets: Vec<Vec3>,
    /// The group of each agent (index into `groups`).
    pub group_of: Vec<usize>,
    /// The groups: members and the path each follows.
    pub groups: Vec<Group>,
}

/// One group of a formation: agents that keep a shape together and follow one path.
#[derive(Clone, Debug, PartialEq)]
pub struct Group {
    /// Member agents, 0-based, ascending.
    pub members: Vec<usize>,
    /// Index of the path the group follows.
    pub path: usize,
}

impl Formation {
    /// `Δ_ij = p_j − p_i` (meaningful when i and j share a group).
    #[inline]
    pub fn delta(&self, i: usize, j: usize) -> Vec3 {
        self.offsets[j] - self.offsets[i]
    }

    /// Whether agents i and j interact (formation term and coupling): same group.
    #[inline]
    pub fn linked(&self, i: usize, j: usize) -> bool {
        self.group_of[i] == self.group_of[j]
    }

    /// Number of agents.
    pub fn len(&self) -> usize {
        self.offsets.len()
    }

    /// Whether the formation has no agents (never, for a loaded scenario).
    pub fn is_empty(&self) -> bool {
        self.offsets.is_empty()
    }

    /// The smallest width of the shape over all directions (the narrowest corridor it fits
    /// through without reshaping), over every group's offsets. In 2D the candidate directions
    /// are the normals of every pair's difference; in 3D the normals of every two differences.
    pub fn min_width(&self) -> f64 {
        let diffs: Vec<Vec3> = (0..self.len())
            .flat_map(|i| (i + 1..self.len()).map(move |j| (i, j)))
            .filter(|&(i, j)| self.linked(i, j))
            .map(|(i, j)| self.delta(i, j))
            .collect();
        let planar = self.offsets.iter().all(|p| p.z == 0.0);
        let mut normals: Vec<Vec3> = Vec::new();
        for (a, da) in diffs.iter().enumerate() {
            if planar {
                normals.push(Vec3::new(-da.y, da.x, 0.0));
            } else {
                normals.extend(diffs[a + 1..].iter().map(|db| da.cross(db)));
            }
        }
        let width = normals
            .iter()
            .filter(|n| n.norm() > 1e-12)
            .map(|n| self.extent_along(&n.normalize()))
            .fold(f64::INFINITY, f64::min);
        if width.is_finite() {
            width
        } else {
            0.0
        }
    }

    /// Largest extent of any group's offsets along the unit direction `d`.
    fn extent_along(&self, d: &Vec3) -> f64 {
        self.groups
            .iter()
            .map(|g| {
                let proj = g.members.iter().map(|&i| self.offsets[i].dot(d));
                let (lo, hi) = proj.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
                    (lo.min(p), hi.max(p))
                });
                hi - lo
            })
            .fold(0.0, f64::max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn one_group(offsets: Vec<Vec3>) -> Formation {
        let n = offsets.len();
        Formation {
            name: "f".into(),
            offsets,
            group_of: vec![0; n],
            groups: vec![Group {
                members: (0..n).collect(),
                path: 0,
            }],
        }
    }

    #[test]
    fn unit_square_is_one_wide_and_a_line_is_zero_wide() {
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let diamond = one_group(vec![
            Vec3::zeros(),
            Vec3::new(h, h, 0.0),
            Vec3::new(2.0 * h, 0.0, 0.0),
            Vec3::new(h, -h, 0.0),
        ]);
        assert!(
            (diamond.min_width() - 1.0).abs() < 1e-12,
            "{}",
            diamond.min_width()
        );
        let line = one_group(vec![
            Vec3::zeros(),
            Vec3::new(0.0, 0.6, 0.0),
            Vec3::new(0.0, 1.2, 0.0),
        ]);
        assert!(line.min_width().abs() < 1e-12);
    }
}
