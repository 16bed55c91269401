//! The agents of a run that were processes of the user's own (`hmas run --external agent:I`,
//! docs/protocol.md), as a recording declares them. Their controls are whatever their laws
//! computed, so a recording must say which agents they were for `replay verify` to re-derive
//! the rest from them: the metadata record `hmas.external`
//! ([`EXTERNAL_METADATA`](crate::schemas::EXTERNAL_METADATA)) holds one key `agent:<I>` per
//! such agent (I from 1, as the recording numbers agents), whose value is the JSON object
//! `{"index": I − 1, "name": …, "version": …, "language": …, "protocol": …}` (what the
//! agent's declaration said of it; other fields are ignored). The writer's side
//! ([`record`]) and the readers' ([`declared`], [`Declared::parse`]) are defined here once.

use hmas_model::error::printable;
use std::collections::BTreeMap;

/// One external agent as the recording declares it: what its process said of itself when it
/// claimed its index (docs/protocol.md, "The claim: a declaration").
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct Declared {
    /// The agent's index, from 0 (agent `index + 1` of the recording).
    pub index: usize,
    /// What the agent is (`saturated.py`).
    pub name: String,
    /// Its version.
    pub version: String,
    /// What it is written in (`python 3.11.7`).
    pub language: String,
    /// The protocol version it spoke.
    pub protocol: u32,
}

/// A valid value, as every message about an invalid one shows it.
const EXAMPLE: &str = r#"{"index": 1, "name": "saturated.py", "version": "0.1.0", "language": "python 3.11.7", "protocol": 1}"#;

/// The most characters of a value a message quotes.
const QUOTED: usize = 200;

impl Declared {
    /// Its key in `hmas.external`: `agent:<index + 1>`.
    pub fn key(&self) -> String {
        format!("agent:{}", self.index + 1)
    }

    /// Its value in `hmas.external`: the JSON object, fields in the order of [`Declared`].
    pub fn value(&self) -> String {
        serde_json::to_string(self).expect("a struct of numbers and strings serializes")
    }

    /// What it is, printable: `saturated.py 0.1.0, python 3.11.7, protocol 1`.
    pub fn who(&self) -> String {
        format!(
            "{} {}, {}, protocol {}",
            printable(&self.name),
            printable(&self.version),
            printable(&self.language),
            self.protocol
        )
    }

    /// The entry `key` = `value` of `hmas.external`, checked: the key is `agent:<I>` with I
    /// from 1 (written without sign or leading zeros), the value a JSON object with `index`
    /// I − 1, the strings `name`, `version` and `language` and the integer `protocol`.
    pub fn parse(key: &str, value: &str) -> Result<Self, Malformed> {
        let bad = |problem| Malformed::Entry {
            key: quoted(key),
            value: quoted(value),
            problem,
        };
        let agent = key_agent(key).ok_or_else(|| bad(Problem::Key))?;
        let json: serde_json::Value = serde_json::from_str(value)
            .map_err(|e| bad(Problem::NotJson { why: e.to_string() }))?;
        let object = json.as_object().ok_or_else(|| bad(Problem::NotObject))?;
        let field = |name: &'static str, expected: &'static str| {
            let v = object.get(name).ok_or(Problem::Missing { field: name })?;
            let found = move || Problem::Type {
                field: name,
                expected,
                found: quoted(&v.to_string()),
            };
            Ok::<_, Problem>((v, found))
        };
        let text = |name| {
            let (v, found) = field(name, "a string")?;
            v.as_str().map(str::to_owned).ok_or_else(found)
        };
        let integer = |name, expected| {
            let (v, found) = field(name, expected)?;
            v.as_u64().ok_or_else(found)
        };
        let read = || -> Result<Declared, Problem> {
            let index = integer("index", "a whole number from 0")?;
            let protocol = integer("protocol", "a whole number from 1")?;
            let protocol = u32::try_from(protocol)
                .ok()
                .filter(|&p| p >= 1)
                .ok_or_else(|| Problem::Type {
                    field: "protocol",
                    expected: "a whole number from 1",
                    found: protocol.to_string(),
                })?;
            if index != agent - 1 {
                return Err(Problem::Index { index, agent });
            }
            Ok(Declared {
                index: (agent - 1) as usize,
                name: text("name")?,
                version: text("version")?,
                language: text("language")?,
                protocol,
            })
        };
        read().map_err(bad)
    }
}

