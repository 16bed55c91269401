//! `errors.{svg,png}`: the formation error e(t) (40) over the whole run and zoomed on its last
//! 80 %, where it has settled, and the disagreement Φ(t) (12), like the paper's Figures 4 and
//! 7. Taken events are dashed vertical lines, coloured and dashed by their cause (a time
//! trigger, a guard, an external request, a fault) and labelled in the top panel with their
//! cause; events refused or deferred are short marks at its top, labelled with their outcome.
//! Coupling switches are thin grey lines, named at the foot of the top panel. When Φ falls
//! fast (a hundredfold within 5 % of the run), a note under the figure says where and why, from
//! the recorded states: how the largest pair error crossed the range where φ pulls hardest.

use super::style::{self, DARK, EVENT};
use super::{DrawResult, Figure};
use hmas_format::proto::{Event as EventMsg, Metrics as MetricsMsg, State as StateMsg};
use hmas_model::{Model, Vec3};
use plotters::coord::ranged1d::{AsRangedCoord, Ranged, ValueFormatter};
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::iter::once;
use std::ops::Range;

/// A panel's chart: t across, `YC` up.
type Chart<'a, DB, YC> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, YC>>;

const WIDTH: u32 = 1200;
const TITLE_H: u32 = 56;
const PANEL_H: u32 = 390;
const NOTE_H: u32 = 28;
const MARGIN: u32 = 16;
const X_LABEL: u32 = 62;
const Y_LABEL: u32 = 100;
/// The zoomed panel shows the run from this fraction of its length on.
const ZOOM_FROM: f64 = 0.2;
/// e(t).
const E_COLOUR: RGBColor = RGBColor(31, 119, 180);
/// Φ(t).
const PHI_COLOUR: RGBColor = RGBColor(44, 140, 44);
/// A coupling switch.
const COUPLING: RGBColor = RGBColor(150, 150, 150);
/// A fall of Φ by this factor within [`DROP_WINDOW`] of the run is a fast drop, explained.
const DROP_FACTOR: f64 = 100.0;
/// The window of a fast drop, as a fraction of the run.
const DROP_WINDOW: f64 = 0.05;

/// How an event of `cause` is drawn: colour, dash and gap (px), and its legend entry.
fn cause_style(cause: &str) -> (RGBColor, u32, u32, &'static str) {
    match cause {
        "time" => (EVENT, 8, 5, "taken: time trigger"),
        "guard" => (RGBColor(225, 115, 0), 3, 3, "taken: guard"),
        "external" => (RGBColor(120, 50, 170), 16, 4, "taken: external request"),
        _ => (DARK, 2, 6, "taken: fault"),
    }
}

/// One event of the run as the figure marks it.
struct Mark {
    t: f64,
    /// `transform2 · guard`, `transform1 · external, refused`.
    label: String,
    cause: String,
    taken: bool,
}

/// The error figure of a run.
pub struct Errors {
    title: String,
    e: Vec<(f64, f64)>,
    phi: Vec<(f64, f64)>,
    /// Every event: taken ones as lines, the others as marks.
    events: Vec<Mark>,
    /// Coupling switches: the time of the first state with the new matrix, and its name.
    couplings: Vec<(f64, String)>,
    t: Range<f64>,
    zoom_from: f64,
    /// Φ on a log axis, with this floor (zeros drawn at it), when it spans many decades.
    phi_floor: Option<f64>,
    notes: Vec<String>,
}

/// One panel: a series against t.
struct Spec<'a> {
    caption: String,
    t: Range<f64>,
    y_desc: &'a str,
    label: &'a str,
    colour: RGBColor,
    points: Vec<(f64, f64)>,
    /// Label the event lines (top panel only).
    event_labels: bool,
    /// Draw y = 0.
    zero: bool,
}

