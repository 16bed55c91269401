//! `trajectories.{svg,png}`: the agents' paths, the obstacles and formation snapshots, like the
//! paper's Figures 2, 3, 6 and 8.
//!
//! Planar runs get one x–y panel of the whole run; when that run is much longer one way than
//! the other (the paper's (38) drifts far up), a second panel shows its first part to scale,
//! like the paper's figures. 3D runs get the x–y and x–z projections. Axes keep one scale (a
//! unit as long across as up) unless that would leave most of a panel empty.

use super::style::{self, DARK, EVENT, GRID_BOLD, GRID_LIGHT};
use super::{DrawResult, Figure};
use hmas_model::obstacle::{Motion, Shape};
use hmas_model::Model;
use hmas_recorder::proto::{Event as EventMsg, State as StateMsg};
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::iter::once;
use std::ops::Range;

/// A point of the state space (planar runs: z = 0).
type P3 = [f64; 3];

/// What drawing a panel returns: its plotting area in pixels.
type PanelResult<DB> =
    Result<(Range<i32>, Range<i32>), DrawingAreaErrorKind<<DB as DrawingBackend>::ErrorType>>;

/// Height of the title strip.
const TITLE_H: u32 = 56;
/// Height of a panel's caption strip.
const CAPTION_H: u32 = 30;
/// Height of one line of notes under the panels.
const NOTE_H: u32 = 28;
/// Margin around each panel.
const MARGIN: u32 = 18;
/// Room for the x tick labels and description.
const X_LABEL: u32 = 66;
/// Room for the y tick labels and description.
const Y_LABEL: u32 = 86;
/// How many evenly spaced formation snapshots a panel shows.
const SNAPSHOTS: usize = 6;
/// A panel keeps one scale on both axes while that leaves at most this factor of it empty.
const MAX_WIDENING: f64 = 2.5;
/// The flattest panel (plot height over width) ...
const MIN_ASPECT: f64 = 0.35;
/// ... and the tallest.
const MAX_ASPECT: f64 = 1.6;
/// A planar run too long one way to be drawn to scale gets a second panel of its first part,
/// while the agents' extent stays within this ratio (the paper's Figures 2/3: about 22 × 10).
const FIRST_PART: f64 = 2.2;
/// Fill of obstacles.
const OBSTACLE_FILL: RGBColor = RGBColor(190, 190, 190);
/// Edges of the formation snapshots.
const SNAPSHOT_EDGE: RGBColor = RGBColor(60, 60, 60);
/// Height of a legend row.
const LEGEND_ROW: i32 = 27;
/// Where legend text starts, right of the legend's edge.
const LEGEND_TEXT: i32 = 46;
/// Names of the axes by coordinate index.
const AXES: [&str; 3] = ["x", "y", "z"];

/// The agents' positions at one time, joined by the pairs of their formation.
struct Snapshot {
    t: f64,
    /// Position of each agent (None if the state did not carry it).
    x: Vec<Option<P3>>,
    /// Pairs (i, j), i < j, in one group of the formation in force.
    edges: Vec<(usize, usize)>,
    /// The taken event it shows, if any: "transform1".
    event: Option<String>,
}

/// An obstacle as drawn at one time.
enum Outline {
    /// A point obstacle.
    Star(P3),
    /// A polygon or polyhedron: its vertices (drawn as the convex hull of their projection).
    Hull(Vec<P3>),
}

/// One obstacle, at the start of a panel's window and, if it moves, at its snapshot times.
struct Drawn {
    /// First the pose at the window's start.
    poses: Vec<Outline>,
    /// The path of its reference point over the window (only for a moving obstacle).
    path: Vec<P3>,
}

/// One panel: a projection of a stretch of the run.
struct Panel {
    /// Coordinates shown across and up.
    axes: (usize, usize),
    /// What it shows, above it (empty: no caption).
    caption: String,
    /// The stretch of the run, both ends included.
    window: (f64, f64),
    snapshots: Vec<Snapshot>,
    obstacles: Vec<Drawn>,
    x: Range<f64>,
    y: Range<f64>,
    /// Size of the plotting area in pixels.
    plot: (u32, u32),
}

/// Where the legend goes.
#[derive(Clone, Debug, PartialEq)]
enum Placement {
    /// In a corner of panel `.0`, where it hides nothing.
    Inside(usize, SeriesLabelPosition),
    /// Right of the panels (every corner would hide something).
    Outside,
}

/// A legend entry's symbol.
enum Symbol {
    Agent(RGBColor),
    Snapshot,
    Switch,
    Obstacle,
    Star,
}

/// The trajectory figure of a run.
pub struct Trajectories {
    title: String,
    /// Lines of notes under the panels.
    notes: Vec<String>,
    agents: usize,
    /// Per agent: (t, position), in time order.
    tracks: Vec<Vec<(f64, P3)>>,
    has_points: bool,
    has_shapes: bool,
    panels: Vec<Panel>,
    /// Panels side by side (true) or stacked (false).
    across: bool,
    /// Whether the panels have caption strips.
    captions: bool,
    legend: Placement,
    /// The figure is at least this wide (for the title); narrower panels are centred.
    min_width: u32,
}

