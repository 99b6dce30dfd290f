//! The reference layout's joint-state files, read with `serde_norway`.
//!
//! The authors' capture node dumped each `sensor_msgs/JointState` with
//! `PyYAML`'s full dumper (`!!python/object/new:` tags over the message's
//! slots, tuples as `!!python/tuple`), and their later scripts rewrote some
//! files as plain mappings. `serde_norway` reads both, in flow or block
//! style, into a [`Value`]. It drops the `!!python/…` tags (they name
//! Python classes, not YAML types) and [`parse`] removes the local (`!…`)
//! ones it keeps, so a genpy dump reads as a mapping whose `state` lists
//! the message's slots in order, and callers see structure only. Quoted
//! and other string scalars are [`Value::String`], numbers
//! [`Value::Number`].

use std::fmt;

use serde_norway::Value;

/// The longest text [`parse`] reads, in bytes.
pub const MAX_BYTES: usize = 1 << 20;

/// Why a text is not YAML that [`parse`] reads.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct YamlError {
    /// 1-based line the problem is on, where the parser names one.
    pub line: Option<usize>,
    /// What is wrong.
    pub message: String,
}

impl fmt::Display for YamlError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.line {
            Some(line) => write!(f, "line {line}: {}", self.message),
            None => f.write_str(&self.message),
        }
    }
}

/// Parses one YAML document, with every value's tag removed.
///
/// # Errors
/// A text longer than [`MAX_BYTES`], or what `serde_norway` refuses in it,
/// with its line.
pub fn parse(text: &str) -> Result<Value, YamlError> {
    if text.len() > MAX_BYTES {
        return Err(YamlError {
            line: None,
            message: format!(
                "the text is larger than {} KiB, more than a joint-state file holds",
                MAX_BYTES >> 10
            ),
        });
    }
    serde_norway::from_str(text)
        .map(untagged)
        .map_err(|e| error(&e, text))
}

/// `value` without tags, on it and on every value inside it (keys keep
/// theirs). `serde_norway` nests values at most 128 deep, which bounds the
/// recursion.
fn untagged(value: Value) -> Value {
    match value {
        Value::Tagged(tagged) => untagged(tagged.value),
        Value::Sequence(items) => Value::Sequence(items.into_iter().map(untagged).collect()),
        Value::Mapping(entries) => {
            Value::Mapping(entries.into_iter().map(|(k, v)| (k, untagged(v))).collect())
        }
        other => other,
    }
}

/// What libyaml says when it is inside an unfinished construct, and what
/// to call that construct.
const OPEN_CONSTRUCTS: [(&str, &str); 3] = [
    (", while parsing a flow sequence at ", "a [ list"),
    (", while parsing a flow mapping at ", "a { mapping"),
    (", while scanning a quoted scalar at ", "a quoted string"),
];

/// `serde_norway`'s error as a [`YamlError`]: its line leads and the
/// message drops the repeated location. When the text ends inside a list,
/// mapping or quoted string, the error names the line that opened it.
fn error(e: &serde_norway::Error, text: &str) -> YamlError {
    let message = e.to_string();
    let Some(at) = e.location() else {
        return YamlError {
            line: None,
            message,
        };
    };
    if at_end(text, at.line(), at.column()) {
        for (context, construct) in OPEN_CONSTRUCTS {
            if let Some((_, opened)) = message.split_once(context)
                && let Some(line) = line_of(opened)
            {
                return YamlError {
                    line: Some(line),
                    message: format!(
                        "{construct} opened at {opened} is never closed before the text ends"
                    ),
                };
            }
        }
    }
    let mark = format!(" at line {} column {}", at.line(), at.column());
    YamlError {
        line: Some(at.line()),
        message: message.replacen(&mark, "", 1),
    }
}

/// Whether 1-based `line` and `column` lie past the last non-blank
/// character of `text`.
fn at_end(text: &str, line: usize, column: usize) -> bool {
    let content = text.trim_end();
    let last_line = content.lines().count().max(1);
    let last_column = content.lines().last().map_or(0, |l| l.chars().count());
    line > last_line || (line == last_line && column > last_column)
}

/// The line in libyaml's `line L column C`.
fn line_of(mark: &str) -> Option<usize> {
    let (line, _) = mark.strip_prefix("line ")?.split_once(" column ")?;
    line.parse().ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn python_tags_go_and_the_structure_stays() {
        let text = "!!python/object/new:pkg.Outer\nstate:\n- !!python/object/new:pkg.Inner\n  state:\n  - 7\n  - !local [1569269855, 12]\n  - ''\n- !!python/tuple [0.5, -1.0e-05,\n  3]\n";
        let value = parse(text).unwrap();
        let state = value.get("state").unwrap().as_sequence().unwrap();
        let inner = state[0].get("state").unwrap().as_sequence().unwrap();
        assert_eq!(inner[0].as_u64(), Some(7));
        assert_eq!(
            inner[1],
            Value::Sequence(vec![1_569_269_855_u64.into(), 12_u64.into()]),
            "a local tag is removed too"
        );
        assert_eq!(inner[2], Value::String(String::new()));
        let tuple: Vec<f64> = state[1]
            .as_sequence()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        assert_eq!(tuple, [0.5, -1.0e-05, 3.0]);
    }

    #[test]
    fn errors_name_the_line() {
        for (text, line, needle) in [
            (
                "a: 1\nb: [1, 2\n",
                Some(2),
                "a [ list opened at line 2 column 4 is never closed",
            ),
            (
                "a: {b: 1\n\n",
                Some(1),
                "a { mapping opened at line 1 column 4 is never closed",
            ),
            (
                "a: 1\nb: 'open\n",
                Some(2),
                "a quoted string opened at line 2 column 4 is never closed",
            ),
            ("a: 1\n  b: 2\n", Some(2), "mapping values are not allowed"),
            ("a: [1, 2] x\n", Some(1), "did not find expected key"),
            ("a: 1\n---\nb: 2\n", None, "more than one document"),
        ] {
            let e = parse(text).unwrap_err();
            assert!(e.message.contains(needle), "{text:?}: {e}");
            assert_eq!(e.line, line, "{text:?}: {e}");
            assert!(!e.message.contains(" at line 2 column 4,"), "{text:?}: {e}");
        }
    }

    #[test]
    fn long_texts_are_refused() {
        let long = format!("a: '{}'\n", "x".repeat(MAX_BYTES));
        assert!(parse(&long).unwrap_err().message.contains("larger than"));
    }
}
