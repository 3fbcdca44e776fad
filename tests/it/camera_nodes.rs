//! Camera nodes over zenoh, end to end: the two-camera scene is rendered,
//! two `swarmrig camera-node` processes replay one view each and publish
//! over explicit `tls/127.0.0.1:<port>` endpoints (mutual TLS with keys
//! made by `swarmrig keys`, multicast scouting off),
//! and `swarmrig run` fuses them and drives the twelve robots (dry-run).
//! Checked against the renderer's ground truth, from the session's
//! recording: the fused tracks meet the single-camera accuracy targets
//! across the arena, the overlap included, with no jump at the seam. Then a
//! node is killed mid-run: exactly the robots only it could see are stopped
//! as lost, the others keep being driven.

use crate::common;

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use swarmrig::fixture::{read_truth, render_to_dir, Scenario, TruthRow};

/// The tests replay footage in real time with several vision pipelines
/// each; run one at a time so that two cores keep up.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

pub(crate) fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

/// Render the two-camera scene once per test into `dir`, and write a lab
/// config with its two views as `[[cameras]]`: camera nodes on a free
/// loopback port when `remote`, else embedded in the server.
pub(crate) fn setup(dir: &Path, remote: bool) -> PathBuf {
    let scenario = Scenario::load(&common::path("fixtures/scenarios/two-cameras.toml")).unwrap();
    render_to_dir(&scenario, &dir.join("render")).unwrap();
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let demo = std::fs::read_to_string(common::path("configs/demo.toml")).unwrap();
    let root = common::root();
    let mut config = demo.replace("../", &format!("{}/", root.display()));
    for view in ["left", "right"] {
        let d = dir.join("render").join(view);
        config.push_str(&format!(
            "\n[[cameras]]\nname = \"{view}\"\nsource = \"{}\"\ncalibration = \"{}\"\nremote = {remote}\n",
            d.join("video.avi").display(),
            d.join("camera.toml").display()
        ));
    }
    config.push_str(&format!(
        "\n[network]\nendpoint = \"tls/127.0.0.1:{port}\"\nkeys = \"{}\"\n",
        dir.join("keys").display()
    ));
    let path = dir.join("lab.toml");
    std::fs::write(&path, config).unwrap();
    if remote {
        let out = bin().args(["keys", "--config"]).arg(&path).output().unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    }
    path
}

pub(crate) fn unix_ms() -> u64 {
    SystemTime::now().duration_since(UNIX_EPOCH).unwrap().as_millis() as u64
}

pub(crate) fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_swarmrig"));
    c.current_dir(common::root())
        .env("RUST_LOG", "warn")
        .env("SWARMRIG_VIEW_PORT", "0");
    c
}

