//! The scene built the plain way, with Foxglove's own prost types: what the hand-written
//! encoder of the parent module must equal byte for byte.

use super::{agent_color, trail_len, TRAIL_EVERY};
use foxglove::schemas::line_primitive::Type as LineType;
use foxglove::schemas::{
    Color, Duration, LinePrimitive, Point3, Pose, Quaternion, SceneEntity, SceneUpdate,
    SpherePrimitive, TextPrimitive, Timestamp, TriangleListPrimitive, Vector3,
};
use hmas_model::obstacle::Shape;
use hmas_model::{Model, Vec3};
use std::collections::VecDeque;

/// A point of the scene.
fn point(p: Vec3) -> Point3 {
    Point3 {
        x: p.x,
        y: p.y,
        z: p.z,
    }
}

/// `p` with the identity orientation.
fn pose(p: Vec3) -> Option<Pose> {
    Some(Pose {
        position: Some(Vector3 {
            x: p.x,
            y: p.y,
            z: p.z,
        }),
        orientation: Some(Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }),
    })
}

/// A sphere of diameter `d`.
fn sphere(p: Vec3, d: f64, color: Color) -> SpherePrimitive {
    SpherePrimitive {
        pose: pose(p),
        size: Some(Vector3 { x: d, y: d, z: d }),
        color: Some(color),
    }
}

const RED: Color = Color {
    r: 0.8,
    g: 0.1,
    b: 0.1,
    a: 0.9,
};

/// A colour of the parent module as Foxglove's type.
fn rgba([r, g, b, a]: [f64; 4]) -> Color {
    Color { r, g, b, a }
}

fn line(kind: LineType, points: Vec<Point3>, thickness: f64, color: Color) -> LinePrimitive {
    LinePrimitive {
        r#type: kind as i32,
        pose: pose(Vec3::zeros()),
        thickness,
        scale_invariant: false,
        points,
        color: Some(color),
        colors: Vec::new(),
        indices: Vec::new(),
    }
}

fn entity(id: &str, t_ns: u64) -> SceneEntity {
    SceneEntity {
        timestamp: Some(Timestamp::new(
            (t_ns / 1_000_000_000) as u32,
            (t_ns % 1_000_000_000) as u32,
        )),
        frame_id: "world".into(),
        id: id.into(),
        lifetime: Some(Duration::new(0, 0)),
        ..Default::default()
    }
}

/// Builds scene updates; remembers the trails.
pub struct Scene {
    trails: Vec<VecDeque<Vec3>>,
    updates: u64,
}

impl Scene {
    /// A scene for `agents` agents with empty trails.
    pub fn new(agents: usize) -> Self {
        Scene {
            trails: vec![VecDeque::with_capacity(trail_len(agents)); agents],
            updates: 0,
        }
    }

    /// The update for state `x` at time `t` (`t_ns` in ns) in formation `formation` with
    /// coupling matrix `coupling`; every [`TRAIL_EVERY`]-th one extends and carries the trails.
    pub fn update(
        &mut self,
        model: &Model,
        x: &[Vec3],
        t: f64,
        t_ns: u64,
        formation: usize,
        coupling: usize,
    ) -> SceneUpdate {
        let with_trails = self.updates.is_multiple_of(TRAIL_EVERY);
        self.updates += 1;
        let mut agents = entity("agents", t_ns);
        for (i, p) in x.iter().enumerate() {
            agents.spheres.push(sphere(*p, 0.15, rgba(agent_color(i))));
            agents.texts.push(TextPrimitive {
                pose: pose(p + Vec3::new(0.0, 0.0, 0.2)),
                billboard: true,
                font_size: 14.0,
                scale_invariant: true,
                color: Some(Color {
                    r: 1.0,
                    g: 1.0,
                    b: 1.0,
                    a: 1.0,
                }),
                text: (i + 1).to_string(),
            });
        }
        let mut shape = entity("formation", t_ns);
        shape.lines.push(edges(model, x, formation, coupling));
        let mut entities = vec![agents, shape, obstacles(model, t, t_ns)];
        if with_trails {
            let mut trails = entity("trails", t_ns);
            let len = trail_len(self.trails.len());
            for (i, (trail, p)) in self.trails.iter_mut().zip(x).enumerate() {
                if trail.len() == len {
                    trail.pop_front();
                }
                trail.push_back(*p);
                trails.lines.push(line(
                    LineType::LineStrip,
                    trail.iter().map(|&q| point(q)).collect(),
                    0.02,
                    rgba(agent_color(i)),
                ));
            }
            entities.push(trails);
        }
        SceneUpdate {
            deletions: Vec::new(),
            entities,
        }
    }
}

/// The formation's edges: pairs in one group that the coupling matrix links.
fn edges(model: &Model, x: &[Vec3], formation: usize, coupling: usize) -> LinePrimitive {
    let q = &model.formations[formation];
    let j = &model.coupling.matrices[coupling];
    let mut points = Vec::new();
    for a in 0..x.len() {
        for b in a + 1..x.len() {
            if q.linked(a, b) && j.get(a, b) != 0.0 {
                points.push(point(x[a]));
                points.push(point(x[b]));
            }
        }
    }
    line(
        LineType::LineList,
        points,
        0.01,
        Color {
            r: 0.6,
            g: 0.6,
            b: 0.6,
            a: 0.8,
        },
    )
}

/// Every obstacle at time `t`.
fn obstacles(model: &Model, t: f64, t_ns: u64) -> SceneEntity {
    let mut e = entity("obstacles", t_ns);
    for o in &model.obstacles {
        let shift = o.motion.offset(t);
        match &o.shape {
            Shape::Point(p) => e.spheres.push(sphere(p + shift, 0.1, RED)),
            Shape::Polygon(v) => e.lines.push(line(
                LineType::LineLoop,
                v.iter().map(|p| point(p + shift)).collect(),
                0.03,
                RED,
            )),
            Shape::Polyhedron { vertices, faces } => {
                let points = faces
                    .iter()
                    .flat_map(|f| (1..f.len() - 1).flat_map(move |k| [f[0], f[k], f[k + 1]]))
                    .map(|i| point(vertices[i] + shift))
                    .collect();
                e.triangles.push(TriangleListPrimitive {
                    pose: pose(Vec3::zeros()),
                    points,
                    color: Some(Color { a: 0.5, ..RED }),
                    colors: Vec::new(),
                    indices: Vec::new(),
                });
            }
        }
    }
    e
}
