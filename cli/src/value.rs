//! A value a flag does not take, as clap's value parsers of `hmas` refuse it.

use core::fmt;

/// A value a flag does not take: the text given, and what the flag takes instead.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BadValue {
    /// The text given.
    pub given: String,
    /// What is wrong with it and what would be valid, said after it (`is not a positive
    /// number of seconds`).
    pub expected: &'static str,
}

impl BadValue {
    /// `given` refused: it `expected`.
    pub fn new(given: &str, expected: &'static str) -> Self {
        Self {
            given: given.to_owned(),
            expected,
        }
    }
}

impl fmt::Display for BadValue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "`{}` {}", self.given, self.expected)
    }
}

impl std::error::Error for BadValue {}