impl Errors {
    /// The figure of `metrics` (in tick order) of a run of `model`, with its `events` and its
    /// `states` (for the coupling switches and the explanation of a fast drop of Φ).
    pub fn new(
        model: &Model,
        metrics: &[MetricsMsg],
        events: &[EventMsg],
        states: &[StateMsg],
    ) -> Self {
        let e: Vec<(f64, f64)> = metrics
            .iter()
            .filter(|m| m.e.is_finite())
            .map(|m| (m.t, m.e))
            .collect();
        let phi: Vec<(f64, f64)> = metrics
            .iter()
            .filter(|m| m.phi.is_finite())
            .map(|m| (m.t, m.phi))
            .collect();
        let t0 = metrics.first().map_or(0.0, |m| m.t);
        let t1 = metrics.last().map_or(1.0, |m| m.t).max(t0 + 1e-9);
        let span = t1 - t0;
        let zoom_from = t0 + ZOOM_FROM * span;
        let events: Vec<Mark> = events
            .iter()
            .map(|e| {
                let taken = e.outcome == "taken";
                let label = if taken {
                    format!("{} · {}", e.event, e.cause)
                } else {
                    format!("{} · {}, {}", e.event, e.cause, e.outcome)
                };
                Mark {
                    t: e.t,
                    label,
                    cause: e.cause.clone(),
                    taken,
                }
            })
            .collect();
        let couplings = states
            .windows(2)
            .filter(|w| w[1].coupling != w[0].coupling)
            .map(|w| (w[1].t, w[1].coupling.clone()))
            .collect();
        let positive = phi.iter().map(|p| p.1).filter(|&v| v > 0.0);
        let (lo, hi) = positive.fold((f64::INFINITY, 0.0f64), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
        let phi_floor = (hi > 0.0 && hi / lo > 1e3).then(|| (lo / 4.0).max(hi * 1e-12));
        let mut notes = vec![format!(
            "e(t) = Σ_(i<j, same group) (‖x_j − x_i‖ − ‖Δ_ij‖) (40); Φ(t) = (1/N) Σ_(i<j, same group) ‖x_j − x_i − Δ_ij‖² (12); N = {}.",
            model.agents()
        )];
        if let Some(floor) = phi_floor {
            let zeros = phi.iter().any(|p| p.1 < floor);
            notes.push(if zeros {
                "Φ(t) on a logarithmic axis; where it is 0 (no pair shares a group) it is drawn at the bottom of the axis.".to_string()
            } else {
                "Φ(t) on a logarithmic axis.".to_string()
            });
        }
        notes.extend(drop_note(model, &phi, states, span));
        let width = f64::from(WIDTH - 2 * MARGIN - 16);
        let notes = notes
            .iter()
            .flat_map(|n| style::wrap(n, style::NOTE, width))
            .collect();
        Errors {
            title: format!("{}: formation error e(t) and disagreement Φ(t)", model.name),
            e,
            phi,
            events,
            couplings,
            t: t0..t1,
            zoom_from,
            phi_floor,
            notes,
        }
    }

    /// The event labels of a panel: time, text and row (close events are staggered).
    fn labels(&self, spec: &Spec) -> Vec<(f64, String, i32)> {
        if !spec.event_labels {
            return Vec::new();
        }
        let span = spec.t.end - spec.t.start;
        let mut out = Vec::new();
        let mut previous: Option<f64> = None;
        for (k, m) in self.events.iter().enumerate() {
            if !spec.t.contains(&m.t) {
                continue;
            }
            let close = previous.is_some_and(|p| m.t - p < 0.15 * span);
            out.push((m.t, m.label.clone(), if close { (k % 3) as i32 } else { 0 }));
            previous = Some(m.t);
        }
        out
    }

    /// The y range and legend corner of a panel: the corner where the legend hides no data
    /// and no event label, or else the top, with the range raised to leave it room there.
    fn fit_legend(
        &self,
        spec: &Spec,
        y: Range<f64>,
        log: bool,
    ) -> (Range<f64>, SeriesLabelPosition) {
        let (plot_w, plot_h) = (
            f64::from(WIDTH - Y_LABEL - 2 * MARGIN - 14),
            f64::from(PANEL_H - X_LABEL - 2 * MARGIN - 32),
        );
        let span = spec.t.end - spec.t.start;
        let to = |v: f64| if log { v.max(y.start).ln() } else { v };
        let (lo, hi) = (to(y.start), to(y.end));
        let frac = |v: f64| (to(v) - lo) / (hi - lo);
        let mut pts: Vec<(f64, f64)> = spec
            .points
            .iter()
            .map(|&(t, v)| ((t - spec.t.start) / span, frac(v)))
            .collect();
        let mut labels = Vec::new();
        for (t, label, row) in self.labels(spec) {
            let (f, w) = (
                (t - spec.t.start) / span,
                style::text_width(&label, style::NOTE, false) / plot_w,
            );
            let top = 1.0 - (6.0 + 22.0 * row as f64) / plot_h;
            labels.extend((0..=20).flat_map(|j| {
                [
                    (f + w * j as f64 / 20.0, top),
                    (f + w * j as f64 / 20.0, top - 0.06),
                ]
            }));
        }
        pts.extend(labels.iter().flat_map(|&q| std::iter::repeat_n(q, 10)));
        let rows = 1 + self.legend_entries(spec).len();
        let size = (280.0 / plot_w, (rows as f64 * 26.0 + 30.0) / plot_h);
        let (position, count) = style::legend_corner(pts.into_iter(), size);
        if count == 0 {
            return (y, position);
        }
        // Room at the top, on the side with fewer event labels.
        let raised = hi + (hi - lo) * size.1 / (1.0 - size.1);
        let raised = if log { raised.exp() } else { raised };
        let right = labels.iter().filter(|q| q.0 > 1.0 - size.0).count();
        let left = labels.iter().filter(|q| q.0 < size.0).count();
        let position = if right > left {
            SeriesLabelPosition::UpperLeft
        } else {
            SeriesLabelPosition::UpperRight
        };
        (y.start..raised, position)
    }

    /// Draws the panel `spec` on `area` over the y axis `y` (the range `y_range`, logarithmic
    /// if `log`): axes and grid, the events, the series, and the legend at `position`.
    fn draw_panel<DB, Y>(
        &self,
        area: &DrawingArea<DB, Shift>,
        spec: &Spec,
        y: Y,
        y_range: &Range<f64>,
        log: bool,
        position: SeriesLabelPosition,
    ) -> DrawResult<DB>
    where
        DB: DrawingBackend,
        Y: AsRangedCoord<Value = f64>,
        Y::CoordDescType: Ranged<ValueType = f64> + ValueFormatter<f64>,
    {
        let mut chart = chart(area, spec, y, y_range, log)?;
        self.draw_events(&mut chart, spec, y_range)?;
        draw_series(&mut chart, spec, &self.legend_entries(spec))?;
        style::legend(&mut chart, position, 32)?;
        Ok(())
    }

    /// Draws y = 0 if `spec` asks for it, a dashed line at each taken event within its time
    /// range and, if it labels them, their labels; returns how many events it shows.
    fn draw_events<DB, YC>(
        &self,
        chart: &mut Chart<DB, YC>,
        spec: &Spec,
        y_range: &Range<f64>,
    ) -> DrawResult<DB, usize>
    where
        DB: DrawingBackend,
        YC: Ranged<ValueType = f64>,
    {
        if spec.zero {
            chart.draw_series(once(DashedPathElement::new(
                vec![(spec.t.start, 0.0), (spec.t.end, 0.0)],
                6,
                4,
                DARK.mix(0.7).stroke_width(1),
            )))?;
        }
        for (t, _) in self.couplings.iter().filter(|c| spec.t.contains(&c.0)) {
            chart.draw_series(once(PathElement::new(
                vec![(*t, y_range.start), (*t, y_range.end)],
                COUPLING.mix(0.8).stroke_width(1),
            )))?;
        }
        if spec.event_labels {
            // The matrices' names at the foot, each where it leaves room for the one before.
            let per_px = (spec.t.end - spec.t.start) / f64::from(WIDTH - Y_LABEL - 2 * MARGIN);
            let mut free_from = f64::NEG_INFINITY;
            for (t, name) in self.couplings.iter().filter(|c| spec.t.contains(&c.0)) {
                if *t < free_from {
                    continue;
                }
                free_from = t + (style::text_width(name, style::NOTE - 4.0, false) + 12.0) * per_px;
                let font = style::font(style::NOTE - 4.0)
                    .color(&DARK)
                    .pos(Pos::new(HPos::Left, VPos::Bottom));
                chart.draw_series(once(
                    EmptyElement::at((*t, y_range.start)) + Text::new(name.clone(), (3, -4), font),
                ))?;
            }
        }
        let mut shown = 0;
        // A mark of an event not taken: the top 8 % of the panel.
        let top = y_range.end - 0.08 * (y_range.end - y_range.start);
        for m in self.events.iter().filter(|m| spec.t.contains(&m.t)) {
            let (colour, dash, gap, _) = cause_style(&m.cause);
            if m.taken {
                shown += 1;
                chart.draw_series(once(DashedPathElement::new(
                    vec![(m.t, y_range.start), (m.t, y_range.end)],
                    dash,
                    gap,
                    colour.stroke_width(2),
                )))?;
            } else if spec.event_labels {
                shown += 1;
                chart.draw_series(once(PathElement::new(
                    vec![(m.t, top), (m.t, y_range.end)],
                    colour.stroke_width(3),
                )))?;
            }
        }
        for (t, label, row) in self.labels(spec) {
            let cause = self
                .events
                .iter()
                .find(|m| m.t == t && m.label == label)
                .map_or("", |m| m.cause.as_str());
            let colour = cause_style(cause).0;
            let font = style::font(style::NOTE)
                .color(&colour)
                .pos(Pos::new(HPos::Left, VPos::Top));
            chart.draw_series(once(
                EmptyElement::at((t, y_range.end)) + Text::new(label, (6, 6 + 22 * row), font),
            ))?;
        }
        Ok(shown)
    }

    /// The legend entries of the marks a panel shows, besides its series: one per cause of a
    /// taken event, one for events not taken (labelled panels), one for coupling switches.
    fn legend_entries(&self, spec: &Spec) -> Vec<&'static str> {
        let within = |t: &f64| spec.t.contains(t);
        let mut entries = Vec::new();
        for cause in ["time", "guard", "external", "fault"] {
            if self
                .events
                .iter()
                .any(|m| m.taken && m.cause == cause && within(&m.t))
            {
                entries.push(cause);
            }
        }
        let mut out: Vec<&'static str> = entries.iter().map(|c| cause_style(c).3).collect();
        if spec.event_labels && self.events.iter().any(|m| !m.taken && within(&m.t)) {
            out.push(NOT_TAKEN);
        }
        if self.couplings.iter().any(|c| within(&c.0)) {
            out.push(SWITCH);
        }
        out
    }