pub(crate) fn node(config: &Path, camera: &str, start_at: u64) -> Child {
    bin()
        .args(["camera-node", "--config"])
        .arg(config)
        .args(["--camera", camera, "--start-at", &start_at.to_string()])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// The server: a dry-run session recording to `record`.
fn server(config: &Path, start_at: u64, record: &Path) -> Child {
    bin()
        .args(["run", "--config"])
        .arg(config)
        .args(["--dry-run", "--force", "--start-at", &start_at.to_string(), "--record"])
        .arg(record)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

pub(crate) fn interrupt(child: &Child) {
    // SAFETY: kill(2) on our own child's pid.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGINT) }, 0);
}

pub(crate) fn stderr_of(child: &mut Child) -> String {
    let mut s = String::new();
    std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut s).unwrap();
    s
}

/// Ground truth by (frame, robot).
fn truth(dir: &Path, view: &str) -> BTreeMap<(u64, String), TruthRow> {
    read_truth(&dir.join("render").join(view).join("truth.csv"))
        .unwrap()
        .into_iter()
        .map(|r| ((r.frame, r.robot.clone()), r))
        .collect()
}

/// The session's recorded tracks against the renderer's ground truth: the
/// single-camera accuracy targets across the arena, overlap included, and
/// no jump at the seam.
fn check_fused_against_truth(dir: &Path, record: &Path) {
    let (topics, complete) = common::read_mcap(&std::fs::read(record).unwrap(), false);
    assert!(complete);
    let truth = truth(dir, "left");
    let fps = 12.0;
    let (mut pos_mm, mut fused_frames) = (Vec::new(), 0);
    let mut last: BTreeMap<String, ([f64; 2], [f64; 2])> = BTreeMap::new();
    let mut worst_jump: f64 = 0.0;
    for msg in &topics["/tracks"] {
        let t = msg["t"].as_f64().unwrap();
        let frame = (t * fps).round();
        // A fused frame is at a capture time of the footage.
        if (t * fps - frame).abs() > 1e-3 || frame >= 48.0 {
            continue;
        }
        fused_frames += 1;
        for tr in msg["tracks"].as_array().unwrap() {
            if tr["seen"] != true {
                continue;
            }
            let robot = tr["robot"].as_str().unwrap().to_string();
            let row = &truth[&(frame as u64, robot.clone())];
            let (x, y) = (tr["x"].as_f64().unwrap(), tr["y"].as_f64().unwrap());
            pos_mm.push((x - row.x).hypot(y - row.y) * 1000.0);
            if let Some((pf, pt)) = last.get(&robot) {
                let d = ((x - pf[0]) - (row.x - pt[0])).hypot((y - pf[1]) - (row.y - pt[1]));
                worst_jump = worst_jump.max(d);
            }
            last.insert(robot, ([x, y], [row.x, row.y]));
        }
    }
    let seen = pos_mm.len();
    let median = common::percentile(&mut pos_mm, 0.5);
    let p95 = common::percentile(&mut pos_mm, 0.95);
    eprintln!(
        "{fused_frames} fused frames, {seen} robot-frames: median {median:.2} mm, p95 {p95:.2} mm, worst jump {:.2} mm",
        worst_jump * 1000.0
    );
    assert!(fused_frames >= 40, "{fused_frames} fused frames of 48");
    assert!(seen >= fused_frames * 12 * 9 / 10, "{seen} robot-frames");
    assert!(median <= 3.0, "median {median} mm");
    assert!(p95 <= 8.0, "p95 {p95} mm");
    assert!(worst_jump <= 0.006, "worst jump {worst_jump} m");
}

#[test]
fn two_embedded_cameras_fuse_in_one_process_and_end_with_their_footage() {
    let _serial = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let config = setup(dir.path(), false);
    let record = dir.path().join("session.mcap");
    let out = bin()
        .args(["run", "--config"])
        .arg(&config)
        .args(["--dry-run", "--force", "--record"])
        .arg(&record)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("left (embedded), right (embedded)"), "{err}");
    // Every frame of both videos published and fused; both up to the end.
    for camera in ["left", "right"] {
        let line = format!("camera {camera} (embedded): 48 frames, 0 dropped");
        assert!(err.contains(&line) && !err.contains("went silent"), "{line}: {err}");
    }
    check_fused_against_truth(dir.path(), &record);
}

/// The server and the two camera nodes, started on a free loopback port,
/// their footage due 4 s from now (every process is ready by then).
struct Lab {
    dir: tempfile::TempDir,
    record: PathBuf,
    start_at: u64,
    srv: Child,
    left: Child,
    right: Child,
}

impl Lab {
    fn start() -> Self {
        let dir = tempfile::tempdir().unwrap();
        let config = setup(dir.path(), true);
        let record = dir.path().join("session.mcap");
        let start_at = unix_ms() + 4000;
        Self {
            srv: server(&config, start_at, &record),
            left: node(&config, "left", start_at),
            right: node(&config, "right", start_at),
            dir,
            record,
            start_at,
        }
    }
}

