//! Errors a user can cause with a scenario file. Each names the file, the field path, the
//! offending value and what would be valid, so that a message alone is enough to fix the file.

use std::fmt;

/// A scenario file that cannot be loaded, and why.
#[derive(Clone, Debug, PartialEq)]
pub struct ScenarioError {
    /// The file (as the user named it), or `<string>` for text handed in directly.
    pub file: String,
    /// The field path inside the file, e.g. `coupling.matrices.J1[2][1]`; empty for the whole file.
    pub field: String,
    /// The offending value as written (or computed), empty when there is none.
    pub value: String,
    /// What is wrong and what would be valid.
    pub expected: String,
}

impl ScenarioError {
    /// An error at `field` with `value`, explained by `expected`; the file is filled in by the loader.
    pub fn at(
        field: impl Into<String>,
        value: impl fmt::Display,
        expected: impl Into<String>,
    ) -> Self {
        ScenarioError {
            file: String::new(),
            field: field.into(),
            value: value.to_string(),
            expected: expected.into(),
        }
    }

    /// The same error, attributed to `file`.
    pub fn in_file(mut self, file: &str) -> Self {
        self.file = file.to_string();
        self
    }
}

impl fmt::Display for ScenarioError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file)?;
        if !self.field.is_empty() {
            write!(f, ": field `{}`", self.field)?;
        }
        if !self.value.is_empty() {
            write!(f, " = {}", self.value)?;
        }
        write!(f, ": {}", self.expected)
    }
}

impl std::error::Error for ScenarioError {}

/// Shorthand for results of loading.
pub type Result<T> = std::result::Result<T, ScenarioError>;
