//! What the figures share: the embedded font, colours, text sizes, number formats and the choice
//! of a legend corner.

use plotters::coord::ranged1d::{Ranged, ValueFormatter};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::register_font;
use plotters::style::text_anchor::{HPos, Pos, VPos};

/// The font family every text uses (registered with the embedded DejaVu Sans).
pub const FAMILY: &str = "sans-serif";
/// The family name of the embedded font, for the rasteriser.
pub const FONT_NAME: &str = "DejaVu Sans";
/// Figure titles.
pub const TITLE: f64 = 30.0;
/// Axis descriptions ("x", "t [s]", …).
pub const DESC: f64 = 24.0;
/// Tick labels and legends.
pub const TICK: f64 = 19.0;
/// Notes, panel captions and annotations.
pub const NOTE: f64 = 18.0;
/// Light grid lines.
pub const GRID_LIGHT: RGBColor = RGBColor(238, 238, 238);
/// Bold grid lines.
pub const GRID_BOLD: RGBColor = RGBColor(205, 205, 205);
/// Dark grey for annotations.
pub const DARK: RGBColor = RGBColor(70, 70, 70);
/// Taken events and the snapshots at them.
pub const EVENT: RGBColor = RGBColor(200, 30, 30);

/// Registers DejaVu Sans (regular, bold, oblique) with plotters as [`FAMILY`], once per
/// process, for laying text out (the PNG rasteriser gets the same files, [`font_files`]).
///
/// The fonts come from the `dejavu` crate (DejaVu fonts 2.37; the crate is MIT OR
/// Apache-2.0, the fonts are under the Bitstream Vera licence with the DejaVu changes in the
/// public domain — a permissive licence that allows embedding and redistribution). With
/// plotters' `ab_glyph` feature they are the only fonts it knows, so no system fonts
/// (fontconfig, font-kit) are looked up.
pub fn register_fonts() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let fonts = [
            (FontStyle::Normal, dejavu::sans::regular()),
            (FontStyle::Bold, dejavu::sans::bold()),
            (FontStyle::Oblique, dejavu::sans::oblique()),
            (FontStyle::Italic, dejavu::sans::oblique()),
        ];
        for (style, bytes) in fonts {
            // The bytes are a known-good TrueType file; a failure would only lose that style
            // (lookups fall back to Normal).
            let _ = register_font(FAMILY, style, bytes);
        }
    });
}

/// The embedded font files: DejaVu Sans regular, bold, oblique and bold oblique.
pub fn font_files() -> [&'static [u8]; 4] {
    [
        dejavu::sans::regular(),
        dejavu::sans::bold(),
        dejavu::sans::oblique(),
        dejavu::sans::bold_oblique(),
    ]
}

/// A text style of `size` pixels in [`FAMILY`], black.
pub fn font(size: f64) -> TextStyle<'static> {
    TextStyle::from((FAMILY, size).into_font()).color(&BLACK)
}

/// A bold text style of `size` pixels.
pub fn bold(size: f64) -> TextStyle<'static> {
    TextStyle::from((FAMILY, size, FontStyle::Bold).into_font()).color(&BLACK)
}

/// Colours of agents (Tableau 10, with its grey replaced by indigo: grey draws snapshots).
const AGENTS: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(60, 60, 160),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// The colour of agent `i` (0-based).
pub fn agent(i: usize) -> RGBColor {
    AGENTS[i % AGENTS.len()]
}

