//! Tests: the closed forms against adaptive Gauss–Kronrod quadrature, distances and
//! penetrations on hand-checked cases, motion, validation messages, and degenerate points.

use super::kernel::{face_normal, fan_normal, loop_pairs};
use super::*;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

/// Gauss–Kronrod 7–15 abscissae on [−1, 1] (the Gauss nodes are the odd entries and 0).
const XGK: [f64; 8] = [
    0.991_455_371_120_812_6,
    0.949_107_912_342_758_5,
    0.864_864_423_359_769_1,
    0.741_531_185_599_394_4,
    0.586_087_235_467_691_1,
    0.405_845_151_377_397_2,
    0.207_784_955_007_898_5,
    0.0,
];
/// Kronrod weights for `XGK`.
const WGK: [f64; 8] = [
    0.022_935_322_010_529_22,
    0.063_092_092_629_978_55,
    0.104_790_010_322_250_2,
    0.140_653_259_715_525_9,
    0.169_004_726_639_267_9,
    0.190_350_578_064_785_4,
    0.204_432_940_075_298_9,
    0.209_482_141_084_727_8,
];
/// Gauss weights for `XGK[1]`, `XGK[3]`, `XGK[5]` and 0.
const WG: [f64; 4] = [
    0.129_484_966_168_869_7,
    0.279_705_391_489_276_7,
    0.381_830_050_505_118_9,
    0.417_959_183_673_469_4,
];

/// A vector as plain numbers: the quadrature runs millions of kernel calls, so it avoids
/// generic vector arithmetic (slow in unoptimised test builds).
type V = [f64; 3];

fn axpy(y: &mut V, a: f64, x: &V) {
    for k in 0..3 {
        y[k] += a * x[k];
    }
}

fn length(v: &V) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

/// One Gauss–Kronrod 7–15 step on [a, b]: the Kronrod estimate and ‖Kronrod − Gauss‖.
fn gk15(f: &dyn Fn(f64) -> V, a: f64, b: f64) -> (V, f64) {
    let (c, h) = (0.5 * (a + b), 0.5 * (b - a));
    let fc = f(c);
    let (mut k, mut g) = ([0.0; 3], [0.0; 3]);
    axpy(&mut k, WGK[7], &fc);
    axpy(&mut g, WG[3], &fc);
    for j in 0..7 {
        let (lo, hi) = (f(c - h * XGK[j]), f(c + h * XGK[j]));
        for s in [lo, hi] {
            axpy(&mut k, WGK[j], &s);
            if j % 2 == 1 {
                axpy(&mut g, WG[j / 2], &s);
            }
        }
    }
    let diff = [k[0] - g[0], k[1] - g[1], k[2] - g[2]];
    (k.map(|c| c * h), length(&diff) * h.abs())
}

/// Globally adaptive GK15 (split the worst piece) until the error estimate is below
/// `rel` times the norm of the result.
fn integrate(f: &dyn Fn(f64) -> V, a: f64, b: f64, rel: f64) -> V {
    let first = gk15(f, a, b);
    let (mut total, mut err) = first;
    let mut parts = vec![(a, b, first)];
    while err > rel * length(&total) && parts.len() < 2000 {
        let worst = (0..parts.len())
            .max_by(|&i, &j| parts[i].2 .1.total_cmp(&parts[j].2 .1))
            .unwrap();
        let (a, b, (value, e)) = parts.swap_remove(worst);
        let m = 0.5 * (a + b);
        for (lo, hi) in [(a, m), (m, b)] {
            let (piece, pe) = gk15(f, lo, hi);
            axpy(&mut total, 1.0, &piece);
            err += pe;
            parts.push((lo, hi, (piece, pe)));
        }
        axpy(&mut total, -1.0, &value);
        err -= e;
    }
    let mut sum = [0.0; 3];
    parts.iter().for_each(|p| axpy(&mut sum, 1.0, &p.2 .0));
    sum
}

/// The integrand `(x − β)/‖x − β‖³` at `β = p + u e1 + w e2`.
fn kernel(x: &V, p: &V, e1: &V, u: f64, e2: &V, w: f64) -> V {
    let d: V = std::array::from_fn(|k| x[k] - p[k] - u * e1[k] - w * e2[k]);
    let r = length(&d);
    d.map(|c| c / (r * r * r))
}

/// `∫ (x − β)/‖x − β‖³ ds` over the segment p → q by quadrature, each half measured from
/// its own end (so that points near a vertex keep their digits).
fn segment_reference(x: &Vec3, p: &Vec3, q: &Vec3) -> Vec3 {
    let half = |from: &Vec3, to: &Vec3| {
        let (xa, pa, ea): (V, V, V) = ((*x).into(), (*from).into(), (to - from).into());
        Vec3::from(integrate(
            &|s| kernel(&xa, &pa, &ea, s, &[0.0; 3], 0.0),
            0.0,
            0.5,
            1e-13,
        ))
    };
    (half(p, q) + half(q, p)) * (q - p).norm()
}

