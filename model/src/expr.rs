//! Expressions in `t` (the components of the path's `b(t)`), parsed once when a scenario loads
//! and evaluated every tick without allocation.

use crate::error::Invalid;
use exmex::{Express, FlatEx};

/// A scalar expression of the single variable `t`, such as `"cos(0.4*t)"`.
#[derive(Clone, Debug)]
pub struct TimeExpr {
    text: String,
    flat: FlatEx<f64>,
}

impl TimeExpr {
    /// Parses `text`; an error says why and which variables are allowed.
    pub fn parse(text: &str) -> Result<Self, Invalid> {
        let flat = exmex::parse::<f64>(text).map_err(|e| {
            Invalid(format!(
                "not an expression in t ({e}); write e.g. \"cos(0.4*t)\""
            ))
        })?;
        match flat.var_names() {
            [] => {}
            [v] if v == "t" => {}
            vars => {
                return Err(Invalid(format!(
                    "uses the variable(s) {vars:?}; the only variable allowed is t"
                )))
            }
        }
        let probe = TimeExpr {
            text: text.to_string(),
            flat,
        };
        if !probe.eval(0.0).is_finite() {
            return Err(Invalid("is not finite at t = 0".into()));
        }
        Ok(probe)
    }

    /// The value at time `t`.
    #[inline]
    pub fn eval(&self, t: f64) -> f64 {
        if self.is_constant() {
            self.flat.eval(&[]).unwrap_or(f64::NAN)
        } else {
            self.flat.eval(&[t]).unwrap_or(f64::NAN)
        }
    }

    /// Whether the expression does not depend on `t`.
    pub fn is_constant(&self) -> bool {
        self.flat.var_names().is_empty()
    }

    /// The text as written in the scenario.
    pub fn text(&self) -> &str {
        &self.text
    }
}

impl PartialEq for TimeExpr {
    fn eq(&self, other: &Self) -> bool {
        self.text == other.text
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn evaluates_the_paper_path() {
        let e = TimeExpr::parse("cos(0.4*t)").unwrap();
        assert_eq!(e.eval(2.0), (0.8f64).cos());
        assert_eq!(TimeExpr::parse("0.5").unwrap().eval(3.0), 0.5);
    }

    #[test]
    fn rejects_other_variables_and_garbage() {
        assert!(TimeExpr::parse("cos(x)")
            .unwrap_err()
            .0
            .contains("only variable allowed is t"));
        assert!(TimeExpr::parse("cos(").is_err());
    }
}