impl Trajectories {
    /// Lays out the figure of `states` (in tick order) of a run of `model`.
    pub fn new(model: &Model, states: &[StateMsg], events: &[EventMsg]) -> Self {
        let n = model.agents();
        let mut tracks = vec![Vec::new(); n];
        for s in states {
            for a in &s.agents {
                let x = p3(&a.x);
                if !x.iter().all(|c| c.is_finite()) {
                    continue;
                }
                if let Some(track) = (a.id as usize)
                    .checked_sub(1)
                    .and_then(|i| tracks.get_mut(i))
                {
                    track.push((s.t, x));
                }
            }
        }
        let t0 = states.first().map_or(0.0, |s| s.t);
        let t1 = states.last().map_or(0.0, |s| s.t);
        let whole = (t0, t1);
        let has_events = events.iter().any(|e| e.outcome == "taken");
        let mut fig = Trajectories {
            title: format!("{}: trajectories and formation snapshots", model.name),
            notes: Vec::new(),
            agents: n,
            tracks,
            has_points: model
                .obstacles
                .iter()
                .any(|o| matches!(o.shape, Shape::Point(_))),
            has_shapes: model
                .obstacles
                .iter()
                .any(|o| !matches!(o.shape, Shape::Point(_))),
            panels: Vec::new(),
            across: true,
            captions: false,
            legend: Placement::Outside,
            min_width: 0,
        };
        // A panel of `axes` over `window`; obstacles widen its frame only if `widen`.
        let panel = |fig: &Trajectories,
                     axes: (usize, usize),
                     caption: String,
                     window: (f64, f64),
                     widen: bool| {
            let lo = states.partition_point(|s| s.t < window.0);
            let hi = states.partition_point(|s| s.t <= window.1);
            let snapshots = snapshots(model, &states[lo..hi], events);
            let obstacles = obstacles(model, window, &snapshots);
            let panel = Panel {
                axes,
                caption,
                window,
                snapshots,
                obstacles,
                x: 0.0..1.0,
                y: 0.0..1.0,
                plot: (1, 1),
            };
            let bounds = fig.bounds(&panel, widen);
            (panel, bounds)
        };
        let mut boxes = Vec::new();
        if model.dim == 3 {
            for (axes, caption) in [((0, 1), "x–y projection"), ((0, 2), "x–z projection")] {
                let (p, b) = panel(&fig, axes, caption.to_string(), whole, true);
                fig.panels.push(p);
                boxes.push(b);
            }
        } else {
            let (mut p, b) = panel(&fig, (0, 1), String::new(), whole, true);
            let aspect = b.h() / b.w();
            let to_scale =
                (MIN_ASPECT / MAX_WIDENING..=MAX_ASPECT * MAX_WIDENING).contains(&aspect);
            let first = if to_scale { None } else { first_part(states) };
            if first.is_some() {
                p.caption = "whole run".to_string();
            }
            fig.panels.push(p);
            boxes.push(b);
            if let Some(t) = first {
                let (p, b) = panel(
                    &fig,
                    (0, 1),
                    format!("first part: t ≤ {} s", style::time(t)),
                    (t0, t),
                    false,
                );
                fig.panels.push(p);
                boxes.push(b);
            }
        }
        fig.captions = fig.panels.iter().any(|p| !p.caption.is_empty());

        // Shape of each panel from its data, then a common height (side by side) or width
        // (stacked), then room for the title, then ranges widened to one scale.
        let aspects: Vec<f64> = boxes
            .iter()
            .map(|b| (b.h() / b.w()).clamp(MIN_ASPECT, MAX_ASPECT))
            .collect();
        let count = fig.panels.len();
        fig.across = count == 1 || aspects.iter().all(|&a| a >= 1.0);
        let (max_w, max_h): (f64, f64) = match (count, fig.across) {
            (1, _) => (1100.0, 860.0),
            (_, true) => (680.0, 860.0),
            (_, false) => (1150.0, 540.0),
        };
        let mut sizes: Vec<(f64, f64)> = aspects
            .iter()
            .map(|&a| {
                let h = max_h.min(max_w * a);
                (h / a, h)
            })
            .collect();
        if fig.across {
            let h = sizes.iter().map(|s| s.1).fold(0.0, f64::max);
            sizes.iter_mut().for_each(|s| s.1 = h);
        } else {
            let w = sizes.iter().map(|s| s.0).fold(0.0, f64::max);
            sizes.iter_mut().for_each(|s| s.0 = w);
        }
        fig.min_width = (style::text_width(&fig.title, style::TITLE, true) + 60.0)
            .max(700.0)
            .ceil() as u32;
        let mut stretched = Vec::new();
        let mut legends = Vec::new();
        for (k, (b, &(pw, ph))) in boxes.iter().zip(&sizes).enumerate() {
            let (sx, sy) = (b.w() / pw, b.h() / ph);
            let (x, y) = if sx.max(sy) / sx.min(sy) <= MAX_WIDENING {
                let s = sx.max(sy);
                (centred(&b.x, s * pw), centred(&b.y, s * ph))
            } else {
                stretched.push(k);
                (b.x.clone(), b.y.clone())
            };
            let panel = &mut fig.panels[k];
            panel.x = x;
            panel.y = y;
            panel.plot = (pw.round() as u32, ph.round() as u32);
            legends.push(fig.legend_corner(&fig.panels[k]));
        }
        // The legend goes to a corner where it hides nothing, or beside the panels.
        if let Some((k, (position, 0))) =
            legends.into_iter().enumerate().min_by_key(|(_, (_, c))| *c)
        {
            fig.legend = Placement::Inside(k, position);
        }

        let mut notes = Vec::new();
        if model.dim == 3 {
            notes.push("3D run: projected onto the x–y and the x–z plane; polyhedra are drawn as their shadows.".to_string());
        }
        let lists: Vec<String> = fig
            .panels
            .iter()
            .filter(|p| !p.snapshots.is_empty())
            .map(|p| {
                let times: Vec<String> = p
                    .snapshots
                    .iter()
                    .filter(|s| s.event.is_none())
                    .map(|s| style::time(s.t))
                    .collect();
                times.join(", ")
            })
            .collect();
        if !lists.is_empty() {
            let mut lists = lists;
            lists.dedup();
            let times = match (lists.len(), fig.across) {
                (1, _) => format!("t = {} s", lists[0]),
                (_, true) => format!(
                    "t = {} s (left) and t = {} s (right)",
                    lists[0],
                    lists[1..].join(", ")
                ),
                (_, false) => format!(
                    "t = {} s (top) and t = {} s (bottom)",
                    lists[0],
                    lists[1..].join(", ")
                ),
            };
            let mut note = format!("Formation snapshots at {times}: the agents, joined by the pairs of the formation in force");
            if has_events {
                note.push_str("; red dashed: when a switch was taken");
            }
            note.push('.');
            notes.push(note);
        }
        if model
            .obstacles
            .iter()
            .any(|o| !matches!(o.motion, Motion::Static))
        {
            notes.push(format!(
                "Moving obstacles: solid at t = {} s, faint at the snapshot times, dashed: their path.",
                style::time(t0)
            ));
        }
        if !stretched.is_empty() {
            if fig.captions {
                for &k in &stretched {
                    fig.panels[k].caption.push_str(" (axes not to scale)");
                }
            } else {
                notes.push("Axes not to scale.".to_string());
            }
        }
        let width = f64::from(fig.size().0 - 2 * MARGIN - 16);
        fig.notes = notes
            .iter()
            .flat_map(|n| style::wrap(n, style::NOTE, width))
            .collect();
        fig
    }