/// `∫ (x − β)/‖x − β‖³ dA` over the triangle (p, q, r) by nested quadrature.
fn triangle_reference(x: &Vec3, p: &Vec3, q: &Vec3, r: &Vec3) -> Vec3 {
    let (e1, e2) = (q - p, r - p);
    let (xa, pa, e1a, e2a): (V, V, V, V) = ((*x).into(), (*p).into(), e1.into(), e2.into());
    let inner = |u: f64| integrate(&|w| kernel(&xa, &pa, &e1a, u, &e2a, w), 0.0, 1.0 - u, 1e-11);
    Vec3::from(integrate(&inner, 0.0, 1.0, 1e-10)) * e1.cross(&e2).norm()
}

/// The boundary integral (36) of a validated shape by quadrature.
fn reference(shape: &Shape, x: &Vec3) -> Vec3 {
    match shape {
        Shape::Point(s) => (x - s) / (x - s).norm().powi(3),
        Shape::Polygon(v) => (0..v.len())
            .map(|i| segment_reference(x, &v[i], &v[(i + 1) % v.len()]))
            .sum(),
        Shape::Polyhedron { vertices: v, faces } => faces
            .iter()
            .flat_map(|f| f[1..].windows(2).map(move |w| (f[0], w[0], w[1])))
            .map(|(i, j, k)| triangle_reference(x, &v[i], &v[j], &v[k]))
            .sum(),
    }
}

fn still(shape: Shape) -> Obstacle {
    Obstacle {
        name: "o".into(),
        shape,
        motion: Motion::Static,
    }
}

fn v2(x: f64, y: f64) -> Vec3 {
    Vec3::new(x, y, 0.0)
}

fn hexagon() -> Shape {
    let corners = [
        (0.0, 0.0),
        (2.0, -0.5),
        (3.0, 1.0),
        (2.5, 2.5),
        (0.5, 2.8),
        (-0.7, 1.2),
    ];
    Shape::polygon(corners.iter().map(|&(x, y)| v2(x, y)).collect()).unwrap()
}

fn tetrahedron() -> Shape {
    let v = vec![
        Vec3::new(0.0, 0.0, 0.0),
        Vec3::new(1.3, 0.1, -0.2),
        Vec3::new(0.2, 1.1, 0.3),
        Vec3::new(0.1, 0.3, 0.9),
    ];
    Shape::polyhedron(
        v,
        vec![vec![0, 1, 2], vec![0, 1, 3], vec![0, 2, 3], vec![1, 2, 3]],
    )
    .unwrap()
}

fn slab() -> Shape {
    Shape::cuboid(Vec3::new(-1.0, 0.0, -0.5), Vec3::new(1.0, 0.5, 0.5)).unwrap()
}

/// Largest ‖closed form − quadrature‖ / ‖quadrature‖ over the points.
fn worst_error(o: &Obstacle, points: &[Vec3]) -> f64 {
    points
        .iter()
        .map(|x| {
            let r = reference(&o.shape, x);
            let err = (o.field(x, 0.0) - r).norm() / r.norm();
            assert!(err.is_finite(), "at {x:?}: {err}");
            err
        })
        .fold(0.0, f64::max)
}

/// Random points outside the obstacle, at least `gap` from it, in its box widened by `pad`.
fn outside_points(
    o: &Obstacle,
    count: usize,
    pad: f64,
    gap: f64,
    planar: bool,
    seed: u64,
) -> Vec<Vec3> {
    let v = match &o.shape {
        Shape::Polygon(v) | Shape::Polyhedron { vertices: v, .. } => v,
        Shape::Point(_) => unreachable!(),
    };
    let lo = v.iter().fold(v[0], |m, p| m.inf(p)).add_scalar(-pad);
    let hi = v.iter().fold(v[0], |m, p| m.sup(p)).add_scalar(pad);
    let mut rng = StdRng::seed_from_u64(seed);
    let mut points = Vec::new();
    while points.len() < count {
        let mut x = Vec3::from_fn(|k, _| rng.random_range(lo[k]..hi[k]));
        if planar {
            x.z = 0.0;
        }
        if o.distance(&x, 0.0) >= gap {
            points.push(x);
        }
    }
    points
}

/// Points at distances 10^[−4, 0] outside random spots of the polygon's edges (and their lines).
fn near_edge_points(v: &[Vec3], count: usize, seed: u64) -> Vec<Vec3> {
    let mut rng = StdRng::seed_from_u64(seed);
    (0..count)
        .map(|_| {
            let i = rng.random_range(0..v.len());
            let (p, q) = (v[i], v[(i + 1) % v.len()]);
            let e = q - p;
            let outward = Vec3::new(e.y, -e.x, 0.0).normalize();
            p + e * rng.random_range(-0.3..1.3) + outward * 10f64.powf(rng.random_range(-4.0..0.0))
        })
        .collect()
}

#[test]
fn polygon_field_matches_quadrature() {
    let o = still(hexagon());
    let Shape::Polygon(v) = &o.shape else {
        unreachable!()
    };
    let far = worst_error(&o, &outside_points(&o, 1000, 3.0, 1e-3, true, 1));
    let near = worst_error(&o, &near_edge_points(v, 300, 2));
    let lifted = worst_error(&o, &outside_points(&o, 200, 2.0, 1e-2, false, 3));
    println!("polygon relative errors: far {far:e}, near {near:e}, off-plane {lifted:e}");
    assert!(
        far <= 1e-9 && near <= 1e-9 && lifted <= 1e-9,
        "{far:e} {near:e} {lifted:e}"
    );
}

