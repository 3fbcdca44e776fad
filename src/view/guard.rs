//! Who may talk to the live view. Every request passes [`Guard::check`]
//! before a handler sees it:
//!
//! - **Host**: the `Host` header must name the served address (for a
//!   loopback bind `127.0.0.1`, `localhost` or `[::1]` with the port), so a
//!   DNS-rebinding page, whose requests carry its own host name, is refused.
//! - **Origin**: a browser request from a page (every WebSocket, every
//!   cross-site `fetch`) carries `Origin`; it must be the view's own
//!   `http://<host>`. Requests without one (curl, scripts) pass this check.
//! - **Token**: with a token (required for a non-loopback bind), `/ws` and
//!   `/api/*` need it as `?token=…` or `Authorization: Bearer …`; the page
//!   itself is static and carries none.
//! - **Connections**: at most `max_connections` WebSockets at once.
//!
//! A refused request gets 403 (503 for the connection limit) and is counted
//! in the session's [`Refusals`], logged once per reason and peer.

use std::net::{IpAddr, SocketAddr};
use std::sync::Arc;

use axum::http::{header, HeaderMap, StatusCode, Uri};
use tokio::sync::{OwnedSemaphorePermit, Semaphore};

use crate::refusals::Refusals;

/// The access rules of one live view.
#[derive(Debug, Clone)]
pub struct Guard {
    /// `host:port` values the `Host` header may take, lower case.
    hosts: Vec<String>,
    /// The `host:port` the page's URL names.
    page_host: String,
    token: Option<String>,
    connections: Arc<Semaphore>,
    max_connections: usize,
    refusals: Refusals,
}

/// Why a request was refused: the reason counted, and the status sent.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Refused {
    /// The reason, as counted (`view-host`, `view-origin`, `view-token`, `view-connections`).
    pub reason: &'static str,
    /// The HTTP status sent.
    pub status: StatusCode,
}

impl Guard {
    /// The rules for a view served at `addr` (the bound address, its real
    /// port): with `token` when one is set, `extra_hosts` as further names
    /// the machine is reached by, and at most `max_connections` WebSockets.
    pub fn new(
        addr: SocketAddr,
        token: Option<String>,
        extra_hosts: &[String],
        max_connections: usize,
        refusals: Refusals,
    ) -> Self {
        let port = addr.port();
        let mut names: Vec<String> = Vec::new();
        let ip = addr.ip();
        if ip.is_loopback() || ip.is_unspecified() {
            names.extend(["127.0.0.1", "localhost", "[::1]"].map(String::from));
        }
        let mut page = host_of(ip);
        if ip.is_unspecified() {
            // Every address of the machine, and its name (what people type).
            if let Ok(addrs) = nix::ifaddrs::getifaddrs() {
                for a in addrs {
                    let Some(sa) = a.address else { continue };
                    if let Some(v4) = sa.as_sockaddr_in() {
                        names.push(host_of(IpAddr::V4(v4.ip())));
                    } else if let Some(v6) = sa.as_sockaddr_in6() {
                        names.push(host_of(IpAddr::V6(v6.ip())));
                    }
                }
            }
            let hostname = nix::unistd::gethostname().ok().and_then(|h| h.into_string().ok());
            if let Some(h) = hostname.filter(|h| !h.is_empty()) {
                names.push(format!("{h}.local"));
                names.push(h.clone());
                page = h;
            } else {
                page = "127.0.0.1".into();
            }
        } else {
            names.push(page.clone());
        }
        names.extend(extra_hosts.iter().cloned());
        let hosts = names
            .into_iter()
            .map(|n| format!("{}:{port}", n.to_ascii_lowercase()))
            .collect();
        Self {
            hosts,
            page_host: format!("{page}:{port}"),
            token,
            connections: Arc::new(Semaphore::new(max_connections)),
            max_connections,
            refusals,
        }
    }