    /// The tracks of agent-points within `window`, projected on `axes`.
    fn track_points<'a>(
        &'a self,
        axes: (usize, usize),
        window: (f64, f64),
    ) -> impl Iterator<Item = (f64, f64)> + 'a {
        self.tracks
            .iter()
            .flatten()
            .filter(move |(t, _)| *t >= window.0 && *t <= window.1)
            .map(move |(_, p)| (p[axes.0], p[axes.1]))
    }

    /// Everything `panel` must show, padded; obstacles count only if `widen` (a first-part panel
    /// shows them cut to its frame).
    fn bounds(&self, panel: &Panel, widen: bool) -> Box2 {
        let axes = panel.axes;
        let mut b = Box2::empty();
        let pr = |p: &P3| (p[axes.0], p[axes.1]);
        self.track_points(axes, panel.window).for_each(|p| b.add(p));
        for s in &panel.snapshots {
            s.x.iter().flatten().for_each(|p| b.add(pr(p)));
        }
        if widen {
            for o in &panel.obstacles {
                for pose in &o.poses {
                    match pose {
                        Outline::Star(p) => b.add(pr(p)),
                        Outline::Hull(v) => v.iter().for_each(|p| b.add(pr(p))),
                    }
                }
                o.path.iter().for_each(|p| b.add(pr(p)));
            }
        }
        b.padded()
    }

    /// Where the legend covers least of the panel's drawing, and how much it covers there.
    fn legend_corner(&self, p: &Panel) -> (SeriesLabelPosition, usize) {
        let (x, y, axes) = (&p.x, &p.y, p.axes);
        let (w, h) = self.legend_size();
        let size = ((w + 12.0) / p.plot.0 as f64, (h + 12.0) / p.plot.1 as f64);
        let frac = |q: (f64, f64)| {
            (
                (q.0 - x.start) / (x.end - x.start),
                (q.1 - y.start) / (y.end - y.start),
            )
        };
        let mut pts: Vec<(f64, f64)> = self.track_points(axes, p.window).map(frac).collect();
        // Markers and labels weigh more than a stretch of line.
        for s in &p.snapshots {
            for q in s.x.iter().flatten() {
                let f = frac((q[axes.0], q[axes.1]));
                pts.extend(std::iter::repeat_n(f, 20));
                pts.extend(std::iter::repeat_n((f.0 + 0.08, f.1), 20));
            }
        }
        for o in &p.obstacles {
            match o.poses.first() {
                Some(Outline::Star(q)) => {
                    pts.extend(std::iter::repeat_n(frac((q[axes.0], q[axes.1])), 50))
                }
                Some(Outline::Hull(v)) => {
                    // Sample the hull's area so that big obstacles count.
                    let hull = convex_hull(v.iter().map(|q| (q[axes.0], q[axes.1])).collect());
                    for i in 0..=20 {
                        for j in 0..=20 {
                            let q = (
                                x.start + (x.end - x.start) * i as f64 / 20.0,
                                y.start + (y.end - y.start) * j as f64 / 20.0,
                            );
                            if inside(&hull, q) {
                                pts.extend(std::iter::repeat_n(frac(q), 20));
                            }
                        }
                    }
                }
                None => {}
            }
        }
        style::legend_corner(pts.into_iter(), size)
    }

    /// Draws panel `k` on `area`; returns its plotting area in pixels.
    fn draw_panel<DB: DrawingBackend>(
        &self,
        k: usize,
        area: &DrawingArea<DB, Shift>,
    ) -> PanelResult<DB> {
        let p = &self.panels[k];
        let area = if self.captions {
            let (top, rest) = area.split_vertically(CAPTION_H);
            let (w, _) = top.dim_in_pixel();
            let x = (MARGIN + Y_LABEL) as i32 + ((w - MARGIN * 2 - Y_LABEL) / 2) as i32;
            top.draw(&Text::new(
                p.caption.clone(),
                (x, 8),
                style::font(style::NOTE + 2.0)
                    .color(&DARK)
                    .pos(Pos::new(HPos::Center, VPos::Top)),
            ))?;
            rest
        } else {
            area.clone()
        };
        let mut chart = ChartBuilder::on(&area)
            .margin(MARGIN)
            .x_label_area_size(X_LABEL)
            .y_label_area_size(Y_LABEL)
            .build_cartesian_2d(p.x.clone(), p.y.clone())?;
        let (fx, fy) = (style::ticks(&p.x), style::ticks(&p.y));
        chart
            .configure_mesh()
            .x_label_formatter(&fx)
            .y_label_formatter(&fy)
            .x_desc(AXES[p.axes.0])
            .y_desc(AXES[p.axes.1])
            .label_style(style::font(style::TICK))
            .axis_desc_style(style::font(style::DESC))
            .bold_line_style(GRID_BOLD)
            .light_line_style(GRID_LIGHT)
            .max_light_lines(4)
            .draw()?;
        let pr = |q: &P3| (q[p.axes.0], q[p.axes.1]);
        let within = |q: (f64, f64)| p.x.contains(&q.0) && p.y.contains(&q.1);
        // Pixel size of one unit, to thin lines to what shows.
        let scale = (
            (p.x.end - p.x.start) / p.plot.0 as f64,
            (p.y.end - p.y.start) / p.plot.1 as f64,
        );

        // Obstacles with an extent, under everything else, cut to the frame.
        for o in &p.obstacles {
            for run in o
                .path
                .iter()
                .map(pr)
                .collect::<Vec<_>>()
                .split(|&q| !within(q))
            {
                if run.len() >= 2 {
                    chart.draw_series(once(DashedPathElement::new(
                        run.to_vec(),
                        5,
                        5,
                        DARK.mix(0.6).stroke_width(1),
                    )))?;
                }
            }
            for (k, pose) in o.poses.iter().enumerate().rev() {
                let Outline::Hull(v) = pose else { continue };
                let hull = convex_hull(v.iter().map(pr).collect());
                let now = k == 0;
                if hull.len() >= 3 {
                    let hull = clip(&hull, &p.x, &p.y);
                    if hull.len() < 3 {
                        continue;
                    }
                    let fill = if now {
                        OBSTACLE_FILL.mix(0.85)
                    } else {
                        OBSTACLE_FILL.mix(0.3)
                    };
                    chart.draw_series(once(Polygon::new(hull.clone(), fill.filled())))?;
                    let mut ring = hull.clone();
                    ring.push(hull[0]);
                    let edge = if now {
                        BLACK.stroke_width(2)
                    } else {
                        DARK.mix(0.5).stroke_width(1)
                    };
                    chart.draw_series(once(PathElement::new(ring, edge)))?;
                } else if hull.iter().all(|&q| within(q)) {
                    // A polygon seen edge-on (x–z view of a planar polygon in 3D).
                    chart.draw_series(once(PathElement::new(hull, BLACK.stroke_width(4))))?;
                }
            }
        }

        // Trajectories over the panel's window.
        for (i, track) in self.tracks.iter().enumerate() {
            let pts: Vec<(f64, f64)> = track
                .iter()
                .filter(|(t, _)| *t >= p.window.0 && *t <= p.window.1)
                .map(|(_, q)| pr(q))
                .collect();
            let pts = style::thin(&pts, scale, 0.7);
            let colour = style::agent(i);
            chart.draw_series(LineSeries::new(pts, colour.stroke_width(2)))?;
        }

        // Formation snapshots: edges, then markers; then their times.
        for s in &p.snapshots {
            let event = s.event.is_some();
            for &(i, j) in &s.edges {
                let (Some(a), Some(b)) = (s.x[i], s.x[j]) else {
                    continue;
                };
                let line = vec![pr(&a), pr(&b)];
                if event {
                    chart.draw_series(once(DashedPathElement::new(
                        line,
                        7,
                        4,
                        EVENT.stroke_width(2),
                    )))?;
                } else {
                    chart.draw_series(once(PathElement::new(
                        line,
                        SNAPSHOT_EDGE.mix(0.6).stroke_width(2),
                    )))?;
                }
            }
            chart.draw_series(s.x.iter().enumerate().filter_map(|(i, q)| {
                let q = pr(q.as_ref()?);
                let c = style::agent(i);
                Some(
                    EmptyElement::at(q)
                        + Circle::new((0, 0), 5, c.filled())
                        + Circle::new((0, 0), 5, BLACK.stroke_width(1)),
                )
            }))?;
        }
        self.label_snapshots(k, &chart)?;

        // Point obstacles on top: black stars, as in the paper.
        for o in &p.obstacles {
            for (k, pose) in o.poses.iter().enumerate().rev() {
                let Outline::Star(q) = pose else { continue };
                if !within(pr(q)) {
                    continue;
                }
                let now = k == 0;
                let colour = if now { BLACK } else { RGBColor(150, 150, 150) };
                chart.draw_series(once(
                    EmptyElement::at(pr(q)) + Polygon::new(style::star(13.0), colour.filled()),
                ))?;
            }
        }

        Ok(chart.plotting_area().get_pixel_range())
    }

    /// Writes each snapshot's time (and event) beside it where it overlaps no marker, star,
    /// other label or the legend: right of it, left, above, below, or a little up or down;
    /// a label with no free place is left out (the notes list the times).
    fn label_snapshots<DB: DrawingBackend>(
        &self,
        k: usize,
        chart: &ChartContext<DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
    ) -> DrawResult<DB> {
        let p = &self.panels[k];
        let pr = |q: &P3| chart.backend_coord(&(q[p.axes.0], q[p.axes.1]));
        let (xs, ys) = chart.plotting_area().get_pixel_range();
        let mut used: Vec<[i32; 4]> = Vec::new();
        for s in &p.snapshots {
            used.extend(s.x.iter().flatten().map(|q| {
                let (x, y) = pr(q);
                [x - 7, y - 7, x + 7, y + 7]
            }));
        }
        for o in &p.obstacles {
            if let Some(Outline::Star(q)) = o.poses.first() {
                let (x, y) = pr(q);
                used.push([x - 14, y - 14, x + 14, y + 14]);
            }
        }
        if let Placement::Inside(panel, position) = &self.legend {
            if *panel == k {
                let (left, top) = self.legend_corner_at(position, &xs, &ys);
                let (w, h) = self.legend_size();
                used.push([left, top, left + w.ceil() as i32, top + h.ceil() as i32]);
            }
        }
        let overlaps = |r: &[i32; 4], used: &[[i32; 4]]| {
            used.iter()
                .any(|u| r[0] < u[2] && u[0] < r[2] && r[1] < u[3] && u[1] < r[3])
        };
        let area = chart.plotting_area().strip_coord_spec();
        let mut order: Vec<&Snapshot> = p.snapshots.iter().collect();
        order.sort_by_key(|s| s.event.is_none());
        for s in order {
            let pts: Vec<(i32, i32)> = s.x.iter().flatten().map(pr).collect();
            let (Some(&right), Some(&left), Some(&top), Some(&bottom)) = (
                pts.iter().max_by_key(|q| q.0),
                pts.iter().min_by_key(|q| q.0),
                pts.iter().min_by_key(|q| q.1),
                pts.iter().max_by_key(|q| q.1),
            ) else {
                continue;
            };
            let (text, colour) = match &s.event {
                Some(e) => (format!("{e}, t = {} s", style::time(s.t)), EVENT),
                None => (format!("t = {} s", style::time(s.t)), DARK),
            };
            let w = style::text_width(&text, style::NOTE, false).ceil() as i32 + 4;
            let h = style::NOTE as i32 + 4;
            let mut candidates = vec![
                (right.0 + 10, right.1 - h / 2),
                (left.0 - 10 - w, left.1 - h / 2),
                (top.0 - w / 2, top.1 - 10 - h),
                (bottom.0 - w / 2, bottom.1 + 10),
            ];
            for k in 1..=3 {
                candidates.push((right.0 + 10, right.1 - h / 2 - k * (h + 2)));
                candidates.push((right.0 + 10, right.1 - h / 2 + k * (h + 2)));
                candidates.push((left.0 - 10 - w, left.1 - h / 2 - k * (h + 2)));
                candidates.push((left.0 - 10 - w, left.1 - h / 2 + k * (h + 2)));
            }
            let free = candidates
                .into_iter()
                .map(|(x, y)| [x, y, x + w, y + h])
                .find(|r| {
                    r[0] >= xs.start
                        && r[2] <= xs.end
                        && r[1] >= ys.start
                        && r[3] <= ys.end
                        && !overlaps(r, &used)
                });
            if let Some(r) = free {
                used.push(r);
                let font = style::font(style::NOTE)
                    .color(&colour)
                    .pos(Pos::new(HPos::Left, VPos::Top));
                area.draw(&Text::new(
                    text,
                    (r[0] - xs.start + 2, r[1] - ys.start + 2),
                    font,
                ))?;
            }
        }
        Ok(())
    }

    /// The legend's entries.
    fn entries(&self) -> Vec<(Symbol, String)> {
        let mut out: Vec<(Symbol, String)> = (0..self.agents)
            .map(|i| (Symbol::Agent(style::agent(i)), format!("agent {}", i + 1)))
            .collect();
        let snapshots = || self.panels.iter().flat_map(|p| &p.snapshots);
        if snapshots().any(|s| s.event.is_none()) {
            out.push((Symbol::Snapshot, "formation snapshot".to_string()));
        }
        if snapshots().any(|s| s.event.is_some()) {
            out.push((Symbol::Switch, "snapshot at a switch".to_string()));
        }
        if self.has_shapes {
            out.push((Symbol::Obstacle, "obstacle".to_string()));
        }
        if self.has_points {
            out.push((Symbol::Star, "point obstacle".to_string()));
        }
        out
    }

    /// The legend's size in pixels.
    fn legend_size(&self) -> (f64, f64) {
        let entries = self.entries();
        let text = entries
            .iter()
            .map(|e| style::text_width(&e.1, style::TICK, false))
            .fold(0.0, f64::max);
        (
            text + LEGEND_TEXT as f64 + 16.0,
            (entries.len() as i32 * LEGEND_ROW + 14) as f64,
        )
    }

    /// The top left corner of the legend in `position` of a plotting area `xs` × `ys`.
    fn legend_corner_at(
        &self,
        position: &SeriesLabelPosition,
        xs: &Range<i32>,
        ys: &Range<i32>,
    ) -> (i32, i32) {
        let (w, h) = self.legend_size();
        let (w, h) = (w.ceil() as i32, h.ceil() as i32);
        match position {
            SeriesLabelPosition::UpperLeft => (xs.start + 12, ys.start + 12),
            SeriesLabelPosition::LowerLeft => (xs.start + 12, ys.end - 12 - h),
            SeriesLabelPosition::LowerRight => (xs.end - 12 - w, ys.end - 12 - h),
            _ => (xs.end - 12 - w, ys.start + 12),
        }
    }

    /// Draws the legend with its top left corner at `at` (pixels of `root`).
    fn draw_legend<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
        at: (i32, i32),
    ) -> DrawResult<DB> {
        let (w, h) = self.legend_size();
        let (x0, y0) = at;
        let corner = (x0 + w.ceil() as i32, y0 + h.ceil() as i32);
        root.draw(&Rectangle::new(
            [(x0, y0), corner],
            WHITE.mix(0.92).filled(),
        ))?;
        root.draw(&Rectangle::new([(x0, y0), corner], DARK.stroke_width(1)))?;
        for (k, (symbol, text)) in self.entries().into_iter().enumerate() {
            let y = y0 + 7 + LEGEND_ROW / 2 + k as i32 * LEGEND_ROW;
            let (x, mid) = (x0 + 12, x0 + 23);
            match symbol {
                Symbol::Agent(c) => {
                    root.draw(&PathElement::new(
                        vec![(x, y), (x + 22, y)],
                        c.stroke_width(3),
                    ))?;
                    root.draw(&Circle::new((mid, y), 4, c.filled()))?;
                }
                Symbol::Snapshot => {
                    root.draw(&PathElement::new(
                        vec![(x, y), (x + 22, y)],
                        SNAPSHOT_EDGE.mix(0.6).stroke_width(2),
                    ))?;
                    root.draw(&Circle::new((mid, y), 5, WHITE.filled()))?;
                    root.draw(&Circle::new((mid, y), 5, BLACK.stroke_width(1)))?;
                }
                Symbol::Switch => {
                    root.draw(&DashedPathElement::new(
                        vec![(x, y), (x + 22, y)],
                        5,
                        3,
                        EVENT.stroke_width(2),
                    ))?;
                    root.draw(&Circle::new((mid, y), 5, WHITE.filled()))?;
                    root.draw(&Circle::new((mid, y), 5, BLACK.stroke_width(1)))?;
                }
                Symbol::Obstacle => {
                    root.draw(&Rectangle::new(
                        [(x, y - 8), (x + 22, y + 8)],
                        OBSTACLE_FILL.filled(),
                    ))?;
                    root.draw(&Rectangle::new(
                        [(x, y - 8), (x + 22, y + 8)],
                        BLACK.stroke_width(1),
                    ))?;
                }
                Symbol::Star => {
                    let star: Vec<(i32, i32)> = style::star(10.0)
                        .into_iter()
                        .map(|(dx, dy)| (mid + dx, y + dy))
                        .collect();
                    root.draw(&Polygon::new(star, BLACK.filled()))?;
                }
            }
            let font = style::font(style::TICK).pos(Pos::new(HPos::Left, VPos::Center));
            root.draw(&Text::new(text, (x0 + LEGEND_TEXT, y), font))?;
        }
        Ok(())
    }

    /// The size of the panels and the legend beside them, if it is.
    fn body_size(&self) -> (u32, u32) {
        let sizes: Vec<(u32, u32)> = self.panels.iter().map(|p| self.panel_size(p)).collect();
        let (w, h) = if self.across {
            (
                sizes.iter().map(|s| s.0).sum(),
                sizes.iter().map(|s| s.1).max().unwrap_or(0),
            )
        } else {
            (
                sizes.iter().map(|s| s.0).max().unwrap_or(0),
                sizes.iter().map(|s| s.1).sum(),
            )
        };
        let legend = if self.legend == Placement::Outside {
            self.legend_size().0.ceil() as u32 + MARGIN
        } else {
            0
        };
        (w + legend, h)
    }

    fn panel_size(&self, p: &Panel) -> (u32, u32) {
        let caption = if self.captions { CAPTION_H } else { 0 };
        (
            p.plot.0 + Y_LABEL + 2 * MARGIN,
            p.plot.1 + X_LABEL + 2 * MARGIN + caption,
        )
    }
}

