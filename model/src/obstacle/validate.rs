//! The validating constructors: a shape that passes them is convex, outward-oriented and
//! bounded, which is what the closed-form fields and exact distances rely on. Messages count
//! vertices and faces from 1; the caller prefixes the file and the field path.

use super::kernel::{fan_normal, loop_pairs, norm};
use super::{Motion, Shape};
use crate::error::Invalid;
use crate::Vec3;
use std::cmp::Ordering;
use std::f64::consts::PI;

/// Relative tolerance of the planarity, convexity and collinearity checks.
const TOL: f64 = 1e-9;

/// Largest coordinate magnitude accepted (it keeps every cube of a distance finite).
const MAX_COORD: f64 = 1e80;

impl Shape {
    /// A convex polygon in the plane z = 0: at least 3 vertices, strictly convex, put in
    /// counter-clockwise order if given clockwise.
    pub fn polygon(mut vertices: Vec<Vec3>) -> Result<Shape, Invalid> {
        if vertices.len() < 3 {
            return Err(Invalid(format!(
                "a polygon needs at least 3 vertices, got {}",
                vertices.len()
            )));
        }
        check_coordinates(&vertices)?;
        if let Some(i) = vertices.iter().position(|p| p.z != 0.0) {
            return Err(Invalid(format!(
                "vertex {} has z = {}; polygon vertices lie in the plane z = 0",
                i + 1,
                vertices[i].z
            )));
        }
        let clockwise = signed_area(&vertices) < 0.0;
        let up = if clockwise { -Vec3::z() } else { Vec3::z() };
        check_convex_loop(&vertices, &up, "the polygon", |i| i + 1)?;
        if clockwise {
            vertices.reverse();
        }
        Ok(Shape::Polygon(vertices))
    }

    /// A convex polyhedron from vertices and faces (0-based vertex indices): each face planar
    /// (1e-9 of the solid's size) and strictly convex, the solid closed and convex; faces are
    /// turned to face outward where needed.
    pub fn polyhedron(vertices: Vec<Vec3>, mut faces: Vec<Vec<usize>>) -> Result<Shape, Invalid> {
        if vertices.len() < 4 || faces.len() < 4 {
            return Err(Invalid(format!(
                "a polyhedron needs at least 4 vertices and 4 faces, got {} and {}",
                vertices.len(),
                faces.len()
            )));
        }
        check_coordinates(&vertices)?;
        let size = extent(&vertices);
        let centre = vertices.iter().sum::<Vec3>() / vertices.len() as f64;
        for (f, face) in faces.iter_mut().enumerate() {
            check_indices(face, f, vertices.len())?;
            check_face(&vertices, face, f, size)?;
            orient_outward(&vertices, face, f, &centre, size)?;
        }
        check_solid_convex(&vertices, &faces, size)?;
        check_closed(&faces, vertices.len())?;
        Ok(Shape::Polyhedron { vertices, faces })
    }

    /// An axis-aligned box `[min, max]` as a polyhedron of 6 quadrilaterals.
    pub fn cuboid(min: Vec3, max: Vec3) -> Result<Shape, Invalid> {
        if let Some(k) = (0..3).find(|&k| min[k].partial_cmp(&max[k]) != Some(Ordering::Less)) {
            let axis = ["x", "y", "z"][k];
            return Err(Invalid(format!(
                "min.{axis} = {} is not below max.{axis} = {}; a cuboid needs min < max in x, y and z",
                min[k], max[k]
            )));
        }
        let corner = |i: usize| Vec3::from_fn(|k, _| if i >> k & 1 == 1 { max[k] } else { min[k] });
        let faces = [
            [0, 2, 3, 1],
            [4, 5, 7, 6],
            [0, 1, 5, 4],
            [2, 6, 7, 3],
            [0, 4, 6, 2],
            [1, 3, 7, 5],
        ];
        Shape::polyhedron((0..8).map(corner).collect(), faces.map(Vec::from).to_vec())
    }
}

impl Motion {
    /// Waypoint motion, checked by the rules of docs/model.md, "Moving obstacles" (see
    /// [`WaypointFault`]) and a positive finite speed.
    pub fn waypoints(points: Vec<Vec3>, speed: f64) -> Result<Motion, Invalid> {
        if let Some(fault) = WaypointFault::find(&points) {
            return Err(Invalid(fault.to_string()));
        }
        if !(speed > 0.0 && speed.is_finite()) {
            return Err(Invalid(format!(
                "speed must be a positive finite number, got {speed}"
            )));
        }
        Ok(Motion::Waypoints { points, speed })
    }
}

