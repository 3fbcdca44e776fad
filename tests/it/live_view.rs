//! The live view end to end: the real binary replays the default fixture
//! (dry-run) and serves its page; headless Chromium (Debian's `chromium`,
//! installed by `scripts/setup`) loads it and is driven over the DevTools
//! protocol with real mouse events. Checks: all 12 robots drawn and listed,
//! a click on the arena moves the chosen team's goal, and the e-stop button
//! puts stop commands for every robot in the dry-run output.
//!
//! `SWARMRIG_SCREENSHOT=docs/img/live-view.png cargo test --test it live_view::`
//! also saves a screenshot of the page.

use crate::common;

use std::io::{BufRead, BufReader, Read};
use std::net::TcpStream;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use serde_json::{json, Value};
use tungstenite::{Message, WebSocket};

/// A DevTools connection to one page of a browser.
struct Cdp {
    ws: WebSocket<TcpStream>,
    next_id: u64,
    session: Option<String>,
}

impl Cdp {
    fn connect(url: &str) -> Self {
        let host = url.trim_start_matches("ws://").split('/').next().unwrap().to_string();
        let stream = TcpStream::connect(&host).expect("connect to DevTools");
        stream.set_read_timeout(Some(Duration::from_secs(20))).unwrap();
        let (ws, _) = tungstenite::client(url, stream).expect("DevTools handshake");
        Self {
            ws,
            next_id: 0,
            session: None,
        }
    }

    /// Send a command and wait for its result (events in between are skipped).
    fn call(&mut self, method: &str, params: Value) -> Value {
        self.next_id += 1;
        let id = self.next_id;
        let mut msg = json!({ "id": id, "method": method, "params": params });
        if let Some(s) = &self.session {
            msg["sessionId"] = json!(s);
        }
        self.ws.send(Message::text(msg.to_string())).expect("send to DevTools");
        loop {
            let reply = self.ws.read().expect("read from DevTools");
            let Message::Text(text) = reply else { continue };
            let v: Value = serde_json::from_str(text.as_str()).unwrap();
            if v["id"] == id {
                assert!(v.get("error").is_none(), "{method}: {v}");
                return v["result"].clone();
            }
        }
    }

    /// Evaluate a JavaScript expression in the page and return its value.
    fn eval(&mut self, expr: &str) -> Value {
        let r = self.call(
            "Runtime.evaluate",
            json!({ "expression": expr, "returnByValue": true, "awaitPromise": true }),
        );
        assert!(r.get("exceptionDetails").is_none(), "{expr}: {r}");
        r["result"]["value"].clone()
    }

    /// Poll `expr` until `ok` holds of its value, at most `within`.
    fn wait_for(&mut self, expr: &str, within: Duration, ok: impl Fn(&Value) -> bool) -> Value {
        let until = Instant::now() + within;
        loop {
            let v = self.eval(expr);
            if ok(&v) {
                return v;
            }
            assert!(Instant::now() < until, "timed out waiting for `{expr}`; last value {v}");
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    /// A left click at client coordinates, as a user's mouse makes it.
    fn click(&mut self, x: f64, y: f64) {
        for kind in ["mouseMoved", "mousePressed", "mouseReleased"] {
            self.call(
                "Input.dispatchMouseEvent",
                json!({ "type": kind, "x": x, "y": y, "button": "left", "clickCount": 1 }),
            );
        }
    }
}

/// Headless Chromium with DevTools on a free port; killed on drop.
struct Browser {
    child: Child,
    _profile: tempfile::TempDir,
    devtools: String,
}

impl Browser {
    fn start() -> Self {
        let profile = tempfile::tempdir().unwrap();
        let mut child = Command::new("chromium")
            .args([
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--no-first-run",
                "--window-size=1400,1000",
                "--remote-debugging-port=0",
                "about:blank",
            ])
            .arg(format!("--user-data-dir={}", profile.path().display()))
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("start chromium (Debian package `chromium`; scripts/setup installs it)");
        let err = child.stderr.take().unwrap();
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(err).lines().map_while(Result::ok) {
                if let Some(at) = line.find("ws://") {
                    let _ = tx.send(line[at..].trim().to_string());
                }
            }
        });
        let devtools = rx
            .recv_timeout(Duration::from_secs(30))
            .expect("chromium printed no DevTools address");
        Self {
            child,
            _profile: profile,
            devtools,
        }
    }

    /// Open `url` in a new tab and attach to it.
    fn open(&self, url: &str) -> Cdp {
        let mut cdp = Cdp::connect(&self.devtools);
        let target = cdp.call("Target.createTarget", json!({ "url": url }));
        let attached = cdp.call(
            "Target.attachToTarget",
            json!({ "targetId": target["targetId"], "flatten": true }),
        );
        cdp.session = Some(attached["sessionId"].as_str().unwrap().to_string());
        cdp
    }
}

