//! `gamma.{svg,png}`: the H∞ index γ_T of a ρ × δ sweep (the paper's Figure 5): against δ with
//! one line per ρ (left) and against ρ with one line per δ (right), markers at the grid points.

use super::style::{self, DARK};
use super::{DrawResult, Figure};
use plotters::coord::ranged1d::{AsRangedCoord, Ranged, ValueFormatter};
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::ops::Range;

const PANEL_W: u32 = 760;
const PANEL_H: u32 = 640;
const TITLE_H: u32 = 56;
const NOTE_H: u32 = 28;
const MARGIN: u32 = 18;
const X_LABEL: u32 = 66;
const Y_LABEL: u32 = 100;

/// A panel's chart: δ or ρ across, `YC` up.
type Chart<'a, DB, YC> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, YC>>;

/// One coordinate of a sweep point (ρ, δ, γ_T).
type Coordinate = fn(&(f64, f64, f64)) -> f64;

/// The sweep figure.
pub struct Gamma {
    title: String,
    /// Finite (ρ, δ, γ_T), sorted by ρ then δ.
    points: Vec<(f64, f64, f64)>,
    /// γ_T on a log axis (it spans more than two decades and is positive).
    log: bool,
    y: Range<f64>,
    notes: Vec<String>,
}

/// The distinct values of `v`, ascending.
fn distinct(v: impl Iterator<Item = f64>) -> Vec<f64> {
    let mut out: Vec<f64> = v.collect();
    out.sort_by(f64::total_cmp);
    out.dedup();
    out
}

