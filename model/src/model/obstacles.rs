//! `[[obstacles]]` validated (docs/model.md, "Obstacle avoidance" and "Moving obstacles"):
//! each obstacle's name, the shape fields of its kind and nothing else, and its motion.

use super::{points, positive, vector};
use crate::error::{Result, ScenarioError};
use crate::obstacle::{Motion, Obstacle, Shape, WaypointFault};
use crate::scenario::{ObstacleKind, ObstacleSpec};

/// The obstacles of a scenario of dimension `dim`, in file order.
pub(super) fn obstacles(specs: &[ObstacleSpec], dim: usize) -> Result<Vec<Obstacle>> {
    let mut out: Vec<Obstacle> = Vec::new();
    for (k, o) in specs.iter().enumerate() {
        let field = format!("obstacles[{}]", k + 1);
        let name = name(&field, o, k)?;
        if let Some(j) = out.iter().position(|p| p.name == name) {
            return Err(ScenarioError::at(
                format!("{field}.name"),
                format!("{name:?}"),
                format!(
                    "obstacle names must be unique, and obstacles[{}] has this one",
                    j + 1
                ),
            ));
        }
        only_own_fields(&field, o)?;
        let shape = shape(&field, o, dim)?;
        let motion = motion(&field, o, dim)?;
        out.push(Obstacle {
            name,
            shape,
            motion,
        });
    }
    Ok(out)
}

/// The default name of the obstacle at 0-based place `k` of the file: `obstacle<k + 1>`.
pub fn default_name(k: usize) -> String {
    format!("obstacle{}", k + 1)
}

/// Whether `name` has the form of a default name: `obstacle` and decimal digits.
pub(super) fn is_default_form(name: &str) -> bool {
    name.strip_prefix("obstacle")
        .is_some_and(|n| !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()))
}

/// The name of the obstacle at 0-based place `k`: as given, else [`default_name`]. A name of
/// the default form is refused unless it is the obstacle's own default name, so that
/// `obstacle<k>` always means the k-th obstacle.
fn name(field: &str, o: &ObstacleSpec, k: usize) -> Result<String> {
    let own = default_name(k);
    match &o.name {
        None => Ok(own),
        Some(name) if !is_default_form(name) || *name == own => Ok(name.clone()),
        Some(name) => Err(ScenarioError::at(
            format!("{field}.name"),
            format!("{name:?}"),
            format!(
                "has the form of a default name, and `obstacle<k>` is the name of the k-th \
                 obstacle in the file, counted from 1 (this one's is {own:?}): write {own:?} \
                 or a name not of that form"
            ),
        )),
    }
}

/// The kind as written in a file.
fn kind_name(kind: ObstacleKind) -> &'static str {
    match kind {
        ObstacleKind::Point => "point",
        ObstacleKind::Polygon => "polygon",
        ObstacleKind::Polyhedron => "polyhedron",
        ObstacleKind::Box => "box",
    }
}

/// The shape fields of a kind, and how they place the obstacle.
fn own_fields(kind: ObstacleKind) -> (&'static [&'static str], &'static str) {
    match kind {
        ObstacleKind::Point => (&["position"], "its `position` places it"),
        ObstacleKind::Polygon => (&["vertices"], "its `vertices` place it"),
        ObstacleKind::Polyhedron => (&["vertices", "faces"], "its `vertices` place it"),
        ObstacleKind::Box => (&["min", "max"], "its `min` and `max` corners place it"),
    }
}

