//! Reading scenario and sweep files from disk, with errors that name the file.

use anyhow::{anyhow, Context, Result};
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

/// Reads a file as text, naming it when that fails.
pub fn read(path: &Path) -> Result<String> {
    std::fs::read_to_string(path)
        .with_context(|| format!("cannot read scenario file {}", path.display()))
}

/// Loads one scenario file.
pub fn scenario(path: &Path) -> Result<Model> {
    let text = read(path)?;
    Model::load(&text, &path.display().to_string()).map_err(|e| anyhow!(e))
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
        return Ok(Input::Scenario(model, text));
    }
    let sweep = parse::<SweepFile>(&text)
        .map_err(|e| anyhow!(e.in_file(&file)))?
        .sweep;
    let base_path: PathBuf = path.parent().unwrap_or(Path::new(".")).join(&sweep.base);
    let base_text = read(&base_path).with_context(|| format!("{file}: field `sweep.base`"))?;
    let base = Model::load(&base_text, &base_path.display().to_string()).map_err(|e| anyhow!(e))?;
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
