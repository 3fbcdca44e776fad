//! The vocabulary every stage validates its own settings with.
//!
//! A stage's settings section (`vision::DetectorSection`, `drive::DriveSection`, …) checks its
//! own fields into a [`Problems`] list, naming each field relative to the section
//! (`quad_decimate`, `params.omega`). Whoever composes the sections (the `config` module for a
//! lab file) scopes them (`detector.quad_decimate`) and turns the names into file positions.
//! This module knows nothing about files or formats; stages depend on it, never on `config`.

use std::time::Duration;

/// One problem with a settings field.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FieldProblem {
    /// Field path, such as `detector.quad_decimate` or `robots[3].link.path`.
    pub field: String,
    /// What is wrong, in words for the person who wrote the file.
    pub message: String,
}

/// Collects problems, each under the current scope's field prefix.
#[derive(Debug, Default)]
pub struct Problems {
    prefix: String,
    found: Vec<FieldProblem>,
}

impl Problems {
    /// No problems yet, at the top level.
    pub fn new() -> Self {
        Self::default()
    }

    /// Record a problem with `field` (relative to the current scope; empty: the scope itself).
    pub fn add(&mut self, field: &str, message: impl Into<String>) {
        let field = match (self.prefix.is_empty(), field.is_empty()) {
            (true, _) => field.to_string(),
            (false, true) => self.prefix.clone(),
            (false, false) if field.starts_with('[') => format!("{}{field}", self.prefix),
            (false, false) => format!("{}.{field}", self.prefix),
        };
        self.found.push(FieldProblem {
            field,
            message: message.into(),
        });
    }

    /// Run `check` with `scope` appended to the prefix (`detector`, `robots[2]`, `link`).
    pub fn scoped<R>(&mut self, scope: &str, check: impl FnOnce(&mut Problems) -> R) -> R {
        let saved = self.prefix.clone();
        self.prefix = match (saved.is_empty(), scope.starts_with('[')) {
            (true, _) => scope.to_string(),
            (false, true) => format!("{saved}{scope}"),
            (false, false) => format!("{saved}.{scope}"),
        };
        let out = check(self);
        self.prefix = saved;
        out
    }

    /// Whether nothing was found.
    pub fn is_empty(&self) -> bool {
        self.found.is_empty()
    }

    /// The problems, in the order found.
    pub fn into_vec(self) -> Vec<FieldProblem> {
        self.found
    }

    /// A finite number greater than zero.
    pub fn positive(&mut self, field: &str, value: f64) {
        if !(value.is_finite() && value > 0.0) {
            self.add(field, format!("must be a positive number, got {value}"));
        }
    }

    /// A finite number, zero or more.
    pub fn non_negative(&mut self, field: &str, value: f64) {
        if !(value.is_finite() && value >= 0.0) {
            self.add(field, format!("must be zero or positive, got {value}"));
        }
    }

    /// A finite number (any sign).
    pub fn finite(&mut self, field: &str, value: f64) {
        if !value.is_finite() {
            self.add(field, format!("must be a finite number, got {value}"));
        }
    }

    /// A finite number in `[lo, hi]`.
    pub fn in_range(&mut self, field: &str, value: f64, lo: f64, hi: f64) {
        if !(value.is_finite() && (lo..=hi).contains(&value)) {
            self.add(field, format!("must be in [{lo}, {hi}], got {value}"));
        }
    }

    /// A number of milliseconds in `[lo, hi]`, as a duration.
    pub fn ms_in(&mut self, field: &str, value: u64, lo: u64, hi: u64) -> Duration {
        if !(lo..=hi).contains(&value) {
            match hi {
                u64::MAX => self.add(field, format!("must be at least {lo} ms, got {value}")),
                _ => self.add(field, format!("must be in [{lo}, {hi}] ms, got {value}")),
            }
        }
        Duration::from_millis(value.clamp(lo, hi))
    }
}

/// The text of a secret file (a token, a private key): it must exist and be
/// readable by its owner only (no group or other permission bits), as ssh
/// insists for its keys. The error says what is wrong, for a field problem.
pub fn read_private(path: &std::path::Path) -> Result<String, String> {
    use std::os::unix::fs::PermissionsExt;
    let meta = std::fs::metadata(path).map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    let mode = meta.permissions().mode() & 0o777;
    if mode & 0o077 != 0 {
        return Err(format!(
            "{} is readable by others (mode {mode:03o}): a secret must be readable by its owner only \
             (chmod 600 {})",
            path.display(),
            path.display()
        ));
    }
    let text = std::fs::read_to_string(path).map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    if text.trim().is_empty() {
        return Err(format!("{} is empty", path.display()));
    }
    Ok(text)
}

/// An access token as a URL carries it unchanged: at least 16 characters
/// of `A–Z a–z 0–9 - _` (`openssl rand -hex 16` makes one).
pub fn check_token(token: &str) -> Result<(), String> {
    let ok = token.len() >= 16 && token.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
    match ok {
        true => Ok(()),
        false => Err(format!(
            "a token must be at least 16 characters of A-Z a-z 0-9 - _ (got {} characters); \
             `openssl rand -hex 16` makes one",
            token.chars().count()
        )),
    }
}

/// Parse a `#rrggbb` colour into RGB bytes.
pub fn parse_colour(s: &str) -> Option<[u8; 3]> {
    let hex = s.strip_prefix('#')?;
    if hex.len() != 6 || !hex.chars().all(|c| c.is_ascii_hexdigit()) {
        return None;
    }
    let byte = |i: usize| u8::from_str_radix(&hex[i..i + 2], 16).ok();
    Some([byte(0)?, byte(2)?, byte(4)?])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scopes_prefix_fields() {
        let mut p = Problems::new();
        p.add("lab", "top");
        p.scoped("robots[2]", |p| {
            p.add("tag", "bad tag");
            p.scoped("link", |p| p.add("path", "no path"));
            p.add("", "the robot itself");
        });
        p.scoped("teams", |p| p.scoped("[0]", |p| p.add("goal", "outside")));
        let fields: Vec<_> = p.into_vec().into_iter().map(|f| f.field).collect();
        assert_eq!(
            fields,
            [
                "lab",
                "robots[2].tag",
                "robots[2].link.path",
                "robots[2]",
                "teams[0].goal"
            ]
        );
    }

    #[test]
    fn number_checks_refuse_non_finite_values() {
        let mut p = Problems::new();
        p.positive("a", f64::NAN);
        p.positive("b", 0.0);
        p.non_negative("c", -1.0);
        p.finite("d", f64::INFINITY);
        p.in_range("e", 2.0, 0.0, 1.0);
        p.positive("ok", 1.0);
        p.non_negative("ok", 0.0);
        p.finite("ok", -3.0);
        p.in_range("ok", 0.5, 0.0, 1.0);
        let fields: Vec<_> = p.into_vec().into_iter().map(|f| f.field).collect();
        assert_eq!(fields, ["a", "b", "c", "d", "e"]);
    }

    #[test]
    fn colours_parse_only_as_six_hex_digits() {
        assert_eq!(parse_colour("#1f77b4"), Some([0x1f, 0x77, 0xb4]));
        assert_eq!(parse_colour("1f77b4"), None);
        assert_eq!(parse_colour("#1f77b"), None);
        assert_eq!(parse_colour("#1f77bz"), None);
    }
}
