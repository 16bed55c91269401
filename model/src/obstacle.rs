//! Obstacles and the obstacle-avoiding functions (32)–(36): point obstacles, convex polygons
//! (closed form per edge) and convex polyhedra (closed form per face), static or moving.
//!
//! It exists so that the repulsion `w_i` of every agent, the sensing weight ρ_il (33) and the
//! penetration count all come from one validated description of each obstacle, computed the
//! same way (bit for bit) by the reference simulator and by the multi-process runtime.

mod gap;
mod kernel;
mod validate;

#[cfg(test)]
mod tests;

use crate::Vec3;
use kernel::{norm, point_field};
pub use validate::WaypointFault;

/// The largest magnitude any field coefficient takes. It is only reached within about 1e-150
/// of a boundary, where the true field (34)/(36) overflows `f64`; it keeps every result finite.
pub const FIELD_CAP: f64 = 1e300;

/// The shape of an obstacle at its reference position (time 0).
///
/// Build the bulky shapes with [`Shape::polygon`], [`Shape::polyhedron`] or [`Shape::cuboid`]:
/// distances and fields rely on the convexity, orientation and bounds those constructors check.
#[derive(Clone, Debug, PartialEq)]
pub enum Shape {
    /// A mass point `s_l` (34).
    Point(Vec3),
    /// A convex polygon in the plane z = 0, vertices counter-clockwise.
    Polygon(Vec<Vec3>),
    /// A convex polyhedron: vertices and faces (0-based vertex indices, outward orientation).
    Polyhedron {
        /// Corner points.
        vertices: Vec<Vec3>,
        /// Faces as vertex index loops, counter-clockwise seen from outside.
        faces: Vec<Vec<usize>>,
    },
}

/// The outline of a [`Shape`]: what the obstacle's boundary is made of, for the code that
/// needs its geometry rather than its field — the corner points of the automaton's corridor
/// guards, the spheres, line loops and triangles of the recording's scene, the stars and hulls
/// of the plots. [`Shape::outline`] is the one match from shapes to outlines: a new kind of
/// shape adds its arm there (and its distance and field in [`Obstacle`]), not one in each of
/// those callers.
///
/// In the paper's terms: a point obstacle is its mass point `s_l` (34); for a polygon or a
/// polyhedron the field (36) integrates `(x − β)/‖x − β‖³` over the boundary, β running over
/// the polygon's edges or the polyhedron's faces, which the vertices (and faces) below span.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Outline<'a> {
    /// A point obstacle: the mass point `s_l` (34).
    Point(&'a Vec3),
    /// A convex polygon in the plane z = 0: its vertices, counter-clockwise; the boundary of
    /// (36) is the closed loop of edges through them.
    Polygon(&'a [Vec3]),
    /// A convex polyhedron: the boundary of (36) is its faces.
    Polyhedron {
        /// Corner points.
        vertices: &'a [Vec3],
        /// Faces as 0-based vertex index loops, counter-clockwise seen from outside.
        faces: &'a [Vec<usize>],
    },
}

impl Shape {
    /// The shape's outline at its reference position (time 0; shift it by
    /// [`Motion::offset`] for time t).
    pub fn outline(&self) -> Outline<'_> {
        match self {
            Shape::Point(s) => Outline::Point(s),
            Shape::Polygon(v) => Outline::Polygon(v),
            Shape::Polyhedron { vertices, faces } => Outline::Polyhedron { vertices, faces },
        }
    }
}

impl<'a> Outline<'a> {
    /// The corner points: the point itself for a point obstacle, else the vertices.
    pub fn vertices(&self) -> &'a [Vec3] {
        match *self {
            Outline::Point(s) => std::slice::from_ref(s),
            Outline::Polygon(v) | Outline::Polyhedron { vertices: v, .. } => v,
        }
    }

    /// The faces of a polyhedron as triangles, each face fanned out from its first vertex
    /// (vertex indices, counter-clockwise seen from outside); none for a point or a polygon.
    pub fn triangles(&self) -> impl Iterator<Item = [usize; 3]> + 'a {
        let faces: &'a [Vec<usize>] = match *self {
            Outline::Polyhedron { faces, .. } => faces,
            Outline::Point(_) | Outline::Polygon(_) => &[],
        };
        faces
            .iter()
            .flat_map(|f| (1..f.len() - 1).map(move |k| [f[0], f[k], f[k + 1]]))
    }

    /// The edges, as pairs of vertex indices: none for a point, the closed loop of a
    /// polygon, and each edge of a polyhedron once (from the lower index to the higher).
    pub fn edges(&self) -> impl Iterator<Item = (usize, usize)> + 'a {
        let (polygon, faces): (usize, &'a [Vec<usize>]) = match *self {
            Outline::Point(_) => (0, &[]),
            Outline::Polygon(v) => (v.len(), &[]),
            Outline::Polyhedron { faces, .. } => (0, faces),
        };
        let around = (0..polygon).map(move |i| (i, (i + 1) % polygon));
        let solid = faces
            .iter()
            .flat_map(|f| kernel::loop_pairs(f).map(|(&a, &b)| (a, b)))
            .filter(|(a, b)| a < b);
        around.chain(solid)
    }
}

