//! What zenoh refuses on its own, counted from its log: a peer whose TLS
//! handshake failed (no certificate, or one the lab's authority did not
//! sign), a message its access control denied (a node publishing on
//! another camera's keys: a put or delete arriving on keys not its own), and
//! a connection whose lab certificate names no camera of the config (all it
//! sends is denied, and zenoh logs only the connection). The decisions
//! access control logs while it fills a key's permission cache are skipped:
//! nobody sent them. zenoh exposes neither through its API; it logs
//! both (`zenoh_link_tls` at warn, `…::access_control` at trace). The
//! binary installs [`layer`] beside its log output; the camera feed turns
//! new counts into refusals of the session ([`crate::refusals`]).
//!
//! The patterns are those of zenoh 1.10 (`zenoh-link-tls/src/unicast.rs`,
//! the accept loop; `zenoh/src/net/routing/interceptor/access_control.rs`);
//! `tests/it/network_security.rs` fails if they stop matching.

use std::sync::atomic::{AtomicU64, Ordering};

use tracing::field::{Field, Visit};
use tracing::{Event, Subscriber};
use tracing_subscriber::filter::{LevelFilter, Targets};
use tracing_subscriber::layer::{Context, Layer};

static TLS_REFUSED: AtomicU64 = AtomicU64::new(0);
static ACL_DENIED: AtomicU64 = AtomicU64::new(0);
static ACL_STRANGER: AtomicU64 = AtomicU64::new(0);

/// The decisions access control logs when it caches a key's permissions:
/// one per kind of message (zenoh 1.10's `compute_keyexpr_cache`).
const CACHED_DECISIONS: u32 = 9;

thread_local! {
    /// Decisions still to come from a permission cache being filled on this
    /// thread: they are no message anyone sent.
    static CACHING: std::cell::Cell<u32> = const { std::cell::Cell::new(0) };
}

const TLS_TARGET: &str = "zenoh_link_tls";
const ACL_TARGET: &str = "zenoh::net::routing::interceptor::access_control";

/// Counts of what zenoh refused so far in this process.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ZenohRefusals {
    /// Connections whose TLS handshake failed.
    pub tls: u64,
    /// Messages access control denied.
    pub acl: u64,
    /// Connections with a lab certificate that names no camera of this
    /// config (everything they send is denied, unlogged by zenoh).
    pub stranger: u64,
}

/// The counts so far.
pub fn counts() -> ZenohRefusals {
    ZenohRefusals {
        tls: TLS_REFUSED.load(Ordering::Relaxed),
        acl: ACL_DENIED.load(Ordering::Relaxed),
        stranger: ACL_STRANGER.load(Ordering::Relaxed),
    }
}

/// The layer that counts, with its own filter: it sees zenoh's TLS and
/// access-control events whatever the log's level is, and nothing else.
pub fn layer<S>() -> impl Layer<S>
where
    S: Subscriber + for<'a> tracing_subscriber::registry::LookupSpan<'a>,
{
    let targets = Targets::new()
        .with_target(TLS_TARGET, LevelFilter::WARN)
        .with_target(ACL_TARGET, LevelFilter::TRACE);
    Counter.with_filter(targets)
}

struct Counter;

impl<S: Subscriber> Layer<S> for Counter {
    fn on_event(&self, event: &Event<'_>, _ctx: Context<'_, S>) {
        let target = event.metadata().target();
        let mut message = Message(String::new());
        event.record(&mut message);
        if let Some(counter) = classify(target, &message.0) {
            counter.fetch_add(1, Ordering::Relaxed);
        }
    }
}

/// Which counter an event of `target` saying `message` counts in.
fn classify(target: &str, message: &str) -> Option<&'static AtomicU64> {
    if target.starts_with(TLS_TARGET) {
        // The accept loop's message for any failed handshake (the hint is zenoh's).
        return message
            .contains("Hint: increase the system open file limit")
            .then_some(&TLS_REFUSED);
    }
    if !target.starts_with(ACL_TARGET) {
        return None;
    }
    if message.contains("caching permissions for") {
        CACHING.with(|c| c.set(CACHED_DECISIONS));
        return None;
    }
    if message.contains("did not match any configured ACL subject") {
        return Some(&ACL_STRANGER);
    }
    let decision = message.contains("is unauthorized to") || message.contains("is authorized to");
    if decision && CACHING.with(|c| c.get()) > 0 {
        CACHING.with(|c| c.set(c.get() - 1));
        return None;
    }
    is_denied_data(message).then_some(&ACL_DENIED)
}

/// A message's data denied on its way in: a put or delete that arrived.
fn is_denied_data(message: &str) -> bool {
    [
        "is unauthorized to Put (ingress)",
        "is unauthorized to Delete (ingress)",
    ]
    .iter()
    .any(|p| message.contains(p))
}

struct Message(String);

impl Visit for Message {
    fn record_debug(&mut self, field: &Field, value: &dyn std::fmt::Debug) {
        if field.name() == "message" {
            self.0 = format!("{value:?}");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn classifies_zenohs_messages() {
        let tls = classify(
            "zenoh_link_tls::unicast",
            "peer sent no certificates. Hint: increase the system open file limit.",
        );
        assert!(tls.is_some_and(|c| std::ptr::eq(c, &TLS_REFUSED)));
        let acl = "zenoh::net::routing::interceptor::access_control";
        let denied = classify(
            acl,
            "Using cached result: 1a2b is unauthorized to Put (ingress) on swarmrig/lab/camera/left/poses",
        );
        assert!(denied.is_some_and(|c| std::ptr::eq(c, &ACL_DENIED)));
        assert!(classify(acl, "1a2b on s is authorized to Put (ingress) on x").is_none());
        assert!(classify("swarmrig", "is unauthorized to Put (ingress)").is_none());
        let stranger = classify(
            acl,
            "1a2b did not match any configured ACL subject. Default permission `Deny` …",
        );
        assert!(stranger.is_some_and(|c| std::ptr::eq(c, &ACL_STRANGER)));
    }

    #[test]
    fn a_permission_cache_being_filled_is_no_message() {
        let acl = "zenoh::net::routing::interceptor::access_control";
        assert!(classify(acl, "ACL (ingress): caching permissions for `swarmrig/lab/camera` ...").is_none());
        let kinds = ["Query", "Reply", "Put", "Delete", "Declare/Undeclare Subscriber"];
        for k in kinds.iter().cycle().take(CACHED_DECISIONS as usize) {
            let line = format!("1a2b on s is unauthorized to {k} (ingress) on swarmrig/lab/camera");
            assert!(classify(acl, &line).is_none(), "{line}");
        }
        // After the cache: a put that arrived and was denied.
        let put = "1a2b on s is unauthorized to Put (ingress) on swarmrig/lab/camera/left/poses";
        assert!(classify(acl, put).is_some());
    }
}
