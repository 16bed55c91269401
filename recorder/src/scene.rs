//! The Foxglove 3D scene (`foxglove.SceneUpdate`): agents as labelled spheres, obstacles
//! (points as spheres, polygons as line loops, polyhedra as triangle lists), formation edges as
//! a line list and trails of bounded length. Every field the published schema requires is
//! filled; everything is in the frame `world`. Typed structs, not `serde_json::Value`: a scene
//! update is written up to 50 times per simulated second.

use hmas_model::obstacle::Shape;
use hmas_model::{Model, Vec3};
use serde::Serialize;
use std::collections::VecDeque;

/// Points kept per agent trail.
pub const TRAIL_LEN: usize = 100;

/// Trails are sampled, and sent, on every this-many-th update (Foxglove keeps the last
/// `trails` entity until the next replaces it).
pub const TRAIL_EVERY: u64 = 10;

#[derive(Serialize, Clone, Copy)]
struct Xyz {
    x: f64,
    y: f64,
    z: f64,
}

impl From<Vec3> for Xyz {
    fn from(p: Vec3) -> Self {
        Xyz {
            x: p.x,
            y: p.y,
            z: p.z,
        }
    }
}

#[derive(Serialize, Clone, Copy)]
struct Quat {
    x: f64,
    y: f64,
    z: f64,
    w: f64,
}

#[derive(Serialize, Clone, Copy)]
struct Pose {
    position: Xyz,
    orientation: Quat,
}

fn pose(p: Vec3) -> Pose {
    Pose {
        position: p.into(),
        orientation: Quat {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        },
    }
}

#[derive(Serialize, Clone, Copy)]
struct Color {
    r: f64,
    g: f64,
    b: f64,
    a: f64,
}

#[derive(Serialize)]
struct Time {
    sec: u64,
    nsec: u64,
}

#[derive(Serialize)]
struct Sphere {
    pose: Pose,
    size: Xyz,
    color: Color,
}

#[derive(Serialize)]
struct Line {
    #[serde(rename = "type")]
    kind: u8,
    pose: Pose,
    thickness: f64,
    scale_invariant: bool,
    points: Vec<Xyz>,
    color: Color,
    colors: [Color; 0],
    indices: [u32; 0],
}

#[derive(Serialize)]
struct Triangles {
    pose: Pose,
    points: Vec<Xyz>,
    color: Color,
    colors: [Color; 0],
    indices: [u32; 0],
}

#[derive(Serialize)]
struct Text {
    pose: Pose,
    billboard: bool,
    font_size: f64,
    scale_invariant: bool,
    color: Color,
    text: String,
}

#[derive(Serialize)]
struct Entity {
    timestamp: Time,
    frame_id: &'static str,
    id: &'static str,
    lifetime: Time,
    frame_locked: bool,
    metadata: [(); 0],
    arrows: [(); 0],
    cubes: [(); 0],
    spheres: Vec<Sphere>,
    cylinders: [(); 0],
    lines: Vec<Line>,
    triangles: Vec<Triangles>,
    texts: Vec<Text>,
    models: [(); 0],
}

/// One `foxglove.SceneUpdate` message.
#[derive(Serialize)]
pub struct SceneUpdate {
    deletions: [(); 0],
    entities: Vec<Entity>,
}

const LINE_STRIP: u8 = 0;
const LINE_LOOP: u8 = 1;
const LINE_LIST: u8 = 2;
const RED: Color = Color {
    r: 0.8,
    g: 0.1,
    b: 0.1,
    a: 0.9,
};

/// A distinct colour per agent.
fn agent_color(i: usize) -> Color {
    let palette = [
        (0.12, 0.47, 0.71),
        (1.0, 0.5, 0.05),
        (0.17, 0.63, 0.17),
        (0.84, 0.15, 0.16),
        (0.58, 0.4, 0.74),
        (0.55, 0.34, 0.29),
    ];
    let (r, g, b) = palette[i % palette.len()];
    Color { r, g, b, a: 1.0 }
}