    /// e(t) over the whole run, with its y range.
    fn whole_e(&self) -> (Spec<'static>, Range<f64>) {
        let (lo, hi) = extent(self.e.iter().map(|p| p.1));
        let spec = Spec {
            caption: "e(t), whole run".to_string(),
            t: self.t.clone(),
            y_desc: "e(t)",
            label: "e(t)  (40)",
            colour: E_COLOUR,
            points: self.e.clone(),
            event_labels: true,
            zero: true,
        };
        (spec, style::padded(lo.min(0.0), hi.max(0.0), 0.06))
    }

    /// e(t), zoomed on the settled part, with its own y range (0 in view).
    fn settled_e(&self) -> (Spec<'static>, Range<f64>) {
        let tail: Vec<(f64, f64)> = self
            .e
            .iter()
            .copied()
            .filter(|p| p.0 >= self.zoom_from)
            .collect();
        let (lo, hi) = extent(tail.iter().map(|p| p.1));
        let spec = Spec {
            caption: format!("e(t), zoomed: t ≥ {} s", style::time(self.zoom_from)),
            t: self.zoom_from..self.t.end,
            y_desc: "e(t)",
            label: "e(t)  (40)",
            colour: E_COLOUR,
            points: tail,
            event_labels: false,
            zero: true,
        };
        (spec, style::padded(lo.min(0.0), hi.max(0.0), 0.08))
    }