/// Refuses a shape field of another kind (a `position` on a polygon, `vertices` on a point):
/// it would be ignored, and it does not say where the obstacle is.
fn only_own_fields(field: &str, o: &ObstacleSpec) -> Result<()> {
    let shown = |v: &Option<Vec<f64>>| v.as_ref().map(|v| format!("{v:?}"));
    let given = [
        ("position", shown(&o.position)),
        ("vertices", o.vertices.as_ref().map(|v| format!("{v:?}"))),
        ("faces", o.faces.as_ref().map(|v| format!("{v:?}"))),
        ("min", shown(&o.min)),
        ("max", shown(&o.max)),
    ];
    let (own, place) = own_fields(o.kind);
    let stray = given
        .into_iter()
        .find_map(|(f, v)| v.filter(|_| !own.contains(&f)).map(|v| (f, v)));
    let Some((f, value)) = stray else {
        return Ok(());
    };
    let takes = own.iter().map(|f| format!("`{f}`")).collect::<Vec<_>>();
    Err(ScenarioError::at(
        format!("{field}.{f}"),
        value,
        format!(
            "a `{}` obstacle takes {} and no `{f}`: {place}, in the scenario's coordinates \
             (`velocity` or `waypoints` move the whole shape); drop `{f}`",
            kind_name(o.kind),
            takes.join(" and ")
        ),
    ))
}

/// The field `v`, or an error saying it is required for `what`.
fn required<'a, T>(field: &str, v: &'a Option<T>, what: &str) -> Result<&'a T> {
    v.as_ref()
        .ok_or_else(|| ScenarioError::at(field, "missing", format!("is required: {what}")))
}

/// The shape of obstacle `field` at t = 0, from the fields of its kind.
fn shape(field: &str, o: &ObstacleSpec, dim: usize) -> Result<Shape> {
    let need = |need: usize| {
        Err(ScenarioError::at(
            format!("{field}.kind"),
            format!("{:?}", o.kind),
            format!("needs dim = {need} (the scenario has dim = {dim})"),
        ))
    };
    let at = |f: &str| format!("{field}.{f}");
    let built = match o.kind {
        ObstacleKind::Point => {
            let p = required(&at("position"), &o.position, "the point's coordinates")?;
            return Ok(Shape::Point(vector(&at("position"), p, dim)?));
        }
        ObstacleKind::Polygon if dim != 2 => return need(2),
        ObstacleKind::Polyhedron | ObstacleKind::Box if dim != 3 => return need(3),
        ObstacleKind::Polygon => {
            let v = required(
                &at("vertices"),
                &o.vertices,
                "the polygon's corners, in order",
            )?;
            Shape::polygon(points(&at("vertices"), v, dim)?)
        }
        ObstacleKind::Polyhedron => return polyhedron(field, o, dim),
        ObstacleKind::Box => {
            let lo = required(&at("min"), &o.min, "the lower corner")?;
            let hi = required(&at("max"), &o.max, "the upper corner")?;
            Shape::cuboid(vector(&at("min"), lo, dim)?, vector(&at("max"), hi, dim)?)
        }
    };
    built.map_err(|why| ScenarioError::at(field, format!("{:?}", o.kind), why))
}

/// A polyhedron from `vertices` and 1-based `faces`.
fn polyhedron(field: &str, o: &ObstacleSpec, dim: usize) -> Result<Shape> {
    let at = |f: &str| format!("{field}.{f}");
    let v = required(&at("vertices"), &o.vertices, "the polyhedron's corners")?;
    let faces = required(&at("faces"), &o.faces, "faces as 1-based vertex loops")?;
    let vs = points(&at("vertices"), v, dim)?;
    let mut zero_based = Vec::new();
    for (f, face) in faces.iter().enumerate() {
        if let Some(&bad) = face.iter().find(|&&i| i == 0 || i > vs.len()) {
            return Err(ScenarioError::at(
                format!("{field}.faces[{}]", f + 1),
                bad,
                format!("vertex indices run from 1 to {}", vs.len()),
            ));
        }
        zero_based.push(face.iter().map(|i| i - 1).collect());
    }
    Shape::polyhedron(vs, zero_based)
        .map_err(|why| ScenarioError::at(field, format!("{:?}", o.kind), why))
}

