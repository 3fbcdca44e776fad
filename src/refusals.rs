//! Input refused at the server's edges: messages from camera nodes, requests
//! to the live view, frames from the future. Every refusal is counted by
//! reason (the session summary prints the counts) and logged once per reason
//! and source (at most [`MAX_SOURCES`] sources per reason, then one line
//! saying that further ones are counted only), so that a flood of bad input
//! can neither go unnoticed nor drown the log.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Display;
use std::sync::{Arc, Mutex};

/// How many sources are logged per reason; refusals from further sources
/// are still counted.
pub const MAX_SOURCES: usize = 16;

/// The refusals of one session, shared by everything that refuses input.
#[derive(Debug, Clone, Default)]
pub struct Refusals(Arc<Mutex<Inner>>);

#[derive(Debug, Default)]
struct Inner {
    counts: BTreeMap<&'static str, u64>,
    /// Per reason, the sources logged so far.
    logged: BTreeMap<&'static str, BTreeSet<String>>,
}

impl Refusals {
    /// A new, empty set of counts.
    pub fn new() -> Self {
        Self::default()
    }

    /// Count a refusal of `reason` (a short kebab-case name, e.g.
    /// `camera-key-mismatch`) from `source` (a camera, a peer address);
    /// the first of each reason and source is logged with `detail`. Returns
    /// whether this one was logged.
    pub fn refuse(&self, reason: &'static str, source: &str, detail: &dyn Display) -> bool {
        self.refuse_n(reason, source, 1, detail)
    }

    /// Count `n` refusals at once (as [`Refusals::refuse`]), e.g. from
    /// another component's counters.
    pub fn refuse_n(&self, reason: &'static str, source: &str, n: u64, detail: &dyn Display) -> bool {
        if n == 0 {
            return false;
        }
        let mut inner = self.0.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        *inner.counts.entry(reason).or_default() += n;
        let sources = inner.logged.entry(reason).or_default();
        let (first, full) = match sources.len() {
            n if n < MAX_SOURCES => (sources.insert(source.to_string()), false),
            MAX_SOURCES if !sources.contains(source) => {
                // One last line for this reason: from here on, counted only.
                sources.insert(String::new());
                (false, true)
            }
            _ => (false, false),
        };
        drop(inner);
        if first {
            // What a peer sent is escaped: no control character reaches the log.
            let detail = detail.to_string().escape_debug().to_string();
            tracing::warn!(
                reason,
                source = ?source,
                detail = %detail,
                "input refused (more of the same are counted, not logged)"
            );
        } else if full {
            tracing::warn!(
                reason,
                max_sources = MAX_SOURCES,
                "input refused from yet another source; further sources of this reason are counted, not logged"
            );
        }
        first
    }

    /// How many refusals of `reason` so far.
    pub fn count(&self, reason: &str) -> u64 {
        let inner = self.0.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        inner.counts.get(reason).copied().unwrap_or(0)
    }

    /// Every reason's count so far.
    pub fn counts(&self) -> BTreeMap<String, u64> {
        let inner = self.0.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        inner.counts.iter().map(|(k, v)| (k.to_string(), *v)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_every_refusal_and_logs_each_source_once() {
        let r = Refusals::new();
        assert!(r.refuse("camera-key-mismatch", "left", &"x"));
        assert!(!r.refuse("camera-key-mismatch", "left", &"x"));
        assert!(r.refuse("camera-key-mismatch", "right", &"x"));
        assert!(r.refuse("oversized", "left", &"x"));
        assert_eq!(r.count("camera-key-mismatch"), 3);
        assert_eq!(r.counts().get("oversized"), Some(&1));
        assert_eq!(r.count("never"), 0);
    }

    #[test]
    fn the_log_is_bounded_per_reason_but_the_counts_are_not() {
        let r = Refusals::new();
        let logged = (0..100).filter(|i| r.refuse("malformed", &i.to_string(), &"x")).count();
        assert_eq!(logged, MAX_SOURCES);
        assert_eq!(r.count("malformed"), 100);
        // Another reason is still logged, however many sources the first had.
        assert!(r.refuse("clock-offset", "left", &"x"));
    }
}