/// The agent (from 1) a key `agent:<I>` names, if it is one.
fn key_agent(key: &str) -> Option<u64> {
    let digits = key.strip_prefix("agent:")?;
    let agent: u64 = digits.parse().ok()?;
    (agent >= 1 && agent.to_string() == digits).then_some(agent)
}

/// `text` as a message quotes it: printable, at most [`QUOTED`] characters.
fn quoted(text: &str) -> String {
    let shown = printable(text);
    match shown.char_indices().nth(QUOTED) {
        Some((at, _)) => format!("{}… ({} bytes in all)", &shown[..at], text.len()),
        None => shown.into_owned(),
    }
}

/// The metadata record `hmas.external` declaring `agents`: what the recorder writes once the
/// run has started.
pub fn record(agents: &[Declared]) -> BTreeMap<String, String> {
    agents.iter().map(|a| (a.key(), a.value())).collect()
}

/// The agents the record `hmas.external` declares in a recording of `agents` agents, by index;
/// the first entry that is not valid is an error naming it.
pub fn declared(
    record: &BTreeMap<String, String>,
    agents: usize,
) -> Result<Vec<Declared>, Malformed> {
    if record.is_empty() {
        return Err(Malformed::Empty);
    }
    let mut out = Vec::with_capacity(record.len());
    for (key, value) in record {
        let d = Declared::parse(key, value)?;
        if d.index >= agents {
            return Err(Malformed::Entry {
                key: quoted(key),
                value: quoted(value),
                problem: Problem::Beyond { agents },
            });
        }
        out.push(d);
    }
    out.sort_by_key(|d| d.index);
    Ok(out)
}

/// Why a recording's `hmas.external` is not what hmas writes.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum Malformed {
    /// The record holds no key.
    #[error(
        "the metadata record `hmas.external` names no agent; valid: one key agent:<I> per \
         external agent (I from 1), each a JSON object such as {EXAMPLE}"
    )]
    Empty,
    /// More than one record of the name.
    #[error("the recording holds {count} metadata records `hmas.external`; valid: one")]
    Repeated {
        /// How many.
        count: usize,
    },
    /// An entry that is not valid.
    #[error("the metadata record `hmas.external` holds {key} = {value}: {problem}")]
    Entry {
        /// Its key, printable (and cut short when long).
        key: String,
        /// Its value, printable (and cut short when long).
        value: String,
        /// What is wrong with it.
        problem: Problem,
    },
}

/// What is wrong with an entry of `hmas.external`, and what would be valid.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum Problem {
    /// The key is not `agent:<I>`.
    #[error("the key is not agent:<I>; valid: agent:1, agent:2, … (agents numbered from 1)")]
    Key,
    /// The key names an agent the scenario lacks.
    #[error("the scenario has {agents} agent(s); valid keys: agent:1 to agent:{agents}")]
    Beyond {
        /// N.
        agents: usize,
    },
    /// The value is not JSON.
    #[error("the value is not JSON ({why}); valid: a JSON object such as {EXAMPLE}")]
    NotJson {
        /// The parser's words.
        why: String,
    },
    /// The value is JSON, but no object.
    #[error("the value is not a JSON object; valid: a JSON object such as {EXAMPLE}")]
    NotObject,
    /// A field is missing.
    #[error("the field `{field}` is missing; valid: a JSON object such as {EXAMPLE}")]
    Missing {
        /// The field.
        field: &'static str,
    },
    /// A field of the wrong type.
    #[error("the field `{field}` is {found}; valid: {expected}")]
    Type {
        /// The field.
        field: &'static str,
        /// What it must be.
        expected: &'static str,
        /// What it is, as JSON.
        found: String,
    },
    /// An index that is not the key's.
    #[error(
        "the field `index` is {index}, but agent:{agent} is index {} (indices count from 0, \
         keys from 1); valid: \"index\": {}",
        agent - 1, agent - 1
    )]
    Index {
        /// The value's index.
        index: u64,
        /// The key's agent, from 1.
        agent: u64,
    },
}