/// Why a list of waypoints is refused (docs/model.md, "Moving obstacles"): the one set of
/// rules behind [`Motion::waypoints`] and the scenario loader, which names the field.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WaypointFault {
    /// Fewer than two waypoints (this many): nothing to move along.
    TooFew(usize),
    /// Waypoint k (0-based) has a coordinate that is not finite.
    NotFinite(usize),
    /// The first waypoint is not the zero offset: the obstacle would not start where its
    /// shape puts it, and the list reads as absolute positions.
    FirstNotZero,
    /// Waypoint k (0-based) equals waypoint k − 1: a leg of length 0, not a pause.
    Repeat(usize),
}

impl WaypointFault {
    /// The first rule `points` breaks, if any.
    pub fn find(points: &[Vec3]) -> Option<WaypointFault> {
        if points.len() < 2 {
            return Some(WaypointFault::TooFew(points.len()));
        }
        if let Some(k) = points.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
            return Some(WaypointFault::NotFinite(k));
        }
        if points[0] != Vec3::zeros() {
            return Some(WaypointFault::FirstNotZero);
        }
        let repeat = points.windows(2).position(|w| w[0] == w[1]);
        repeat.map(|k| WaypointFault::Repeat(k + 1))
    }

    /// The 0-based waypoint at fault, or `None` when the list as a whole is.
    pub fn index(&self) -> Option<usize> {
        match *self {
            WaypointFault::TooFew(_) => None,
            WaypointFault::FirstNotZero => Some(0),
            WaypointFault::NotFinite(k) | WaypointFault::Repeat(k) => Some(k),
        }
    }
}

impl std::fmt::Display for WaypointFault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            WaypointFault::TooFew(n) => write!(
                f,
                "waypoint motion needs at least 2 points (the zero offset and one more), got {n}"
            ),
            WaypointFault::NotFinite(k) => {
                write!(f, "waypoint {} has a coordinate that is not finite", k + 1)
            }
            WaypointFault::FirstNotZero => write!(
                f,
                "waypoint 1 must be the zero offset: waypoints are offsets from the shape as given"
            ),
            WaypointFault::Repeat(k) => write!(
                f,
                "waypoint {} repeats waypoint {}: a leg of length 0 (waypoints are not pauses)",
                k + 1,
                k
            ),
        }
    }
}

/// Every coordinate finite and within ±1e80.
fn check_coordinates(vertices: &[Vec3]) -> Result<(), Invalid> {
    match vertices.iter().position(|p| !p.iter().all(|c| c.abs() <= MAX_COORD)) {
        Some(i) => Err(Invalid(format!(
            "vertex {} ({}, {}, {}) has a coordinate that is not finite or exceeds 1e80 in magnitude",
            i + 1,
            vertices[i].x,
            vertices[i].y,
            vertices[i].z
        ))),
        None => Ok(()),
    }
}

/// Twice the signed area of a polygon in z = 0 (positive: counter-clockwise).
fn signed_area(v: &[Vec3]) -> f64 {
    v[1..]
        .windows(2)
        .map(|w| (w[0] - v[0]).cross(&(w[1] - v[0])).z)
        .sum()
}

/// The diagonal of the bounding box.
fn extent(v: &[Vec3]) -> f64 {
    let lo = v.iter().fold(v[0], |m, p| m.inf(p));
    let hi = v.iter().fold(v[0], |m, p| m.sup(p));
    norm(&(hi - lo))
}

/// Checks that the planar loop `p` turns left about `up` at every vertex and winds once.
/// `what` names the loop in messages, `label` gives the vertex number of a position.
fn check_convex_loop(
    p: &[Vec3],
    up: &Vec3,
    what: &str,
    label: impl Fn(usize) -> usize,
) -> Result<(), Invalid> {
    let k = p.len();
    if let Some(i) = (0..k).find(|&i| p[i] == p[(i + k - 1) % k]) {
        return Err(Invalid(format!(
            "{what}: vertex {} repeats vertex {}; remove it",
            label(i),
            label((i + k - 1) % k)
        )));
    }
    let mut winding = 0.0;
    for i in 0..k {
        let (e1, e2) = (p[i] - p[(i + k - 1) % k], p[(i + 1) % k] - p[i]);
        let turn = e1.cross(&e2).dot(up);
        if turn.abs() <= TOL * e1.norm() * e2.norm() {
            return Err(Invalid(format!(
                "{what}: vertex {} lies on the line through its neighbours; \
                 a strictly convex outline turns at every vertex, so remove it",
                label(i)
            )));
        }
        if turn < 0.0 {
            return Err(Invalid(format!(
                "{what} is not convex: vertex {} is reflex (the outline turns the other way there); \
                 list the corners of a convex outline in order around it",
                label(i)
            )));
        }
        winding += turn.atan2(e1.dot(&e2));
    }
    if winding > 3.0 * PI {
        return Err(Invalid(format!(
            "{what} crosses itself: its outline winds {} times around; list the corners once around",
            (winding / (2.0 * PI)).round()
        )));
    }
    Ok(())
}

