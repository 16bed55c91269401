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

    /// The smallest width of the shape (docs/model.md, "Triggers": the width that
    /// `corridor-narrower` compares with the gap): the least, over unit directions d, of the
    /// largest extent of a group's offsets along d. The directions are those of the space the
    /// differences Δ_ij within groups span: their plane when they lie in one (every 2D
    /// formation, and a flat one in 3D, whatever its plane), all of space when they span it.
    /// A line, and a formation of single agents, is 0 wide.
    pub fn min_width(&self) -> f64 {
        let diffs = self.differences();
        let normals: Vec<Vec3> = match span(&diffs) {
            Span::Line => return 0.0,
            Span::Plane(m) => diffs.iter().map(|d| in_plane_normal(&m, d)).collect(),
            Span::Space => diffs
                .iter()
                .enumerate()
                .flat_map(|(a, da)| diffs[a + 1..].iter().map(move |db| da.cross(db)))
                .collect(),
        };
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

    /// `Δ_ij` of every pair i < j that shares a group.
    fn differences(&self) -> Vec<Vec3> {
        (0..self.len())
            .flat_map(|i| (i + 1..self.len()).map(move |j| (i, j)))
            .filter(|&(i, j)| self.linked(i, j))
            .map(|(i, j)| self.delta(i, j))
            .collect()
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

/// What a formation's differences span.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Span {
    /// At most a line (or nothing): the formation has width 0.
    Line,
    /// A plane, with this unit normal.
    Plane(Vec3),
    /// All of space.
    Space,
}

/// Relative tolerance of "the differences lie in one plane".
const FLAT: f64 = 1e-9;

/// What `diffs` span: a plane when every difference lies within [`FLAT`] of the largest
/// one's scale off the plane of the two that span the most area; exactly the plane z = 0
/// when every difference has z = 0.
fn span(diffs: &[Vec3]) -> Span {
    if diffs.iter().all(|d| d.z == 0.0) {
        let line = diffs.iter().all(|d| d.norm() <= 1e-12);
        return if line {
            Span::Line
        } else {
            Span::Plane(Vec3::z())
        };
    }
    let widest = diffs
        .iter()
        .enumerate()
        .flat_map(|(a, da)| diffs[a + 1..].iter().map(move |db| da.cross(db)))
        .max_by(|x, y| x.norm().total_cmp(&y.norm()));
    let scale = diffs.iter().map(|d| d.norm()).fold(0.0, f64::max);
    let Some(m) = widest.filter(|m| m.norm() > FLAT * scale * scale) else {
        return Span::Line;
    };
    let m = m.normalize();
    if diffs.iter().all(|d| d.dot(&m).abs() <= FLAT * scale) {
        Span::Plane(m)
    } else {
        Span::Space
    }
}

/// The direction within the plane of unit normal `m` perpendicular to `d`, `m × d`; for the
/// plane z = 0 written out, `(−d_y, d_x, 0)`.
fn in_plane_normal(m: &Vec3, d: &Vec3) -> Vec3 {
    if *m == Vec3::z() {
        Vec3::new(-d.y, d.x, 0.0)
    } else {
        m.cross(d)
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

    #[test]
    fn a_flat_formation_is_as_wide_in_3d_whatever_its_plane() {
        let square = |p: fn(f64, f64) -> Vec3| {
            one_group(vec![p(0.0, 0.0), p(1.0, 0.0), p(1.0, 2.0), p(0.0, 2.0)]).min_width()
        };
        assert_eq!(square(|a, b| Vec3::new(a, b, 0.0)), 1.0);
        assert_eq!(square(|a, b| Vec3::new(a, b, 0.5)), 1.0);
        assert!((square(|a, b| Vec3::new(a, 0.0, b)) - 1.0).abs() < 1e-12);
        let tilted = square(|a, b| Vec3::new(a, 0.6 * b, 0.8 * b));
        assert!((tilted - 1.0).abs() < 1e-12, "{tilted}");
        let line = one_group(vec![
            Vec3::zeros(),
            Vec3::new(1.0, 1.0, 1.0),
            Vec3::new(2.0, 2.0, 2.0),
        ]);
        assert_eq!(line.min_width(), 0.0);
    }

    #[test]
    fn a_solid_formation_is_as_wide_as_its_narrowest_slab() {
        let octahedron = one_group(vec![
            Vec3::new(0.6, 0.0, 0.0),
            Vec3::new(-0.6, 0.0, 0.0),
            Vec3::new(0.0, 0.6, 0.0),
            Vec3::new(0.0, -0.6, 0.0),
            Vec3::new(0.0, 0.0, 0.6),
            Vec3::new(0.0, 0.0, -0.6),
        ]);
        // between opposite faces x + y + z = ±0.6
        assert!((octahedron.min_width() - 1.2 / 3f64.sqrt()).abs() < 1e-12);
        let slab = one_group(vec![
            Vec3::zeros(),
            Vec3::new(2.0, 0.0, 0.0),
            Vec3::new(0.0, 3.0, 0.0),
            Vec3::new(0.0, 0.0, 0.5),
        ]);
        // from the origin to the face x/2 + y/3 + z/0.5 = 1, below the other faces' heights
        // (0.5, 2, 3) and the distances between opposite edges (0.485, 0.493, 1.664)
        assert!((slab.min_width() - 6.0 / 157f64.sqrt()).abs() < 1e-12);
    }
}
