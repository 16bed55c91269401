//! `--set KEY=VALUE`: a scenario's text with some values changed, to replay a recording under
//! a changed law parameter (`law.l_a=1.0`), a moved agent (`agents[2].position=[0.0, 1.0]`)
//! or anything else a scenario file holds. The changed text is loaded by `hmas_model`'s own
//! loader before anything runs, so a key the scenario does not know, or a value it refuses,
//! gets the loader's error: the key, the value and what would be valid.
//!
//! A KEY is a dotted path of TOML keys; an element of an array is `name[i]`, numbered from 1
//! as in the scenario's error messages. A key that the text lacks is added (its tables too), so
//! a default can be set. A VALUE is TOML (`1.0`, `"J2"`, `[0.0, 1.0]`, `true`); one that is no
//! TOML value is taken as a string (`automaton.initial=line`).

use hmas_model::Model;

/// A `--set` that cannot be applied: the whole assignment, and why.
#[derive(Debug, thiserror::Error)]
pub enum SetError {
    /// Not `KEY=VALUE`, or a KEY that is no path.
    #[error("--set {given}: {why}")]
    Malformed {
        /// The assignment as given.
        given: String,
        /// What is wrong and what would be valid.
        why: Unassignable,
    },
    /// The changed scenario does not load (the loader's error: file, field, value, what is
    /// valid).
    #[error(transparent)]
    Scenario(#[from] hmas_model::error::ScenarioError),
}

/// What is wrong with one `--set KEY=VALUE`, and what would be valid; `walked` is the KEY up
/// to the step in the way.
#[derive(Debug, thiserror::Error)]
pub enum Unassignable {
    /// No `=`.
    #[error("expected KEY=VALUE, such as law.l_a=1.0 or agents[2].position=[0.0, 1.0]")]
    NoValue,
    /// A KEY with an empty step.
    #[error("`{key}` has an empty key: write a dotted path such as law.l_a")]
    EmptyKey {
        /// The KEY.
        key: String,
    },
    /// A step with brackets that is no `name[i]`, i from 1.
    #[error("`{step}` is no array element: write name[i] with i from 1, such as agents[2]")]
    NoElement {
        /// The step.
        step: String,
    },
    /// A KEY of no step.
    #[error("an empty key")]
    NoStep,
    /// A step under a value that is no table.
    #[error("`{walked}` is {} {kind}, not a table", article(kind))]
    NotTable {
        /// The KEY up to the value.
        walked: String,
        /// The value's TOML type.
        kind: &'static str,
    },
    /// An element of an array the scenario lacks.
    #[error("`{walked}`: the scenario has no `{key}`")]
    NoArray {
        /// The KEY up to the element.
        walked: String,
        /// The array's key.
        key: String,
    },
    /// An element of a value that is no array.
    #[error("`{walked}`: `{key}` is {} {kind}, not an array", article(kind))]
    NotArray {
        /// The KEY up to the element.
        walked: String,
        /// The value's key.
        key: String,
        /// Its TOML type.
        kind: &'static str,
    },
    /// An element past the end of its array.
    #[error("`{walked}`: the scenario's `{key}` has {elements} elements (1 to {elements})")]
    NoElementThere {
        /// The KEY up to the element.
        walked: String,
        /// The array's key.
        key: String,
        /// Its elements.
        elements: usize,
    },
    /// The changed scenario cannot be written back as TOML (`cause` is not the error's
    /// `source()`: the message already says it).
    #[error("the changed scenario cannot be written as TOML: {cause}")]
    Unwritable {
        /// Why.
        cause: toml::ser::Error,
    },
}

/// One step of a KEY: a table's key, or the `i`-th (from 0) element of an array under a key.
enum Step<'a> {
    Key(&'a str),
    Index(&'a str, usize),
}

/// The steps of `key` (`a.b[2].c`), or why it is no path.
fn steps(key: &str) -> Result<Vec<Step<'_>>, Unassignable> {
    key.split('.')
        .map(|part| {
            let Some((name, rest)) = part.split_once('[') else {
                return match part.is_empty() {
                    true => Err(Unassignable::EmptyKey {
                        key: key.to_owned(),
                    }),
                    false => Ok(Step::Key(part)),
                };
            };
            let index = rest
                .strip_suffix(']')
                .and_then(|i| i.parse::<usize>().ok())
                .filter(|&i| i >= 1 && !name.is_empty())
                .ok_or_else(|| Unassignable::NoElement {
                    step: part.to_owned(),
                })?;
            Ok(Step::Index(name, index - 1))
        })
        .collect()
}

/// VALUE as TOML, or as a string when it is none.
fn value(text: &str) -> toml::Value {
    toml::from_str::<toml::Table>(&format!("v = {text}"))
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(text.to_owned()))
}

/// The TOML type of `v`, in words.
fn kind(v: &toml::Value) -> &'static str {
    v.type_str()
}

/// Sets `path` in `table` to `v`, adding missing tables; what is in the way, if anything.
fn assign(table: &mut toml::Table, path: &[Step], v: toml::Value) -> Result<(), Unassignable> {
    let (last, up) = path.split_last().ok_or(Unassignable::NoStep)?;
    let mut at = table;
    let mut walked = String::new();
    for step in up {
        let item = child(at, step, &mut walked)?;
        at = match item {
            toml::Value::Table(t) => t,
            other => {
                let kind = kind(other);
                return Err(Unassignable::NotTable { walked, kind });
            }
        };
    }
    match last {
        Step::Key(k) => {
            at.insert((*k).to_owned(), v);
        }
        Step::Index(..) => *child(at, last, &mut walked)? = v,
    }
    Ok(())
}