#[test]
fn polygon_field_on_edge_lines_is_the_limit() {
    let o = still(hexagon());
    let Shape::Polygon(v) = &o.shape else {
        unreachable!()
    };
    let mut worst: f64 = 0.0;
    for i in 0..v.len() {
        let (p, q) = (v[i], v[(i + 1) % v.len()]);
        for s in [1.0 + 1e-6, 1.001, 1.5, 3.0, 20.0, -1e-6, -0.01, -0.7, -9.0] {
            let x = p + (q - p) * s;
            if o.distance(&x, 0.0) > 0.0 {
                let r = reference(&o.shape, &x);
                worst = worst.max((o.field(&x, 0.0) - r).norm() / r.norm());
            }
        }
    }
    println!("polygon on extended edge lines: worst relative error {worst:e}");
    assert!(worst <= 1e-9, "{worst:e}");
    // the h⊥ term vanishes continuously: a hair off the line changes nothing visible
    let x = v[1] + (v[1] - v[0]) * 0.5;
    let n = Vec3::new(-(v[1] - v[0]).y, (v[1] - v[0]).x, 0.0).normalize() * 1e-12;
    let (on, off) = (o.field(&x, 0.0), o.field(&(x + n), 0.0));
    assert!((on - off).norm() <= 1e-10 * on.norm(), "{on:?} {off:?}");
}

#[test]
fn polyhedron_field_matches_quadrature() {
    for (name, shape, seed) in [("box", slab(), 4), ("tetrahedron", tetrahedron(), 5)] {
        let o = still(shape);
        let worst = worst_error(&o, &outside_points(&o, 1000, 1.5, 0.05, false, seed));
        println!("{name}: worst relative error {worst:e} over 1000 points");
        assert!(worst <= 1e-9, "{name}: {worst:e}");
    }
}

#[test]
fn polyhedron_field_in_face_planes_and_on_edge_lines() {
    let o = still(slab());
    let points = [
        Vec3::new(1.5, 0.25, 0.5),  // in the plane z = 0.5 of the top face
        Vec3::new(0.3, -0.7, 0.5),  // same plane, beside another edge
        Vec3::new(1.5, 0.5, 0.5),   // on the line of the top +y edge
        Vec3::new(-3.0, 0.0, -0.5), // on the line of a bottom edge
        Vec3::new(1.0, 0.5, 2.0),   // on the line of a vertical edge
        Vec3::new(1.3, 0.8, 0.9),   // in the diagonal region of a vertex
    ];
    for x in points {
        let r = reference(&o.shape, &x);
        let err = (o.field(&x, 0.0) - r).norm() / r.norm();
        assert!(err <= 1e-9, "at {x:?}: {err:e}");
    }
}

#[test]
fn point_field_is_34() {
    let o = still(Shape::Point(v2(1.0, 2.0)));
    let f = o.field(&v2(4.0, 6.0), 0.0);
    assert!(
        (f - Vec3::new(3.0, 4.0, 0.0) / 125.0).norm() <= 1e-17,
        "{f:?}"
    );
    assert_eq!(o.field(&v2(1.0, 2.0), 0.0), Vec3::zeros());
}

/// Distances at which the sweep probes, from the smallest subnormal to the largest finite.
const SCALES: [f64; 22] = [
    5e-324,
    1e-320,
    1e-300,
    1e-200,
    1e-160,
    1e-150,
    1e-100,
    1e-50,
    1e-20,
    1e-12,
    1e-8,
    1e-3,
    1.0,
    1e3,
    1e10,
    1e50,
    1e99,
    1e101,
    1e150,
    1e200,
    1e300,
    f64::MAX,
];

/// An anchor on the boundary: the point, a direction `c` of its normal cone (so that
/// `(p + s c − β)·c ≥ s` for every β of the obstacle) and the edge lines through it.
type Anchor = (Vec3, Vec3, Vec<Vec3>);

/// Every vertex, edge midpoint and (3D) face centre of a validated shape.
fn anchors(shape: &Shape) -> Vec<Anchor> {
    match shape {
        Shape::Polygon(v) => {
            let n = v.len();
            let dir = |i: usize| (v[(i + 1) % n] - v[i]).normalize();
            let normal = |i: usize| Vec3::new(dir(i).y, -dir(i).x, 0.0);
            let before = |i: usize| (i + n - 1) % n;
            let corners = (0..n).map(|i| {
                let lines = vec![dir(i), -dir(i), dir(before(i)), -dir(before(i))];
                (v[i], (normal(i) + normal(before(i))).normalize(), lines)
            });
            let edges = (0..n).map(|i| {
                (
                    (v[i] + v[(i + 1) % n]) / 2.0,
                    normal(i),
                    vec![dir(i), -dir(i)],
                )
            });
            corners.chain(edges).collect()
        }
        Shape::Polyhedron { vertices: v, faces } => {
            let normals: Vec<Vec3> = faces.iter().map(|f| face_normal(v, f)).collect();
            let runs: Vec<(usize, usize, Vec3)> = faces
                .iter()
                .zip(&normals)
                .flat_map(|(f, n)| loop_pairs(f).map(move |(&i, &j)| (i, j, *n)))
                .collect();
            let line = |i: usize, j: usize| (v[j] - v[i]).normalize();
            let corners = (0..v.len()).map(|i| {
                let around: Vec3 = runs.iter().filter(|r| r.0 == i).map(|r| r.2).sum();
                let lines = runs
                    .iter()
                    .filter(|r| r.0 == i)
                    .flat_map(|r| [line(i, r.1), -line(i, r.1)]);
                (v[i], around.normalize(), lines.collect())
            });
            let edges = runs.iter().map(|&(i, j, n)| {
                let twin = runs.iter().find(|r| (r.0, r.1) == (j, i)).unwrap().2;
                (
                    (v[i] + v[j]) / 2.0,
                    (n + twin).normalize(),
                    vec![line(i, j), line(j, i)],
                )
            });
            let centres = faces.iter().zip(&normals).map(|(f, n)| {
                (
                    f.iter().map(|&i| v[i]).sum::<Vec3>() / f.len() as f64,
                    *n,
                    vec![],
                )
            });
            corners.chain(edges).chain(centres).collect()
        }
        Shape::Point(_) => unreachable!(),
    }
}

