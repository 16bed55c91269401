//! `trajectories.{svg,png}`: the agents' paths, the obstacles and formation snapshots, like the
//! paper's Figures 2, 3, 6 and 8.
//!
//! Planar runs get one x–y panel of the whole run; when that run is much longer one way than
//! the other (the paper's (38) drifts far up), a second panel shows its first part to scale,
//! like the paper's figures. 3D runs get the x–y and x–z projections. Axes keep one scale (a
//! unit as long across as up) unless that would leave most of a panel empty.

mod geometry;

use super::style::{self, DARK, EVENT};
use super::{DrawResult, Figure};
use geometry::{centred, centroid, clip, convex_hull, inside, Box2};
use hmas_format::proto::{Event as EventMsg, State as StateMsg};
use hmas_model::obstacle::{Motion, Obstacle, Outline};
use hmas_model::Model;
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
type PanelResult<DB> = DrawResult<DB, (Range<i32>, Range<i32>)>;

/// A panel's chart: plot coordinates across and up.
type Chart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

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
    /// The taken event it shows, if any, with its cause: "transform1 (guard)".
    event: Option<String>,
}

/// An obstacle as drawn at one time.
enum Pose {
    /// A point obstacle: a star.
    Star(P3),
    /// A polygon or polyhedron: its vertices (drawn as the convex hull of their projection).
    Hull(Vec<P3>),
}

/// One obstacle, at the start of a panel's window and, if it moves, at its snapshot times.
struct Drawn {
    /// First the pose at the window's start.
    poses: Vec<Pose>,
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
    /// Lays out the figure of `states` (in tick order) of a run of `model`: its panels, their
    /// ranges and sizes, the legend's place and the notes under the panels.
    pub fn new(model: &Model, states: &[StateMsg], events: &[EventMsg]) -> Self {
        let mut fig = Self::unlaid(model, states);
        let boxes = fig.add_panels(model, states, events);
        let stretched = fig.fit_panels(&boxes);
        fig.legend = fig.legend_placement();
        let notes = fig.describe(model, states, events, &stretched);
        let width = f64::from(fig.size().0 - 2 * MARGIN - 16);
        fig.notes = notes
            .iter()
            .flat_map(|n| style::wrap(n, style::NOTE, width))
            .collect();
        fig
    }

    /// The figure's title, tracks and legend flags, without panels yet.
    fn unlaid(model: &Model, states: &[StateMsg]) -> Self {
        let is_point = |o: &Obstacle| matches!(o.shape.outline(), Outline::Point(_));
        let title = format!("{}: trajectories and formation snapshots", model.name);
        Trajectories {
            min_width: (style::text_width(&title, style::TITLE, true) + 60.0)
                .max(700.0)
                .ceil() as u32,
            title,
            notes: Vec::new(),
            agents: model.agents(),
            tracks: tracks(model.agents(), states),
            has_points: model.obstacles.iter().any(is_point),
            has_shapes: model.obstacles.iter().any(|o| !is_point(o)),
            panels: Vec::new(),
            across: true,
            captions: false,
            legend: Placement::Outside,
        }
    }

    /// Adds the panels — 3D: the x–y and x–z projections; planar: the whole run and, if it is
    /// too long one way to be drawn to scale, its first part — and returns what each must show.
    fn add_panels(&mut self, model: &Model, states: &[StateMsg], events: &[EventMsg]) -> Vec<Box2> {
        let t0 = states.first().map_or(0.0, |s| s.t);
        let t1 = states.last().map_or(0.0, |s| s.t);
        let whole = (t0, t1);
        let mut boxes = Vec::new();
        if model.dim == 3 {
            for (axes, caption) in [((0, 1), "x–y projection"), ((0, 2), "x–z projection")] {
                let p = Panel::new(model, states, events, axes, caption.to_string(), whole);
                boxes.push(self.bounds(&p, true));
                self.panels.push(p);
            }
        } else {
            let mut p = Panel::new(model, states, events, (0, 1), String::new(), whole);
            let b = self.bounds(&p, true);
            let aspect = b.h() / b.w();
            let to_scale =
                (MIN_ASPECT / MAX_WIDENING..=MAX_ASPECT * MAX_WIDENING).contains(&aspect);
            let first = if to_scale { None } else { first_part(states) };
            if first.is_some() {
                p.caption = "whole run".to_string();
            }
            self.panels.push(p);
            boxes.push(b);
            if let Some(t) = first {
                let caption = format!("first part: t ≤ {} s", style::time(t));
                let p = Panel::new(model, states, events, (0, 1), caption, (t0, t));
                boxes.push(self.bounds(&p, false));
                self.panels.push(p);
            }
        }
        self.captions = self.panels.iter().any(|p| !p.caption.is_empty());
        boxes
    }

