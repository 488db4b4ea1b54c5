//! `--set dotted.key=value` overrides, applied to the TOML document before it is deserialised.
//!
//! A key is a dotted path; an array entry is named by its index, either as a path segment
//! (`regions.0.spacing_scale`) or in brackets (`regions[0].spacing_scale`). The value is read
//! as a TOML value (number, bool, string, array, inline table) and, where it is not one, taken
//! as a bare string (`--set materials.0.eos.preset=water`). Missing tables on the way are
//! created, so defaulted sections can be set (`--set output.snapshot_every=0.1`); a key the
//! schema does not know is reported by the typed deserialisation, which names the override.

use super::error::{ErrorKind, ErrorSite, SceneError};

/// One `--set key=value` and how the command line gave it: `--set key=value` itself, or a
/// flag that stands for it (`--threads 4` for `--set decomposition.threads=4`). Messages and
/// `used.toml` name it as given.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SetArg {
    /// `key=value`.
    pub set: String,
    /// As given on the command line.
    pub given_as: String,
}

impl SetArg {
    /// A `--set key=value`.
    pub fn set(raw: impl Into<String>) -> Self {
        let set = raw.into();
        SetArg {
            given_as: format!("--set {set}"),
            set,
        }
    }

    /// `--set key=value` given as the flag `given_as` (`--threads 4`).
    pub fn alias(key: &str, value: &str, given_as: impl Into<String>) -> Self {
        SetArg {
            set: format!("{key}={value}"),
            given_as: given_as.into(),
        }
    }
}

/// One step of an override's key path.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Segment {
    /// A table key.
    Key(String),
    /// An array index.
    Index(usize),
}

/// A parsed `--set key=value`.
#[derive(Debug, Clone, PartialEq)]
pub struct Override {
    /// The key path.
    pub path: Vec<Segment>,
    /// The value to put there.
    pub value: toml::Value,
    /// The override as written, for messages.
    pub raw: String,
}

impl Override {
    /// Parses `key=value`; `file` names the scene in error messages.
    pub fn parse(raw: &str, file: &str) -> Result<Self, SceneError> {
        let fail = |key: &str, message: String| {
            SceneError::Override(ErrorSite {
                file: file.to_owned(),
                line: 0,
                column: 0,
                key: key.to_owned(),
                message: format!("bad --set {raw}: {message}"),
            })
        };
        let Some((key, value)) = raw.split_once('=') else {
            return Err(fail("", "expected key=value".into()));
        };
        let key = key.trim();
        let mut path = Vec::new();
        for part in key.split('.') {
            // `name[2][0]` → Key(name), Index(2), Index(0); a bare number is an index.
            let (name, mut rest) = part.split_at(part.find('[').unwrap_or(part.len()));
            if name.is_empty() && rest.is_empty() {
                return Err(fail(key, "empty key segment".into()));
            }
            if !name.is_empty() {
                match name.parse::<usize>() {
                    Ok(i) => path.push(Segment::Index(i)),
                    Err(_) => path.push(Segment::Key(name.to_owned())),
                }
            }
            while !rest.is_empty() {
                let close = rest
                    .find(']')
                    .ok_or_else(|| fail(key, format!("unclosed '[' in '{part}'")))?;
                let index = rest[1..close]
                    .trim()
                    .parse::<usize>()
                    .map_err(|_| fail(key, format!("'{}' is not an index", &rest[1..close])))?;
                path.push(Segment::Index(index));
                rest = &rest[close + 1..];
                if !rest.is_empty() && !rest.starts_with('[') {
                    return Err(fail(key, format!("unexpected '{rest}' after ']'")));
                }
            }
        }
        if !matches!(path.first(), Some(Segment::Key(_))) {
            return Err(fail(key, "the key must start with a name".into()));
        }
        Ok(Override {
            path,
            value: parse_value(value.trim()),
            raw: raw.to_owned(),
        })
    }

    /// The key path in the form errors use (`regions[0].spacing_scale`).
    pub fn key_path(&self) -> String {
        display_path(&self.path)
    }