/// The field at `x` is finite, and zero if `x` is a penetration.
fn assert_finite(o: &Obstacle, x: &Vec3) -> Vec3 {
    let f = o.field(x, 0.0);
    assert!(
        f.iter().all(|c| c.is_finite()),
        "{:?} at {x:?}: {f:?}",
        o.shape
    );
    if o.penetrated(x, 0.0) {
        assert_eq!(f, Vec3::zeros(), "penetrated at {x:?}");
    }
    f
}

#[test]
fn fields_are_finite_at_degenerate_points() {
    let square = Shape::Polygon(vec![v2(0.0, 0.0), v2(1.0, 0.0), v2(1.0, 1.0), v2(0.0, 1.0)]);
    let axes = [
        Vec3::x(),
        Vec3::y(),
        Vec3::z(),
        -Vec3::x(),
        -Vec3::y(),
        -Vec3::z(),
    ];
    let (mut probed, mut outward) = (0, 0);
    for shape in [square, hexagon(), slab(), tetrahedron()] {
        let o = still(shape);
        for (p, c, lines) in anchors(&o.shape) {
            assert_finite(&o, &p);
            for s in SCALES {
                let pushed = p + c * s;
                let f = assert_finite(&o, &pushed);
                // pushed out along the normal cone (by a representable step), the field
                // points out too
                if s <= 1e150 && pushed != p && (pushed - p).norm() >= 0.5 * s {
                    assert!(f.dot(&c) > 0.0, "{:?} at {pushed:?}: {f:?}", o.shape);
                    outward += 1;
                }
                for dir in lines.iter().chain(&axes).chain([&-c]) {
                    assert_finite(&o, &(p + dir * s));
                }
                probed += 2 + lines.len() + axes.len();
            }
        }
    }
    for scale in SCALES {
        let o = still(Shape::Point(Vec3::zeros()));
        let x = Vec3::new(0.6, 0.0, 0.8) * scale;
        let f = o.field(&x, 0.0);
        let expected = (1.0 / scale / scale).min(FIELD_CAP);
        if expected > 0.0 {
            assert!(
                ((f / expected).norm() - 1.0).abs() <= 1e-12,
                "{scale:e}: {f:?}"
            );
        } else {
            assert_eq!(f, Vec3::zeros(), "{scale:e}: the true field underflows");
        }
        probed += 1;
    }
    println!("{probed} degenerate points probed, {outward} of them checked to point outward");
    assert!(outward > 500);
}

/// The perimeter of a polygon, the surface area of a polyhedron.
fn total_charge(shape: &Shape) -> f64 {
    match shape {
        Shape::Polygon(v) => (0..v.len())
            .map(|i| (v[(i + 1) % v.len()] - v[i]).norm())
            .sum(),
        Shape::Polyhedron { vertices: v, faces } => faces
            .iter()
            .flat_map(|f| f[1..].windows(2).map(move |w| (f[0], w[0], w[1])))
            .map(|(i, j, k)| (v[j] - v[i]).cross(&(v[k] - v[i])).norm() / 2.0)
            .sum(),
        Shape::Point(_) => 1.0,
    }
}

#[test]
fn far_fields_are_accurate_and_become_the_total_charge() {
    for (shape, dir) in [
        (slab(), Vec3::new(0.48, 0.6, 0.64)),
        (tetrahedron(), Vec3::new(-0.48, 0.6, -0.64)),
        (hexagon(), Vec3::new(0.6, 0.8, 0.0)),
    ] {
        let charge = total_charge(&shape);
        let o = still(shape);
        // across the switch to the total charge (at 1e5 reaches for a polyhedron)
        for d in [1e2, 1e4, 1e5, 3e5, 1e6, 1e8, 1e12] {
            let (x, r) = (dir * d, reference(&o.shape, &(dir * d)));
            let err = (o.field(&x, 0.0) - r).norm() / r.norm();
            assert!(err <= 1e-10, "{:?} at {d:e}: {err:e}", o.shape);
        }
        for d in [1e20, 1e99, 1e101, 1e150] {
            let f = o.field(&(dir * d), 0.0) * d * d;
            assert!((f - dir * charge).norm() <= 1e-12 * charge, "{d:e}: {f:?}");
        }
    }
}

