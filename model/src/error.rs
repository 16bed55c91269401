//! Errors a user can cause with a scenario file. Each names the file, the field path, the
//! offending value and what would be valid, so that a message alone is enough to fix the file.

use std::fmt;

/// What is wrong with one value and what would be valid, before the loader knows the file and
/// the field: it becomes the `expected` of a [`ScenarioError`].
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Invalid(pub String);

impl fmt::Display for Invalid {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for Invalid {}

impl From<Invalid> for String {
    fn from(i: Invalid) -> Self {
        i.0
    }
}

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
        write!(f, "{}", printable(&self.file))?;
        if !self.field.is_empty() {
            write!(f, ": field `{}`", printable(&self.field))?;
        }
        if !self.value.is_empty() {
            write!(f, " = {}", printable(&compact(&self.value)))?;
        }
        write!(f, ": {}", printable(&compact(&self.expected)))
    }
}

/// `text` with every number written out in more than 20 characters (an `f64` such as 1e300
/// formatted with `{}` has 301 digits) in its short scientific form.
fn compact(text: &str) -> String {
    let is_num = |c: char| c.is_ascii_digit() || c == '.' || c == '-';
    let mut out = String::with_capacity(text.len());
    let mut rest = text;
    while let Some(start) = rest.find(is_num) {
        out.push_str(&rest[..start]);
        let len = rest[start..]
            .find(|c| !is_num(c))
            .unwrap_or(rest.len() - start);
        let token = &rest[start..start + len];
        match token.parse::<f64>() {
            Ok(v) if token.len() > 20 => out.push_str(&format!("{v:e}")),
            _ => out.push_str(token),
        }
        rest = &rest[start + len..];
    }
    out.push_str(rest);
    out
}

impl std::error::Error for ScenarioError {}

/// `text` fit to print on a terminal: every control character (C0, DEL, C1: what would move
/// the cursor, clear the screen or ring the bell) written as its escape, `\u{1b}`; the rest
/// as it is. Whatever a user or a file wrote goes through here before it is printed.
pub fn printable(text: &str) -> std::borrow::Cow<'_, str> {
    if !text.chars().any(char::is_control) {
        return std::borrow::Cow::Borrowed(text);
    }
    let mut out = String::with_capacity(text.len() + 8);
    for c in text.chars() {
        match c.is_control() {
            true => out.push_str(&format!("\\u{{{:x}}}", c as u32)),
            false => out.push(c),
        }
    }
    std::borrow::Cow::Owned(out)
}

/// Why `label` cannot be an event label or a formation name, if it holds a control character:
/// which, and where (names are printed, recorded and echoed, and must stay plain text).
pub fn unprintable(label: &str) -> Option<String> {
    let (at, c) = label.char_indices().find(|(_, c)| c.is_control())?;
    Some(format!(
        "holds the control character U+{:04X} at byte {at}: a label is printable text",
        c as u32
    ))
}

/// The bytes of a scenario file as text; not UTF-8 is an error that says where.
pub fn text(bytes: Vec<u8>) -> Result<String> {
    String::from_utf8(bytes).map_err(|e| {
        let at = e.utf8_error().valid_up_to();
        let before = &e.as_bytes()[..at];
        let line = before.iter().filter(|&&b| b == b'\n').count() + 1;
        let column = at
            - before
                .iter()
                .rposition(|&b| b == b'\n')
                .map_or(0, |p| p + 1)
            + 1;
        ScenarioError::at(
            "",
            "",
            format!(
                "is not UTF-8 text: byte {at} (line {line}, column {column}) is not valid UTF-8"
            ),
        )
    })
}

/// Shorthand for results of loading.
pub type Result<T> = std::result::Result<T, ScenarioError>;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn long_numbers_print_short() {
        let e = ScenarioError::at("dt", 1e300, format!("below {} s", 1e-300)).in_file("a.toml");
        let text = e.to_string();
        assert_eq!(text, "a.toml: field `dt` = 1e300: below 1e-300 s");
        let plain = ScenarioError::at("agents[2].c", -1.5, "1.0 or more, not 12345").in_file("b");
        assert_eq!(
            plain.to_string(),
            "b: field `agents[2].c` = -1.5: 1.0 or more, not 12345"
        );
    }
}
