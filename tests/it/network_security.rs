//! Camera nodes are the lab's own or nothing, against the real server
//! (`swarmrig run`, dry-run) with the two-camera lab's keys made by
//! `swarmrig keys`. The rogues are real zenoh 1.10 peers (the `zenoh` crate
//! the nodes use) configured as an attacker would: one over plain TCP, one
//! over TLS without a client certificate, one holding the right camera's
//! certificate that publishes as the left camera, and a node whose clock is
//! an hour ahead. None of their poses is used, the summary counts each
//! refusal, and an e-stop posted while the clock-skewed node publishes
//! stops every robot within one tick.

use crate::camera_nodes::{bin, interrupt, node, one_at_a_time, setup, unix_ms};
use crate::live_view::post;

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use swarmrig::nodes::msg::{HealthMsg, PoseMsg, PosesMsg};
use swarmrig::nodes::{unix_ns_now, zenoh_config, Role};
use zenoh::Wait;

/// The server of `config`: its stdout (dry-run lines, then the JSON
/// summary) and stderr (log) line by line.
struct Server {
    child: Child,
    /// Each stdout line with when it arrived.
    out: mpsc::Receiver<(Instant, String)>,
    err: mpsc::Receiver<(Instant, String)>,
}

impl Server {
    fn start(config: &Path, extra: &[&str]) -> Self {
        let mut child = bin()
            .args(["run", "--config"])
            .arg(config)
            .args(["--dry-run", "--force", "--format", "json"])
            .args(extra)
            .env("RUST_LOG", "info,zenoh=warn")
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let lines = |r: Box<dyn std::io::Read + Send>| {
            let (tx, rx) = mpsc::channel();
            std::thread::spawn(move || {
                // Dry-run commands are JSON lines (`--format json`): read as text lines.
                for l in BufReader::new(r).lines().map_while(Result::ok) {
                    let _ = tx.send((Instant::now(), crate::common::as_text(&l)));
                }
            });
            rx
        };
        let out = lines(Box::new(child.stdout.take().unwrap()));
        let err = lines(Box::new(child.stderr.take().unwrap()));
        Self { child, out, err }
    }

    /// Wait for a log line containing `what`; the line.
    fn log_line(&self, what: &str) -> String {
        let until = Instant::now() + Duration::from_secs(30);
        loop {
            let (_, line) = self
                .err
                .recv_timeout(until.saturating_duration_since(Instant::now()))
                .unwrap_or_else(|_| panic!("the server never logged `{what}`"));
            if line.contains(what) {
                return line;
            }
        }
    }

    /// Interrupt it; its stdout lines, the last being the summary.
    fn finish(self) -> (Vec<String>, serde_json::Value) {
        let (timed, summary) = self.finish_timed();
        (timed.into_iter().map(|(_, l)| l).collect(), summary)
    }

    /// [`Server::finish`], with when each line arrived.
    fn finish_timed(mut self) -> (Vec<(Instant, String)>, serde_json::Value) {
        interrupt(&self.child);
        let status = self.child.wait().unwrap();
        let err: Vec<String> = self.err.try_iter().map(|(_, l)| l).collect();
        assert!(status.success(), "{}", err.join("\n"));
        let lines: Vec<(Instant, String)> = self.out.iter().collect();
        let summary = serde_json::from_str(&lines.last().expect("a summary").1).expect("JSON summary");
        (lines, summary)
    }
}

/// Twelve plausible poses as camera `camera` would publish them.
fn poses(camera: &str, frame: u64, capture_ns: u64, sent_ns: u64) -> Vec<u8> {
    let msg = PosesMsg {
        camera: camera.into(),
        frame,
        capture_ns,
        sent_ns,
        poses: (0..12)
            .map(|i| PoseMsg {
                tag: i,
                robot: format!("epuck-{:02}", i + 1),
                x: 0.2 + 0.1 * i as f64,
                y: 0.6,
                theta: 0.0,
                decision_margin: 80.0,
                side: 0.03,
                edge: 0.2,
            })
            .collect(),
    };
    serde_json::to_vec(&msg).unwrap()
}

fn health(camera: &str, frames: u64, sent_ns: u64) -> Vec<u8> {
    let msg = HealthMsg {
        camera: camera.into(),
        frames,
        dropped: 0,
        fps: 12.0,
        last_capture_ns: None,
        sent_ns,
    };
    serde_json::to_vec(&msg).unwrap()
}