#[test]
fn distance_and_penetration_of_a_polygon() {
    let o = still(
        Shape::polygon(vec![v2(0.0, 0.0), v2(1.0, 0.0), v2(1.0, 1.0), v2(0.0, 1.0)]).unwrap(),
    );
    for (x, d) in [
        (v2(0.5, 0.5), 0.0),
        (v2(1.0, 0.5), 0.0),
        (v2(1.0, 1.0), 0.0),
        (v2(1.3, 1.4), 0.5),
        (v2(0.5, -0.25), 0.25),
        (v2(-2.0, 0.0), 2.0),
    ] {
        assert!((o.distance(&x, 0.0) - d).abs() <= 1e-15, "{x:?}");
        assert_eq!(o.penetrated(&x, 0.0), d == 0.0, "{x:?}");
    }
}

#[test]
fn distance_and_penetration_of_a_polyhedron() {
    let o = still(Shape::cuboid(Vec3::zeros(), Vec3::new(1.0, 1.0, 1.0)).unwrap());
    for (x, d) in [
        (Vec3::new(0.5, 0.5, 0.5), 0.0),
        (Vec3::new(0.5, 0.5, 1.0), 0.0),
        (Vec3::new(1.0, 1.0, 0.5), 0.0),
        (Vec3::new(1.0, 1.0, 1.0), 0.0),
        (Vec3::new(0.5, 0.5, 1.25), 0.25),
        (Vec3::new(1.3, 1.4, 0.5), 0.5),
        (Vec3::new(1.1, 1.2, 1.2), 0.3),
        (Vec3::new(-0.3, 0.5, -0.4), 0.5),
    ] {
        assert!(
            (o.distance(&x, 0.0) - d).abs() <= 1e-15,
            "{x:?}: {}",
            o.distance(&x, 0.0)
        );
        assert_eq!(o.penetrated(&x, 0.0), d == 0.0, "{x:?}");
    }
    // the corner tetrahedron x, y, z ≥ 0, x + y + z ≤ 1, faces given in mixed orientation
    let corner = vec![Vec3::zeros(), Vec3::x(), Vec3::y(), Vec3::z()];
    let faces = vec![vec![0, 1, 2], vec![0, 1, 3], vec![0, 3, 2], vec![1, 2, 3]];
    let t = still(Shape::polyhedron(corner, faces).unwrap());
    for (x, d) in [
        (Vec3::new(0.25, 0.25, 0.25), 0.0),
        (Vec3::new(0.5, 0.5, 0.0), 0.0),
        (Vec3::new(0.0, 0.0, 1.0), 0.0),
        (Vec3::new(0.2, 0.2, -0.3), 0.3),
        (Vec3::new(-0.1, -0.1, -0.1), 0.03f64.sqrt()),
        (Vec3::new(0.5, 0.5, 0.5), 0.5 / 3f64.sqrt()),
        (Vec3::new(1.0, 1.0, -1.0), 1.5f64.sqrt()),
    ] {
        assert!(
            (t.distance(&x, 0.0) - d).abs() <= 1e-15,
            "{x:?}: {}",
            t.distance(&x, 0.0)
        );
        assert_eq!(t.penetrated(&x, 0.0), d == 0.0, "{x:?}");
    }
}

#[test]
fn distance_and_penetration_of_a_point() {
    let o = still(Shape::Point(v2(2.5, 5.0)));
    assert!(o.penetrated(&v2(2.5, 5.0), 0.0));
    assert_eq!(o.distance(&v2(2.5, 5.0), 0.0), 0.0);
    let origin = still(Shape::Point(Vec3::zeros()));
    assert!(!origin.penetrated(&v2(0.0, 1e-300), 0.0) && origin.penetrated(&Vec3::zeros(), 0.0));
    assert_eq!(origin.distance(&v2(0.0, 1e-300), 0.0), 1e-300);
    assert_eq!(o.distance(&v2(5.5, 9.0), 0.0), 5.0);
}

#[test]
fn obstacles_move() {
    let fly = Obstacle {
        name: "fly".into(),
        shape: Shape::Point(Vec3::zeros()),
        motion: Motion::Velocity(v2(1.0, 0.5)),
    };
    assert_eq!(fly.motion.offset(2.0), v2(2.0, 1.0));
    assert_eq!(fly.distance(&v2(5.0, 5.0), 2.0), 5.0);
    assert!(fly.penetrated(&v2(2.0, 1.0), 2.0) && !fly.penetrated(&v2(2.0, 1.0), 0.0));
    assert_eq!(
        fly.field(&v2(5.0, 5.0), 2.0),
        Vec3::new(3.0, 4.0, 0.0) / 125.0
    );

    let path = Motion::waypoints(vec![v2(0.0, 0.0), v2(3.0, 0.0), v2(3.0, 4.0)], 2.0).unwrap();
    for (t, at) in [
        (-1.0, v2(0.0, 0.0)),
        (0.5, v2(1.0, 0.0)),
        (2.5, v2(3.0, 2.0)),
        (100.0, v2(3.0, 4.0)),
    ] {
        assert_eq!(path.offset(t), at, "t = {t}");
    }
    let square =
        Shape::polygon(vec![v2(0.0, 0.0), v2(1.0, 0.0), v2(1.0, 1.0), v2(0.0, 1.0)]).unwrap();
    let walker = Obstacle {
        name: "w".into(),
        shape: square,
        motion: path,
    };
    assert!(walker.penetrated(&v2(3.5, 2.5), 2.5) && !walker.penetrated(&v2(3.5, 2.5), 0.0));
    assert_eq!(
        walker.distance(&v2(3.5, 2.5), 0.0),
        (2.5f64 * 2.5 + 1.5 * 1.5).sqrt()
    );
    assert_eq!(walker.field(&v2(3.5, 2.5), 2.5), Vec3::zeros());
}