/// At least 3 entries, each an existing vertex, none repeated.
fn check_indices(face: &[usize], f: usize, n: usize) -> Result<(), Invalid> {
    if face.len() < 3 {
        return Err(Invalid(format!(
            "face {} has {} vertices; a face needs at least 3",
            f + 1,
            face.len()
        )));
    }
    if let Some(e) = face.iter().position(|&i| i >= n) {
        return Err(Invalid(format!(
            "face {}: entry {} refers to a vertex that does not exist (there are {n})",
            f + 1,
            e + 1
        )));
    }
    match (1..face.len()).find_map(|e| face[..e].iter().position(|&i| i == face[e]).map(|d| (d, e)))
    {
        Some((d, e)) => Err(Invalid(format!(
            "face {}: entries {} and {} are the same vertex {}",
            f + 1,
            d + 1,
            e + 1,
            face[e] + 1
        ))),
        None => Ok(()),
    }
}

/// The face has an area, is planar to `TOL · size` and strictly convex.
fn check_face(v: &[Vec3], face: &[usize], f: usize, size: f64) -> Result<(), Invalid> {
    let fan = fan_normal(v, face);
    if norm(&fan) <= TOL * size * size {
        return Err(Invalid(format!(
            "face {} has no area: its vertices are collinear",
            f + 1
        )));
    }
    let n = fan / norm(&fan);
    let corners: Vec<Vec3> = face.iter().map(|&j| v[j]).collect();
    let centre = corners.iter().sum::<Vec3>() / corners.len() as f64;
    let off = corners
        .iter()
        .map(|p| (p - centre).dot(&n).abs())
        .fold(0.0, f64::max);
    if off > TOL * size {
        return Err(Invalid(format!(
            "face {} is not planar: its vertices lie up to {off:e} off a common plane \
             (at most {:e}, 1e-9 of the solid's size, is allowed)",
            f + 1,
            TOL * size
        )));
    }
    check_convex_loop(&corners, &n, &format!("face {}", f + 1), |e| face[e] + 1)
}

/// Reverses the face if its normal points towards the vertex centroid.
fn orient_outward(
    v: &[Vec3],
    face: &mut [usize],
    f: usize,
    centre: &Vec3,
    size: f64,
) -> Result<(), Invalid> {
    let fan = fan_normal(v, face);
    let side = (v[face[0]] - centre).dot(&(fan / norm(&fan)));
    if side.abs() <= TOL * size {
        return Err(Invalid(format!(
            "the solid is flat: its centre lies in the plane of face {}",
            f + 1
        )));
    }
    if side < 0.0 {
        face.reverse();
    }
    Ok(())
}

/// No vertex lies outside the plane of any (outward) face.
fn check_solid_convex(v: &[Vec3], faces: &[Vec<usize>], size: f64) -> Result<(), Invalid> {
    for (f, face) in faces.iter().enumerate() {
        let fan = fan_normal(v, face);
        let n = fan / norm(&fan);
        let p = v[face[0]];
        if let Some(j) = (0..v.len()).find(|&j| (v[j] - p).dot(&n) > TOL * size) {
            return Err(Invalid(format!(
                "the solid is not convex: vertex {} lies {:e} outside the plane of face {}",
                j + 1,
                (v[j] - p).dot(&n),
                f + 1
            )));
        }
    }
    Ok(())
}

/// Every edge is run once each way by two faces, and every vertex is on a face.
fn check_closed(faces: &[Vec<usize>], n: usize) -> Result<(), Invalid> {
    let mut runs: Vec<(usize, usize, usize)> = faces
        .iter()
        .enumerate()
        .flat_map(|(f, face)| loop_pairs(face).map(move |(&a, &b)| (a, b, f)))
        .collect();
    runs.sort_unstable();
    if let Some(w) = runs
        .windows(2)
        .find(|w| w[0].0 == w[1].0 && w[0].1 == w[1].1)
    {
        return Err(Invalid(format!(
            "faces {} and {} overlap: both run from vertex {} to vertex {}",
            w[0].2 + 1,
            w[1].2 + 1,
            w[0].0 + 1,
            w[0].1 + 1
        )));
    }
    let twin = |&(a, b, _): &(usize, usize, usize)| {
        runs.binary_search_by(|r| (r.0, r.1).cmp(&(b, a))).is_ok()
    };
    if let Some(&(a, b, f)) = runs.iter().find(|r| !twin(r)) {
        return Err(Invalid(format!(
            "the edge from vertex {} to vertex {} of face {} belongs to no other face: \
             the faces do not close up into a solid",
            a + 1,
            b + 1,
            f + 1
        )));
    }
    match (0..n).find(|&j| !runs.iter().any(|r| r.0 == j)) {
        Some(j) => Err(Invalid(format!("vertex {} is on no face", j + 1))),
        None => Ok(()),
    }
}