impl Figure for Trajectories {
    fn size(&self) -> (u32, u32) {
        let (w, h) = self.body_size();
        (
            w.max(self.min_width),
            h + TITLE_H + NOTE_H * self.notes.len() as u32 + 8,
        )
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult<DB> {
        let (w, h) = root.dim_in_pixel();
        let rest = style::titled(root, &self.title, TITLE_H)?;
        let notes_h = NOTE_H * self.notes.len() as u32 + 8;
        let (body, notes) = rest.split_vertically(h - TITLE_H - notes_h);
        // Centre the panels (and a legend beside them) under a wider title.
        let (_, mut body) = body.split_horizontally(w.saturating_sub(self.body_size().0) / 2);
        let mut frames = Vec::new();
        for (k, p) in self.panels.iter().enumerate() {
            let (pw, ph) = self.panel_size(p);
            let (area, next) = if self.across {
                body.split_horizontally(pw)
            } else {
                body.split_vertically(ph)
            };
            frames.push(self.draw_panel(k, &area)?);
            body = next;
        }
        let at = match &self.legend {
            Placement::Inside(k, position) => frames
                .get(*k)
                .map(|(xs, ys)| self.legend_corner_at(position, xs, ys)),
            Placement::Outside => frames
                .iter()
                .map(|(xs, ys)| (xs.end + MARGIN as i32, ys.start))
                .max_by_key(|a| a.0),
        };
        if let Some(at) = at {
            self.draw_legend(root, at)?;
        }
        style::notes(&notes, &self.notes, (MARGIN, 2, NOTE_H))
    }
}

/// The end of the first part of a long planar run: the last time up to which the agents'
/// extent stays within `FIRST_PART` to one, if that part is neither too short nor nearly all
/// of the run.
fn first_part(states: &[StateMsg]) -> Option<f64> {
    let (first, last) = (states.first()?, states.last()?);
    let ratio = |b: &Box2| {
        let (w, h) = (b.w(), b.h());
        if w > 0.0 && h > 0.0 {
            (w / h).max(h / w)
        } else {
            f64::INFINITY
        }
    };
    let mut b = Box2::empty();
    let mut end = None;
    for s in states {
        s.agents.iter().for_each(|a| {
            b.add((
                a.x.first().copied().unwrap_or(0.0),
                a.x.get(1).copied().unwrap_or(0.0),
            ))
        });
        if ratio(&b) <= FIRST_PART {
            end = Some(s.t);
        }
    }
    let span = last.t - first.t;
    let end = end?;
    (end - first.t >= 0.15 * span && end <= last.t - 0.1 * span).then_some(end)
}

/// `model`'s obstacles as a panel over `window` draws them: at the window's start and, if they
/// move, at every snapshot time, with their path.
fn obstacles(model: &Model, window: (f64, f64), snapshots: &[Snapshot]) -> Vec<Drawn> {
    let mut times = vec![window.0];
    times.extend(snapshots.iter().map(|s| s.t).filter(|&t| t != window.0));
    model
        .obstacles
        .iter()
        .map(|o| {
            let at = |t: f64| {
                let off = o.motion.offset(t);
                let shift = |v: &hmas_model::Vec3| [v.x + off.x, v.y + off.y, v.z + off.z];
                match &o.shape {
                    Shape::Point(s) => Outline::Star(shift(s)),
                    Shape::Polygon(v) => Outline::Hull(v.iter().map(shift).collect()),
                    Shape::Polyhedron { vertices, .. } => {
                        Outline::Hull(vertices.iter().map(shift).collect())
                    }
                }
            };
            if matches!(o.motion, Motion::Static) {
                return Drawn {
                    poses: vec![at(window.0)],
                    path: Vec::new(),
                };
            }
            let path = (0..=200)
                .map(
                    |k| match at(window.0 + (window.1 - window.0) * k as f64 / 200.0) {
                        Outline::Star(p) => p,
                        Outline::Hull(v) => centroid(&v),
                    },
                )
                .collect();
            Drawn {
                poses: times.iter().map(|&t| at(t)).collect(),
                path,
            }
        })
        .collect()
}

/// Snapshots: about `SNAPSHOTS` at round times over the states, and one at each taken event
/// among them (the state on which it was decided); a round one too close to an event's gives
/// way to it.
fn snapshots(model: &Model, states: &[StateMsg], events: &[EventMsg]) -> Vec<Snapshot> {
    let (Some(first), Some(last)) = (states.first(), states.last()) else {
        return Vec::new();
    };
    let span = last.t - first.t;
    let taken: Vec<&EventMsg> = events
        .iter()
        .filter(|e| e.outcome == "taken" && e.tick >= first.tick && e.tick <= last.tick)
        .collect();
    let mut picks: Vec<(usize, Option<String>)> = taken
        .iter()
        .map(|e| {
            (
                nearest(states, |s| s.tick as f64, e.tick as f64),
                Some(e.event.clone()),
            )
        })
        .collect();
    for t in snapshot_times(first.t, last.t) {
        if t > first.t && taken.iter().any(|e| (e.t - t).abs() < 0.03 * span) {
            continue;
        }
        picks.push((nearest(states, |s| s.t, t), None));
    }
    picks.sort_by_key(|p| (p.0, p.1.is_none()));
    picks.dedup_by_key(|p| p.0);
    let n = model.agents();
    picks
        .into_iter()
        .map(|(k, event)| {
            let s = &states[k];
            let mut x = vec![None; n];
            for a in &s.agents {
                let p = p3(&a.x);
                if let Some(slot) = (a.id as usize).checked_sub(1).and_then(|i| x.get_mut(i)) {
                    *slot = p.iter().all(|c| c.is_finite()).then_some(p);
                }
            }
            let edges = model
                .formation_index(&s.formation)
                .map(|q| {
                    let f = &model.formations[q];
                    (0..n)
                        .flat_map(|i| (i + 1..n).map(move |j| (i, j)))
                        .filter(|&(i, j)| f.linked(i, j))
                        .collect()
                })
                .unwrap_or_default();
            Snapshot {
                t: s.t,
                x,
                edges,
                event,
            }
        })
        .collect()
}

/// Round snapshot times over `t0..=t1`: the multiples of a step of 1, 2, 2.5 or 5 × 10^k that
/// makes about `SNAPSHOTS` of them, and `t1` unless a multiple is close to it.
fn snapshot_times(t0: f64, t1: f64) -> Vec<f64> {
    let span = t1 - t0;
    if span <= 0.0 || !span.is_finite() {
        return vec![t0];
    }
    let raw = span / (SNAPSHOTS - 1) as f64;
    let decade = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 2.5, 5.0, 10.0]
        .iter()
        .map(|m| m * decade)
        .min_by(|a, b| (a / raw).ln().abs().total_cmp(&(b / raw).ln().abs()))
        .unwrap_or(raw);
    let mut times = vec![t0];
    let mut k = (t0 / step).floor() + 1.0;
    while k * step <= t1 + 1e-9 * step {
        times.push(k * step);
        k += 1.0;
    }
    if times.last().is_some_and(|&t| t1 - t > 0.3 * step) {
        times.push(t1);
    }
    times
}