#[test]
fn polygons_are_validated() {
    let err = |v: &[(f64, f64)]| {
        Shape::polygon(v.iter().map(|&(x, y)| v2(x, y)).collect())
            .unwrap_err()
            .0
    };
    let reflex = err(&[(0.0, 0.0), (2.0, 0.0), (2.0, 2.0), (1.0, 0.5), (0.0, 2.0)]);
    assert!(
        reflex.contains("vertex 4") && reflex.contains("not convex"),
        "{reflex}"
    );
    let straight = err(&[(0.0, 0.0), (1.0, 0.0), (2.0, 0.0), (2.0, 2.0), (0.0, 2.0)]);
    assert!(
        straight.contains("vertex 2") && straight.contains("line"),
        "{straight}"
    );
    let repeat = err(&[(0.0, 0.0), (1.0, 0.0), (1.0, 0.0), (0.0, 1.0)]);
    assert!(
        repeat.contains("vertex 3") && repeat.contains("repeats"),
        "{repeat}"
    );
    let star = (0..5).map(|k| {
        let a = std::f64::consts::TAU * (2 * k) as f64 / 5.0;
        (a.cos(), a.sin())
    });
    let star = err(&star.collect::<Vec<_>>());
    assert!(
        star.contains("crosses itself") && star.contains("2 times"),
        "{star}"
    );
    assert!(err(&[(0.0, 0.0), (1.0, 0.0)]).contains("at least 3 vertices, got 2"));
    let lifted = Shape::polygon(vec![v2(0.0, 0.0), Vec3::new(1.0, 0.0, 0.1), v2(0.0, 1.0)]);
    assert!(lifted.unwrap_err().0.contains("vertex 2 has z = 0.1"));
    let huge = err(&[(0.0, 0.0), (1e90, 0.0), (0.0, 1.0)]);
    assert!(huge.contains("vertex 2"), "{huge}");

    let clockwise = vec![v2(0.0, 0.0), v2(0.0, 1.0), v2(1.0, 1.0), v2(1.0, 0.0)];
    let mut ccw = clockwise.clone();
    ccw.reverse();
    assert_eq!(
        Shape::polygon(clockwise).unwrap(),
        Shape::Polygon(ccw.clone())
    );
    assert_eq!(Shape::polygon(ccw.clone()).unwrap(), Shape::Polygon(ccw));
}

fn cube_faces() -> Vec<Vec<usize>> {
    let Shape::Polyhedron { faces, .. } =
        Shape::cuboid(Vec3::zeros(), Vec3::new(1.0, 1.0, 1.0)).unwrap()
    else {
        unreachable!()
    };
    faces
}

fn cube_vertices() -> Vec<Vec3> {
    (0..8)
        .map(|i| Vec3::new((i & 1) as f64, (i >> 1 & 1) as f64, (i >> 2 & 1) as f64))
        .collect()
}

#[test]
fn polyhedra_are_validated() {
    let mut bent = cube_vertices();
    bent[7].z += 0.01;
    let err = Shape::polyhedron(bent, cube_faces()).unwrap_err().0;
    assert!(err.contains("face 2 is not planar"), "{err}");

    // a bipyramid whose lower apex is pushed up into the upper pyramid: closed but dented
    let dented = vec![
        Vec3::new(0.0, 0.0, 0.0),
        Vec3::new(2.0, 0.0, 0.0),
        Vec3::new(0.0, 2.0, 0.0),
        Vec3::new(0.5, 0.5, 1.0),
        Vec3::new(0.5, 0.5, 0.5),
    ];
    let faces = vec![
        vec![0, 1, 3],
        vec![1, 2, 3],
        vec![2, 0, 3],
        vec![1, 0, 4],
        vec![2, 1, 4],
        vec![0, 2, 4],
    ];
    let err = Shape::polyhedron(dented, faces).unwrap_err().0;
    assert!(err.contains("not convex"), "{err}");

    let open = Shape::polyhedron(cube_vertices(), cube_faces()[..5].to_vec())
        .unwrap_err()
        .0;
    assert!(open.contains("do not close up"), "{open}");
    let mut faces = cube_faces();
    faces[3][1] = 8;
    let err = Shape::polyhedron(cube_vertices(), faces).unwrap_err().0;
    assert!(
        err.contains("face 4: entry 2") && err.contains("there are 8"),
        "{err}"
    );
    let mut faces = cube_faces();
    faces[2][3] = faces[2][0];
    let err = Shape::polyhedron(cube_vertices(), faces).unwrap_err().0;
    assert!(err.contains("face 3: entries 1 and 4"), "{err}");

    // faces given inward are turned outward
    let mut inward = cube_faces();
    inward[0].reverse();
    inward[4].reverse();
    let Shape::Polyhedron { vertices, faces } = Shape::polyhedron(cube_vertices(), inward).unwrap()
    else {
        unreachable!()
    };
    assert_eq!(faces[1], cube_faces()[1]);
    assert_ne!(
        faces[0],
        cube_faces()[0].iter().rev().copied().collect::<Vec<_>>()
    );
    let centre = Vec3::new(0.5, 0.5, 0.5);
    for f in &faces {
        assert!(
            fan_normal(&vertices, f).dot(&(vertices[f[0]] - centre)) > 0.0,
            "{f:?}"
        );
    }
}