impl Gamma {
    /// The figure of sweep `name` over `points` = (ρ, δ, γ_T).
    pub fn new(name: &str, points: &[(f64, f64, f64)]) -> Self {
        let mut finite: Vec<(f64, f64, f64)> = points
            .iter()
            .copied()
            .filter(|p| p.0.is_finite() && p.1.is_finite() && p.2.is_finite())
            .collect();
        finite.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
        let mut notes = Vec::new();
        let dropped = points.len() - finite.len();
        if dropped > 0 {
            notes.push(format!(
                "{dropped} grid point(s) without a finite γ_T are not drawn."
            ));
        }
        let (lo, hi) = finite
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
                (lo.min(p.2), hi.max(p.2))
            });
        let log = lo > 0.0 && hi / lo > 100.0;
        let y = if !lo.is_finite() {
            0.0..1.0
        } else if log {
            (lo / 1.5)..(hi * 1.5)
        } else {
            style::padded(lo, hi, 0.08)
        };
        if log {
            notes.push("γ_T on a logarithmic axis.".to_string());
        }
        notes.push(format!(
            "γ_T = the left side of (13) over the run, one simulation per (ρ, δ); {} grid point{}.",
            finite.len(),
            if finite.len() == 1 { "" } else { "s" }
        ));
        Gamma {
            title: format!("{name}: H∞ index γ_T over ρ and δ"),
            points: finite,
            log,
            y,
            notes,
        }
    }

    /// γ_T against δ (`against_delta`) or ρ: x of a point, and the value its line is for.
    fn axes(against_delta: bool) -> (Coordinate, Coordinate) {
        if against_delta {
            (|p| p.1, |p| p.0)
        } else {
            (|p| p.0, |p| p.1)
        }
    }

    /// The x range of a panel.
    fn x_range(&self, against_delta: bool) -> Range<f64> {
        let xs = distinct(self.points.iter().map(Self::axes(against_delta).0));
        match (xs.first(), xs.last()) {
            (Some(&a), Some(&b)) => style::padded(a, b, 0.05),
            _ => 0.0..1.0,
        }
    }

    /// The legend corner of a panel over `y` where it hides no line, and whether there is one.
    fn corner(&self, against_delta: bool, y: &Range<f64>) -> (SeriesLabelPosition, bool) {
        let (x_of, line_of) = Self::axes(against_delta);
        let x = self.x_range(against_delta);
        let frac_y = |v: f64| {
            if self.log {
                (v.ln() - y.start.ln()) / (y.end.ln() - y.start.ln())
            } else {
                (v - y.start) / (y.end - y.start)
            }
        };
        let lines = distinct(self.points.iter().map(line_of));
        // Sample the lines densely so that the legend avoids them, not just their markers.
        let mut samples = Vec::new();
        for &value in &lines {
            let mut pts: Vec<(f64, f64)> = self
                .points
                .iter()
                .filter(|p| line_of(p) == value)
                .map(|p| ((x_of(p) - x.start) / (x.end - x.start), frac_y(p.2)))
                .collect();
            pts.sort_by(|a, b| a.0.total_cmp(&b.0));
            for w in pts.windows(2) {
                samples.extend((0..=20).map(|s| {
                    let f = s as f64 / 20.0;
                    (
                        w[0].0 + (w[1].0 - w[0].0) * f,
                        w[0].1 + (w[1].1 - w[0].1) * f,
                    )
                }));
            }
            samples.extend(pts);
        }
        let (pw, ph) = (
            f64::from(PANEL_W - Y_LABEL - 2 * MARGIN - 14),
            f64::from(PANEL_H - X_LABEL - 2 * MARGIN - 32),
        );
        let size = (
            self.legend_width(against_delta) / pw,
            self.legend_height(against_delta) / ph,
        );
        let (position, count) = style::legend_corner(samples.into_iter(), size);
        (position, count == 0)
    }

    /// The legend's size in pixels, about.
    fn legend_width(&self, against_delta: bool) -> f64 {
        let line_of = Self::axes(against_delta).1;
        let widest = distinct(self.points.iter().map(line_of))
            .iter()
            .map(|&v| style::text_width(&format!("ρ = {}", style::num(v)), style::TICK, false))
            .fold(0.0, f64::max);
        widest + 80.0
    }

    /// The legend's height in pixels, about: a row per line and the frame.
    fn legend_height(&self, against_delta: bool) -> f64 {
        distinct(self.points.iter().map(Self::axes(against_delta).1)).len() as f64 * 25.0 + 30.0
    }

    /// One panel: γ_T against δ with one line per ρ (`against_delta`), or the other way round,
    /// over the y axis `y` (the range `y_range`), the legend at `position`.
    fn panel<DB, Y>(
        &self,
        area: &DrawingArea<DB, Shift>,
        y: Y,
        y_range: &Range<f64>,
        against_delta: bool,
        position: SeriesLabelPosition,
    ) -> DrawResult<DB>
    where
        DB: DrawingBackend,
        Y: AsRangedCoord<Value = f64>,
        Y::CoordDescType: Ranged<ValueType = f64> + ValueFormatter<f64>,
    {
        let mut chart = self.chart(area, y, y_range, against_delta)?;
        self.draw_lines(&mut chart, against_delta)?;
        style::legend(&mut chart, position, 34)?;
        Ok(())
    }

    /// The chart of a panel (`against_delta` or against ρ) on `area` over the y axis `y` (the
    /// range `y_range`), its caption, axes, ticks and grid drawn.
    fn chart<'a, DB, Y>(
        &self,
        area: &'a DrawingArea<DB, Shift>,
        y: Y,
        y_range: &Range<f64>,
        against_delta: bool,
    ) -> DrawResult<DB, Chart<'a, DB, Y::CoordDescType>>
    where
        DB: DrawingBackend,
        Y: AsRangedCoord<Value = f64>,
        Y::CoordDescType: Ranged<ValueType = f64> + ValueFormatter<f64>,
    {
        let (x_name, line_name) = names(against_delta);
        let x = self.x_range(against_delta);
        let mut chart = ChartBuilder::on(area)
            .caption(
                format!("γ_T against {x_name}, one line per {line_name}"),
                style::font(style::NOTE + 2.0).color(&DARK),
            )
            .margin(MARGIN)
            .margin_right(MARGIN + 14)
            .x_label_area_size(X_LABEL)
            .y_label_area_size(Y_LABEL)
            .build_cartesian_2d(x.clone(), y)?;
        let fx = style::ticks(&x);
        let linear = style::ticks(y_range);
        let fy: &dyn Fn(&f64) -> String = if self.log { &style::log_ticks } else { &linear };
        style::mesh(&mut chart, (&fx, fy), (x_name, "γ_T"))?;
        Ok(chart)
    }

    /// Draws a panel's lines (one per ρ if `against_delta`, else one per δ), a colour each
    /// from the ramp, with markers at the grid points and their legend entries.
    fn draw_lines<'a, DB, YC>(
        &self,
        chart: &mut Chart<'a, DB, YC>,
        against_delta: bool,
    ) -> DrawResult<DB>
    where
        DB: DrawingBackend + 'a,
        YC: Ranged<ValueType = f64>,
    {
        let (x_of, line_of) = Self::axes(against_delta);
        let (_, line_name) = names(against_delta);
        let lines = distinct(self.points.iter().map(line_of));
        for (k, &value) in lines.iter().enumerate() {
            let colour = style::ramp(k, lines.len());
            let mut pts: Vec<(f64, f64)> = self
                .points
                .iter()
                .filter(|p| line_of(p) == value)
                .map(|p| (x_of(p), p.2))
                .collect();
            pts.sort_by(|a, b| a.0.total_cmp(&b.0));
            chart
                .draw_series(LineSeries::new(pts.clone(), colour.stroke_width(2)))?
                .label(format!("{line_name} = {}", style::num(value)))
                .legend(move |(x, y)| {
                    EmptyElement::at((x, y))
                        + PathElement::new(vec![(0, 0), (24, 0)], colour.stroke_width(3))
                        + Circle::new((12, 0), 5, colour.filled())
                });
            chart.draw_series(pts.iter().map(|&p| Circle::new(p, 5, colour.filled())))?;
        }
        Ok(())
    }
}

