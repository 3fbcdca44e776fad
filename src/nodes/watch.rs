//! What zenoh refuses on its own, counted from its log: a peer whose TLS
//! handshake failed (no certificate, or one the lab's authority did not
//! sign) and a message its access control denied (a node publishing on
//! another camera's keys: a put or delete arriving on keys not its own). zenoh exposes neither through its API; it logs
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

const TLS_TARGET: &str = "zenoh_link_tls";
const ACL_TARGET: &str = "zenoh::net::routing::interceptor::access_control";

/// Counts of what zenoh refused so far in this process.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ZenohRefusals {
    /// Connections whose TLS handshake failed.
    pub tls: u64,
    /// Messages access control denied.
    pub acl: u64,
}

/// The counts so far.
pub fn counts() -> ZenohRefusals {
    ZenohRefusals {
        tls: TLS_REFUSED.load(Ordering::Relaxed),
        acl: ACL_DENIED.load(Ordering::Relaxed),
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
    if target.starts_with(TLS_TARGET) && message.contains("Hint: increase the system open file limit") {
        // The accept loop's message for any failed handshake (the hint is zenoh's).
        Some(&TLS_REFUSED)
    } else if target.starts_with(ACL_TARGET) && is_denied_data(message) {
        Some(&ACL_DENIED)
    } else {
        None
    }
}

/// A message's data denied on its way in: a put or delete that arrived on a
/// camera's key (`swarmrig/<lab>/camera/<name>/<kind>`). Access control also
/// logs the permissions it caches for the key prefixes peers declare
/// (`swarmrig/<lab>/camera`), for every kind of message and both
/// directions; those are not messages anyone sent.
fn is_denied_data(message: &str) -> bool {
    let denied = [
        "is unauthorized to Put (ingress) on ",
        "is unauthorized to Delete (ingress) on ",
    ]
    .iter()
    .find_map(|p| message.split_once(p).map(|(_, key)| key));
    denied.is_some_and(|key| key.split('/').count() >= 5)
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
        let acl = classify(
            "zenoh::net::routing::interceptor::access_control",
            "Using cached result: 1a2b is unauthorized to Put (ingress) on swarmrig/lab/camera/left/poses",
        );
        assert!(acl.is_some_and(|c| std::ptr::eq(c, &ACL_DENIED)));
        assert!(classify("zenoh::net::routing::interceptor::access_control", "is authorized to").is_none());
        let acl = "zenoh::net::routing::interceptor::access_control";
        let cached = "1a2b on node-right is unauthorized to Query (egress) on swarmrig/lab/camera/left/poses";
        assert!(classify(acl, cached).is_none());
        let prefix = "1a2b on node-left is unauthorized to Put (ingress) on swarmrig/lab/camera";
        assert!(classify(acl, prefix).is_none(), "a declared prefix's cached permission");
        assert!(classify("swarmrig", "is unauthorized to").is_none());
    }
}
