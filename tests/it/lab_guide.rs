//! `docs/lab-guide.md` stays true: every `swarmrig` command in its
//! `console` blocks is run here, in the guide's order, on a rehearsal of the
//! lab it describes. The rehearsal differs from a real lab only where
//! hardware would be:
//! - the camera is a live MJPEG stream ([`crate::mjpeg`]) showing chessboard
//!   views rendered through the default scenario's camera while the
//!   chessboard is captured, and the bundled footage (the same camera over
//!   the reference rig) otherwise; so `[camera]` reads the stream, without
//!   the V4L2 format and controls a real camera takes;
//! - the twelve e-pucks are simulated firmware on pseudo-terminals
//!   ([`crate::pty_robot`]) where `/dev/rfcommN` would be;
//! - the reference markers are the footage's (`fixtures/default/reference.toml`);
//! - the camera node of the keys chapter runs on this computer, its camera
//!   the same stream, its server on a free loopback port.
//!
//! A command the guide gains without a case here fails the test.

use std::net::TcpListener;
use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::Duration;

use swarmrig::link::Protocol;

use crate::common::{path, stderr, stdout};
use crate::mjpeg::{footage, held_views, serve, Phase, FPS};
use crate::pty_robot::{ends_stopped, SimRobot};

/// The `$ swarmrig …` lines of the guide's `console` blocks, in order.
fn guide_commands() -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(path("docs/lab-guide.md")).unwrap();
    let mut inside = false;
    let mut out = Vec::new();
    for line in text.lines().map(str::trim_start) {
        if line.starts_with("```") {
            inside = line == "```console";
            continue;
        }
        if let Some(cmd) = line.strip_prefix("$ swarmrig ").filter(|_| inside) {
            out.push(cmd.split_whitespace().map(str::to_string).collect());
        }
    }
    out
}

/// The rehearsal lab: `lab/lab.toml` as chapter 1 makes it, the camera on
/// the stream at `url`, the robots on the ptys under `dev`.
fn prepare_lab(root: &Path, url: &str, dev: &Path) {
    let lab = root.join("lab");
    std::fs::create_dir_all(&lab).unwrap();
    let config = std::fs::read_to_string(path("configs/lab-12-epuck.toml")).unwrap();
    let start = config.find("[camera]").unwrap();
    let end = config.find("[detector]").unwrap();
    let camera = format!(
        "[camera]\nsource = \"{url}\"\ncalibration = \"calibration.toml\"\nwidth = 1280\nheight = 720\nfps = {FPS}\n\n"
    );
    let config = format!("{}{camera}{}", &config[..start], &config[end..])
        .replace("/dev/rfcomm", &format!("{}/rfcomm", dev.display()));
    std::fs::write(lab.join("lab.toml"), config).unwrap();
    std::fs::copy(path("fixtures/default/reference.toml"), lab.join("reference.toml")).unwrap();
}

/// What the rehearsal's camera stream plays while a command runs: its
/// frames at 30 fps, over again from the first when they run out, for
/// `play` (or until the command hangs up).
struct Stream {
    frames: Vec<Vec<u8>>,
    play: Duration,
}

impl Stream {
    /// The bundled footage ([`footage`]) once, and at least 10 s.
    fn footage() -> Self {
        let frames = footage();
        let play = Duration::from_secs_f64(frames.len().max(300) as f64 / FPS);
        Self { frames, play }
    }

    /// The frames `passes` times over. A busy machine can miss a held
    /// chessboard view on one pass (a camera reader keeps the newest frame);
    /// the next pass shows it again, while a view already kept is not kept
    /// twice.
    fn passes(frames: Vec<Vec<u8>>, passes: u32) -> Self {
        let play = Duration::from_secs_f64(frames.len() as f64 / FPS) * passes;
        Self { frames, play }
    }
}