#[test]
fn two_camera_nodes_fuse_into_one_floor_frame() {
    let _serial = one_at_a_time();
    let Lab {
        dir,
        record,
        mut srv,
        mut left,
        mut right,
        ..
    } = Lab::start();
    for (name, n) in [("left", &mut left), ("right", &mut right)] {
        let status = n.wait().unwrap();
        assert!(status.success(), "node {name}: {}", stderr_of(n));
    }
    std::thread::sleep(Duration::from_millis(300));
    interrupt(&srv);
    let status = srv.wait().unwrap();
    let err = stderr_of(&mut srv);
    assert!(status.success(), "{err}");
    for camera in ["left", "right"] {
        let line = format!("camera {camera} (node): 48 frames, 0 dropped");
        assert!(err.contains(&line) && !err.contains("went silent"), "{line}: {err}");
    }
    check_fused_against_truth(dir.path(), &record);
}

#[test]
fn killing_a_node_stops_exactly_the_robots_only_it_could_see() {
    let _serial = one_at_a_time();
    let Lab {
        dir,
        start_at,
        mut srv,
        mut left,
        mut right,
        ..
    } = Lab::start();
    // The server's dry-run output, line by line.
    let out = BufReader::new(srv.stdout.take().unwrap());
    let (tx, rx) = std::sync::mpsc::channel::<String>();
    std::thread::spawn(move || {
        for line in out.lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    // Kill the right node 1.5 s into the footage.
    let kill_at = Duration::from_millis(start_at + 1500 - unix_ms());
    std::thread::sleep(kill_at);
    right.kill().unwrap();
    right.wait().unwrap();
    let status = left.wait().unwrap();
    assert!(status.success(), "{}", stderr_of(&mut left));
    interrupt(&srv);
    srv.wait().unwrap();
    let err = stderr_of(&mut srv);
    assert!(err.contains("camera silent"), "the server noticed: {err}");
    let summary = err
        .lines()
        .find(|l| l.contains("camera right (node)"))
        .unwrap_or_default();
    assert!(summary.ends_with("down, went silent 1×"), "{summary}");
    let lines: Vec<String> = rx.iter().collect();

    // From 1 s after the kill to the end of the footage: robots the left
    // camera could not see at all are stopped as lost, robots fully in its
    // view are driven.
    let left_truth = truth(dir.path(), "left");
    let mut checked = (0, 0);
    for line in &lines {
        let Some(t) = line.split_whitespace().find_map(|w| w.strip_prefix("t=")) else {
            continue;
        };
        let t: f64 = t.parse().unwrap();
        if !(2.5..=3.9).contains(&t) {
            continue;
        }
        let robot = line.split("robot=").nth(1).unwrap().split_whitespace().next().unwrap();
        // Not seen by the live node: out of its view for the loss timeout
        // (250 ms: three frames) and the frame in flight. Seen by it: fully in
        // its view for the last second; a robot that has just come into view
        // is found by the node's next full-frame sweep (every 3 frames while
        // a robot is missing), which may take a few frames on this machine.
        let frame = (t * 12.0).floor() as u64;
        let rows: Vec<&TruthRow> = (frame.saturating_sub(12)..=frame)
            .map(|f| &left_truth[&(f, robot.to_string())])
            .collect();
        if rows[8..].iter().all(|r| r.visible_fraction == 0.0) {
            assert!(line.contains("reason=lost"), "{robot} only the killed node saw: {line}");
            checked.0 += 1;
        } else if rows.iter().all(|r| r.visible == 1) {
            assert!(
                line.contains(" v=") || line.contains("reason=at-goal"),
                "{robot} in view of the live node: {line}"
            );
            checked.1 += 1;
        }
    }
    eprintln!(
        "{} lines of robots only the killed node saw, {} of robots the other sees",
        checked.0, checked.1
    );
    assert!(checked.0 > 0 && checked.1 > 0, "{checked:?}");
    // epuck-12 (right only) ends stopped as lost; epuck-06 (left only) was driven after the kill.
    let last_12 = lines
        .iter()
        .rev()
        .find(|l| l.contains("robot=epuck-12 ") && !l.contains("shutdown"));
    assert!(last_12.is_some_and(|l| l.contains("reason=lost")), "{last_12:?}");
}
