//! Who may use the live view, against the real binary: a WebSocket opened
//! by a foreign page (its browser sends that page's `Origin`, as every
//! browser does on a WebSocket handshake, RFC 6455 §4.1) and a request whose
//! `Host` is a rebinding attacker's name are refused with 403 and counted in
//! the summary, while the view's own page connects; a bind that is not
//! loopback is refused without a token, and with one only requests carrying
//! it get in. (The page itself, in Chromium, is `live_view.rs`.)

use crate::common;
use crate::live_view::start_session;

use std::io::{Read, Write};
use std::net::TcpStream;
use std::time::Duration;

use tungstenite::client::IntoClientRequest;

/// Open `/ws` at `addr` (`host:port`) with these extra headers: the HTTP
/// status of the handshake (101 when it upgraded), and the first message.
fn websocket(addr: &str, query: &str, headers: &[(&str, &str)]) -> (u16, Option<String>) {
    let mut request = format!("ws://{addr}/ws{query}").into_client_request().unwrap();
    for (k, v) in headers {
        request.headers_mut().insert(
            tungstenite::http::HeaderName::from_bytes(k.as_bytes()).unwrap(),
            v.parse().unwrap(),
        );
    }
    let stream = TcpStream::connect(addr).unwrap();
    stream.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    match tungstenite::client(request, stream) {
        Ok((mut ws, response)) => {
            let first = ws.read().ok().map(|m| m.to_string());
            (response.status().as_u16(), first)
        }
        Err(tungstenite::HandshakeError::Failure(tungstenite::Error::Http(response))) => {
            (response.status().as_u16(), None)
        }
        Err(e) => panic!("handshake: {e}"),
    }
}

/// A raw HTTP request to `addr`: its status.
fn request(addr: &str, head: &str) -> u16 {
    let mut s = TcpStream::connect(addr).unwrap();
    write!(s, "{head}\r\nConnection: close\r\nContent-Length: 0\r\n\r\n").unwrap();
    let mut reply = String::new();
    s.read_to_string(&mut reply).unwrap();
    reply.split_whitespace().nth(1).unwrap().parse().unwrap()
}

fn addr_of(url: &str) -> String {
    url.trim_start_matches("http://").split('/').next().unwrap().to_string()
}

/// The JSON summary: the last line of stdout.
fn summary(lines: &[String]) -> serde_json::Value {
    serde_json::from_str(lines.last().expect("a summary")).expect("the summary is JSON")
}

fn interrupt(child: &std::process::Child) {
    // SAFETY: kill(2) on our own child's pid.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGINT) }, 0);
}

#[test]
fn foreign_origins_and_rebinding_hosts_are_refused_and_the_pages_own_connection_works() {
    let mut cmd = common::demo_replay("fixtures/default", "0.1");
    cmd.args(["--format", "json"]);
    let (mut replay, url, stdout) = start_session(cmd);
    let addr = addr_of(&url);
    let port = addr.rsplit(':').next().unwrap();

    // Another site's page in the operator's browser.
    let (status, _) = websocket(&addr, "", &[("Origin", "http://evil.example")]);
    assert_eq!(status, 403, "a foreign page's WebSocket");
    // DNS rebinding: the attacker's name resolves to 127.0.0.1.
    let rebound = format!("evil.example:{port}");
    let (status, _) = websocket(&addr, "", &[("Host", &rebound)]);
    assert_eq!(status, 403, "a WebSocket with a rebinding Host");
    let status = request(
        &addr,
        &format!("POST /api/control HTTP/1.1\r\nHost: {rebound}\r\nContent-Type: application/json"),
    );
    assert_eq!(status, 403, "a control request with a rebinding Host");
    let status = request(
        &addr,
        &format!("GET /api/state HTTP/1.1\r\nHost: {addr}\r\nOrigin: http://evil.example"),
    );
    assert_eq!(status, 403, "a cross-site fetch");

    // The view's own page: its Origin is the view's address.
    let own = format!("http://{addr}");
    let (status, first) = websocket(&addr, "", &[("Origin", &own)]);
    assert_eq!(status, 101);
    assert!(first.unwrap_or_default().contains("\"type\":\"scene\""));
    let status = request(&addr, &format!("GET /api/state HTTP/1.1\r\nHost: {addr}"));
    assert_eq!(status, 200, "a script on this machine");

    interrupt(&replay);
    assert_eq!(replay.wait().unwrap().code(), Some(0));
    let s = summary(&stdout.rest());
    assert_eq!(s["refused"]["view-origin"], 2, "{s}");
    assert_eq!(s["refused"]["view-host"], 2, "{s}");
}

#[test]
fn a_bind_that_is_not_loopback_needs_a_token() {
    let dir = tempfile::tempdir().unwrap();
    let demo = std::fs::read_to_string(common::path("configs/demo.toml")).unwrap();
    let root = common::root();
    let text = demo.replace("../", &format!("{}/", root.display())) + "\n[view]\nbind = \"0.0.0.0\"\n";
    let open = common::write(dir.path(), "open.toml", &text);
    for args in [
        vec!["check-config", open.to_str().unwrap()],
        vec![
            "replay",
            "--config",
            open.to_str().unwrap(),
            "--dry-run",
            "--speed",
            "max",
        ],
    ] {
        let out = common::swarmrig(&args);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let err = common::stderr(&out);
        assert!(err.contains("view.bind") && err.contains("token"), "{err}");
        assert!(!common::stdout(&out).contains("robot="), "no robot was commanded");
    }

    // With a token for the session: printed in the page's URL, required by
    // the data routes.
    let with_token = common::write(dir.path(), "token.toml", &(text + "token = \"session\"\n"));
    let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_swarmrig"));
    cmd.args(["replay", "--config"])
        .arg(&with_token)
        .args(["--dry-run", "--speed", "0.1", "--format", "json"])
        .env("RUST_LOG", "warn")
        .env("SWARMRIG_VIEW_PORT", "0");
    let (mut replay, url, stdout) = start_session(cmd);
    let token = url
        .split("?token=")
        .nth(1)
        .expect("the URL carries the token")
        .to_string();
    assert_eq!(token.len(), 32, "{url}");
    let port = addr_of(&url).rsplit(':').next().unwrap().to_string();
    let addr = format!("127.0.0.1:{port}");
    let (status, _) = websocket(&addr, "", &[]);
    assert_eq!(status, 403, "no token");
    let (status, _) = websocket(&addr, "?token=0123456789abcdef0123456789abcdef", &[]);
    assert_eq!(status, 403, "a wrong token");
    let (status, first) = websocket(&addr, &format!("?token={token}"), &[]);
    assert_eq!(status, 101);
    assert!(first.unwrap_or_default().contains("\"type\":\"scene\""));
    let bearer = format!("GET /api/state HTTP/1.1\r\nHost: {addr}\r\nAuthorization: Bearer {token}");
    assert_eq!(request(&addr, &bearer), 200);
    // The page itself is static: it loads, and takes the token from its URL.
    assert_eq!(request(&addr, &format!("GET / HTTP/1.1\r\nHost: {addr}")), 200);

    interrupt(&replay);
    assert_eq!(replay.wait().unwrap().code(), Some(0));
    let s = summary(&stdout.rest());
    assert_eq!(s["refused"]["view-token"], 2, "{s}");
}