/// The names of a panel's x axis and of what its lines are for: δ and ρ (`against_delta`),
/// or ρ and δ.
fn names(against_delta: bool) -> (&'static str, &'static str) {
    if against_delta {
        ("δ", "ρ")
    } else {
        ("ρ", "δ")
    }
}

impl Figure for Gamma {
    /// Two panels side by side, the title above and the notes below.
    fn size(&self) -> (u32, u32) {
        (
            2 * PANEL_W,
            TITLE_H + PANEL_H + NOTE_H * self.notes.len() as u32 + 8,
        )
    }

    /// The title, both panels on one y range, and the notes.
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult<DB> {
        let rest = style::titled(root, &self.title, TITLE_H)?;
        let (body, notes) = rest.split_vertically(PANEL_H);
        let (left, right) = body.split_horizontally(PANEL_W);
        // Legends where they hide no line; else both at the top, with the range raised.
        let (mut left_at, left_free) = self.corner(true, &self.y);
        let (mut right_at, right_free) = self.corner(false, &self.y);
        let mut y = self.y.clone();
        if !(left_free && right_free) {
            let ph = f64::from(PANEL_H - X_LABEL - 2 * MARGIN - 32);
            let f = (self.legend_height(true).max(self.legend_height(false)) + 10.0) / ph;
            let f = f.min(0.6);
            y = if self.log {
                let (lo, hi) = (y.start.ln(), y.end.ln());
                y.start..(hi + (hi - lo) * f / (1.0 - f)).exp()
            } else {
                y.start..(y.end + (y.end - y.start) * f / (1.0 - f))
            };
            left_at = SeriesLabelPosition::UpperRight;
            right_at = SeriesLabelPosition::UpperRight;
        }
        if self.log {
            self.panel(&left, y.clone().log_scale(), &y, true, left_at)?;
            self.panel(&right, y.clone().log_scale(), &y, false, right_at)?;
        } else {
            self.panel(&left, y.clone(), &y, true, left_at)?;
            self.panel(&right, y.clone(), &y, false, right_at)?;
        }
        style::notes(&notes, &self.notes, (MARGIN, 4, NOTE_H))
    }
}