/// The motion of obstacle `field`: none, `velocity`, or `waypoints` with `speed`; both
/// motions at once, and a `speed` without waypoints, are refused.
fn motion(field: &str, o: &ObstacleSpec, dim: usize) -> Result<Motion> {
    match (&o.velocity, &o.waypoints) {
        (Some(v), Some(w)) => Err(ScenarioError::at(
            format!("{field}.waypoints"),
            format!("{w:?}"),
            format!(
                "given together with `velocity` = {v:?}: an obstacle moves either at a \
                 constant `velocity` or along `waypoints` at `speed`, not both; drop one"
            ),
        )),
        (v, None) => {
            if let Some(s) = o.speed {
                return Err(speed_without_waypoints(field, s, v.is_some()));
            }
            match v {
                Some(v) => Ok(Motion::Velocity(vector(
                    &format!("{field}.velocity"),
                    v,
                    dim,
                )?)),
                None => Ok(Motion::Static),
            }
        }
        (None, Some(w)) => waypoints(field, o, w, dim),
    }
}

/// A `speed` given to an obstacle without `waypoints` (with a `velocity`, or static).
fn speed_without_waypoints(field: &str, speed: f64, velocity: bool) -> ScenarioError {
    let why = if velocity {
        "this obstacle moves by `velocity`, which sets its speed and direction itself"
    } else {
        "this obstacle has no `waypoints` (and does not move)"
    };
    ScenarioError::at(
        format!("{field}.speed"),
        speed,
        format!("is the speed along `waypoints`, and {why}: drop `speed` or give `waypoints`"),
    )
}

/// Waypoint motion: offsets (the first zero, no leg of length 0) and a speed > 0.
fn waypoints(field: &str, o: &ObstacleSpec, w: &[Vec<f64>], dim: usize) -> Result<Motion> {
    let wf = format!("{field}.waypoints");
    let points = points(&wf, w, dim)?;
    if let Some(fault) = WaypointFault::find(&points) {
        return Err(waypoint_error(&wf, o, w, fault, dim));
    }
    let sf = format!("{field}.speed");
    let speed = *required(
        &sf,
        &o.speed,
        "a moving obstacle with waypoints needs a speed",
    )?;
    Ok(Motion::Waypoints {
        points,
        speed: positive(&sf, speed)?,
    })
}

/// The message for waypoints `w` of obstacle `o` (field `wf`) that break a rule.
fn waypoint_error(
    wf: &str,
    o: &ObstacleSpec,
    w: &[Vec<f64>],
    fault: WaypointFault,
    dim: usize,
) -> ScenarioError {
    let zero = if dim == 2 { "[0, 0]" } else { "[0, 0, 0]" };
    let place = own_fields(o.kind).1;
    let Some(k) = fault.index() else {
        return ScenarioError::at(
            wf,
            format!("{w:?}"),
            format!(
                "needs at least 2 waypoints: the first {zero}, where the obstacle is as given \
                 ({place}), then the offsets it moves to; an obstacle that does not move has \
                 no `waypoints`"
            ),
        );
    };
    let expected = match fault {
        WaypointFault::FirstNotZero => first_not_zero(o, &w[0], zero),
        WaypointFault::Repeat(k) => format!(
            "repeats waypoints[{k}]: a leg of length 0. An obstacle does not stop at a \
             waypoint (it moves through them all at `speed` and stays at the last); remove \
             the repeat"
        ),
        _ => "must be finite".to_string(),
    };
    ScenarioError::at(format!("{wf}[{}]", k + 1), format!("{:?}", w[k]), expected)
}

/// Why the first waypoint must be zero, with a hint for absolute positions.
fn first_not_zero(o: &ObstacleSpec, first: &[f64], zero: &str) -> String {
    let place = own_fields(o.kind).1;
    let hint = match &o.position {
        Some(p) if o.kind == ObstacleKind::Point => {
            let same = if p.as_slice() == first {
                " (this one is the point's `position`)"
            } else {
                ""
            };
            format!(
                "{same}; for a point that passes positions p1, p2, …, write `position = p1` \
                 and `waypoints = [p1 − p1, p2 − p1, …]`"
            )
        }
        _ => "; every point of the shape moves by the same offset".to_string(),
    };
    format!(
        "must be {zero}: waypoints are offsets from where the obstacle is as given ({place}), \
         not positions, and the first is its offset at t = 0{hint}"
    )
}
