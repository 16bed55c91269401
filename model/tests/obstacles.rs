//! The definitions of docs/model.md, "Moving obstacles", "Obstacle names" and the
//! `corridor-narrower` guard, each held against values computed by hand here.

use hmas_model::automaton::TriggerKind;
use hmas_model::coordinator::holds;
use hmas_model::obstacle::Obstacle;
use hmas_model::{Model, Simulation, Vec3};

/// A 2D scenario of one agent at rest at the origin (dismissed: no formation or coupling
/// term; no path, no avoidance), with `obstacles` and `triggers` spliced in.
fn still_agent(obstacles: &str, triggers: &str) -> String {
    format!(
        r#"name = "obstacles"
dim = 2
dt = 0.01
duration = 10.0
[[agents]]
position = [0.0, 0.0]
[paths.main]
[coupling]
switching = {{ initial = "K" }}
[coupling.matrices]
K = [[0.0]]
[avoidance]
enabled = false
rho = 0.5
delta = 3.0
{obstacles}
[formations.alone]
dismissed = true
[automaton]
initial = "alone"
triggers = [{triggers}]
"#
    )
}

fn load(text: &str) -> Model {
    Model::load(text, "test.toml").unwrap_or_else(|e| panic!("{e}"))
}

/// Where the corners of obstacle `o` are at time `t`.
fn corners_at(o: &Obstacle, t: f64) -> Vec<Vec3> {
    let shift = o.motion.offset(t);
    o.shape
        .outline()
        .vertices()
        .iter()
        .map(|v| v + shift)
        .collect()
}

fn v2(x: f64, y: f64) -> Vec3 {
    Vec3::new(x, y, 0.0)
}

/// Waypoints are offsets from `position`, walked at `speed` from t = 0, then held.
#[test]
fn waypoints_are_offsets_from_the_position_walked_at_speed() {
    let m = load(&still_agent(
        "[[obstacles]]\nkind = \"point\"\nposition = [5.0, 1.0]\nwaypoints = [[0.0, 0.0], [3.0, 0.0], [3.0, 4.0]]\nspeed = 2.0\n",
        "",
    ));
    let o = &m.obstacles[0];
    // legs of length 3 and 4 at speed 2: the corner at t = 1.5, the end at t = 3.5
    for (t, at) in [
        (0.0, v2(5.0, 1.0)),
        (1.0, v2(7.0, 1.0)),
        (1.5, v2(8.0, 1.0)),
        (2.5, v2(8.0, 3.0)),
        (3.5, v2(8.0, 5.0)),
        (9.0, v2(8.0, 5.0)),
    ] {
        assert_eq!(corners_at(o, t), [at], "t = {t}");
        assert_eq!(o.distance(&Vec3::zeros(), t), at.norm(), "t = {t}");
    }
}

/// A body has no `position`: its vertices as written are its place at t = 0, and every
/// vertex moves by the same offset.
#[test]
fn a_body_moves_every_vertex_by_the_same_offset() {
    let m = load(&still_agent(
        "[[obstacles]]\nkind = \"polygon\"\nvertices = [[2.0, 2.0], [3.0, 2.0], [3.0, 3.0], [2.0, 3.0]]\nwaypoints = [[0.0, 0.0], [0.0, -4.0]]\nspeed = 1.0\n",
        "",
    ));
    let o = &m.obstacles[0];
    let square = |dy: f64| {
        vec![
            v2(2.0, 2.0 + dy),
            v2(3.0, 2.0 + dy),
            v2(3.0, 3.0 + dy),
            v2(2.0, 3.0 + dy),
        ]
    };
    assert_eq!(corners_at(o, 0.0), square(0.0));
    assert_eq!(corners_at(o, 2.5), square(-2.5));
    assert_eq!(corners_at(o, 7.0), square(-4.0));
    // at t = 2.5 the square spans y ∈ [−0.5, 0.5]: the origin is 2 from its left edge
    assert_eq!(o.distance(&Vec3::zeros(), 2.5), 2.0);
}

/// A waypoint may recur when it is not the one before (there and back); there is no pause.
#[test]
fn there_and_back_without_a_pause() {
    let m = load(&still_agent(
        "[[obstacles]]\nkind = \"point\"\nposition = [4.0, 0.0]\nwaypoints = [[0.0, 0.0], [1.0, 0.0], [0.0, 0.0]]\nspeed = 1.0\n",
        "",
    ));
    let o = &m.obstacles[0];
    for (t, x) in [(0.5, 4.5), (1.0, 5.0), (1.5, 4.5), (2.0, 4.0), (6.0, 4.0)] {
        assert_eq!(corners_at(o, t), [v2(x, 0.0)], "t = {t}");
    }
}

/// `velocity`: the shape as given, moved by `v t`.
#[test]
fn velocity_moves_the_shape_as_given() {
    let m = load(&still_agent(
        "[[obstacles]]\nkind = \"point\"\nposition = [1.0, 2.0]\nvelocity = [0.5, -1.0]\n",
        "",
    ));
    assert_eq!(corners_at(&m.obstacles[0], 4.0), [v2(3.0, -2.0)]);
}

/// The run sees the definition: a guard on the distance to an obstacle that comes at speed
/// 1 from 5 away rises on the first tick with 5 − t < 2.055, t = 2.95 (tick 295).
#[test]
fn the_run_meets_the_obstacle_when_the_definition_says() {
    let m = load(&still_agent(
        "[[obstacles]]\nkind = \"point\"\nposition = [5.0, 0.0]\nwaypoints = [[0.0, 0.0], [-4.0, 0.0]]\nspeed = 1.0\n",
        "{ event = \"near\", guard = { kind = \"near-obstacle\", obstacle = \"obstacle1\", distance = 2.055 } }",
    ));
    let summary = Simulation::new(&m).run(|_| {});
    let ticks: Vec<u64> = summary.events.iter().map(|e| e.tick).collect();
    assert_eq!(ticks, [295]);
    assert_eq!(summary.final_positions, [vec![0.0, 0.0]]);
}