#[test]
fn cuboids_are_validated() {
    let err = Shape::cuboid(Vec3::zeros(), Vec3::new(1.0, 0.0, 1.0))
        .unwrap_err()
        .0;
    assert!(err.contains("min.y = 0 is not below max.y = 0"), "{err}");
    let err = Shape::cuboid(Vec3::new(0.0, 0.0, 2.0), Vec3::new(1.0, 1.0, 1.0))
        .unwrap_err()
        .0;
    assert!(err.contains("min.z"), "{err}");
    assert!(Shape::cuboid(Vec3::zeros(), Vec3::new(f64::NAN, 1.0, 1.0)).is_err());
    let Shape::Polyhedron { vertices, faces } =
        Shape::cuboid(Vec3::zeros(), Vec3::new(1.0, 2.0, 3.0)).unwrap()
    else {
        unreachable!()
    };
    assert_eq!(
        (vertices.len(), faces.len(), vertices[7]),
        (8, 6, Vec3::new(1.0, 2.0, 3.0))
    );
    assert_eq!(faces, cube_faces());
}

#[test]
fn waypoints_are_validated() {
    let fault = |p: Vec<Vec3>| Motion::waypoints(p, 1.0).unwrap_err().0;
    assert!(fault(vec![]).contains("at least 2 points"));
    assert!(fault(vec![Vec3::zeros()]).contains("got 1"));
    assert!(fault(vec![Vec3::zeros(), v2(f64::NAN, 0.0)]).contains("waypoint 2"));
    assert!(fault(vec![v2(1.0, 0.0), v2(2.0, 0.0)]).contains("waypoint 1 must be the zero offset"));
    let repeat = vec![Vec3::zeros(), v2(1.0, 0.0), v2(1.0, 0.0), v2(2.0, 0.0)];
    assert!(fault(repeat.clone()).contains("waypoint 3 repeats waypoint 2"));
    assert_eq!(WaypointFault::find(&repeat), Some(WaypointFault::Repeat(2)));
    assert_eq!(WaypointFault::Repeat(2).index(), Some(2));
    assert_eq!(WaypointFault::TooFew(1).index(), None);
    let back_and_forth = vec![Vec3::zeros(), v2(1.0, 0.0), Vec3::zeros()];
    assert_eq!(WaypointFault::find(&back_and_forth), None);
    assert!(Motion::waypoints(back_and_forth, 0.0)
        .unwrap_err()
        .0
        .contains("positive"));
}

#[test]
fn outlines_list_each_edge_once() {
    assert_eq!(Shape::Point(Vec3::zeros()).outline().edges().count(), 0);
    let triangle = Shape::polygon(vec![v2(0.0, 0.0), v2(1.0, 0.0), v2(0.0, 1.0)]).unwrap();
    let edges: Vec<_> = triangle.outline().edges().collect();
    assert_eq!(edges, [(0, 1), (1, 2), (2, 0)]);
    let cube = Shape::cuboid(Vec3::zeros(), Vec3::new(1.0, 1.0, 1.0)).unwrap();
    let mut edges: Vec<_> = cube.outline().edges().collect();
    edges.sort_unstable();
    edges.dedup();
    assert_eq!(edges.len(), 12);
    assert_eq!(cube.outline().edges().count(), 12);
}

/// An axis-aligned box obstacle `[lo, hi]` moving with `motion`.
fn block(lo: [f64; 3], hi: [f64; 3], motion: Motion) -> Obstacle {
    Obstacle {
        name: "b".into(),
        shape: Shape::cuboid(Vec3::from(lo), Vec3::from(hi)).unwrap(),
        motion,
    }
}

#[test]
fn the_gap_is_the_distance_between_the_obstacles() {
    // two walls with parallel faces 0.8 apart: a vertex of one is nearest the other
    let left = block([-3.0, 6.0, -1.0], [-0.4, 10.0, 1.0], Motion::Static);
    let right = block([0.4, 6.0, -1.0], [3.0, 10.0, 1.0], Motion::Static);
    assert!((left.gap(&right, 0.0) - 0.8).abs() < 1e-15);
    // crossed bars, one 1.0 above the other: the nearest points lie inside an edge of each
    // (no vertex of either is within 4 of the other)
    let low = block([0.0, 0.0, 0.0], [1.0, 10.0, 1.0], Motion::Static);
    let high = block([-10.0, 4.0, 2.0], [10.0, 5.0, 3.0], Motion::Static);
    assert_eq!(low.gap(&high, 0.0), 1.0);
    assert_eq!(high.gap(&low, 0.0), 1.0);
    // apart by 1 in x and 1 in z, overlapping in y: √2
    let beside = block([2.0, 5.5, 2.0], [12.0, 6.5, 3.0], Motion::Static);
    assert!((low.gap(&beside, 0.0) - 2f64.sqrt()).abs() < 1e-15);
    // moving: the high bar comes down by 1 per second and touches at t = 1, then overlaps
    // without any vertex of either inside the other (a plus sign)
    let falling = block(
        [-10.0, 4.0, 2.0],
        [10.0, 5.0, 3.0],
        Motion::Velocity(-Vec3::z()),
    );
    assert!((low.gap(&falling, 0.5) - 0.5).abs() < 1e-15);
    assert_eq!(low.gap(&falling, 1.0), 0.0);
    assert_eq!(low.gap(&falling, 1.5), 0.0);
    assert_eq!(falling.gap(&low, 1.5), 0.0);
}