impl Drop for Browser {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A replay's stdout, line by line.
pub(crate) struct Lines(mpsc::Receiver<String>);

impl Lines {
    /// Read until a line satisfies `pred` (within `within`); every line read.
    pub(crate) fn until(&self, within: Duration, pred: impl Fn(&str) -> bool) -> Vec<String> {
        let until = Instant::now() + within;
        let mut seen = Vec::new();
        loop {
            let left = until.saturating_duration_since(Instant::now());
            match self.0.recv_timeout(left) {
                Ok(line) => {
                    let done = pred(&line);
                    seen.push(line);
                    if done {
                        return seen;
                    }
                }
                Err(e) => panic!(
                    "no such line ({e:?}); last lines: {:?}",
                    &seen[seen.len().saturating_sub(5)..]
                ),
            }
        }
    }

    /// Every line left, once the process has ended.
    pub(crate) fn rest(&self) -> Vec<String> {
        self.0.iter().collect()
    }
}

/// A slow dry-run replay of the default fixture with its live view on a
/// free port: the child, the page's address, and its stdout.
fn start_replay() -> (Child, String, Lines) {
    start_session(common::demo_replay("fixtures/default", "0.1"))
}

/// Start `cmd` (a session with its live view on): the child, the page's
/// address as printed, and its stdout.
pub(crate) fn start_session(mut cmd: Command) -> (Child, String, Lines) {
    let mut child = cmd
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start swarmrig");
    let err = BufReader::new(child.stderr.take().unwrap());
    let (url_tx, url_rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in err.lines().map_while(Result::ok) {
            if let Some(url) = line.strip_prefix("live view at ") {
                let _ = url_tx.send(url.trim().to_string());
            }
        }
    });
    let out = BufReader::new(child.stdout.take().unwrap());
    let (out_tx, out_rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in out.lines().map_while(Result::ok) {
            if out_tx.send(line).is_err() {
                return;
            }
        }
    });
    let url = url_rx
        .recv_timeout(Duration::from_secs(30))
        .expect("swarmrig printed no live view address");
    (child, url, Lines(out_rx))
}

#[test]
fn the_page_shows_every_robot_moves_goals_and_e_stops_the_robots() {
    let (mut replay, url, stdout) = start_replay();
    let browser = Browser::start();
    let mut page = browser.open(&url);
    let within = Duration::from_secs(20);

    // All twelve robots: drawn on the arena and listed with their links.
    page.wait_for("window.swarmrig && window.swarmrig.drawn", within, |v| v == 12);
    let rows = page.eval("document.querySelectorAll('#robots tbody tr').length");
    assert_eq!(rows, 12);
    let canvas = page.eval("document.getElementById('arena').dataset.robotsDrawn");
    assert_eq!(canvas, "12");
    let link = page.eval("document.querySelector('#robots tbody tr .link').textContent");
    assert_eq!(link, "dry-run");
    // The stream runs at the configured 25 Hz (20 Hz at least).
    let rate = page.wait_for("window.swarmrig.rateHz", within, |v| v.as_f64().unwrap_or(0.0) >= 20.0);
    assert!(rate.as_f64().unwrap() <= 40.0, "{rate}");

    // A click on the arena moves team B's goal to the point clicked.
    page.eval("document.querySelector('input[name=goal-team][value=\"1\"]').click()");
    let (gx, gy) = (0.9, 0.35);
    let at = page.eval(&format!("window.swarmrig.floorToClient({gx}, {gy})"));
    page.click(at["x"].as_f64().unwrap(), at["y"].as_f64().unwrap());
    let goal = page.wait_for("window.swarmrig.state.goals[1]", within, |g| {
        (g[0].as_f64().unwrap() - gx).abs() < 0.01 && (g[1].as_f64().unwrap() - gy).abs() < 0.01
    });
    let shown = page.eval("document.getElementById('goal-1').textContent");
    let expect = format!(
        "B: ({:.3}, {:.3}) m",
        goal[0].as_f64().unwrap(),
        goal[1].as_f64().unwrap()
    );
    assert_eq!(shown.as_str().unwrap().trim(), expect);
    // Team A's goal did not move.
    let a = page.eval("window.swarmrig.state.goals[0]");
    assert_eq!(a, json!([1.6, 0.6]));

    if let Ok(path) = std::env::var("SWARMRIG_SCREENSHOT") {
        let shot = page.call("Page.captureScreenshot", json!({ "format": "png" }));
        let png = common::base64_decode(shot["data"].as_str().unwrap());
        std::fs::write(common::path(&path), png).unwrap();
    }

    // The e-stop button, clicked like a user: the page shows it engaged and
    // every robot is sent stop.
    let b = page.eval(
        "(() => { const r = document.getElementById('estop').getBoundingClientRect(); \
         return { x: r.x + r.width / 2, y: r.y + r.height / 2 }; })()",
    );
    page.click(b["x"].as_f64().unwrap(), b["y"].as_f64().unwrap());
    page.wait_for("window.swarmrig.state.estop", within, |v| v == true);
    page.wait_for("document.getElementById('status').textContent", within, |v| {
        v == "E-STOP"
    });
    let stopped = page.wait_for(
        "window.swarmrig.state.robots.filter(r => r.stopped === 'e-stop').length",
        within,
        |v| v == 12,
    );
    assert_eq!(stopped, 12);

    // SIGINT ends the replay; its dry-run output holds the e-stops.
    // SAFETY: kill(2) on our own child's pid.
    assert_eq!(unsafe { libc::kill(replay.id() as i32, libc::SIGINT) }, 0);
    let status = replay.wait().unwrap();
    assert_eq!(status.code(), Some(0));
    let all = stdout.rest();
    let lines: Vec<&str> = all
        .iter()
        .map(String::as_str)
        .filter(|l| l.contains("robot="))
        .collect();
    let first = lines
        .iter()
        .position(|l| l.contains("reason=e-stop"))
        .expect("an e-stop in the dry-run output");
    let robots: std::collections::BTreeSet<&str> = lines[first..first + 12]
        .iter()
        .map(|l| l.split("robot=").nth(1).unwrap().split_whitespace().next().unwrap())
        .collect();
    assert_eq!(robots.len(), 12, "{:?}", &lines[first..first + 12]);
    assert!(lines[first..first + 12].iter().all(|l| l.contains("reason=e-stop")));
    // Held: no robot drives again before the session ends.
    assert!(
        !lines[first..].iter().any(|l| l.contains(" v=")),
        "drove after the e-stop"
    );
}