fn line(kind: u8, points: Vec<Xyz>, thickness: f64, color: Color) -> Line {
    Line {
        kind,
        pose: pose(Vec3::zeros()),
        thickness,
        scale_invariant: false,
        points,
        color,
        colors: [],
        indices: [],
    }
}

fn entity(id: &'static str, t_ns: u64) -> Entity {
    Entity {
        timestamp: Time {
            sec: t_ns / 1_000_000_000,
            nsec: t_ns % 1_000_000_000,
        },
        frame_id: "world",
        id,
        lifetime: Time { sec: 0, nsec: 0 },
        frame_locked: false,
        metadata: [],
        arrows: [],
        cubes: [],
        spheres: Vec::new(),
        cylinders: [],
        lines: Vec::new(),
        triangles: Vec::new(),
        texts: Vec::new(),
        models: [],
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
            trails: vec![VecDeque::with_capacity(TRAIL_LEN); agents],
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
            agents.spheres.push(Sphere {
                pose: pose(*p),
                size: Xyz {
                    x: 0.15,
                    y: 0.15,
                    z: 0.15,
                },
                color: agent_color(i),
            });
            agents.texts.push(Text {
                pose: pose(p + Vec3::new(0.0, 0.0, 0.2)),
                billboard: true,
                font_size: 14.0,
                scale_invariant: true,
                color: Color {
                    r: 1.0,
                    g: 1.0,
                    b: 1.0,
                    a: 1.0,
                },
                text: (i + 1).to_string(),
            });
        }
        let mut shape = entity("formation", t_ns);
        shape.lines.push(edges(model, x, formation, coupling));
        let mut entities = vec![agents, shape, obstacles(model, t, t_ns)];
        if with_trails {
            let mut trails = entity("trails", t_ns);
            for (i, (trail, p)) in self.trails.iter_mut().zip(x).enumerate() {
                if trail.len() == TRAIL_LEN {
                    trail.pop_front();
                }
                trail.push_back(*p);
                trails.lines.push(line(
                    LINE_STRIP,
                    trail.iter().map(|&q| q.into()).collect(),
                    0.02,
                    agent_color(i),
                ));
            }
            entities.push(trails);
        }
        SceneUpdate {
            deletions: [],
            entities,
        }
    }
}

/// The formation's edges: pairs in one group that the coupling matrix links.
fn edges(model: &Model, x: &[Vec3], formation: usize, coupling: usize) -> Line {
    let q = &model.formations[formation];
    let j = &model.coupling.matrices[coupling];
    let mut points = Vec::new();
    for a in 0..x.len() {
        for b in a + 1..x.len() {
            if q.linked(a, b) && j.get(a, b) != 0.0 {
                points.push(x[a].into());
                points.push(x[b].into());
            }
        }
    }
    line(
        LINE_LIST,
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
fn obstacles(model: &Model, t: f64, t_ns: u64) -> Entity {
    let mut e = entity("obstacles", t_ns);
    for o in &model.obstacles {
        let shift = o.motion.offset(t);
        match &o.shape {
            Shape::Point(p) => e.spheres.push(Sphere {
                pose: pose(p + shift),
                size: Xyz {
                    x: 0.1,
                    y: 0.1,
                    z: 0.1,
                },
                color: RED,
            }),
            Shape::Polygon(v) => e.lines.push(line(
                LINE_LOOP,
                v.iter().map(|p| (p + shift).into()).collect(),
                0.03,
                RED,
            )),
            Shape::Polyhedron { vertices, faces } => {
                let points = faces
                    .iter()
                    .flat_map(|f| (1..f.len() - 1).flat_map(move |k| [f[0], f[k], f[k + 1]]))
                    .map(|i| (vertices[i] + shift).into())
                    .collect();
                e.triangles.push(Triangles {
                    pose: pose(Vec3::zeros()),
                    points,
                    color: Color { a: 0.5, ..RED },
                    colors: [],
                    indices: [],
                });
            }
        }
    }
    e
}