/// Run one guide command in the rehearsal, the camera playing `stream`
/// meanwhile; interrupted (Ctrl-C) after `interrupt_after` when given.
fn run(
    root: &Path,
    listener: &TcpListener,
    stream: Option<Stream>,
    args: &[String],
    interrupt_after: Option<Duration>,
) -> Output {
    let server = stream.map(|Stream { frames, play }| {
        let l = listener.try_clone().unwrap();
        std::thread::spawn(move || serve(l, frames, vec![Phase::Play(play)]))
    });
    let child = Command::new(env!("CARGO_BIN_EXE_swarmrig"))
        .args(args)
        .current_dir(root)
        .env("RUST_LOG", "warn")
        .env("SWARMRIG_VIEW_PORT", "0")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    if let Some(after) = interrupt_after {
        std::thread::sleep(after);
        crate::camera_nodes::interrupt(&child);
    }
    let out = child.wait_with_output().unwrap();
    if let Some(server) = server {
        server.join().unwrap();
    }
    out
}

/// The keys chapter's step 1: the lab file gains a remote camera `right`
/// (here the stream again) and a TLS endpoint with its keys directory.
fn add_camera_node(root: &Path, url: &str) {
    let port = TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let lab = root.join("lab/lab.toml");
    let mut config = std::fs::read_to_string(&lab).unwrap();
    config.push_str(&format!(
        "\n[[cameras]]\nname = \"right\"\nsource = \"{url}\"\ncalibration = \"calibration.toml\"\nremote = true\n\n\
         [network]\nendpoint = \"tls/127.0.0.1:{port}\"\nkeys = \"keys\"\n"
    ));
    std::fs::write(lab, config).unwrap();
}

/// The node publishes to the lab's server: a dry run of the lab, which
/// fuses the node's poses (its summary counts the frames the node published).
fn camera_node(root: &Path, listener: &TcpListener, args: &[String]) {
    let server = Command::new(env!("CARGO_BIN_EXE_swarmrig"))
        .args([
            "run",
            "--config",
            "lab/lab.toml",
            "--dry-run",
            "--no-view",
            "--format",
            "json",
        ])
        .current_dir(root)
        .env("RUST_LOG", "warn")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(500));
    let node = run(
        root,
        listener,
        Some(Stream::footage()),
        args,
        Some(Duration::from_secs(5)),
    );
    crate::camera_nodes::interrupt(&server);
    let server = server.wait_with_output().unwrap();
    assert!(node.status.success(), "camera-node: {}", stderr(&node));
    assert!(server.status.success(), "the server: {}", stderr(&server));
    let summary: serde_json::Value = serde_json::from_str(stdout(&server).lines().last().unwrap()).unwrap();
    let right = &summary["cameras"][0];
    assert_eq!(right["name"], "right", "{summary}");
    assert!(
        right["frames"].as_u64().unwrap() > 30,
        "the node's frames reached the server: {summary}"
    );
}