    /// Draws Φ(t) over the whole run on `area`: on a log axis above its floor (zeros drawn at
    /// it) when it spans many decades, else on a linear one.
    fn draw_phi<DB: DrawingBackend>(&self, area: &DrawingArea<DB, Shift>) -> DrawResult<DB> {
        let mut spec = Spec {
            caption: "Φ(t), whole run".to_string(),
            t: self.t.clone(),
            y_desc: "Φ(t)",
            label: "Φ(t)  (12)",
            colour: PHI_COLOUR,
            points: self.phi.clone(),
            event_labels: false,
            zero: false,
        };
        match self.phi_floor {
            Some(floor) => {
                spec.points.iter_mut().for_each(|p| p.1 = p.1.max(floor));
                let (_, hi) = extent(spec.points.iter().map(|p| p.1));
                let (y, position) = self.fit_legend(&spec, (floor / 1.5)..(hi * 2.0), true);
                self.draw_panel(area, &spec, y.clone().log_scale(), &y, true, position)
            }
            None => {
                let (lo, hi) = extent(self.phi.iter().map(|p| p.1));
                let (y, position) =
                    self.fit_legend(&spec, style::padded(lo.min(0.0), hi, 0.06), false);
                self.draw_panel(area, &spec, y.clone(), &y, false, position)
            }
        }
    }
}

