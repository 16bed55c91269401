//! Reading scenario and sweep files from disk, with errors that name the file.

use anyhow::{anyhow, bail, Context, Result};
use hmas_model::model::parse;
use hmas_model::scenario::SweepFile;
use hmas_model::Model;
use std::path::{Path, PathBuf};

/// What a file given to `hmas sim` holds.
pub enum Input {
    /// One scenario, and its text.
    Scenario(Model, String),
    /// A sweep: the base model and its grid.
    Sweep {
        /// The base scenario.
        base: Model,
        /// Its text.
        text: String,
        /// ρ values.
        rho: Vec<f64>,
        /// δ values.
        delta: Vec<f64>,
    },
}

/// The most ticks a scenario may ask for (`hmas --max-ticks`): a `dt` of 1e-9 or a
/// `duration` of 1e6 asks for 10⁹–10¹⁰ ticks, minutes to hours of work, by a slip of a digit.
pub static MAX_TICKS: std::sync::OnceLock<u64> = std::sync::OnceLock::new();

/// The default of [`MAX_TICKS`]: 10⁸ ticks, about a minute of `hmas sim` for four agents.
pub const DEFAULT_MAX_TICKS: u64 = 100_000_000;

/// Refuses `model` (from `file`) if it asks for more ticks than [`MAX_TICKS`].
pub fn within_limit(model: &Model, file: &str) -> Result<()> {
    let max = *MAX_TICKS.get().unwrap_or(&DEFAULT_MAX_TICKS);
    if model.ticks > max {
        bail!(
            "{file}: `duration` / `dt` = {} ticks, more than the limit of {max}: lengthen \
             `dt` (it is {:e} s), shorten `duration` (it is {:.3} s), or raise the limit with \
             `hmas --max-ticks N`",
            model.ticks,
            model.dt,
            model.time(model.ticks)
        );
    }
    Ok(())
}

/// Reads a file as text, naming it when that fails.
pub fn read(path: &Path) -> Result<String> {
    let bytes = std::fs::read(path)
        .with_context(|| format!("cannot read scenario file {}", path.display()))?;
    hmas_model::error::text(bytes).map_err(|e| anyhow!(e.in_file(&path.display().to_string())))
}

/// The scenario text `base` with `avoidance.rho` and `avoidance.delta` set: one sweep point,
/// complete enough to replay on its own.
pub fn with_avoidance(base: &str, rho: f64, delta: f64) -> Result<String> {
    let mut table: toml::Table = base.parse()?;
    let avoidance = table
        .entry("avoidance")
        .or_insert_with(|| toml::Value::Table(toml::Table::new()));
    let avoidance = avoidance
        .as_table_mut()
        .ok_or_else(|| anyhow!("`avoidance` is not a table"))?;
    avoidance.insert("rho".into(), toml::Value::Float(rho));
    avoidance.insert("delta".into(), toml::Value::Float(delta));
    Ok(toml::to_string(&table)?)
}

/// Loads a scenario, or a sweep file when the text has a `[sweep]` table.
pub fn input(path: &Path) -> Result<Input> {
    let text = read(path)?;
    let file = path.display().to_string();
    let is_sweep = text
        .parse::<toml::Table>()
        .is_ok_and(|t| t.contains_key("sweep"));
    if !is_sweep {
        let model = Model::load(&text, &file).map_err(|e| anyhow!(e))?;
        within_limit(&model, &file)?;
        return Ok(Input::Scenario(model, text));
    }
    let sweep = parse::<SweepFile>(&text)
        .map_err(|e| anyhow!(e.in_file(&file)))?
        .sweep;
    let base_path: PathBuf = path.parent().unwrap_or(Path::new(".")).join(&sweep.base);
    let base_text = read(&base_path).with_context(|| format!("{file}: field `sweep.base`"))?;
    let base_file = base_path.display().to_string();
    let base = Model::load(&base_text, &base_file).map_err(|e| anyhow!(e))?;
    within_limit(&base, &base_file)?;
    for (field, values) in [("sweep.rho", &sweep.rho), ("sweep.delta", &sweep.delta)] {
        if values.is_empty() {
            return Err(anyhow!(
                "{file}: field `{field}` = []: needs at least one value"
            ));
        }
        for v in values {
            base.with_avoidance(*v, 1.0)
                .map_err(|e| anyhow!(e.in_file(&file)))?;
        }
    }
    Ok(Input::Sweep {
        base,
        text: base_text,
        rho: sweep.rho,
        delta: sweep.delta,
    })
}