    /// Shapes each panel from its data `boxes`, then gives them a common height (side by side)
    /// or width (stacked) and widens their ranges to one scale; returns the panels left
    /// stretched (one scale would leave most of them empty).
    fn fit_panels(&mut self, boxes: &[Box2]) -> Vec<usize> {
        let aspects: Vec<f64> = boxes
            .iter()
            .map(|b| (b.h() / b.w()).clamp(MIN_ASPECT, MAX_ASPECT))
            .collect();
        self.across = self.panels.len() == 1 || aspects.iter().all(|&a| a >= 1.0);
        let sizes = plot_sizes(&aspects, self.across);
        let mut stretched = Vec::new();
        for (k, (b, &(pw, ph))) in boxes.iter().zip(&sizes).enumerate() {
            let (sx, sy) = (b.w() / pw, b.h() / ph);
            let (x, y) = if sx.max(sy) / sx.min(sy) <= MAX_WIDENING {
                let s = sx.max(sy);
                (centred(&b.x, s * pw), centred(&b.y, s * ph))
            } else {
                stretched.push(k);
                (b.x.clone(), b.y.clone())
            };
            let panel = &mut self.panels[k];
            panel.x = x;
            panel.y = y;
            panel.plot = (pw.round() as u32, ph.round() as u32);
        }
        stretched
    }

    /// The legend goes to a corner where it hides nothing, or beside the panels.
    fn legend_placement(&self) -> Placement {
        let corners = self.panels.iter().map(|p| self.legend_corner(p));
        match corners.enumerate().min_by_key(|(_, (_, c))| *c) {
            Some((k, (position, 0))) => Placement::Inside(k, position),
            _ => Placement::Outside,
        }
    }

    /// The notes under the panels, unwrapped: the projection of a 3D run, the snapshot times,
    /// moving obstacles and axes not to scale (which the captions of the `stretched` panels
    /// say instead, where there are captions).
    fn describe(
        &mut self,
        model: &Model,
        states: &[StateMsg],
        events: &[EventMsg],
        stretched: &[usize],
    ) -> Vec<String> {
        let mut notes = Vec::new();
        if model.dim == 3 {
            notes.push("3D run: projected onto the x–y and the x–z plane; polyhedra are drawn as their shadows.".to_string());
        }
        let has_events = events.iter().any(|e| e.outcome == "taken");
        notes.extend(self.snapshot_note(has_events));
        if model
            .obstacles
            .iter()
            .any(|o| !matches!(o.motion, Motion::Static))
        {
            let t0 = states.first().map_or(0.0, |s| s.t);
            notes.push(format!(
                "Moving obstacles: solid at t = {} s, faint at the snapshot times, dashed: their path.",
                style::time(t0)
            ));
        }
        if !stretched.is_empty() {
            if self.captions {
                for &k in stretched {
                    self.panels[k].caption.push_str(" (axes not to scale)");
                }
            } else {
                notes.push("Axes not to scale.".to_string());
            }
        }
        notes
    }

