//! How a run paces its ticks.

use core::fmt;
use core::str::FromStr;

/// How the plant paces the ticks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LoopMode {
    /// The barrier: tick k + 1 starts when every control of tick k is in. Deterministic.
    Lockstep,
    /// A wall-clock period per tick with a deadline for the controls.
    Realtime,
}

impl fmt::Display for LoopMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Lockstep => "lockstep",
            Self::Realtime => "realtime",
        })
    }
}

/// A name that is no [`LoopMode`].
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown mode `{0}`: expected lockstep or realtime")]
pub struct ParseModeError(pub String);

impl FromStr for LoopMode {
    type Err = ParseModeError;

    fn from_str(s: &str) -> Result<Self, ParseModeError> {
        match s {
            "lockstep" => Ok(Self::Lockstep),
            "realtime" => Ok(Self::Realtime),
            _ => Err(ParseModeError(s.to_owned())),
        }
    }
}
