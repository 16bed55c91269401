//! Reading scenario and sweep files from disk, with errors that name the file.

use anyhow::{anyhow, Context, Result};
use hmas_model::model::parse;
use hmas_model::scenario::SweepFile;
use hmas_model::Model;
use std::path::{Path, PathBuf};

/// What a file given to `hmas sim` holds.
pub enum Input {
    /// One scenario.
    Scenario(Model),
    /// A sweep: the base model and its grid.
    Sweep {
        /// The base scenario.
        base: Model,
        /// ρ values.
        rho: Vec<f64>,
        /// δ values.
        delta: Vec<f64>,
    },
}

/// Reads a file as text, naming it when that fails.
pub fn read(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).with_context(|| format!("cannot read scenario file {}", path.display()))
}

/// Loads one scenario file.
pub fn scenario(path: &Path) -> Result<Model> {
    let text = read(path)?;
    Model::load(&text, &path.display().to_string()).map_err(|e| anyhow!(e))
}

/// Loads a scenario, or a sweep file when the text has a `[sweep]` table.
pub fn input(path: &Path) -> Result<Input> {
    let text = read(path)?;
    let file = path.display().to_string();
    let is_sweep = text.parse::<toml::Table>().is_ok_and(|t| t.contains_key("sweep"));
    if !is_sweep {
        return Ok(Input::Scenario(Model::load(&text, &file).map_err(|e| anyhow!(e))?));
    }
    let sweep = parse::<SweepFile>(&text).map_err(|e| anyhow!(e.in_file(&file)))?.sweep;
    let base_path: PathBuf = path.parent().unwrap_or(Path::new(".")).join(&sweep.base);
    let base = scenario(&base_path).with_context(|| format!("{file}: field `sweep.base`"))?;
    for (field, values) in [("sweep.rho", &sweep.rho), ("sweep.delta", &sweep.delta)] {
        if values.is_empty() {
            return Err(anyhow!("{file}: field `{field}` = []: needs at least one value"));
        }
        for v in values {
            base.with_avoidance(*v, 1.0).map_err(|e| anyhow!(e.in_file(&file)))?;
        }
    }
    Ok(Input::Sweep { base, rho: sweep.rho, delta: sweep.delta })
}