#[test]
fn every_command_of_the_lab_guide_runs_on_a_rehearsal_of_the_lab() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    let dev = root.join("dev");
    std::fs::create_dir_all(&dev).unwrap();
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let url = format!(
        "http://127.0.0.1:{}/?action=stream",
        listener.local_addr().unwrap().port()
    );
    prepare_lab(root, &url, &dev);
    let robots: Vec<SimRobot> = (0..12)
        .map(|i| SimRobot::start(&dev.join(format!("rfcomm{i}")), Protocol::Epuck1Ascii))
        .collect();
    let commands = guide_commands();
    assert!(commands.len() >= 10, "{commands:?}");
    let mut ran = Vec::new();
    for args in &commands {
        let words: Vec<&str> = args.iter().map(String::as_str).collect();
        let what = format!("swarmrig {}", words.join(" "));
        let ok = |o: &Output| assert!(o.status.success(), "{what}:\n{}\n{}", stdout(o), stderr(o));
        let file = |rel: &str| root.join(rel);
        match words.as_slice() {
            ["tags", .., "--out", out] => {
                ok(&run(root, &listener, None, args, None));
                assert!(file(out).is_file(), "{what} wrote {out}");
            }
            ["camera", "list"] => ok(&run(root, &listener, None, args, None)),
            ["check-config", ..] => {
                let o = run(root, &listener, None, args, None);
                ok(&o);
                let text = stdout(&o);
                // After chapter 6: the camera's mode as asked, its calibration there.
                assert!(
                    text.contains("http://127.0.0.1") && text.contains("1280×720 @ 30 fps"),
                    "{what}: {text}"
                );
                assert!(!text.contains("(missing!)"), "{what}: {text}");
                if file("lab/keys").is_dir() {
                    assert!(
                        text.contains(": server ok") && text.contains("camera-right: ok"),
                        "{what}: {text}"
                    );
                }
            }
            ["keys", ..] => {
                add_camera_node(root, &url);
                ok(&run(root, &listener, None, args, None));
                for f in [
                    "ca.pem",
                    "ca.key",
                    "server.pem",
                    "server.key",
                    "camera-right.pem",
                    "camera-right.key",
                ] {
                    assert!(file("lab/keys").join(f).is_file(), "{what} wrote {f}");
                }
            }
            ["camera-node", ..] => camera_node(root, &listener, args),
            ["capture", "chessboard", ..] => {
                // 18 views for the guide's 15: a pose the renderer draws close
                // to an earlier one is not kept, as a person's repeated pose is not.
                // Each is held a second: a view is kept from two still frames,
                // and on a busy machine (the tests on both cores) finding the
                // corners can take longer than a quarter of a second.
                let frames = held_views(&root.join("rendered"), 18, Duration::from_secs(1));
                let o = run(root, &listener, Some(Stream::passes(frames, 3)), args, None);
                ok(&o);
                assert!(file("lab/intrinsics.toml").is_file());
            }
            ["capture", "floor", ..] => {
                let o = run(root, &listener, Some(Stream::footage()), args, None);
                ok(&o);
                assert!(file("lab/floor.png").is_file() && file("lab/floor.markers.png").is_file());
            }
            ["calibrate", "floor", ..] => {
                ok(&run(root, &listener, None, args, None));
                assert!(file("lab/calibration.toml").is_file());
            }
            ["run", .., "--dry-run"] => {
                let o = run(
                    root,
                    &listener,
                    Some(Stream::footage()),
                    args,
                    Some(Duration::from_secs(5)),
                );
                ok(&o);
                assert!(
                    stdout(&o).contains("robot=epuck-12"),
                    "{what}: every robot's commands printed"
                );
                for r in &robots {
                    assert!(r.received().is_empty(), "{what} sent nothing to the robots");
                }
            }
            ["run", .., "--record", recording] => {
                let o = run(
                    root,
                    &listener,
                    Some(Stream::footage()),
                    args,
                    Some(Duration::from_secs(6)),
                );
                ok(&o);
                assert!(stderr(&o).contains("start-up checks passed"), "{what}: {}", stderr(&o));
                assert!(file(recording).is_file());
                for (i, r) in robots.iter().enumerate() {
                    let bytes = r.take();
                    assert!(!bytes.is_empty(), "{what}: robot {i} was driven");
                    assert!(
                        ends_stopped(&bytes, Protocol::Epuck1Ascii),
                        "{what}: robot {i} left moving"
                    );
                }
            }
            ["report", _, "--out", out] => {
                ok(&run(root, &listener, None, args, None));
                assert!(file(out).join("summary.json").is_file());
            }
            ["stop", ..] => {
                ok(&run(root, &listener, None, args, None));
                for (i, r) in robots.iter().enumerate() {
                    assert!(
                        ends_stopped(&r.take(), Protocol::Epuck1Ascii),
                        "{what}: robot {i} was sent stop"
                    );
                }
            }
            _ => panic!("the lab guide runs `{what}`, which this test does not rehearse: add it here"),
        }
        ran.push(words[0].to_string());
    }
    for needed in [
        "tags",
        "camera",
        "capture",
        "calibrate",
        "check-config",
        "run",
        "report",
        "stop",
        "keys",
        "camera-node",
    ] {
        assert!(ran.iter().any(|r| r == needed), "the guide has no `swarmrig {needed}`");
    }
}
