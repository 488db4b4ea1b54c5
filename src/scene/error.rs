//! Scene errors, and the map from key paths (`regions[1].rho`) to lines of the scene file.
//!
//! Every error of loading or set-up names the file, the line and column of the key, and the
//! key path, in the form `inputs/sod.toml:12:1: key 'method.cfl': must be in (0, 1], got 1.5`.
//! A value that came from a `--set` override has no line in the file; its error says so
//! instead (`inputs/sod.toml: key 'method.cfl': from --set method.cfl=1.5: ...`).

use std::fmt;
use std::ops::Range;

use toml::Spanned;
use toml::de::{DeTable, DeValue};

/// Where a scene problem lies and what it is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ErrorSite {
    /// The scene file (or the origin name given to `parse_scene`).
    pub file: String,
    /// 1-based line of the key; 0 where the value has no line in the file (it came from
    /// `--set`, or the file could not be read).
    pub line: usize,
    /// 1-based column (in characters) of the key; 0 where unknown.
    pub column: usize,
    /// Key path, array entries as `[i]` (`regions[1].rho`); empty for the file as a whole.
    pub key: String,
    /// What is wrong, and with which value.
    pub message: String,
}

impl fmt::Display for ErrorSite {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.line > 0 {
            write!(f, "{}:{}:{}: ", self.file, self.line, self.column.max(1))?;
        } else {
            write!(f, "{}: ", self.file)?;
        }
        if !self.key.is_empty() {
            write!(f, "key '{}': ", self.key)?;
        }
        f.write_str(&self.message)
    }
}

/// The kinds of scene error, one per [`SceneError`] variant.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ErrorKind {
    /// The file could not be read.
    Io,
    /// The text is not valid TOML.
    Syntax,
    /// A key that the schema does not know.
    UnknownKey,
    /// A value of the wrong type, or a string that names no known variant.
    WrongType,
    /// A required key is absent.
    MissingKey,
    /// A value that breaks a rule of the scene (a range, a vector length, a cross-reference).
    Invalid,
    /// A `--set` override that cannot be applied (bad syntax, unknown key, missing entry).
    Override,
    /// Building the particles failed (empty region, too many particles, EOS inverse failed).
    Setup,
}

/// Every way loading a scene or building its particles can fail; each carries an
/// [`ErrorSite`] naming the file, line, column and key.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SceneError {
    /// The file could not be read.
    #[error("{0}")]
    Io(ErrorSite),
    /// The text is not valid TOML.
    #[error("{0}")]
    Syntax(ErrorSite),
    /// A key that the schema does not know (`deny_unknown_fields`).
    #[error("{0}")]
    UnknownKey(ErrorSite),
    /// A value of the wrong type, or a string naming no known variant.
    #[error("{0}")]
    WrongType(ErrorSite),
    /// A required key is absent.
    #[error("{0}")]
    MissingKey(ErrorSite),
    /// A value that breaks a semantic rule of the scene.
    #[error("{0}")]
    Invalid(ErrorSite),
    /// A `--set` override that cannot be applied.
    #[error("{0}")]
    Override(ErrorSite),
    /// Building the initial particles failed.
    #[error("{0}")]
    Setup(ErrorSite),
}

impl SceneError {
    /// Wraps a site in the variant of `kind`.
    pub fn new(kind: ErrorKind, site: ErrorSite) -> Self {
        match kind {
            ErrorKind::Io => Self::Io(site),
            ErrorKind::Syntax => Self::Syntax(site),
            ErrorKind::UnknownKey => Self::UnknownKey(site),
            ErrorKind::WrongType => Self::WrongType(site),
            ErrorKind::MissingKey => Self::MissingKey(site),
            ErrorKind::Invalid => Self::Invalid(site),
            ErrorKind::Override => Self::Override(site),
            ErrorKind::Setup => Self::Setup(site),
        }
    }

    /// The kind of this error.
    pub fn kind(&self) -> ErrorKind {
        match self {
            Self::Io(_) => ErrorKind::Io,
            Self::Syntax(_) => ErrorKind::Syntax,
            Self::UnknownKey(_) => ErrorKind::UnknownKey,
            Self::WrongType(_) => ErrorKind::WrongType,
            Self::MissingKey(_) => ErrorKind::MissingKey,
            Self::Invalid(_) => ErrorKind::Invalid,
            Self::Override(_) => ErrorKind::Override,
            Self::Setup(_) => ErrorKind::Setup,
        }
    }

    /// File, line, column, key and message of this error.
    pub fn site(&self) -> &ErrorSite {
        match self {
            Self::Io(s)
            | Self::Syntax(s)
            | Self::UnknownKey(s)
            | Self::WrongType(s)
            | Self::MissingKey(s)
            | Self::Invalid(s)
            | Self::Override(s)
            | Self::Setup(s) => s,
        }
    }
}

/// One key (or array entry) of a parsed document and where it is written.
#[derive(Debug, Clone)]
struct Entry {
    path: String,
    /// Span of the key itself (absent for array entries).
    key_span: Option<Range<usize>>,
    /// Span of the value (for a `[table]` or `[[array]]` entry: its header).
    value_span: Range<usize>,
}

