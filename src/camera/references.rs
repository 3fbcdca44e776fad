//! Reference-marker files: the floor markers at surveyed positions that
//! `calibrate floor` and `capture floor` look for and `tags` prints.
//!
//! ```toml
//! [[marker]]
//! id = 20      # tag id
//! x = 0.12     # centre on the floor, metres
//! y = 0.12
//! size = 0.1   # side of the black square, metres
//! ```

use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::ReferenceMarker;

/// A reference-marker file that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ReferenceError {
    /// It could not be read.
    #[error("cannot read reference-marker file {}: {source}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// It is not TOML of the expected shape.
    #[error("invalid reference-marker file {}: {message}", path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// Why.
        message: String,
    },
    /// An entry cannot be right.
    #[error("invalid reference-marker file {}: {field}: {message}", path.display())]
    Invalid {
        /// The file.
        path: PathBuf,
        /// The field (`marker[2].size`).
        field: String,
        /// What is wrong.
        message: String,
    },
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct References {
    marker: Vec<ReferenceMarker>,
}

impl ReferenceMarker {
    /// Read and check a reference-marker file: at least one marker, finite
    /// positions, sizes in (0, 1] m, no id twice.
    pub fn load_all(path: &Path) -> Result<Vec<ReferenceMarker>, ReferenceError> {
        let text = std::fs::read_to_string(path).map_err(|source| ReferenceError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse_all(&text, path)
    }

    /// [`ReferenceMarker::load_all`] on text already read (`path` names it in errors).
    pub fn parse_all(text: &str, path: &Path) -> Result<Vec<ReferenceMarker>, ReferenceError> {
        let r: References = toml::from_str(text).map_err(|e| ReferenceError::Parse {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        let invalid = |field: String, message: String| ReferenceError::Invalid {
            path: path.to_path_buf(),
            field,
            message,
        };
        if r.marker.is_empty() {
            return Err(invalid("marker".into(), "no [[marker]] entries".into()));
        }
        for (i, m) in r.marker.iter().enumerate() {
            for (name, v) in [("x", m.x), ("y", m.y)] {
                if !v.is_finite() || v.abs() > 1000.0 {
                    return Err(invalid(
                        format!("marker[{i}].{name}"),
                        format!("{v} is not a floor position"),
                    ));
                }
            }
            if !(m.size > 0.0 && m.size <= 1.0) {
                return Err(invalid(
                    format!("marker[{i}].size"),
                    format!("{} m: the black square's side must be in (0, 1] m", m.size),
                ));
            }
            if r.marker[..i].iter().any(|o| o.id == m.id) {
                return Err(invalid(
                    format!("marker[{i}].id"),
                    format!("tag {} is listed twice", m.id),
                ));
            }
        }
        Ok(r.marker)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_entries_are_named_by_index_and_field() {
        let p = Path::new("refs.toml");
        let one = "[[marker]]\nid = 1\nx = 0.0\ny = 0.0\nsize = 0.1\n";
        assert_eq!(ReferenceMarker::parse_all(one, p).unwrap().len(), 1);
        let twice = format!("{one}{one}");
        let e = ReferenceMarker::parse_all(&twice, p).unwrap_err().to_string();
        assert!(
            e.contains("reference-marker file refs.toml: marker[1].id: tag 1 is listed twice"),
            "{e}"
        );
        let e = ReferenceMarker::parse_all(&one.replace("0.1", "0"), p)
            .unwrap_err()
            .to_string();
        assert!(e.contains("marker[0].size"), "{e}");
        let e = ReferenceMarker::parse_all("marker = []", p).unwrap_err().to_string();
        assert!(e.contains("no [[marker]] entries"), "{e}");
        assert!(ReferenceMarker::parse_all("[[marker]]\nid = 1\n", p).is_err());
    }
}