/// A zenoh peer that connects to `endpoint` as an attacker configures it:
/// trusting `tls_ca` if given, presenting `cert` (certificate, key) if given.
fn rogue(endpoint: &str, tls_ca: Option<&Path>, cert: Option<(&Path, &Path)>) -> Option<zenoh::Session> {
    let mut c = zenoh::Config::default();
    let set = |c: &mut zenoh::Config, k: &str, v: String| c.insert_json5(k, &v).unwrap();
    set(&mut c, "mode", "\"peer\"".into());
    set(&mut c, "connect/endpoints", serde_json::to_string(&[endpoint]).unwrap());
    set(&mut c, "listen/endpoints", "[]".into());
    set(&mut c, "scouting/multicast/enabled", "false".into());
    if let Some(ca) = tls_ca {
        set(
            &mut c,
            "transport/link/tls/root_ca_certificate",
            serde_json::to_string(ca).unwrap(),
        );
    }
    if let Some((cert, key)) = cert {
        set(&mut c, "transport/link/tls/enable_mtls", "true".into());
        set(
            &mut c,
            "transport/link/tls/connect_certificate",
            serde_json::to_string(cert).unwrap(),
        );
        set(
            &mut c,
            "transport/link/tls/connect_private_key",
            serde_json::to_string(key).unwrap(),
        );
    }
    // The server refuses the connection: opening may fail, or succeed with
    // no peer; either way nothing gets through.
    zenoh::open(c).wait().ok()
}