#[cfg(test)]
mod tests {
    use super::*;

    fn saturated() -> Declared {
        Declared {
            index: 1,
            name: "saturated.py".into(),
            version: "0.1.0".into(),
            language: "python 3.11.7".into(),
            protocol: 1,
        }
    }

    /// What the writer writes reads back the same, and the brief's spaced form reads too.
    #[test]
    fn a_declaration_reads_back_as_written() {
        let d = saturated();
        let r = record(std::slice::from_ref(&d));
        assert_eq!(r.keys().collect::<Vec<_>>(), ["agent:2"]);
        assert_eq!(declared(&r, 4).unwrap(), std::slice::from_ref(&d));
        assert_eq!(Declared::parse("agent:2", EXAMPLE).unwrap(), d);
        assert_eq!(d.who(), "saturated.py 0.1.0, python 3.11.7, protocol 1");
    }

    /// Each way an entry can be wrong is named with its key, its value and what is valid.
    #[test]
    fn a_malformed_entry_names_its_key_its_value_and_what_is_valid() {
        let cases = [
            ("agent:2", "not json", "is not JSON"),
            ("agent:02", EXAMPLE, "the key is not agent:<I>"),
            ("agent:0", EXAMPLE, "the key is not agent:<I>"),
            ("robot:2", EXAMPLE, "the key is not agent:<I>"),
            ("agent:2", "[1, 2]", "not a JSON object"),
            (
                "agent:2",
                r#"{"index": 1, "name": "a", "version": "b", "protocol": 1}"#,
                "the field `language` is missing",
            ),
            (
                "agent:2",
                r#"{"index": 1, "name": 7, "version": "b", "language": "c", "protocol": 1}"#,
                "the field `name` is 7; valid: a string",
            ),
            (
                "agent:2",
                r#"{"index": 2, "name": "a", "version": "b", "language": "c", "protocol": 1}"#,
                "the field `index` is 2, but agent:2 is index 1",
            ),
            (
                "agent:2",
                r#"{"index": 1, "name": "a", "version": "b", "language": "c", "protocol": 0}"#,
                "the field `protocol` is 0; valid: a whole number from 1",
            ),
        ];
        for (key, value, says) in cases {
            let e = Declared::parse(key, value).unwrap_err().to_string();
            assert!(e.contains(says), "{key} = {value}: {e}");
            assert!(e.contains("hmas.external") && e.contains(key), "{e}");
            assert!(e.contains(&printable(value).to_string()), "{e}");
            assert!(e.contains("valid"), "{e}");
        }
        let beyond = record(&[Declared {
            index: 4,
            ..saturated()
        }]);
        let e = declared(&beyond, 4).unwrap_err().to_string();
        assert!(
            e.contains("agent:5 = ") && e.contains("agent:1 to agent:4"),
            "{e}"
        );
        let e = declared(&BTreeMap::new(), 4).unwrap_err().to_string();
        assert!(e.contains("names no agent"), "{e}");
    }

    /// A long or unprintable value is quoted printable and cut short.
    #[test]
    fn a_hostile_value_is_quoted_printable_and_short() {
        let value = format!("\u{1b}[2J{}", "x".repeat(10_000));
        let e = Declared::parse("agent:1", &value).unwrap_err().to_string();
        assert!(!e.contains('\u{1b}') && e.contains("\\u{1b}"), "{e}");
        assert!(e.len() < 1_000 && e.contains("10004 bytes in all"), "{e}");
    }
}