/// The chart of panel `spec` on `area` over the y axis `y` (the range `y_range`, with
/// logarithmic tick labels if `log`), its axes, ticks and grid drawn.
fn chart<'a, DB, Y>(
    area: &'a DrawingArea<DB, Shift>,
    spec: &Spec,
    y: Y,
    y_range: &Range<f64>,
    log: bool,
) -> DrawResult<DB, Chart<'a, DB, Y::CoordDescType>>
where
    DB: DrawingBackend,
    Y: AsRangedCoord<Value = f64>,
    Y::CoordDescType: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    let mut chart = ChartBuilder::on(area)
        .caption(&spec.caption, style::font(style::NOTE + 2.0).color(&DARK))
        .margin(MARGIN)
        .margin_right(MARGIN + 14)
        .x_label_area_size(X_LABEL)
        .y_label_area_size(Y_LABEL)
        .build_cartesian_2d(spec.t.clone(), y)?;
    let fx = style::ticks(&spec.t);
    let linear = style::ticks(y_range);
    let fy: &dyn Fn(&f64) -> String = if log { &style::log_ticks } else { &linear };
    style::mesh(&mut chart, (&fx, fy), ("t [s]", spec.y_desc))?;
    Ok(chart)
}

/// The legend entry of events not taken.
const NOT_TAKEN: &str = "event refused or deferred";
/// The legend entry of coupling switches.
const SWITCH: &str = "coupling switch (matrix named at the foot)";

/// Draws the series of `spec`, thinned to what the plot's columns show, with its legend
/// entry, and the legend `entries` of the marks shown ([`Errors::legend_entries`]).
fn draw_series<'a, DB, YC>(
    chart: &mut Chart<'a, DB, YC>,
    spec: &Spec,
    entries: &[&'static str],
) -> DrawResult<DB>
where
    DB: DrawingBackend + 'a,
    YC: Ranged<ValueType = f64>,
{
    let (plot_w, _) = chart.plotting_area().dim_in_pixel();
    let column = (spec.t.end - spec.t.start) / (plot_w.max(1) as f64 * 1.5);
    let points = style::thin_series(&spec.points, column);
    let colour = spec.colour;
    chart
        .draw_series(LineSeries::new(points, colour.stroke_width(2)))?
        .label(spec.label)
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], colour.stroke_width(3)));
    for &entry in entries {
        // Empty series, so that the marks come after the series in the legend.
        let series = chart
            .draw_series(std::iter::empty::<PathElement<(f64, f64)>>())?
            .label(entry);
        match entry {
            NOT_TAKEN => series.legend(|(x, y)| {
                PathElement::new(vec![(x + 12, y - 8), (x + 12, y + 8)], DARK.stroke_width(3))
            }),
            SWITCH => series.legend(|(x, y)| {
                PathElement::new(
                    vec![(x + 12, y - 8), (x + 12, y + 8)],
                    COUPLING.stroke_width(1),
                )
            }),
            _ => {
                let cause = ["time", "guard", "external", "fault"]
                    .into_iter()
                    .find(|c| cause_style(c).3 == entry)
                    .unwrap_or("fault");
                let (c, dash, gap, _) = cause_style(cause);
                series.legend(move |(x, y)| {
                    DashedPathElement::new(vec![(x, y), (x + 24, y)], dash, gap, c.stroke_width(2))
                })
            }
        };
    }
    Ok(())
}

/// The largest ‖e_ij‖ = ‖x_j − x_i − Δ_ij‖ over the pairs that share a group in the
/// formation of `state`; `None` when no pair does or the formation is unknown.
fn largest_pair_error(model: &Model, state: &StateMsg) -> Option<f64> {
    let q = &model.formations[model.formation_index(&state.formation)?];
    let x: Vec<Vec3> = state
        .agents
        .iter()
        .map(|a| {
            let c = |k: usize| a.x.get(k).copied().unwrap_or(0.0);
            Vec3::new(c(0), c(1), c(2))
        })
        .collect();
    let n = x.len().min(q.len());
    (0..n)
        .flat_map(|i| (i + 1..n).map(move |j| (i, j)))
        .filter(|&(i, j)| q.linked(i, j))
        .map(|(i, j)| (x[j] - x[i] - q.delta(i, j)).norm())
        .reduce(f64::max)
}

/// The state nearest in time to `t` among `states` (in tick order).
fn state_at(states: &[StateMsg], t: f64) -> Option<&StateMsg> {
    let k = states.partition_point(|s| s.t < t);
    [k.checked_sub(1), Some(k)]
        .into_iter()
        .flatten()
        .filter_map(|k| states.get(k))
        .min_by(|a, b| (a.t - t).abs().total_cmp(&(b.t - t).abs()))
}