/// `POST path` with a JSON body to `url` (`http://host:port/`): status code and body.
pub(crate) fn post(url: &str, path: &str, body: &str) -> (u16, String) {
    use std::io::Write;
    let host = url.trim_start_matches("http://").trim_end_matches('/');
    let mut s = TcpStream::connect(host).unwrap();
    write!(
        s,
        "POST {path} HTTP/1.1\r\nHost: {host}\r\nContent-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    )
    .unwrap();
    let mut reply = String::new();
    s.read_to_string(&mut reply).unwrap();
    let code = reply.split_whitespace().nth(1).unwrap().parse().unwrap();
    let body = reply.split("\r\n\r\n").nth(1).unwrap_or_default().to_string();
    (code, body)
}

#[test]
fn pause_holds_every_robot_and_resume_lets_them_go_again() {
    let (mut replay, url, stdout) = start_replay();
    let within = Duration::from_secs(30);
    stdout.until(within, |l| l.contains(" v="));
    assert_eq!(post(&url, "/api/control", r#"{"op":"pause"}"#).0, 200);
    // Every robot stopped at once, then held over the next ticks.
    let mut seen = stdout.until(within, |l| l.contains("reason=paused"));
    let from = seen.len() - 1;
    let count = std::cell::Cell::new(1);
    seen.extend(stdout.until(within, |l| {
        count.set(count.get() + usize::from(l.contains("reason=paused")));
        count.get() >= 36
    }));
    let held = &seen[from..];
    assert!(held[..12].iter().all(|l| l.contains("reason=paused")), "{held:?}");
    assert!(!held.iter().any(|l| l.contains(" v=")), "drove while paused: {held:?}");
    assert_eq!(post(&url, "/api/control", r#"{"op":"resume"}"#).0, 200);
    // Resumed: the robots drive again.
    stdout.until(within, |l| l.contains(" v="));
    // Refused controls say why, and change nothing.
    let (code, body) = post(&url, "/api/control", r#"{"op":"goal","team":0,"x":5,"y":0.5}"#);
    assert_eq!(code, 400);
    assert!(body.contains("outside the arena"), "{body}");
    let (code, _) = post(&url, "/api/control", r#"{"op":"fly"}"#);
    assert!(code >= 400, "{code}");
    // SAFETY: kill(2) on our own child's pid.
    assert_eq!(unsafe { libc::kill(replay.id() as i32, libc::SIGINT) }, 0);
    assert_eq!(replay.wait().unwrap().code(), Some(0));
}

#[test]
fn a_port_in_use_is_refused_before_any_robot_is_commanded() {
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = taken.local_addr().unwrap().port().to_string();
    let out = common::demo_replay("fixtures/default", "max")
        .env("SWARMRIG_VIEW_PORT", &port)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = common::stderr(&out);
    assert!(
        err.contains(&format!("127.0.0.1:{port}")) && err.contains("view.port"),
        "{err}"
    );
    assert!(!common::stdout(&out).contains("robot="), "no robot was commanded");
}