/// The index of the state whose `key` is nearest to `target` (`states` ascending in `key`).
fn nearest(states: &[StateMsg], key: impl Fn(&StateMsg) -> f64, target: f64) -> usize {
    let k = states.partition_point(|s| key(s) < target);
    if k == 0 {
        0
    } else if k >= states.len() {
        states.len() - 1
    } else if target - key(&states[k - 1]) <= key(&states[k]) - target {
        k - 1
    } else {
        k
    }
}

fn p3(x: &[f64]) -> P3 {
    [
        x.first().copied().unwrap_or(0.0),
        x.get(1).copied().unwrap_or(0.0),
        x.get(2).copied().unwrap_or(0.0),
    ]
}

fn centroid(v: &[P3]) -> P3 {
    let n = v.len().max(1) as f64;
    let s = v
        .iter()
        .fold([0.0; 3], |a, p| [a[0] + p[0], a[1] + p[1], a[2] + p[2]]);
    [s[0] / n, s[1] / n, s[2] / n]
}

/// `r` widened (or kept) to `len`, about its centre.
fn centred(r: &Range<f64>, len: f64) -> Range<f64> {
    let c = 0.5 * (r.start + r.end);
    (c - 0.5 * len)..(c + 0.5 * len)
}

/// The convex hull of `pts`, counter-clockwise (Andrew's monotone chain); fewer than three
/// points when they are collinear.
fn convex_hull(mut pts: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
    pts.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    pts.dedup_by(|a, b| (a.0 - b.0).abs() < 1e-12 && (a.1 - b.1).abs() < 1e-12);
    if pts.len() < 3 {
        return pts;
    }
    let cross = |o: (f64, f64), a: (f64, f64), b: (f64, f64)| {
        (a.0 - o.0) * (b.1 - o.1) - (a.1 - o.1) * (b.0 - o.0)
    };
    let mut hull: Vec<(f64, f64)> = Vec::with_capacity(2 * pts.len());
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &(f64, f64)>> = if pass == 0 {
            Box::new(pts.iter())
        } else {
            Box::new(pts.iter().rev())
        };
        for &p in iter {
            while hull.len() >= start + 2
                && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 1e-12
            {
                hull.pop();
            }
            hull.push(p);
        }
        hull.pop();
    }
    if hull.len() < 3 {
        // Collinear: the two ends.
        return vec![pts[0], pts[pts.len() - 1]];
    }
    hull
}