/// A colour for the `k`-th of `n` ordered values (a viridis-like ramp, dark violet to green,
/// leaving out the yellow end that is hard to see on white).
pub fn ramp(k: usize, n: usize) -> RGBColor {
    const STOPS: [(f64, f64, f64); 5] = [
        (68.0, 1.0, 84.0),
        (59.0, 82.0, 139.0),
        (33.0, 145.0, 140.0),
        (94.0, 201.0, 98.0),
        (170.0, 200.0, 40.0),
    ];
    let s = if n <= 1 {
        0.0
    } else {
        k as f64 / (n - 1) as f64
    } * (STOPS.len() - 1) as f64;
    let i = (s.floor() as usize).min(STOPS.len() - 2);
    let f = s - i as f64;
    let (a, b) = (STOPS[i], STOPS[i + 1]);
    let mix = |x: f64, y: f64| (x + (y - x) * f).round().clamp(0.0, 255.0) as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// A number as short as it reads well: at most 4 decimals, trailing zeros dropped.
pub fn num(v: f64) -> String {
    let plain = format!("{v}");
    if plain.len() <= 7 {
        return plain;
    }
    let s = format!("{v:.4}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" {
        "0".to_string()
    } else {
        s.to_string()
    }
}

/// The corner of a plot where a legend of `size` (fractions of the plot's width and height)
/// covers the fewest of `points` (in plot fractions, (0, 0) lower left), and how many it
/// covers there. Ties go to the upper right, then upper left, lower right, lower left.
pub fn legend_corner(
    points: impl Iterator<Item = (f64, f64)>,
    size: (f64, f64),
) -> (SeriesLabelPosition, usize) {
    let (w, h) = (size.0.clamp(0.05, 1.0), size.1.clamp(0.05, 1.0));
    // (position, x range, y range)
    let corners = [
        (
            SeriesLabelPosition::UpperRight,
            (1.0 - w, 1.0),
            (1.0 - h, 1.0),
        ),
        (SeriesLabelPosition::UpperLeft, (0.0, w), (1.0 - h, 1.0)),
        (SeriesLabelPosition::LowerRight, (1.0 - w, 1.0), (0.0, h)),
        (SeriesLabelPosition::LowerLeft, (0.0, w), (0.0, h)),
    ];
    let mut counts = [0usize; 4];
    for (x, y) in points {
        for (c, (_, xr, yr)) in corners.iter().enumerate() {
            if x >= xr.0 && x <= xr.1 && y >= yr.0 && y <= yr.1 {
                counts[c] += 1;
            }
        }
    }
    let best = (0..4).min_by_key(|&c| counts[c]).unwrap_or(0);
    (corners[best].0.clone(), counts[best])
}

/// Draws the legend of `chart`'s labelled series at `position`, each entry `area` pixels
/// wide for its symbol, in the figures' style.
pub fn legend<'a, DB: DrawingBackend + 'a, CT: plotters::coord::CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    position: SeriesLabelPosition,
    area: u32,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    chart
        .configure_series_labels()
        .position(position)
        .margin(10)
        .legend_area_size(area)
        .label_font(font(TICK))
        .background_style(WHITE.mix(0.9))
        .border_style(DARK)
        .draw()
}

/// A five-pointed star of outer radius `r` pixels around (0, 0), for point obstacles.
pub fn star(r: f64) -> Vec<(i32, i32)> {
    (0..10)
        .map(|k| {
            let a = -std::f64::consts::FRAC_PI_2 + k as f64 * std::f64::consts::PI / 5.0;
            let rr = if k % 2 == 0 { r } else { r * 0.42 };
            ((rr * a.cos()).round() as i32, (rr * a.sin()).round() as i32)
        })
        .collect()
}

/// Thins a line for drawing: keeps the first and last points and every point at least `step`
/// (in each axis' units scaled by `scale`) from the last one kept.
pub fn thin(points: &[(f64, f64)], scale: (f64, f64), step: f64) -> Vec<(f64, f64)> {
    let mut out: Vec<(f64, f64)> = Vec::with_capacity(points.len().min(4096));
    for (k, &p) in points.iter().enumerate() {
        let keep = match out.last() {
            None => true,
            Some(&q) => {
                k + 1 == points.len()
                    || ((p.0 - q.0) / scale.0).hypot((p.1 - q.1) / scale.1) >= step
            }
        };
        if keep {
            out.push(p);
        }
    }
    out
}

/// Thins a time series for drawing without losing its peaks: per column of width `column`,
/// keeps the first, lowest, highest and last point, in time order.
pub fn thin_series(points: &[(f64, f64)], column: f64) -> Vec<(f64, f64)> {
    if points.len() < 4 || column <= 0.0 {
        return points.to_vec();
    }
    let mut out = Vec::new();
    let mut start = 0;
    let t0 = points[0].0;
    while start < points.len() {
        let bucket = ((points[start].0 - t0) / column).floor();
        let mut end = start + 1;
        while end < points.len() && ((points[end].0 - t0) / column).floor() == bucket {
            end += 1;
        }
        let slice = &points[start..end];
        let lo = (0..slice.len())
            .min_by(|&a, &b| slice[a].1.total_cmp(&slice[b].1))
            .unwrap_or(0);
        let hi = (0..slice.len())
            .max_by(|&a, &b| slice[a].1.total_cmp(&slice[b].1))
            .unwrap_or(0);
        let mut keep = vec![0, lo, hi, slice.len() - 1];
        keep.sort_unstable();
        keep.dedup();
        out.extend(keep.into_iter().map(|k| slice[k]));
        start = end;
    }
    out
}

/// `lo..hi` widened by `frac` of its span on each side (or by 1 when it is empty).
pub fn padded(lo: f64, hi: f64, frac: f64) -> std::ops::Range<f64> {
    if !(lo.is_finite() && hi.is_finite()) || hi < lo {
        return -1.0..1.0;
    }
    let span = hi - lo;
    let pad = if span > 1e-12 * lo.abs().max(hi.abs()).max(1e-300) {
        span * frac
    } else {
        lo.abs().max(1.0) * 0.1
    };
    (lo - pad)..(hi + pad)
}

/// Short text for a time in seconds: "6", "6.25", "12.5".
pub fn time(t: f64) -> String {
    let s = format!("{t:.2}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" {
        "0".to_string()
    } else {
        s.to_string()
    }
}

/// The width in pixels of `text` at `size` (bold or not), as the layout measures it.
pub fn text_width(text: &str, size: f64, bold: bool) -> f64 {
    register_fonts();
    let style = if bold {
        FontStyle::Bold
    } else {
        FontStyle::Normal
    };
    (FAMILY, size, style)
        .into_font()
        .box_size(text)
        .map_or(text.chars().count() as f64 * size * 0.6, |b| b.0 as f64)
}

/// `text` broken at spaces into lines no wider than `width` pixels at `size`.
pub fn wrap(text: &str, size: f64, width: f64) -> Vec<String> {
    let mut lines: Vec<String> = Vec::new();
    let mut line = String::new();
    for word in text.split(' ') {
        let candidate = if line.is_empty() {
            word.to_string()
        } else {
            format!("{line} {word}")
        };
        if !line.is_empty() && text_width(&candidate, size, false) > width {
            lines.push(std::mem::replace(&mut line, word.to_string()));
        } else {
            line = candidate;
        }
    }
    if !line.is_empty() {
        lines.push(line);
    }
    lines
}

/// Tick labels for an axis over `range`: as many decimals as its ticks need, trailing zeros
/// dropped, and never "-0".
pub fn ticks(range: &std::ops::Range<f64>) -> impl Fn(&f64) -> String {
    let step = (range.end - range.start).abs() / 10.0;
    let decimals = if step > 0.0 && step.is_finite() {
        (1.0 - step.log10().floor()).clamp(0.0, 12.0) as usize
    } else {
        2
    };
    move |v: &f64| {
        let s = format!("{v:.decimals$}");
        let s = if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            s
        };
        if s == "-0" {
            "0".to_string()
        } else {
            s
        }
    }
}

/// Tick labels for a logarithmic axis: powers of ten as "0.01", "1", "100" within 10^±3 and
/// "1e-6" beyond; other values with two significant digits.
pub fn log_ticks(v: &f64) -> String {
    if *v <= 0.0 || !v.is_finite() {
        return num(*v);
    }
    let e = v.log10().round();
    if (v / 10f64.powf(e) - 1.0).abs() < 1e-6 {
        if (-3.0..=3.0).contains(&e) {
            num(10f64.powf(e))
        } else {
            format!("1e{e}")
        }
    } else {
        let s = format!("{v:.1e}");
        s.replace("e0", "")
    }
}

/// Clears `root` to white, writes `title` centred in a band `height` pixels high at its top,
/// and returns the area below the band.
pub fn titled<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    height: u32,
) -> Result<DrawingArea<DB, Shift>, DrawingAreaErrorKind<DB::ErrorType>> {
    root.fill(&WHITE)?;
    let (w, _) = root.dim_in_pixel();
    let (top, rest) = root.split_vertically(height);
    top.draw(&Text::new(
        title.to_string(),
        (w as i32 / 2, 14),
        bold(TITLE).pos(Pos::new(HPos::Center, VPos::Top)),
    ))?;
    Ok(rest)
}

