//! hmas-plot — the figures of hmas, as SVG and PNG: the paper's figures from a recording or a
//! sweep table (`hmas replay plot`), and the loop latency of `hmas bench --sweep`.
//!
//! It is a crate of its own so that the command stays what it claims to be — argument parsing
//! and printing — and the figures are a library with one input: recordings read through
//! hmas-recorder's typed reader ([`Recording`] and its [`run`](Recording::run)), never by
//! looking at MCAP itself. Two commands draw (`replay plot` and `bench`), the drawing stack
//! (plotters, resvg, an embedded font) is linked into this crate alone, and the ~2.5k lines of
//! layout compile and are tested apart from the command's.
//!
//! * `trajectories.{svg,png}` — the agents' paths in the x–y plane (3D runs: the x–y and x–z
//!   projections; a planar run too long to draw to scale: also its first part, to scale, as in
//!   the paper), obstacles, and formation snapshots (Figures 2, 3, 6, 8);
//! * `errors.{svg,png}` — e(t) (40), e(t) zoomed on the settled part, and Φ(t) (12), with the
//!   events marked by cause (time, guard, external, fault) and outcome, the coupling switches
//!   named, and, when Φ falls fast, a note saying how the pair errors entered the range where
//!   φ pulls hardest (Figures 4, 7);
//! * `gamma.{svg,png}` — for a sweep, γ_T against δ (one line per ρ) and against ρ (one line
//!   per δ) (Figure 5);
//! * `latency.{svg,png}` — `hmas bench --sweep`: loop latency against N per wait strategy and
//!   CPU placement.
//!
//! `plotters` draws each figure once, as SVG, laying text out with `ab_glyph` metrics of DejaVu
//! Sans (embedded from the `dejavu` crate, so no system fonts are needed); `resvg` rasterises
//! that SVG to the PNG, antialiased, with the same embedded font. The PNG is the SVG, pixel for
//! unit, and both come out the same on a machine without any fonts installed. SVG text names
//! the family `sans-serif`, which viewers map to their own sans-serif font.

mod errors;
mod gamma;
mod latency;
mod style;
mod trajectories;

use anyhow::{anyhow, Context, Result};
use hmas_format::proto::{Event as EventMsg, Metrics as MetricsMsg, State as StateMsg};
use hmas_format::schemas::ATTACHMENT;
use hmas_format::Recording;
use hmas_model::Model;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

pub use latency::Point as LatencyPoint;

/// Writes trajectories.{svg,png} and errors.{svg,png} of the recording `file` into `dir`
/// (created if missing): the model from the scenario attached to it, the states, metrics and
/// events from its messages. Returns the paths written.
pub fn plot_recording(file: &Path, dir: &Path) -> Result<Vec<PathBuf>> {
    plot_recording_with(file, dir, &|_, _| {})
}

/// The steps of [`plot_recording_with`]: reading the file, drawing each figure.
pub const PLOT_STEPS: u64 = 3;

/// [`plot_recording`], calling `step(k, what)` as its step k of [`PLOT_STEPS`] begins (0:
/// reading the recording, 1 and 2: drawing a figure), for a progress line.
pub fn plot_recording_with(
    file: &Path,
    dir: &Path,
    step: &dyn Fn(u64, &str),
) -> Result<Vec<PathBuf>> {
    step(0, "reading the recording");
    let rec = Recording::open(file)?;
    let text = rec.scenario()?;
    let model = Model::load(&text, &format!("{} (attached {ATTACHMENT})", rec.path()))
        .map_err(|e| anyhow!(e))?;
    let run = rec.run()?;
    draw_run(&model, &run.states, &run.metrics, &run.events, dir, step)
}

/// Writes gamma.{svg,png} of the sweep table `file` (the `sweep.json` of
/// `hmas sim SWEEP --out DIR`) into `dir` (created if missing), named by the file's stem;
/// returns the paths written.
pub fn plot_sweep_table(file: &Path, dir: &Path) -> Result<Vec<PathBuf>> {
    let text =
        std::fs::read_to_string(file).with_context(|| format!("cannot read {}", file.display()))?;
    let points = sweep_points(file, &text)?;
    let name = file
        .file_stem()
        .map_or("sweep".into(), |s| s.to_string_lossy().into_owned());
    plot_sweep(&name, &points, dir)
}

/// The (ρ, δ, γ_T) points of the sweep table `text`, read from `file`.
fn sweep_points(file: &Path, text: &str) -> Result<Vec<(f64, f64, f64)>> {
    let v: serde_json::Value =
        serde_json::from_str(text).with_context(|| format!("{}: not JSON", file.display()))?;
    let rows = v
        .as_array()
        .ok_or_else(|| anyhow!("{}: expected the array of a sweep table", file.display()))?;
    rows.iter()
        .enumerate()
        .map(|(k, p)| {
            let num = |key: &str| {
                p[key].as_f64().ok_or_else(|| {
                    anyhow!("{}: entry {} has no number `{key}`", file.display(), k + 1)
                })
            };
            if p["gamma_infinite"].as_bool() == Some(true) {
                anyhow::bail!(
                    "{}: entry {} (ρ = {}, δ = {}) has γ_T = ∞ (no finite γ satisfies (13)), \
                     which a plot of γ_T cannot show",
                    file.display(),
                    k + 1,
                    p["rho"],
                    p["delta"]
                );
            }
            Ok((num("rho")?, num("delta")?, num("gamma")?))
        })
        .collect()
}

