//! `hmas recover`: a truncated recording in, a valid indexed one out.

use anyhow::{bail, Result};
use std::path::Path;

/// Runs `hmas recover BROKEN -o FIXED`.
pub fn run(broken: &Path, fixed: &Path) -> Result<()> {
    if broken == fixed {
        bail!(
            "{}: the output must be a different file from the input",
            fixed.display()
        );
    }
    let kept = hmas_format::recover(broken, fixed)?;
    println!(
        "recovered {} messages and {} attachment(s) from {} into {}",
        kept.messages,
        kept.attachments,
        broken.display(),
        fixed.display()
    );
    match kept.stopped {
        Some(why) => println!("stopped at the damage: {why}"),
        None => println!("the input was readable to its end"),
    }
    Ok(())
}