/// Writes `notes` one per line into `area`, starting `left` pixels in and `top` pixels down,
/// `line` pixels apart.
pub fn notes<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    notes: &[String],
    (left, top, line): (u32, i32, u32),
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    for (k, note) in notes.iter().enumerate() {
        area.draw(&Text::new(
            note.clone(),
            (left as i32 + 8, k as i32 * line as i32 + top),
            font(NOTE).color(&DARK),
        ))?;
    }
    Ok(())
}

/// A tick label format.
pub type Format<'a> = &'a dyn Fn(&f64) -> String;

/// Draws the axes of `chart` as every figure does: tick labels by `fx` and `fy`, the axes
/// named `x` and `y`, a grid of bold lines and at most four light ones between them.
pub fn mesh<DB, X, Y>(
    chart: &mut ChartContext<'_, DB, Cartesian2d<X, Y>>,
    (fx, fy): (Format, Format),
    (x, y): (&str, &str),
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>>
where
    DB: DrawingBackend,
    X: Ranged<ValueType = f64> + ValueFormatter<f64>,
    Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    chart
        .configure_mesh()
        .x_label_formatter(fx)
        .y_label_formatter(fy)
        .x_desc(x)
        .y_desc(y)
        .label_style(font(TICK))
        .axis_desc_style(font(DESC))
        .bold_line_style(GRID_BOLD)
        .light_line_style(GRID_LIGHT)
        .max_light_lines(4)
        .draw()
}