/// The value under `step` in `table` (a missing key becomes an empty table); `walked` grows by
/// the step, for messages.
fn child<'t>(
    table: &'t mut toml::Table,
    step: &Step,
    walked: &mut String,
) -> Result<&'t mut toml::Value, Unassignable> {
    if !walked.is_empty() {
        walked.push('.');
    }
    match *step {
        Step::Key(k) => {
            walked.push_str(k);
            Ok(table
                .entry(k)
                .or_insert_with(|| toml::Value::Table(toml::Table::new())))
        }
        Step::Index(k, i) => {
            walked.push_str(&format!("{k}[{}]", i + 1));
            let (walked, key) = (walked.clone(), k.to_owned());
            let Some(item) = table.get_mut(k) else {
                return Err(Unassignable::NoArray { walked, key });
            };
            let kind = kind(item);
            let toml::Value::Array(items) = item else {
                return Err(Unassignable::NotArray { walked, key, kind });
            };
            let elements = items.len();
            (items.get_mut(i)).ok_or(Unassignable::NoElementThere {
                walked,
                key,
                elements,
            })
        }
    }
}

/// `a` or `an` before `word`.
fn article(word: &str) -> &'static str {
    match word.chars().next() {
        Some('a' | 'e' | 'i' | 'o' | 'u') => "an",
        _ => "a",
    }
}

/// `text` with every assignment of `sets` (`KEY=VALUE`) made, and its model, loaded as the
/// file `file` (a name for messages). With no assignment the text is returned as it is.
pub fn apply(text: &str, sets: &[String], file: &str) -> Result<(String, Model), SetError> {
    if sets.is_empty() {
        return Ok((text.to_owned(), Model::load(text, file)?));
    }
    let mut table: toml::Table = toml::from_str(text).map_err(|e| {
        hmas_model::error::ScenarioError::at("", "", format!("not TOML: {}", e.message()))
            .in_file(file)
    })?;
    for given in sets {
        let malformed = |why: Unassignable| SetError::Malformed {
            given: given.clone(),
            why,
        };
        let (key, v) = (given.split_once('=')).ok_or_else(|| malformed(Unassignable::NoValue))?;
        let path = steps(key.trim()).map_err(malformed)?;
        assign(&mut table, &path, value(v.trim())).map_err(malformed)?;
    }
    let changed = toml::to_string(&table).map_err(|cause| SetError::Malformed {
        given: sets.join(" "),
        why: Unassignable::Unwritable { cause },
    })?;
    let with = format!("{file} with --set {}", sets.join(" --set "));
    let model = Model::load(&changed, &with).map_err(|mut e| {
        e.expected = unplaced(&e.expected);
        e
    })?;
    Ok((changed, model))
}

/// `expected` without the ` at line L, column C` the TOML parser adds: a place in the
/// rewritten text, which the user never sees.
fn unplaced(expected: &str) -> String {
    let Some(at) = expected.find(" at line ") else {
        return expected.to_owned();
    };
    let rest = &expected[at + " at line ".len()..];
    let digits = |s: &str| s.len() - s.trim_start_matches(|c: char| c.is_ascii_digit()).len();
    let line = digits(rest);
    let Some(after) = rest[line..].strip_prefix(", column ") else {
        return expected.to_owned();
    };
    let column = digits(after);
    if line == 0 || column == 0 {
        return expected.to_owned();
    }
    format!("{}{}", &expected[..at], &after[column..])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fig3() -> String {
        std::fs::read_to_string("../scenarios/paper-fig3.toml").unwrap()
    }

    fn set(sets: &[&str]) -> Result<(String, Model), SetError> {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        apply(&fig3(), &sets, "fig3.toml")
    }

    #[test]
    fn a_value_is_changed_and_nothing_else() {
        let (_, before) = set(&[]).unwrap();
        let (text, after) = set(&["law.l_a=1.0", "agents[2].position=[0.5, 3.5]"]).unwrap();
        assert!(text.contains("l_a = 1.0"), "{text}");
        assert_eq!(after.law.l_a, 1.0);
        assert_eq!(after.x0[1].x, 0.5);
        assert_eq!(
            (after.law.s_a, after.x0[0], after.ticks),
            (before.law.s_a, before.x0[0], before.ticks)
        );
    }

    #[test]
    fn the_same_value_loads_the_same_model() {
        let (text, model) = set(&["law.l_a=0.31"]).unwrap();
        let (_, before) = set(&[]).unwrap();
        assert_eq!(model.law.l_a.to_bits(), before.law.l_a.to_bits());
        assert_ne!(text, fig3(), "the text is rewritten (comments go)");
    }

    #[test]
    fn bad_assignments_name_the_key_the_value_and_what_is_valid() {
        let e = set(&["law.nope=1"]).unwrap_err().to_string();
        assert!(e.contains("nope") && e.contains("l_a"), "{e}");
        assert!(
            !e.contains("at line"),
            "no place in a text the user never saw: {e}"
        );
        let e = set(&["law.l_a=fast"]).unwrap_err().to_string();
        assert!(e.contains("l_a") && e.contains("fast"), "{e}");
        let e = set(&["law.l_a"]).unwrap_err().to_string();
        assert!(e.contains("KEY=VALUE"), "{e}");
        let e = set(&["agents[9].c=1.0"]).unwrap_err().to_string();
        assert!(e.contains("agents[9]") && e.contains("1 to 4"), "{e}");
        let e = set(&["agents[0].c=1.0"]).unwrap_err().to_string();
        assert!(e.contains("from 1"), "{e}");
        let e = set(&["law.l_a.x=1.0"]).unwrap_err().to_string();
        assert!(e.contains("law.l_a") && e.contains("not a table"), "{e}");
        let e = set(&["law..l_a=1.0"]).unwrap_err().to_string();
        assert!(e.contains("empty key"), "{e}");
    }
}