    /// The note that says when the formation snapshots were taken, per panel where they
    /// differ (and, `has_events`, what the red ones mean); None without snapshots.
    fn snapshot_note(&self, has_events: bool) -> Option<String> {
        let mut lists: Vec<String> = self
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
        if lists.is_empty() {
            return None;
        }
        lists.dedup();
        let times = match (lists.len(), self.across) {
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
            note.push_str("; red dashed: when a switch was taken (named with its event and cause)");
        }
        note.push('.');
        Some(note)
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
                        Pose::Star(p) => b.add(pr(p)),
                        Pose::Hull(v) => v.iter().for_each(|p| b.add(pr(p))),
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
                Some(Pose::Star(q)) => {
                    pts.extend(std::iter::repeat_n(frac((q[axes.0], q[axes.1])), 50))
                }
                Some(Pose::Hull(v)) => {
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

    /// Draws panel `k` on `area`: its caption, axes and grid, the obstacles with an extent
    /// under everything else, the tracks, the formation snapshots and their times, and the
    /// point obstacles on top; returns its plotting area in pixels.
    fn draw_panel<DB: DrawingBackend>(
        &self,
        k: usize,
        area: &DrawingArea<DB, Shift>,
    ) -> PanelResult<DB> {
        let p = &self.panels[k];
        let area = self.below_caption(p, area)?;
        let mut chart = p.chart(&area)?;
        for o in &p.obstacles {
            p.draw_extent(&mut chart, o)?;
        }
        self.draw_tracks(&mut chart, p)?;
        for s in &p.snapshots {
            p.draw_snapshot(&mut chart, s)?;
        }
        self.label_snapshots(k, &chart)?;
        for o in &p.obstacles {
            p.draw_stars(&mut chart, o)?;
        }
        Ok(chart.plotting_area().get_pixel_range())
    }

    /// Writes `p`'s caption in a strip at the top of `area`, if the panels have captions;
    /// returns the area below it.
    fn below_caption<DB: DrawingBackend>(
        &self,
        p: &Panel,
        area: &DrawingArea<DB, Shift>,
    ) -> DrawResult<DB, DrawingArea<DB, Shift>> {
        if !self.captions {
            return Ok(area.clone());
        }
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
        Ok(rest)
    }

    /// Draws every agent's track over `p`'s window, thinned to what shows.
    fn draw_tracks<DB: DrawingBackend>(&self, chart: &mut Chart<DB>, p: &Panel) -> DrawResult<DB> {
        // Pixel size of one unit, to thin lines to what shows.
        let scale = (
            (p.x.end - p.x.start) / p.plot.0 as f64,
            (p.y.end - p.y.start) / p.plot.1 as f64,
        );
        for (i, track) in self.tracks.iter().enumerate() {
            let pts: Vec<(f64, f64)> = track
                .iter()
                .filter(|(t, _)| *t >= p.window.0 && *t <= p.window.1)
                .map(|(_, q)| p.project(q))
                .collect();
            let pts = style::thin(&pts, scale, 0.7);
            let colour = style::agent(i);
            chart.draw_series(LineSeries::new(pts, colour.stroke_width(2)))?;
        }
        Ok(())
    }

    /// Writes each snapshot's time (and event) beside it where it overlaps no marker, star,
    /// other label or the legend: right of it, left, above, below, or a little up or down;
    /// a label with no free place is left out (the notes list the times).
    fn label_snapshots<DB: DrawingBackend>(&self, k: usize, chart: &Chart<DB>) -> DrawResult<DB> {
        let p = &self.panels[k];
        let pixel = |q: &P3| chart.backend_coord(&p.project(q));
        let (xs, ys) = chart.plotting_area().get_pixel_range();
        let mut used = self.occupied(k, chart);
        let area = chart.plotting_area().strip_coord_spec();
        let mut order: Vec<&Snapshot> = p.snapshots.iter().collect();
        order.sort_by_key(|s| s.event.is_none());
        for s in order {
            let pts: Vec<(i32, i32)> = s.x.iter().flatten().map(pixel).collect();
            let (text, colour) = match &s.event {
                Some(e) => (format!("{e}, t = {} s", style::time(s.t)), EVENT),
                None => (format!("t = {} s", style::time(s.t)), DARK),
            };
            let w = style::text_width(&text, style::NOTE, false).ceil() as i32 + 4;
            let h = style::NOTE as i32 + 4;
            let Some(r) = free_place(&pts, (w, h), (&xs, &ys), &used) else {
                continue;
            };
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
        Ok(())
    }

    /// What a snapshot label in panel `k` must not cover, as pixel boxes [left, top, right,
    /// bottom]: the snapshots' markers, the stars of point obstacles at the window's start
    /// and the legend, if it is inside this panel.
    fn occupied<DB: DrawingBackend>(&self, k: usize, chart: &Chart<DB>) -> Vec<[i32; 4]> {
        let p = &self.panels[k];
        let pixel = |q: &P3| chart.backend_coord(&p.project(q));
        let mut used: Vec<[i32; 4]> = Vec::new();
        for s in &p.snapshots {
            used.extend(s.x.iter().flatten().map(|q| {
                let (x, y) = pixel(q);
                [x - 7, y - 7, x + 7, y + 7]
            }));
        }
        for o in &p.obstacles {
            if let Some(Pose::Star(q)) = o.poses.first() {
                let (x, y) = pixel(q);
                used.push([x - 14, y - 14, x + 14, y + 14]);
            }
        }
        if let Placement::Inside(panel, position) = &self.legend {
            if *panel == k {
                let (xs, ys) = chart.plotting_area().get_pixel_range();
                let (left, top) = self.legend_corner_at(position, &xs, &ys);
                let (w, h) = self.legend_size();
                used.push([left, top, left + w.ceil() as i32, top + h.ceil() as i32]);
            }
        }
        used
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
            draw_symbol(root, &symbol, (x0 + 12, y))?;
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

    /// The size of panel `p` with its margins, tick labels and caption strip.
    fn panel_size(&self, p: &Panel) -> (u32, u32) {
        let caption = if self.captions { CAPTION_H } else { 0 };
        (
            p.plot.0 + Y_LABEL + 2 * MARGIN,
            p.plot.1 + X_LABEL + 2 * MARGIN + caption,
        )
    }
}

impl Figure for Trajectories {
    /// The panels (and a legend beside them), at least as wide as the title, with the title
    /// above and the notes below.
    fn size(&self) -> (u32, u32) {
        let (w, h) = self.body_size();
        (
            w.max(self.min_width),
            h + TITLE_H + NOTE_H * self.notes.len() as u32 + 8,
        )
    }

    /// The title, the panels centred under it, the legend and the notes.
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

impl Panel {
    /// A panel of `axes` over `window` of the run of `model` (`states` in tick order), with
    /// its snapshots and obstacles; its ranges and size are set when the figure is laid out.
    fn new(
        model: &Model,
        states: &[StateMsg],
        events: &[EventMsg],
        axes: (usize, usize),
        caption: String,
        window: (f64, f64),
    ) -> Self {
        let lo = states.partition_point(|s| s.t < window.0);
        let hi = states.partition_point(|s| s.t <= window.1);
        let snapshots = snapshots(model, &states[lo..hi], events);
        let obstacles = obstacles(model, window, &snapshots);
        Panel {
            axes,
            caption,
            window,
            snapshots,
            obstacles,
            x: 0.0..1.0,
            y: 0.0..1.0,
            plot: (1, 1),
        }
    }

    /// `q` in the panel's coordinates: across and up.
    fn project(&self, q: &P3) -> (f64, f64) {
        (q[self.axes.0], q[self.axes.1])
    }

    /// Whether `q` (panel coordinates) is within the panel's ranges.
    fn shows(&self, q: (f64, f64)) -> bool {
        self.x.contains(&q.0) && self.y.contains(&q.1)
    }

    /// The panel's chart on `area`, its axes, ticks and grid drawn.
    fn chart<'a, DB: DrawingBackend>(
        &self,
        area: &'a DrawingArea<DB, Shift>,
    ) -> DrawResult<DB, Chart<'a, DB>> {
        let mut chart = ChartBuilder::on(area)
            .margin(MARGIN)
            .x_label_area_size(X_LABEL)
            .y_label_area_size(Y_LABEL)
            .build_cartesian_2d(self.x.clone(), self.y.clone())?;
        let (fx, fy) = (style::ticks(&self.x), style::ticks(&self.y));
        style::mesh(
            &mut chart,
            (&fx, &fy),
            (AXES[self.axes.0], AXES[self.axes.1]),
        )?;
        Ok(chart)
    }

    /// Draws obstacle `o`'s extent, cut to the frame: its path (dashed, a moving one's), then
    /// its hulls, the later poses first so that the one at the window's start is on top.
    fn draw_extent<DB: DrawingBackend>(&self, chart: &mut Chart<DB>, o: &Drawn) -> DrawResult<DB> {
        let path: Vec<(f64, f64)> = o.path.iter().map(|q| self.project(q)).collect();
        for run in path.split(|&q| !self.shows(q)) {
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
            if let Pose::Hull(v) = pose {
                self.draw_hull(chart, v, k == 0)?;
            }
        }
        Ok(())
    }

    /// Draws the convex hull of the projected `corners`, cut to the frame: filled and edged,
    /// solid when it is the pose `now` (at the window's start), faint otherwise; a polygon
    /// seen edge-on as a thick line.
    fn draw_hull<DB: DrawingBackend>(
        &self,
        chart: &mut Chart<DB>,
        corners: &[P3],
        now: bool,
    ) -> DrawResult<DB> {
        let hull = convex_hull(corners.iter().map(|q| self.project(q)).collect());
        if hull.len() >= 3 {
            let hull = clip(&hull, &self.x, &self.y);
            if hull.len() < 3 {
                return Ok(());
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
        } else if hull.iter().all(|&q| self.shows(q)) {
            // A polygon seen edge-on (x–z view of a planar polygon in 3D).
            chart.draw_series(once(PathElement::new(hull, BLACK.stroke_width(4))))?;
        }
        Ok(())
    }

    /// Draws snapshot `s`: the edges of its formation (red dashed at a switch), then the
    /// agents' markers.
    fn draw_snapshot<DB: DrawingBackend>(
        &self,
        chart: &mut Chart<DB>,
        s: &Snapshot,
    ) -> DrawResult<DB> {
        let event = s.event.is_some();
        for &(i, j) in &s.edges {
            let (Some(a), Some(b)) = (s.x[i], s.x[j]) else {
                continue;
            };
            let line = vec![self.project(&a), self.project(&b)];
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
            let q = self.project(q.as_ref()?);
            let c = style::agent(i);
            Some(
                EmptyElement::at(q)
                    + Circle::new((0, 0), 5, c.filled())
                    + Circle::new((0, 0), 5, BLACK.stroke_width(1)),
            )
        }))?;
        Ok(())
    }

    /// Draws point obstacle `o` as stars, as in the paper: black at the window's start, grey
    /// at the snapshot times; none outside the frame.
    fn draw_stars<DB: DrawingBackend>(&self, chart: &mut Chart<DB>, o: &Drawn) -> DrawResult<DB> {
        for (k, pose) in o.poses.iter().enumerate().rev() {
            let Pose::Star(q) = pose else { continue };
            if !self.shows(self.project(q)) {
                continue;
            }
            let colour = if k == 0 {
                BLACK
            } else {
                RGBColor(150, 150, 150)
            };
            chart.draw_series(once(
                EmptyElement::at(self.project(q))
                    + Polygon::new(style::star(13.0), colour.filled()),
            ))?;
        }
        Ok(())
    }
}

/// Draws a legend entry's `symbol` on `root`, starting at `at` = (left, middle) in pixels.
fn draw_symbol<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    symbol: &Symbol,
    (x, y): (i32, i32),
) -> DrawResult<DB> {
    let mid = x + 11;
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
    Ok(())
}

/// Where a label of `(w, h)` pixels goes beside a snapshot whose markers are at `pts`: the
/// first place right of them, left, above, below, or one to three rows up or down on the
/// right or the left, that stays within the plotting area `xs` × `ys` and overlaps nothing
/// `used`. None when there is no such place, or no marker.
fn free_place(
    pts: &[(i32, i32)],
    (w, h): (i32, i32),
    (xs, ys): (&Range<i32>, &Range<i32>),
    used: &[[i32; 4]],
) -> Option<[i32; 4]> {
    let (Some(&right), Some(&left), Some(&top), Some(&bottom)) = (
        pts.iter().max_by_key(|q| q.0),
        pts.iter().min_by_key(|q| q.0),
        pts.iter().min_by_key(|q| q.1),
        pts.iter().max_by_key(|q| q.1),
    ) else {
        return None;
    };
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
    candidates
        .into_iter()
        .map(|(x, y)| [x, y, x + w, y + h])
        .find(|r| {
            r[0] >= xs.start
                && r[2] <= xs.end
                && r[1] >= ys.start
                && r[3] <= ys.end
                && !overlaps(r, used)
        })
}

/// Whether the pixel box `r` overlaps any of `used`.
fn overlaps(r: &[i32; 4], used: &[[i32; 4]]) -> bool {
    used.iter()
        .any(|u| r[0] < u[2] && u[0] < r[2] && r[1] < u[3] && u[1] < r[3])
}

/// The plotting areas' sizes in pixels for panels of `aspects` (height over width): as large
/// as the figure allows, then of one height side by side (`across`) or one width stacked.
fn plot_sizes(aspects: &[f64], across: bool) -> Vec<(f64, f64)> {
    let (max_w, max_h): (f64, f64) = match (aspects.len(), across) {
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
    if across {
        let h = sizes.iter().map(|s| s.1).fold(0.0, f64::max);
        sizes.iter_mut().for_each(|s| s.1 = h);
    } else {
        let w = sizes.iter().map(|s| s.0).fold(0.0, f64::max);
        sizes.iter_mut().for_each(|s| s.0 = w);
    }
    sizes
}

/// Per agent of the `n`, its finite positions over `states`, with their times.
fn tracks(n: usize, states: &[StateMsg]) -> Vec<Vec<(f64, P3)>> {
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
    tracks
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
            if matches!(o.motion, Motion::Static) {
                return Drawn {
                    poses: vec![pose(o, window.0)],
                    path: Vec::new(),
                };
            }
            let path = (0..=200)
                .map(
                    |k| match pose(o, window.0 + (window.1 - window.0) * k as f64 / 200.0) {
                        Pose::Star(p) => p,
                        Pose::Hull(v) => centroid(&v),
                    },
                )
                .collect();
            Drawn {
                poses: times.iter().map(|&t| pose(o, t)).collect(),
                path,
            }
        })
        .collect()
}