/// Key paths of a scene document and their positions, plus the `--set` overrides applied to
/// it; used to put a line number on every error. Filled by the loader.
#[derive(Debug, Clone, Default)]
pub struct SourceMap {
    file: String,
    text: String,
    line_starts: Vec<usize>,
    entries: Vec<Entry>,
    /// `(key path, the override as written)` for each `--set`.
    overrides: Vec<(String, String)>,
}

impl SourceMap {
    /// Parses `text` (reporting TOML syntax errors with their line) and records the position
    /// of every key path.
    pub(crate) fn parse(file: &str, text: &str) -> Result<Self, SceneError> {
        let mut map = SourceMap {
            file: file.to_owned(),
            text: text.to_owned(),
            line_starts: std::iter::once(0)
                .chain(text.match_indices('\n').map(|(i, _)| i + 1))
                .collect(),
            entries: Vec::new(),
            overrides: Vec::new(),
        };
        let (root, errors) = DeTable::parse_recoverable(text);
        map.record_table(root.get_ref(), "");
        if let Some(err) = errors.into_iter().next() {
            let offset = err.span().map_or(0, |s| s.start);
            let (line, column) = map.line_column(offset);
            // The key being written on the line of the error, if the parser got that far.
            let key = map
                .entries
                .iter()
                .filter(|e| {
                    let start = e.key_span.clone().unwrap_or(e.value_span.clone()).start;
                    start <= offset && map.line_column(start).0 == line
                })
                .max_by_key(|e| e.value_span.start)
                .map(|e| e.path.clone())
                .unwrap_or_else(|| map.key_written_at(line, offset));
            let message = format!("TOML syntax error: {}", err.message().trim());
            return Err(SceneError::Syntax(ErrorSite {
                file: file.to_owned(),
                line,
                column,
                key,
                message,
            }));
        }
        Ok(map)
    }

    /// For a syntax error on `line` that the parser did not record: the `name` of a
    /// `name = ...` on that line, under the table of the last key recorded before `offset`.
    fn key_written_at(&self, line: usize, offset: usize) -> String {
        let start = self.line_starts[line - 1];
        let end = self.line_starts.get(line).copied().unwrap_or(self.text.len());
        let Some((name, _)) = self.text.get(start..end).and_then(|l| l.split_once('=')) else {
            return String::new();
        };
        let name = name.trim();
        if name.is_empty() || name.starts_with('[') || name.starts_with('#') {
            return String::new();
        }
        // The last `[table]` or `[[array]]` header before the error: a value span that
        // starts a line with '['.
        let is_header = |e: &&Entry| {
            let at = e.value_span.start;
            let line_start = self.line_starts[self.line_column(at).0 - 1];
            self.text.get(at..).is_some_and(|t| t.starts_with('['))
                && self.text.get(line_start..at).is_some_and(|t| t.trim().is_empty())
        };
        let table = self
            .entries
            .iter()
            .filter(|e| e.value_span.start < offset)
            .filter(is_header)
            .max_by_key(|e| e.value_span.start)
            .map_or("", |e| e.path.as_str());
        if table.is_empty() {
            name.to_owned()
        } else {
            format!("{table}.{name}")
        }
    }

    /// The direct sub-tables of `path` written in the document.
    pub(crate) fn child_tables(&self, path: &str) -> Vec<String> {
        let mut out: Vec<String> = Vec::new();
        for e in &self.entries {
            let Some(rest) = e.path.strip_prefix(path).and_then(|r| r.strip_prefix('.')) else {
                continue;
            };
            if let Some((child, _)) = rest.split_once('.')
                && !out.iter().any(|c| c == child)
            {
                out.push(child.to_owned());
            }
        }
        out
    }

    fn record_table(&mut self, table: &DeTable<'_>, prefix: &str) {
        for (key, value) in table.iter() {
            let path = if prefix.is_empty() {
                key.get_ref().to_string()
            } else {
                format!("{prefix}.{}", key.get_ref())
            };
            self.entries.push(Entry {
                path: path.clone(),
                key_span: Some(key.span()),
                value_span: value.span(),
            });
            self.record_value(value, &path);
        }
    }

    fn record_value(&mut self, value: &Spanned<DeValue<'_>>, path: &str) {
        match value.get_ref() {
            DeValue::Table(t) => self.record_table(t, path),
            DeValue::Array(a) => {
                for (i, item) in a.iter().enumerate() {
                    let item_path = format!("{path}[{i}]");
                    self.entries.push(Entry {
                        path: item_path.clone(),
                        key_span: None,
                        value_span: item.span(),
                    });
                    self.record_value(item, &item_path);
                }
            }
            _ => {}
        }
    }

    /// 1-based line and character column of a byte offset.
    fn line_column(&self, offset: usize) -> (usize, usize) {
        let offset = offset.min(self.text.len());
        let line = self.line_starts.partition_point(|&s| s <= offset).max(1);
        let start = self.line_starts[line - 1];
        let column = self.text.get(start..offset).map_or(0, |s| s.chars().count()) + 1;
        (line, column)
    }