/// The convex polygon `poly` cut to the rectangle `x` × `y` (Sutherland–Hodgman).
fn clip(poly: &[(f64, f64)], x: &Range<f64>, y: &Range<f64>) -> Vec<(f64, f64)> {
    // Each edge of the frame: is a point inside, and where does a segment cross it.
    type Inside = fn(&(f64, f64), f64) -> bool;
    let edges: [(Inside, f64, bool); 4] = [
        (|p, v| p.0 >= v, x.start, true),
        (|p, v| p.0 <= v, x.end, true),
        (|p, v| p.1 >= v, y.start, false),
        (|p, v| p.1 <= v, y.end, false),
    ];
    let mut out = poly.to_vec();
    for (keep, v, vertical) in edges {
        let input = std::mem::take(&mut out);
        for (k, &b) in input.iter().enumerate() {
            let a = input[(k + input.len() - 1) % input.len()];
            let cross = |a: (f64, f64), b: (f64, f64)| {
                if vertical {
                    let f = (v - a.0) / (b.0 - a.0);
                    (v, a.1 + (b.1 - a.1) * f)
                } else {
                    let f = (v - a.1) / (b.1 - a.1);
                    (a.0 + (b.0 - a.0) * f, v)
                }
            };
            match (keep(&a, v), keep(&b, v)) {
                (true, true) => out.push(b),
                (true, false) => out.push(cross(a, b)),
                (false, true) => {
                    out.push(cross(a, b));
                    out.push(b);
                }
                (false, false) => {}
            }
        }
    }
    out
}