/// Obstacle `o` at time `t`: a star at a point obstacle, else its outline's corners.
fn pose(o: &Obstacle, t: f64) -> Pose {
    let off = o.motion.offset(t);
    let shift = |v: &hmas_model::Vec3| [v.x + off.x, v.y + off.y, v.z + off.z];
    match o.shape.outline() {
        Outline::Point(s) => Pose::Star(shift(s)),
        outline => Pose::Hull(outline.vertices().iter().map(shift).collect()),
    }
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
                // Its cause, so that a guard's switch and a requested one read apart.
                Some(format!("{} ({})", e.event, e.cause)),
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
    picks
        .into_iter()
        .map(|(k, event)| Snapshot::of(model, &states[k], event))
        .collect()
}

impl Snapshot {
    /// The snapshot of state `s` of a run of `model`, showing `event` if it is one.
    fn of(model: &Model, s: &StateMsg, event: Option<String>) -> Self {
        let n = model.agents();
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
    }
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

/// `x` as a point of the state space: missing coordinates are 0.
fn p3(x: &[f64]) -> P3 {
    [
        x.first().copied().unwrap_or(0.0),
        x.get(1).copied().unwrap_or(0.0),
        x.get(2).copied().unwrap_or(0.0),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Snapshot times are round multiples of 1, 2, 2.5 or 5 × 10^k, and the end.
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