    /// Puts the value into `root`, creating missing tables; fails on an index past the end
    /// of an array or on a path through a plain value.
    pub fn apply(&self, root: &mut toml::Table, file: &str) -> Result<(), SceneError> {
        let fail = |depth: usize, message: String| {
            SceneError::Override(ErrorSite {
                file: file.to_owned(),
                line: 0,
                column: 0,
                key: display_path(&self.path[..=depth]),
                message: format!("cannot apply --set {}: {message}", self.raw),
            })
        };
        let Some((Segment::Key(first), rest)) = self.path.split_first() else {
            return Err(fail(0, "the key must start with a name".into()));
        };
        let mut slot: &mut toml::Value = root
            .entry(first.clone())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        for (offset, seg) in rest.iter().enumerate() {
            let depth = offset + 1;
            let here = display_path(&self.path[..depth]);
            slot = match (seg, slot) {
                (Segment::Key(k), toml::Value::Table(t)) => t
                    .entry(k.clone())
                    .or_insert_with(|| toml::Value::Table(toml::Table::new())),
                (Segment::Index(i), toml::Value::Array(a)) => {
                    let len = a.len();
                    a.get_mut(*i)
                        .ok_or_else(|| fail(depth, format!("'{here}' has {len} entries, index {i} is out of range")))?
                }
                (Segment::Key(k), other) => {
                    return Err(fail(
                        depth,
                        format!("'{here}' is a {}, it has no key '{k}'", other.type_str()),
                    ));
                }
                (Segment::Index(i), toml::Value::Table(t)) if t.is_empty() => {
                    return Err(fail(depth, format!("'{here}' has no entries (index {i})")));
                }
                (Segment::Index(i), other) => {
                    return Err(fail(
                        depth,
                        format!("'{here}' is a {}, not an array (index {i})", other.type_str()),
                    ));
                }
            };
        }
        *slot = self.value.clone();
        Ok(())
    }
}

/// Reads a TOML value; anything that is not one is a bare string.
fn parse_value(text: &str) -> toml::Value {
    let doc = format!("v = {text}");
    match toml::from_str::<toml::Table>(&doc) {
        Ok(mut t) => t.remove("v").unwrap_or_else(|| toml::Value::String(text.to_owned())),
        Err(_) => toml::Value::String(text.to_owned()),
    }
}

/// Path segments in the form errors use.
fn display_path(path: &[Segment]) -> String {
    let mut out = String::new();
    for seg in path {
        match seg {
            Segment::Key(k) => {
                if !out.is_empty() {
                    out.push('.');
                }
                out.push_str(k);
            }
            Segment::Index(i) => {
                out.push('[');
                out.push_str(&i.to_string());
                out.push(']');
            }
        }
    }
    out
}

/// Applies every override to the text of a scene and returns the new document text and, for
/// each override, `(key path, override as given)`.
pub(crate) fn apply_overrides(
    text: &str,
    file: &str,
    overrides: &[SetArg],
) -> Result<(String, Vec<(String, String)>), SceneError> {
    let parsed = overrides
        .iter()
        .map(|o| Override::parse(&o.set, file))
        .collect::<Result<Vec<_>, _>>()?;
    let mut root: toml::Table = toml::from_str(text).map_err(|e| {
        SceneError::new(
            ErrorKind::Syntax,
            ErrorSite {
                file: file.to_owned(),
                line: 0,
                column: 0,
                key: String::new(),
                message: format!("TOML syntax error: {}", e.message()),
            },
        )
    })?;
    for o in &parsed {
        o.apply(&mut root, file)?;
    }
    let text = toml::to_string(&root).map_err(|e| {
        SceneError::Override(ErrorSite {
            file: file.to_owned(),
            line: 0,
            column: 0,
            key: String::new(),
            message: format!("cannot write the overridden scene: {e}"),
        })
    })?;
    Ok((
        text,
        parsed
            .iter()
            .zip(overrides)
            .map(|(o, given)| (o.key_path(), given.given_as.clone()))
            .collect(),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paths_and_values_parse() {
        let o = Override::parse("regions.0.spacing_scale=2", "f").unwrap();
        assert_eq!(
            o.path,
            vec![
                Segment::Key("regions".into()),
                Segment::Index(0),
                Segment::Key("spacing_scale".into())
            ]
        );
        assert_eq!(o.value, toml::Value::Integer(2));
        assert_eq!(o.key_path(), "regions[0].spacing_scale");
        let o = Override::parse("regions[1].velocity=[1.0, 2]", "f").unwrap();
        assert_eq!(o.key_path(), "regions[1].velocity");
        assert!(o.value.is_array());
        let o = Override::parse("materials.0.eos.preset=water", "f").unwrap();
        assert_eq!(o.value, toml::Value::String("water".into()));
        let o = Override::parse("m.eos={ kind = \"ideal_gas\", gamma = 1.4 }", "f").unwrap();
        assert!(o.value.is_table());
        assert!(Override::parse("novalue", "f").is_err());
        assert!(Override::parse("0.a=1", "f").is_err());
    }

    #[test]
    fn out_of_range_index_is_an_error() {
        let mut t: toml::Table = toml::from_str("[[r]]\na = 1\n").unwrap();
        let o = Override::parse("r.3.a=2", "f").unwrap();
        let err = o.apply(&mut t, "f").unwrap_err();
        assert_eq!(err.kind(), ErrorKind::Override);
        assert!(err.to_string().contains("index 3 is out of range"), "{err}");
        let o = Override::parse("r.0.a.b=2", "f").unwrap();
        assert!(o.apply(&mut t, "f").is_err());
        let o = Override::parse("r.0.a=2", "f").unwrap();
        o.apply(&mut t, "f").unwrap();
        assert_eq!(t["r"][0]["a"].as_integer(), Some(2));
    }
}