/// The pair error below which φ(‖e‖²) is above half its peak φ(0): where its attraction pulls
/// hardest (found on a grid out to 10 L_a).
fn strong_range(model: &Model) -> f64 {
    let (peak, reach) = (model.law.phi0(), 10.0 * model.law.l_a);
    (1..=10_000)
        .map(|k| reach * f64::from(k) / 10_000.0)
        .find(|r| model.law.phi(r * r) < peak / 2.0)
        .unwrap_or(reach)
}

/// `v` to three significant digits: plain between 10⁻³ and 10⁵, else scientific (`4.59e-6`).
fn short(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    if (1e-3..1e5).contains(&v.abs()) {
        let decimals = (2 - v.abs().log10().floor() as i32).max(0) as usize;
        format!("{v:.decimals$}")
    } else {
        format!("{v:.2e}")
    }
}

/// The note under Φ(t) when Φ falls fast: by [`DROP_FACTOR`] or more within [`DROP_WINDOW`] of
/// the run (`span` s), the steepest such fall, with the largest pair error before and after it
/// from the recorded `states`, against the range where φ pulls hardest.
fn drop_note(model: &Model, phi: &[(f64, f64)], states: &[StateMsg], span: f64) -> Vec<String> {
    let window = DROP_WINDOW * span;
    let mut best: Option<(usize, usize, f64)> = None;
    let mut j = 0;
    for (i, &(t, v)) in phi.iter().enumerate() {
        while j < phi.len() && phi[j].0 < t + window {
            j += 1;
        }
        let Some(&(_, after)) = phi.get(j) else {
            break;
        };
        if v > 0.0 && after > 0.0 && best.is_none_or(|b| v / after > b.2) {
            best = Some((i, j, v / after));
        }
    }
    let Some((i, j, factor)) = best.filter(|b| b.2 >= DROP_FACTOR) else {
        return Vec::new();
    };
    let ((t1, v1), (t2, v2)) = (phi[i], phi[j]);
    let mut notes = vec![format!(
        "Φ falls {}-fold, from {} at t = {} s to {} at t = {} s.",
        short(factor),
        short(v1),
        style::time(t1),
        short(v2),
        style::time(t2)
    )];
    let errors = (
        state_at(states, t1).and_then(|s| largest_pair_error(model, s)),
        state_at(states, t2).and_then(|s| largest_pair_error(model, s)),
    );
    if let (Some(r1), Some(r2)) = errors {
        let strong = strong_range(model);
        let (peak, la) = (short(model.law.phi0()), short(model.law.l_a));
        notes.push(if r1 > strong && r2 <= strong {
            format!(
                "The largest pair error ‖e_ij‖ goes from {} to {}: the agents enter the range ‖e_ij‖ < {} where φ's attraction dominates \
                 (φ above half its peak φ(0) = {peak}; L_a = {la}), so the gain on each error grows as it closes and Φ drops fast.",
                short(r1),
                short(r2),
                short(strong)
            )
        } else {
            format!(
                "The largest pair error ‖e_ij‖ goes from {} to {} (φ's attraction is above half its peak φ(0) = {peak} for ‖e_ij‖ < {}; L_a = {la}).",
                short(r1),
                short(r2),
                short(strong)
            )
        });
    }
    notes
}

/// `lo..hi` of `values`, or 0..1 without any.
fn extent(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
        (lo.min(v), hi.max(v))
    });
    if lo.is_finite() {
        (lo, hi)
    } else {
        (0.0, 1.0)
    }
}

impl Figure for Errors {
    /// Three panels stacked under the title, the notes below.
    fn size(&self) -> (u32, u32) {
        (
            WIDTH,
            TITLE_H + 3 * PANEL_H + NOTE_H * self.notes.len() as u32 + 8,
        )
    }

    /// The title, e(t) whole and zoomed, Φ(t), and the notes.
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult<DB> {
        let rest = style::titled(root, &self.title, TITLE_H)?;
        let (full, rest) = rest.split_vertically(PANEL_H);
        let (zoom, rest) = rest.split_vertically(PANEL_H);
        let (phi, notes) = rest.split_vertically(PANEL_H);

        for (area, (spec, y)) in [(&full, self.whole_e()), (&zoom, self.settled_e())] {
            let (y, position) = self.fit_legend(&spec, y, false);
            self.draw_panel(area, &spec, y.clone(), &y, false, position)?;
        }
        self.draw_phi(&phi)?;
        style::notes(&notes, &self.notes, (MARGIN, 4, NOTE_H))
    }
}