/// Publish `count` messages on `key`, 50 ms apart, once zenoh says a
/// subscriber (the server's) matches the key, so that each one is sent.
fn flood(session: &zenoh::Session, key: &str, count: u64, body: impl Fn(u64) -> Vec<u8>) {
    let publisher = session.declare_publisher(key.to_string()).wait().unwrap();
    let until = Instant::now() + Duration::from_secs(10);
    while !publisher.matching_status().wait().unwrap().matching() && Instant::now() < until {
        std::thread::sleep(Duration::from_millis(20));
    }
    for i in 0..count {
        publisher.put(body(i)).wait().unwrap();
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn settings(config: &Path) -> swarmrig::config::Settings {
    swarmrig::config::load(config, &Default::default()).unwrap()
}

#[test]
fn peers_without_the_labs_credentials_or_with_another_cameras_move_no_robot() {
    let _serial = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let config = setup(dir.path(), true);
    let s = settings(&config);
    let endpoint = s.network.endpoint.clone();
    let tcp = endpoint.replace("tls/", "tcp/");
    let server = Server::start(&config, &[]);
    server.log_line("listening for camera nodes");
    let now = unix_ns_now;
    let lab_key = |camera: &str, what: &str| format!("{}/{what}", s.camera_key(camera));

    // No credentials: plain TCP, and TLS without a client certificate.
    let ca = s.network.keys.as_ref().unwrap().join("ca.pem");
    for session in [rogue(&tcp, None, None), rogue(&endpoint, Some(&ca), None)]
        .into_iter()
        .flatten()
    {
        flood(&session, &lab_key("left", "poses"), 5, |i| {
            poses("left", i, now(), now())
        });
        let _ = session.close().wait();
    }
    // A lab certificate that is no camera's (the server's own): connected,
    // but everything it sends is denied.
    let keys = s.network.keys.clone().unwrap();
    let (cert, key) = (keys.join("server.pem"), keys.join("server.key"));
    if let Some(stranger) = rogue(&endpoint, Some(&ca), Some((&cert, &key))) {
        std::thread::sleep(Duration::from_millis(300));
        for i in 0..5 {
            stranger
                .put(lab_key("left", "poses"), poses("left", i, now(), now()))
                .wait()
                .unwrap();
        }
        let _ = stranger.close().wait();
    }
    // The right camera's credentials: publishing on the left camera's keys
    // (access control drops it), and on its own keys as the left camera.
    let right_role = Role::Node { camera: "right".into() };
    let right = zenoh::open(zenoh_config(&s.network, &right_role).unwrap())
        .wait()
        .unwrap();
    flood(&right, &lab_key("left", "poses"), 10, |i| {
        poses("left", i, now(), now())
    });
    flood(&right, &lab_key("left", "health"), 5, |i| health("left", i, now()));
    flood(&right, &lab_key("right", "poses"), 5, |i| {
        poses("left", i, now(), now())
    });
    let _ = right.close().wait();

    let (lines, summary) = server.finish();
    let refused = &summary["refused"];
    eprintln!("refused: {refused}");
    assert!(refused["tls-refused"].as_u64().unwrap_or(0) >= 2, "{summary}");
    // Every put on the left camera's keys (10 poses, 5 health), each denied.
    assert_eq!(refused["acl-denied"], 15, "{summary}");
    assert_eq!(refused["acl-stranger"], 1, "{summary}");
    assert_eq!(refused["camera-key-mismatch"], 5, "{summary}");
    // Nothing they sent was used: no frame, no robot driven.
    assert_eq!(summary["frames"], 0, "{summary}");
    assert!(!lines.iter().any(|l| l.contains(" v=")), "a robot was driven");
    for camera in summary["cameras"].as_array().unwrap() {
        assert_eq!(camera["up"], false, "{camera}");
    }
}

#[test]
fn a_node_an_hour_ahead_is_refused_and_an_e_stop_stops_every_robot_within_a_tick() {
    let _serial = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let config = setup(dir.path(), true);
    let s = settings(&config);
    let start_at = unix_ms() + 4000;
    let server = Server::start(&config, &["--start-at", &start_at.to_string()]);
    let view = server.log_line("live view at");
    let url = view.split("live view at ").nth(1).unwrap().trim().to_string();
    let mut left = node(&config, "left", start_at);
    // The right node's clock is an hour ahead: its capture and send times both.
    let hour = 3_600_000_000_000u64;
    let right_role = Role::Node { camera: "right".into() };
    let right = zenoh::open(zenoh_config(&s.network, &right_role).unwrap())
        .wait()
        .unwrap();
    let key = s.camera_key("right");
    let skewed = std::thread::spawn(move || {
        let end = Instant::now() + Duration::from_secs(7);
        let mut frame = 0;
        while Instant::now() < end {
            let t = unix_ns_now() + hour;
            right
                .put(format!("{key}/poses"), poses("right", frame, t, t))
                .wait()
                .unwrap();
            right
                .put(format!("{key}/health"), health("right", frame, t))
                .wait()
                .unwrap();
            frame += 1;
            std::thread::sleep(Duration::from_millis(83));
        }
        let _ = right.close().wait();
    });
    // 2 s into the footage the left camera's robots are driving: e-stop.
    std::thread::sleep(Duration::from_millis((start_at + 2000).saturating_sub(unix_ms())));
    let posted = Instant::now();
    let (code, body) = post(&url, "/api/control", r#"{"op":"estop"}"#);
    assert_eq!(code, 200, "{body}");
    skewed.join().unwrap();
    let status = left.wait().unwrap();
    assert!(status.success());
    let (timed, summary) = server.finish_timed();
    // The stops reach the robots as the e-stop arrives, not held up behind
    // the feed: a frozen loop would take the hour the node is ahead. (The
    // bound is generous: it includes this test's own reading of the pipe.)
    let first_stop = timed
        .iter()
        .position(|(_, l)| l.contains("reason=e-stop"))
        .expect("an e-stop");
    let delay = timed[first_stop].0.saturating_duration_since(posted);
    assert!(delay < Duration::from_secs(1), "the e-stop took {delay:?}");
    let lines: Vec<String> = timed.into_iter().map(|(_, l)| l).collect();

    let refused = &summary["refused"];
    eprintln!("refused: {refused}");
    let skew = refused["clock-offset"].as_u64().unwrap_or(0) + refused["capture-in-future"].as_u64().unwrap_or(0);
    assert!(skew >= 20, "the skewed node's frames are refused: {summary}");
    assert!(
        refused.get("acl-denied").is_none(),
        "the nodes' own messages pass: {summary}"
    );
    let right_summary = summary["cameras"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["name"] == "right")
        .unwrap()
        .clone();
    assert_eq!(right_summary["up"], false, "{right_summary}");
    assert!(
        right_summary["clock_offset_ms"].as_f64().unwrap() < -3.0e6,
        "{right_summary}"
    );

    // The e-stop: one stop line per robot at once, and no robot driven after.
    let robot_lines: Vec<&String> = lines.iter().filter(|l| l.contains("robot=")).collect();
    let first = robot_lines
        .iter()
        .position(|l| l.contains("reason=e-stop"))
        .expect("an e-stop in the dry-run output");
    assert!(
        robot_lines[..first].iter().any(|l| l.contains(" v=")),
        "robots drove before"
    );
    let t_of = |l: &str| -> f64 {
        l.split_whitespace()
            .find_map(|w| w.strip_prefix("t="))
            .unwrap()
            .parse()
            .unwrap()
    };
    let last_drive = robot_lines[..first].iter().rev().find(|l| l.contains(" v=")).unwrap();
    let stops = &robot_lines[first..first + 12];
    assert!(stops.iter().all(|l| l.contains("reason=e-stop")), "{stops:?}");
    let period = 1.0 / s.controller.rate_hz;
    assert!(
        t_of(stops[11]) - t_of(last_drive) <= period + 1e-6,
        "within one tick: {stops:?}"
    );
    assert!(
        !robot_lines[first..].iter().any(|l| l.contains(" v=")),
        "drove after the e-stop"
    );
}