/// Unnamed obstacles are `obstacle<k>`, k their place in the file counted from 1 (named ones
/// keep their place in the count).
#[test]
fn default_names_count_from_one_in_file_order() {
    let point = |x: f64| format!("kind = \"point\"\nposition = [{x:.1}, 0.0]\n");
    let obstacles = format!(
        "[[obstacles]]\n{}[[obstacles]]\nname = \"post\"\n{}[[obstacles]]\n{}[[obstacles]]\nname = \"obstacle4\"\n{}",
        point(3.0),
        point(4.0),
        point(5.0),
        point(6.0)
    );
    let m = load(&still_agent(
        &obstacles,
        "{ event = \"e\", guard = { kind = \"near-obstacle\", obstacle = \"obstacle3\", distance = 1.0 } }",
    ));
    let names: Vec<&str> = m.obstacles.iter().map(|o| o.name.as_str()).collect();
    assert_eq!(names, ["obstacle1", "post", "obstacle3", "obstacle4"]);
    assert_eq!(hmas_model::model::default_name(0), "obstacle1");
    let TriggerKind::Guard(hmas_model::automaton::Guard::NearObstacle { obstacle, .. }) =
        &m.automaton.triggers[0].kind
    else {
        panic!("a near-obstacle guard")
    };
    assert_eq!(*obstacle, 2, "obstacle3 is the third obstacle (index 2)");
}

/// A 3D scenario heading +y: four agents, a square 1.0 wide in the x–z plane and a line
/// along y; walls 0.8 apart, and crossed bars 0.9 apart whose nearest points lie inside an
/// edge of each (no vertex of either is within 1.7 of the other).
const CORRIDORS_3D: &str = r#"name = "corridors-3d"
dim = 3
dt = 0.001
duration = 1.0
[[agents]]
position = [-0.5, 5.0, -0.5]
[[agents]]
position = [0.5, 5.0, -0.5]
[[agents]]
position = [0.5, 5.0, 0.5]
[[agents]]
position = [-0.5, 5.0, 0.5]
[paths.main]
b = ["0.0", "1.0", "0.0"]
[coupling]
switching = { initial = "K" }
[coupling.matrices]
K = [[-0.6, 0.2, 0.2, 0.2], [0.2, -0.6, 0.2, 0.2], [0.2, 0.2, -0.6, 0.2], [0.2, 0.2, 0.2, -0.6]]
[[obstacles]]
name = "left"
kind = "box"
min = [-3.0, 6.0, -2.0]
max = [-0.4, 10.0, 2.0]
[[obstacles]]
name = "right"
kind = "box"
min = [0.4, 6.0, -2.0]
max = [3.0, 10.0, 2.0]
[[obstacles]]
name = "under"
kind = "box"
min = [-0.5, 6.0, -2.0]
max = [0.5, 10.0, -0.45]
[[obstacles]]
name = "over"
kind = "box"
min = [-3.0, 7.5, 0.45]
max = [3.0, 8.5, 2.0]
[formations.square]
offsets = [[-0.5, 0.0, -0.5], [0.5, 0.0, -0.5], [0.5, 0.0, 0.5], [-0.5, 0.0, 0.5]]
[formations.line]
offsets = [[0.0, -0.9, 0.0], [0.0, -0.3, 0.0], [0.0, 0.3, 0.0], [0.0, 0.9, 0.0]]
[automaton]
initial = "square"
triggers = [
  { event = "walls", guard = { kind = "corridor-narrower", between = ["left", "right"], ahead = 2.5 } },
  { event = "bars", guard = { kind = "corridor-narrower", between = ["under", "over"], ahead = 3.0 } },
]
"#;

/// In 3D the corridor's width is the distance between the two obstacles (exact, edge to edge
/// too) and the formation's width is taken in its own plane: the square in the x–z plane is
/// 1.0 wide, so both corridors (0.8 and 0.9) are narrower; the line (width 0) fits both.
#[test]
fn corridor_width_in_3d() {
    let m = load(CORRIDORS_3D);
    let o = &m.obstacles;
    assert!((o[0].gap(&o[1], 0.0) - 0.8).abs() < 1e-15);
    assert!((o[2].gap(&o[3], 0.0) - 0.9).abs() < 1e-15);
    let (square, line) = (
        m.formation_index("square").unwrap(),
        m.formation_index("line").unwrap(),
    );
    assert_eq!(m.formations[square].min_width(), 1.0);
    assert_eq!(m.formations[line].min_width(), 0.0);
    let guards: Vec<_> = m
        .automaton
        .triggers
        .iter()
        .map(|t| match &t.kind {
            TriggerKind::Guard(g) => g.clone(),
            TriggerKind::At(_) => panic!("guards only"),
        })
        .collect();
    for g in &guards {
        assert!(holds(&m, g, square, 0, &m.x0), "{g:?} holds for the square");
        assert!(!holds(&m, g, line, 0, &m.x0), "{g:?} does not for the line");
    }
    // past the corridors (centroid at y = 12) the middle is behind: no guard holds
    let past: Vec<Vec3> = m.x0.iter().map(|x| x + Vec3::new(0.0, 7.0, 0.0)).collect();
    assert!(guards.iter().all(|g| !holds(&m, g, square, 0, &past)));
}