    /// The address to give people: the page URL, with the token when there is one.
    pub fn page_url(&self) -> String {
        let host = &self.page_host;
        match &self.token {
            Some(t) => format!("http://{host}/?token={t}"),
            None => format!("http://{host}/"),
        }
    }

    /// Check one request from `peer`; refusals are counted and logged once.
    pub fn check(&self, peer: SocketAddr, uri: &Uri, headers: &HeaderMap) -> Result<(), Refused> {
        let refuse = |reason: &'static str, status: StatusCode, detail: String| {
            self.refusals.refuse(reason, &peer.ip().to_string(), &detail);
            Err(Refused { reason, status })
        };
        let host = headers
            .get(header::HOST)
            .and_then(|h| h.to_str().ok())
            .map(str::to_ascii_lowercase);
        let Some(host) = host.filter(|h| self.hosts.contains(h)) else {
            let got = headers
                .get(header::HOST)
                .map(|h| String::from_utf8_lossy(h.as_bytes()).into_owned());
            return refuse(
                "view-host",
                StatusCode::FORBIDDEN,
                format!("Host {got:?} is not the live view's address"),
            );
        };
        if let Some(origin) = headers.get(header::ORIGIN) {
            let ok = origin
                .to_str()
                .is_ok_and(|o| o.eq_ignore_ascii_case(&format!("http://{host}")));
            if !ok {
                return refuse(
                    "view-origin",
                    StatusCode::FORBIDDEN,
                    format!(
                        "Origin {:?} is not the live view's page",
                        String::from_utf8_lossy(origin.as_bytes())
                    ),
                );
            }
        }
        let protected = uri.path() == "/ws" || uri.path().starts_with("/api/");
        if let (Some(token), true) = (&self.token, protected) {
            if !presented(uri, headers).is_some_and(|t| same(t.as_bytes(), token.as_bytes())) {
                return refuse(
                    "view-token",
                    StatusCode::FORBIDDEN,
                    format!("{} without the session's token", uri.path()),
                );
            }
        }
        Ok(())
    }

    /// Count a control message that was refused (not parsed, or not
    /// applicable), from `peer`.
    pub fn refuse_control(&self, peer: SocketAddr, detail: &str) {
        self.refusals
            .refuse("view-control-invalid", &peer.ip().to_string(), &detail);
    }

    /// Until every WebSocket has ended (each gives its slot back).
    pub async fn drained(&self) {
        let all = u32::try_from(self.max_connections).unwrap_or(u32::MAX);
        let _ = self.connections.acquire_many(all).await;
    }

    /// A WebSocket slot, if one is free; otherwise counted as refused.
    pub fn connection(&self, peer: SocketAddr) -> Result<OwnedSemaphorePermit, Refused> {
        self.connections.clone().try_acquire_owned().map_err(|_| {
            self.refusals.refuse(
                "view-connections",
                &peer.ip().to_string(),
                &"too many live-view connections",
            );
            Refused {
                reason: "view-connections",
                status: StatusCode::SERVICE_UNAVAILABLE,
            }
        })
    }
}

/// An IP as it appears in a `Host` header.
fn host_of(ip: IpAddr) -> String {
    match ip {
        IpAddr::V4(v4) => v4.to_string(),
        IpAddr::V6(v6) => format!("[{v6}]"),
    }
}

/// The token a request presents: `?token=` or `Authorization: Bearer`.
fn presented<'a>(uri: &'a Uri, headers: &'a HeaderMap) -> Option<&'a str> {
    let from_query = uri
        .query()
        .and_then(|q| q.split('&').find_map(|kv| kv.strip_prefix("token=")));
    from_query.or_else(|| {
        headers
            .get(header::AUTHORIZATION)
            .and_then(|h| h.to_str().ok())
            .and_then(|h| h.split_once(' '))
            .filter(|(scheme, _)| scheme.eq_ignore_ascii_case("bearer"))
            .map(|(_, token)| token.trim())
    })
}

