//! `latency.{svg,png}` of `hmas bench --sweep`: the loop latency p50 (solid) and p99 (dashed
//! thin) against N, one colour per wait strategy, one panel per CPU placement; both axes
//! logarithmic (N = 1, 4, 16, 64; latencies from µs to ms).

use super::style::{self, DARK, GRID_BOLD, GRID_LIGHT};
use super::{DrawResult, Figure};
use plotters::coord::Shift;
use plotters::prelude::*;

const PANEL_W: u32 = 640;
const PANEL_H: u32 = 480;
const TITLE_H: u32 = 56;

/// One measured point: placement, wait strategy, N, p50 µs, p99 µs.
pub type Point = (String, String, usize, f64, f64);

/// The sweep's latency figure.
pub struct Latency {
    points: Vec<Point>,
    placements: Vec<String>,
    waits: Vec<String>,
    y: std::ops::Range<f64>,
}

/// The distinct strings of `v`, in order of first appearance.
fn distinct(v: impl Iterator<Item = String>) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    for s in v {
        if !out.contains(&s) {
            out.push(s);
        }
    }
    out
}

impl Latency {
    /// The figure of `points` (in any order; the first appearance orders panels and lines).
    pub fn new(points: &[Point]) -> Self {
        let points: Vec<Point> = points
            .iter()
            .filter(|p| p.3 > 0.0 && p.4 > 0.0 && p.3.is_finite() && p.4.is_finite())
            .cloned()
            .collect();
        let lo = points.iter().map(|p| p.3).fold(f64::INFINITY, f64::min);
        let hi = points.iter().map(|p| p.4).fold(0.0, f64::max);
        let y = if lo.is_finite() && hi > 0.0 {
            (lo / 1.5)..(hi * 1.5)
        } else {
            1.0..10.0
        };
        Self {
            placements: distinct(points.iter().map(|p| p.0.clone())),
            waits: distinct(points.iter().map(|p| p.1.clone())),
            points,
            y,
        }
    }

    /// The panel of placement `place`: p50 and p99 against N, a line pair per wait strategy.
    fn panel<DB: DrawingBackend>(
        &self,
        area: &DrawingArea<DB, Shift>,
        place: &str,
    ) -> DrawResult<DB> {
        let mut chart = ChartBuilder::on(area)
            .caption(
                format!("cpus {place}"),
                style::font(style::NOTE + 2.0).color(&DARK),
            )
            .margin(16)
            .x_label_area_size(52)
            .y_label_area_size(84)
            .build_cartesian_2d((0.8f64..80.0).log_scale(), self.y.clone().log_scale())?;
        chart
            .configure_mesh()
            .x_label_formatter(&|v| style::num(*v))
            .y_label_formatter(&style::log_ticks)
            .x_desc("agents N")
            .y_desc("loop latency, µs")
            .label_style(style::font(style::TICK))
            .axis_desc_style(style::font(style::DESC))
            .bold_line_style(GRID_BOLD)
            .light_line_style(GRID_LIGHT)
            .draw()?;
        for (k, wait) in self.waits.iter().enumerate() {
            let colour = style::agent(k);
            let mut pts: Vec<&Point> = self
                .points
                .iter()
                .filter(|p| p.0 == place && &p.1 == wait)
                .collect();
            pts.sort_by_key(|p| p.2);
            let p50: Vec<(f64, f64)> = pts.iter().map(|p| (p.2 as f64, p.3)).collect();
            let p99: Vec<(f64, f64)> = pts.iter().map(|p| (p.2 as f64, p.4)).collect();
            chart
                .draw_series(LineSeries::new(p50.clone(), colour.stroke_width(2)))?
                .label(format!("{wait} (p50; p99 thin)"))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
                });
            chart.draw_series(p50.iter().map(|&c| Circle::new(c, 4, colour.filled())))?;
            chart.draw_series(LineSeries::new(p99, colour.stroke_width(1)))?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .label_font(style::font(style::TICK))
            .background_style(WHITE.mix(0.85))
            .border_style(DARK)
            .draw()?;
        Ok(())
    }
}

impl Figure for Latency {
    /// Panels two to a row under the title.
    fn size(&self) -> (u32, u32) {
        let cols = self.placements.len().clamp(1, 2) as u32;
        let rows = self.placements.len().div_ceil(2).max(1) as u32;
        (cols * PANEL_W, rows * PANEL_H + TITLE_H)
    }

    /// The title and a panel per placement.
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult<DB> {
        let body = style::titled(root, "hmas bench: lockstep loop latency against N", TITLE_H)?;
        let cols = self.placements.len().clamp(1, 2);
        let rows = self.placements.len().div_ceil(2).max(1);
        let panels = body.split_evenly((rows, cols));
        for (area, place) in panels.iter().zip(&self.placements) {
            self.panel(area, place)?;
        }
        Ok(())
    }
}
