//! Configuration errors that point at the offending place in the file.
//!
//! Every problem carries the field path (`robots[3].tag`) and, where the
//! field or its nearest parent exists in the file, its line and column.

use std::fmt;
use std::ops::Range;
use std::path::PathBuf;

/// One segment of a field path.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Seg {
    /// A table key.
    Key(String),
    /// An array index.
    Index(usize),
}

/// A path to a field, such as `robots[3].tag`.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct FieldPath(pub Vec<Seg>);

impl FieldPath {
    /// Parse a dotted path with indices, as written in messages (`robots[3].tag`).
    pub fn parse(text: &str) -> Self {
        let mut segs = Vec::new();
        for part in text.split('.').filter(|p| !p.is_empty()) {
            let mut rest = part;
            if let Some(open) = rest.find('[') {
                if open > 0 {
                    segs.push(Seg::Key(rest[..open].to_string()));
                }
                rest = &rest[open..];
                while let Some(stripped) = rest.strip_prefix('[') {
                    let close = stripped.find(']').unwrap_or(stripped.len());
                    if let Ok(i) = stripped[..close].parse() {
                        segs.push(Seg::Index(i));
                    }
                    rest = stripped.get(close + 1..).unwrap_or("");
                }
            } else {
                segs.push(Seg::Key(rest.to_string()));
            }
        }
        Self(segs)
    }
}

impl fmt::Display for FieldPath {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, seg) in self.0.iter().enumerate() {
            match seg {
                Seg::Key(k) if i == 0 => write!(f, "{k}")?,
                Seg::Key(k) => write!(f, ".{k}")?,
                Seg::Index(n) => write!(f, "[{n}]")?,
            }
        }
        Ok(())
    }
}

/// A line and column, both counted from 1.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Location {
    /// Line, from 1.
    pub line: usize,
    /// Column in characters, from 1.
    pub column: usize,
}

impl Location {
    /// The location of byte `offset` in `text`.
    pub fn of_offset(text: &str, offset: usize) -> Self {
        let offset = offset.min(text.len());
        let before = &text[..offset];
        let line = before.matches('\n').count() + 1;
        let line_start = before.rfind('\n').map(|i| i + 1).unwrap_or(0);
        let column = before[line_start..].chars().count() + 1;
        Self { line, column }
    }
}

/// One thing wrong with a configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct Problem {
    /// Which field.
    pub field: FieldPath,
    /// Where in the file, if known.
    pub location: Option<Location>,
    /// What is wrong.
    pub message: String,
}

/// A configuration that could not be read or is not valid.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read at all.
    #[error("cannot read config file {path}")]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The file was read but has problems (syntax, schema or validation).
    #[error("{}", render_problems(.path, .problems))]
    Invalid {
        /// The file.
        path: PathBuf,
        /// Every problem found.
        problems: Vec<Problem>,
    },
}

impl ConfigError {
    /// The problems, empty for a read error.
    pub fn problems(&self) -> &[Problem] {
        match self {
            ConfigError::Read { .. } => &[],
            ConfigError::Invalid { problems, .. } => problems,
        }
    }
}

fn render_problems(path: &std::path::Path, problems: &[Problem]) -> String {
    let mut out = format!(
        "invalid config {} ({} problem{})",
        path.display(),
        problems.len(),
        if problems.len() == 1 { "" } else { "s" }
    );
    for p in problems {
        out.push_str("\n  ");
        out.push_str(&path.display().to_string());
        if let Some(loc) = p.location {
            out.push_str(&format!(":{}:{}", loc.line, loc.column));
        }
        if p.field.0.is_empty() {
            out.push_str(&format!(": {}", p.message));
        } else {
            out.push_str(&format!(": {}: {}", p.field, p.message));
        }
    }
    out
}

/// Looks up where fields sit in the source text.
pub struct SpanIndex<'a> {
    text: &'a str,
    doc: Option<toml_edit::Document<&'a str>>,
}

impl<'a> SpanIndex<'a> {
    /// Index `text`; a file that does not parse yields no locations.
    pub fn new(text: &'a str) -> Self {
        // toml_edit 0.23.10 panics on some malformed documents ("all items
        // have spans", found by fuzz/fuzz_targets/config_parse.rs on
        // `==""]..=`): only a document the `toml` parser accepts is indexed.
        let valid = text.parse::<toml::Table>().is_ok();
        Self {
            text,
            doc: valid.then(|| toml_edit::Document::parse(text).ok()).flatten(),
        }
    }

    /// Byte range of `path`, or of its nearest ancestor present in the file.
    pub fn span(&self, path: &FieldPath) -> Option<Range<usize>> {
        let doc = self.doc.as_ref()?;
        let mut item: &toml_edit::Item = doc.as_item();
        let mut best: Option<Range<usize>> = None;
        for seg in &path.0 {
            let (next, key_span) = match seg {
                Seg::Key(k) => {
                    let key_span = item
                        .as_table_like()
                        .and_then(|t| t.get_key_value(k))
                        .and_then(|(key, _)| key.span());
                    (item.get(k.as_str()), key_span)
                }
                Seg::Index(i) => (item.get(*i), None),
            };
            match next {
                Some(n) => {
                    item = n;
                    if let Some(s) = key_span.or_else(|| item_span(n)) {
                        best = Some(s);
                    }
                }
                None => break,
            }
        }
        best
    }

    /// Line and column of `path`, or of its nearest ancestor.
    pub fn locate(&self, path: &FieldPath) -> Option<Location> {
        self.span(path).map(|s| Location::of_offset(self.text, s.start))
    }
}

fn item_span(item: &toml_edit::Item) -> Option<Range<usize>> {
    match item {
        toml_edit::Item::Value(v) => v.span(),
        toml_edit::Item::Table(t) => t.span(),
        toml_edit::Item::ArrayOfTables(a) => a.span(),
        toml_edit::Item::None => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn path_round_trips() {
        for text in ["robots[3].tag", "arena.width", "teams[0].goal[1]", "camera"] {
            assert_eq!(FieldPath::parse(text).to_string(), text);
        }
    }

    #[test]
    fn locates_nested_fields() {
        let text = "[arena]\nwidth = 1\n\n[[robots]]\nname = \"a\"\n\n[[robots]]\nname = \"b\"\ntag = 4\n";
        let idx = SpanIndex::new(text);
        let loc = idx.locate(&FieldPath::parse("robots[1].tag")).unwrap();
        assert_eq!((loc.line, loc.column), (9, 1));
        let loc = idx.locate(&FieldPath::parse("arena.width")).unwrap();
        assert_eq!((loc.line, loc.column), (2, 1));
        // A missing field falls back to its parent table.
        let loc = idx.locate(&FieldPath::parse("robots[0].team")).unwrap();
        assert_eq!(loc.line, 4);
    }
}