/// Equality in time independent of where the first difference is.
fn same(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// A new random session token: 128 bits, hex.
pub fn new_token() -> String {
    use rand::RngCore;
    let mut bytes = [0u8; 16];
    rand::rng().fill_bytes(&mut bytes);
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn headers(pairs: &[(&'static str, &str)]) -> HeaderMap {
        let mut h = HeaderMap::new();
        for (k, v) in pairs {
            h.insert(*k, v.parse().unwrap());
        }
        h
    }

    fn peer() -> SocketAddr {
        "127.0.0.1:5000".parse().unwrap()
    }

    #[test]
    fn host_and_origin_must_be_the_views_own() {
        let r = Refusals::new();
        let g = Guard::new("127.0.0.1:8765".parse().unwrap(), None, &[], 4, r.clone());
        let ws: Uri = "/ws".parse().unwrap();
        assert!(g.check(peer(), &ws, &headers(&[("host", "127.0.0.1:8765")])).is_ok());
        assert!(g
            .check(
                peer(),
                &ws,
                &headers(&[("host", "localhost:8765"), ("origin", "http://localhost:8765")])
            )
            .is_ok());
        let rebind = g.check(peer(), &ws, &headers(&[("host", "evil.example:8765")]));
        assert_eq!(rebind.unwrap_err().reason, "view-host");
        let foreign = g.check(
            peer(),
            &ws,
            &headers(&[("host", "127.0.0.1:8765"), ("origin", "http://evil.example")]),
        );
        assert_eq!(foreign.unwrap_err().status, StatusCode::FORBIDDEN);
        let null = g.check(peer(), &ws, &headers(&[("host", "127.0.0.1:8765"), ("origin", "null")]));
        assert_eq!(null.unwrap_err().reason, "view-origin");
        assert!(g.check(peer(), &ws, &HeaderMap::new()).is_err(), "no Host");
        assert_eq!(r.count("view-host"), 2);
        assert_eq!(r.count("view-origin"), 2);
    }

    #[test]
    fn with_a_token_the_data_routes_need_it() {
        let g = Guard::new(
            "10.0.0.5:8765".parse().unwrap(),
            Some("abc123".into()),
            &[],
            4,
            Refusals::new(),
        );
        let h = headers(&[("host", "10.0.0.5:8765")]);
        assert!(g.check(peer(), &"/".parse().unwrap(), &h).is_ok(), "the page is static");
        assert!(g.check(peer(), &"/ws".parse().unwrap(), &h).is_err());
        assert!(g.check(peer(), &"/ws?token=abc12".parse().unwrap(), &h).is_err());
        assert!(g.check(peer(), &"/ws?token=abc123".parse().unwrap(), &h).is_ok());
        let bearer = headers(&[("host", "10.0.0.5:8765"), ("authorization", "bearer abc123")]);
        assert!(g.check(peer(), &"/api/control".parse().unwrap(), &bearer).is_ok());
        assert_eq!(g.page_url(), "http://10.0.0.5:8765/?token=abc123");
        assert!(g
            .check(peer(), &"/ws".parse().unwrap(), &headers(&[("host", "127.0.0.1:8765")]))
            .is_err());
    }

    #[test]
    fn connections_are_limited() {
        let r = Refusals::new();
        let g = Guard::new("127.0.0.1:1".parse().unwrap(), None, &[], 2, r.clone());
        let a = g.connection(peer()).unwrap();
        let _b = g.connection(peer()).unwrap();
        assert_eq!(
            g.connection(peer()).unwrap_err().status,
            StatusCode::SERVICE_UNAVAILABLE
        );
        drop(a);
        assert!(g.connection(peer()).is_ok());
        assert_eq!(r.count("view-connections"), 1);
    }

    #[test]
    fn tokens_are_random_and_long() {
        let (a, b) = (new_token(), new_token());
        assert_eq!(a.len(), 32);
        assert_ne!(a, b);
    }
}