/// Writes trajectories.{svg,png} and errors.{svg,png} into `dir` (created if missing); returns
/// the paths written.
pub fn plot_run(
    model: &Model,
    states: &[StateMsg],
    metrics: &[MetricsMsg],
    events: &[EventMsg],
    dir: &Path,
) -> Result<Vec<PathBuf>> {
    draw_run(model, states, metrics, events, dir, &|_, _| {})
}

/// [`plot_run`], calling `step` as each figure begins (steps 1 and 2 of [`PLOT_STEPS`]).
fn draw_run(
    model: &Model,
    states: &[StateMsg],
    metrics: &[MetricsMsg],
    events: &[EventMsg],
    dir: &Path,
    step: &dyn Fn(u64, &str),
) -> Result<Vec<PathBuf>> {
    create(dir)?;
    step(1, "drawing the trajectories");
    let mut written = write_figure(
        &trajectories::Trajectories::new(model, states, events),
        dir,
        "trajectories",
    )?;
    step(2, "drawing e(t) and Φ(t)");
    written.extend(write_figure(
        &errors::Errors::new(model, metrics, events, states),
        dir,
        "errors",
    )?);
    Ok(written)
}

/// Writes gamma.{svg,png} into `dir` (created if missing): γ_T against δ, one line per ρ, and
/// γ_T against ρ, one line per δ. `points` are (ρ, δ, γ_T) in any order; returns the paths
/// written.
pub fn plot_sweep(name: &str, points: &[(f64, f64, f64)], dir: &Path) -> Result<Vec<PathBuf>> {
    create(dir)?;
    write_figure(&gamma::Gamma::new(name, points), dir, "gamma")
}

/// Writes latency.{svg,png} into `dir` (created if missing): `hmas bench --sweep`'s loop
/// latency against N, per wait strategy and placement; returns the paths written.
pub fn plot_latency(points: &[LatencyPoint], dir: &Path) -> Result<Vec<PathBuf>> {
    create(dir)?;
    write_figure(&latency::Latency::new(points), dir, "latency")
}

/// Creates the plot directory `dir` if it is missing.
fn create(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir)
        .with_context(|| format!("cannot create the plot directory {}", dir.display()))
}

/// What drawing on a plotters backend returns: nothing, or a `T` (a chart, an area).
type DrawResult<DB, T = ()> =
    std::result::Result<T, DrawingAreaErrorKind<<DB as DrawingBackend>::ErrorType>>;

/// A figure that draws the same on any plotters backend.
trait Figure {
    /// Width and height in pixels (SVG user units).
    fn size(&self) -> (u32, u32);
    /// Draws the whole figure on `root`.
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult<DB>;
}

/// Draws `figure` as `dir/stem.svg`, and rasterises that SVG as `dir/stem.png`.
fn write_figure(figure: &impl Figure, dir: &Path, stem: &str) -> Result<Vec<PathBuf>> {
    style::register_fonts();
    let size = figure.size();
    let svg = dir.join(format!("{stem}.svg"));
    let mut text = String::new();
    {
        let root = SVGBackend::with_string(&mut text, size).into_drawing_area();
        figure
            .draw(&root)
            .and_then(|()| root.present())
            .map_err(|e| anyhow!("cannot draw {}: {e}", svg.display()))?;
    }
    std::fs::write(&svg, &text).with_context(|| format!("cannot write {}", svg.display()))?;
    let png = dir.join(format!("{stem}.png"));
    rasterise(&text, &png)?;
    Ok(vec![svg, png])
}

/// Renders SVG `text` to the PNG file `png`, one pixel per SVG unit, on white, antialiased,
/// with the same embedded DejaVu Sans as the layout (resvg; no system fonts are looked up).
fn rasterise(text: &str, png: &Path) -> Result<()> {
    use resvg::{tiny_skia, usvg};
    static FONTS: std::sync::OnceLock<std::sync::Arc<usvg::fontdb::Database>> =
        std::sync::OnceLock::new();
    let fonts = FONTS.get_or_init(|| {
        let mut db = usvg::fontdb::Database::new();
        for bytes in style::font_files() {
            db.load_font_data(bytes.to_vec());
        }
        db.set_sans_serif_family(style::FONT_NAME);
        std::sync::Arc::new(db)
    });
    let options = usvg::Options {
        font_family: style::FONT_NAME.to_string(),
        fontdb: fonts.clone(),
        ..Default::default()
    };
    let tree = usvg::Tree::from_str(text, &options)
        .with_context(|| format!("cannot rasterise {}", png.display()))?;
    let size = tree.size().to_int_size();
    let mut pixmap = tiny_skia::Pixmap::new(size.width(), size.height())
        .ok_or_else(|| anyhow!("cannot rasterise {}: empty figure", png.display()))?;
    pixmap.fill(tiny_skia::Color::WHITE);
    resvg::render(
        &tree,
        tiny_skia::Transform::identity(),
        &mut pixmap.as_mut(),
    );
    pixmap
        .save_png(png)
        .map_err(|e| anyhow!("cannot write {}: {e}", png.display()))
}

#[cfg(test)]
mod tests;