#[test]
fn the_gap_of_polygons_and_points() {
    let left = still(
        Shape::polygon(vec![
            v2(-3.0, 6.0),
            v2(-0.4, 6.0),
            v2(-0.4, 10.0),
            v2(-3.0, 10.0),
        ])
        .unwrap(),
    );
    let right = still(
        Shape::polygon(vec![
            v2(0.4, 6.0),
            v2(3.0, 6.0),
            v2(3.0, 10.0),
            v2(0.4, 10.0),
        ])
        .unwrap(),
    );
    assert!((left.gap(&right, 0.0) - 0.8).abs() < 1e-15);
    // a plus sign: the bars cross, no vertex of either inside the other
    let across = still(
        Shape::polygon(vec![
            v2(-2.0, 7.0),
            v2(2.0, 7.0),
            v2(2.0, 8.0),
            v2(-2.0, 8.0),
        ])
        .unwrap(),
    );
    let along = still(
        Shape::polygon(vec![
            v2(-0.5, 5.0),
            v2(0.5, 5.0),
            v2(0.5, 10.0),
            v2(-0.5, 10.0),
        ])
        .unwrap(),
    );
    assert_eq!(across.gap(&along, 0.0), 0.0);
    let post = still(Shape::Point(v2(0.0, 3.0)));
    assert_eq!(post.gap(&along, 0.0), 2.0);
    assert_eq!(post.gap(&still(Shape::Point(v2(3.0, 7.0))), 0.0), 5.0);
}

#[test]
fn segment_distances() {
    use super::gap::segment_distance as d;
    let (o, x) = (Vec3::zeros(), Vec3::x());
    assert_eq!(
        d(&o, &x, &Vec3::new(0.5, 1.0, 0.0), &Vec3::new(0.5, 1.0, 2.0)),
        1.0
    );
    assert_eq!(
        d(&o, &x, &Vec3::new(2.0, 0.0, 0.0), &Vec3::new(3.0, 0.0, 0.0)),
        1.0
    );
    assert_eq!(
        d(&o, &x, &Vec3::new(0.2, 1.0, 0.0), &Vec3::new(0.8, 1.0, 0.0)),
        1.0
    );
    assert_eq!(
        d(
            &o,
            &x,
            &Vec3::new(0.5, -1.0, 0.0),
            &Vec3::new(0.5, 1.0, 0.0)
        ),
        0.0
    );
    assert_eq!(d(&o, &o, &x, &x), 1.0);
}

#[test]
fn avoidance_weighs_obstacles_within_delta() {
    // the paper's Section 5 obstacles, δ = 3, ρ = 0.5, and a box
    let near = still(Shape::Point(v2(2.5, 5.0)));
    let far = still(Shape::Point(v2(-0.82, 15.90)));
    let cube = still(Shape::cuboid(Vec3::new(2.0, 2.0, -1.0), Vec3::new(3.0, 3.0, 1.0)).unwrap());
    let x = v2(1.0, 4.0);
    let w = avoidance(&[near.clone(), far.clone()], &x, 0.0, 0.5, 3.0);
    assert_eq!(w, near.field(&x, 0.0) * 0.5);
    assert!((w - Vec3::new(-1.5, -1.0, 0.0) * (0.5 / 3.25f64.powf(1.5))).norm() <= 1e-15);
    let both = avoidance(&[near.clone(), far, cube.clone()], &x, 0.0, 0.5, 3.0);
    assert!((both - (near.field(&x, 0.0) + cube.field(&x, 0.0)) * 0.5).norm() <= 1e-15);
    assert_eq!(avoidance(&[near], &x, 0.0, 0.5, 1.5), Vec3::zeros());
}

/// The outline of each kind of shape: a point is its own one corner, a polygon its vertices
/// without triangles, a cuboid its eight corners and two triangles per face, fanned out from
/// each face's first vertex.
#[test]
fn outlines_give_corners_and_triangles() {
    let p = Shape::Point(v2(1.0, 2.0));
    assert_eq!(p.outline(), Outline::Point(&v2(1.0, 2.0)));
    assert_eq!(p.outline().vertices(), &[v2(1.0, 2.0)]);
    assert_eq!(p.outline().triangles().count(), 0);
    let polygon = hexagon();
    let Shape::Polygon(v) = &polygon else {
        unreachable!()
    };
    assert_eq!(polygon.outline().vertices(), v.as_slice());
    assert_eq!(polygon.outline().triangles().count(), 0);
    let cube = slab();
    let Shape::Polyhedron { vertices, faces } = &cube else {
        unreachable!()
    };
    let outline = cube.outline();
    assert_eq!(outline.vertices(), vertices.as_slice());
    let triangles: Vec<[usize; 3]> = outline.triangles().collect();
    assert_eq!(triangles.len(), 12);
    assert_eq!(triangles[0], [faces[0][0], faces[0][1], faces[0][2]]);
    assert_eq!(triangles[1], [faces[0][0], faces[0][2], faces[0][3]]);
}