/// Whether `q` is inside the counter-clockwise convex polygon `hull`.
fn inside(hull: &[(f64, f64)], q: (f64, f64)) -> bool {
    hull.len() >= 3
        && (0..hull.len()).all(|k| {
            let (a, b) = (hull[k], hull[(k + 1) % hull.len()]);
            (b.0 - a.0) * (q.1 - a.1) - (b.1 - a.1) * (q.0 - a.0) >= 0.0
        })
}

/// An axis-aligned box in a panel's coordinates.
struct Box2 {
    x: Range<f64>,
    y: Range<f64>,
}

impl Box2 {
    fn empty() -> Self {
        Box2 {
            x: f64::INFINITY..f64::NEG_INFINITY,
            y: f64::INFINITY..f64::NEG_INFINITY,
        }
    }
    fn add(&mut self, (x, y): (f64, f64)) {
        if x.is_finite() && y.is_finite() {
            self.x = self.x.start.min(x)..self.x.end.max(x);
            self.y = self.y.start.min(y)..self.y.end.max(y);
        }
    }
    fn w(&self) -> f64 {
        self.x.end - self.x.start
    }
    fn h(&self) -> f64 {
        self.y.end - self.y.start
    }
    /// Padded on each side by 6 % of its own extent and at least 2 % of the larger one; an
    /// empty or single-point box gets room too.
    fn padded(&self) -> Box2 {
        if !(self.x.start.is_finite() && self.y.start.is_finite()) {
            return Box2 {
                x: -1.0..1.0,
                y: -1.0..1.0,
            };
        }
        let larger = self.w().max(self.h());
        let floor = if larger > 0.0 { 0.02 * larger } else { 1.0 };
        let (px, py) = ((0.06 * self.w()).max(floor), (0.06 * self.h()).max(floor));
        Box2 {
            x: (self.x.start - px)..(self.x.end + px),
            y: (self.y.start - py)..(self.y.end + py),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hull_of_a_square_with_an_inner_point() {
        let h = convex_hull(vec![
            (0.0, 0.0),
            (1.0, 0.0),
            (1.0, 1.0),
            (0.0, 1.0),
            (0.5, 0.5),
        ]);
        assert_eq!(h.len(), 4);
        assert!(inside(&h, (0.5, 0.5)));
        assert!(!inside(&h, (1.5, 0.5)));
        let flat = convex_hull(vec![(0.0, 0.0), (1.0, 0.0), (2.0, 0.0)]);
        assert_eq!(flat, vec![(0.0, 0.0), (2.0, 0.0)]);
        let cut = clip(&h, &(0.5..2.0), &(-1.0..0.5));
        assert_eq!(cut.len(), 4);
        assert!(cut.iter().all(|p| p.0 >= 0.5 && p.1 <= 0.5));
    }

    #[test]
    fn snapshot_times_are_round() {
        assert_eq!(
            snapshot_times(0.0, 30.0),
            vec![0.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0]
        );
        assert_eq!(
            snapshot_times(0.0, 11.39),
            vec![0.0, 2.5, 5.0, 7.5, 10.0, 11.39]
        );
        let short: Vec<String> = snapshot_times(0.0, 1.0)
            .into_iter()
            .map(style::time)
            .collect();
        assert_eq!(short, ["0", "0.2", "0.4", "0.6", "0.8", "1"]);
    }
}