    /// The name of the scene file.
    pub fn file(&self) -> &str {
        &self.file
    }

    /// Whether `key` is written in the document (after overrides, for the map of the
    /// overridden text).
    pub fn contains(&self, key: &str) -> bool {
        self.entries.iter().any(|e| e.path == key)
    }

    /// The innermost key path whose key or value span holds `span`; `None` for the root.
    pub(crate) fn path_at(&self, span: Range<usize>) -> Option<String> {
        if span.is_empty() && span.start == 0 {
            return None;
        }
        let holds = |s: &Range<usize>| s.start <= span.start && span.end <= s.end.max(s.start + 1);
        self.entries
            .iter()
            .flat_map(|e| {
                e.key_span
                    .iter()
                    .chain(std::iter::once(&e.value_span))
                    .filter(|s| holds(s))
                    .map(move |s| (s.len(), e))
            })
            .min_by_key(|(len, _)| *len)
            .map(|(_, e)| e.path.clone())
    }

    /// Line and column of `key`, or of its nearest written ancestor (a defaulted key points
    /// at its table); `(1, 1)` for the root.
    pub fn locate(&self, key: &str) -> (usize, usize) {
        let mut path = key;
        loop {
            if let Some(e) = self.entries.iter().find(|e| e.path == path) {
                let span = e.key_span.clone().unwrap_or(e.value_span.clone());
                return self.line_column(span.start);
            }
            match parent_path(path) {
                Some(p) => path = p,
                None => return (1, 1),
            }
        }
    }

    /// Records the overrides (key path, override as written) applied to the document.
    pub(crate) fn set_overrides(&mut self, overrides: Vec<(String, String)>) {
        self.overrides = overrides;
    }

    /// The override that set `key` or a table above it, as written on the command line.
    fn override_of(&self, key: &str) -> Option<&str> {
        self.overrides
            .iter()
            .rev()
            .find(|(p, _)| is_within(key, p))
            .map(|(_, raw)| raw.as_str())
    }

    /// An error of `kind` about `key`, placed at the key's line (or marked as coming from
    /// `--set` when an override gave that value).
    pub fn error(&self, kind: ErrorKind, key: &str, message: impl Into<String>) -> SceneError {
        let mut message = message.into();
        let (line, column) = match self.override_of(key) {
            Some(raw) => {
                message = format!("from {raw}: {message}");
                (0, 0)
            }
            None => {
                // An override below this key may be the cause: say so.
                if let Some((_, raw)) = self.overrides.iter().find(|(p, _)| is_within(p, key)) {
                    message = format!("{message} (after {raw})");
                }
                self.locate(key)
            }
        };
        SceneError::new(
            kind,
            ErrorSite {
                file: self.file.clone(),
                line,
                column,
                key: key.to_owned(),
                message,
            },
        )
    }
}

/// `text` with its control characters (other than newlines) escaped (`\u{1b}`), so that a
/// user's string echoed in a message cannot drive the terminal.
pub fn escape_controls(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        if c.is_control() && c != '\n' {
            out.extend(c.escape_default());
        } else {
            out.push(c);
        }
    }
    out
}

/// The path one level up: `regions[1].rho` → `regions[1]` → `regions` → root (`None`).
pub(crate) fn parent_path(path: &str) -> Option<&str> {
    if path.is_empty() {
        return None;
    }
    let cut = path.rfind(['.', '[']).unwrap_or(0);
    Some(&path[..cut])
}

/// Whether `key` equals `ancestor` or lies below it.
fn is_within(key: &str, ancestor: &str) -> bool {
    key == ancestor
        || (key.starts_with(ancestor) && matches!(key.as_bytes().get(ancestor.len()), Some(b'.') | Some(b'[')))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn control_characters_are_escaped() {
        assert_eq!(escape_controls("a\u{1b}[31mb\u{7}\tc\nd"), "a\\u{1b}[31mb\\u{7}\\tc\nd");
        assert_eq!(escape_controls("plain 'ü' text"), "plain 'ü' text");
    }

    #[test]
    fn parent_paths_walk_up_to_the_root() {
        assert_eq!(parent_path("regions[1].rho"), Some("regions[1]"));
        assert_eq!(parent_path("regions[1]"), Some("regions"));
        assert_eq!(parent_path("regions"), Some(""));
        assert_eq!(parent_path(""), None);
        assert!(is_within("regions[1].rho", "regions"));
        assert!(!is_within("regionsx", "regions"));
    }

    #[test]
    fn keys_are_located_on_their_lines() {
        let text = "a = 1\n[m]\ncfl = 0.3\n[[r]]\nrho = 1\n[[r]]\n  rho = 2\n";
        let map = SourceMap::parse("t.toml", text).unwrap();
        assert_eq!(map.locate("a"), (1, 1));
        assert_eq!(map.locate("m.cfl"), (3, 1));
        assert_eq!(map.locate("r[1].rho"), (7, 3));
        // A key not written points at its table.
        assert_eq!(map.locate("m.eta"), (2, 2));
        assert_eq!(map.locate("nothing"), (1, 1));
    }
}