/// How an obstacle moves (docs/model.md, "Moving obstacles"): its whole shape as given
/// (the point's `position`, a body's `vertices` or `min`/`max`) is translated by
/// [`Motion::offset`], `β_l(t) = β_l(0) + offset(t)` for every point β of it.
#[derive(Clone, Debug, PartialEq)]
pub enum Motion {
    /// Does not move.
    Static,
    /// Moves at a constant velocity from t = 0: `offset(t) = v t`.
    Velocity(Vec3),
    /// Moves along the polyline through the offsets `points` at a constant speed from t = 0,
    /// without pausing at any, and stays at the last one. The first offset is zero (the shape
    /// as given), and no leg has length 0 ([`Motion::waypoints`] checks both).
    Waypoints {
        /// Offsets visited in order, the first zero.
        points: Vec<Vec3>,
        /// Speed along the polyline.
        speed: f64,
    },
}

impl Motion {
    /// The translation of the obstacle at time `t`. Waypoints: the point at arc length
    /// `speed · t` along the polyline, clamped to its ends (the first point for t ≤ 0).
    pub fn offset(&self, t: f64) -> Vec3 {
        match self {
            Motion::Static => Vec3::zeros(),
            Motion::Velocity(v) => v * t,
            Motion::Waypoints { points, speed } => along(points, speed * t),
        }
    }
}

/// The point at arc length `s` along the polyline `points`, clamped to its ends.
fn along(points: &[Vec3], s: f64) -> Vec3 {
    let mut left = s.max(0.0);
    for w in points.windows(2) {
        let step = w[1] - w[0];
        let len = step.norm();
        if left < len {
            return w[0] + step * (left / len);
        }
        left -= len;
    }
    points.last().copied().unwrap_or_else(Vec3::zeros)
}

/// One obstacle of a scenario.
#[derive(Clone, Debug, PartialEq)]
pub struct Obstacle {
    /// Its name in the scenario file (guards refer to it).
    pub name: String,
    /// Its shape at t = 0.
    pub shape: Shape,
    /// Its motion.
    pub motion: Motion,
}

impl Obstacle {
    /// Distance from `x` to the obstacle at time `t`; 0 on the boundary or inside.
    pub fn distance(&self, x: &Vec3, t: f64) -> f64 {
        let x = x - self.motion.offset(t);
        match &self.shape {
            Shape::Point(s) => norm(&(x - s)),
            Shape::Polygon(v) => kernel::polygon_distance(v, &x),
            Shape::Polyhedron { vertices, faces } => {
                kernel::polyhedron_distance(vertices, faces, &x)
            }
        }
    }

    /// The distance between this obstacle and `other` at time `t`: the least distance from
    /// a point of one to a point of the other, 0 when they touch or overlap (docs/model.md,
    /// "Triggers": the gap of `corridor-narrower`).
    pub fn gap(&self, other: &Obstacle, t: f64) -> f64 {
        gap::between(self, other, t)
    }

    /// Whether `x` is on the boundary of or inside the obstacle at time `t` (a penetration).
    pub fn penetrated(&self, x: &Vec3, t: f64) -> bool {
        let x = x - self.motion.offset(t);
        match &self.shape {
            Shape::Point(s) => x == *s,
            Shape::Polygon(v) => x.z == 0.0 && kernel::polygon_contains(v, &x),
            Shape::Polyhedron { vertices, faces } => {
                kernel::polyhedron_contains(vertices, faces, &x)
            }
        }
    }

    /// The unweighted field at `x`: `(x − s)/‖x − s‖³` for a point, `∮ (x − β)/‖x − β‖³ dβ`
    /// over the boundary otherwise (36). Zero (never NaN) when penetrated.
    pub fn field(&self, x: &Vec3, t: f64) -> Vec3 {
        let x = x - self.motion.offset(t);
        match &self.shape {
            Shape::Point(s) => point_field(&(x - s)),
            Shape::Polygon(v) => kernel::polygon_field(v, &x),
            Shape::Polyhedron { vertices, faces } => kernel::polyhedron_field(vertices, faces, &x),
        }
    }
}

/// The obstacle-avoiding function of one agent at `x` (34)/(36): `Σ_l ρ_il field_l(x)`, with
/// `ρ_il = rho` while the distance to obstacle l is below `delta` and 0 otherwise (33).
pub fn avoidance(obstacles: &[Obstacle], x: &Vec3, t: f64, rho: f64, delta: f64) -> Vec3 {
    obstacles
        .iter()
        .filter(|o| o.distance(x, t) < delta)
        .map(|o| o.field(x, t))
        .sum::<Vec3>()
        * rho
}
