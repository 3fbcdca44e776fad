//! A live session on a live camera stream, as a lab's first session meets
//! it: `swarmrig run --dry-run` reads an MJPEG stream over HTTP that this
//! test serves in real time ([`crate::mjpeg`], modelled on mjpg-streamer),
//! through OpenCV's FFmpeg backend, as it would read a lab's network camera.

use std::net::TcpListener;
use std::process::{Command, Stdio};
use std::time::Duration;

use crate::common::{path, root, stderr, stdout};
use crate::mjpeg::{footage, serve, Phase, FPS};

/// Per robot, its dry-run commands in order: `(t, "stop" reason or "drive")`,
/// from a `--format json` session's stdout.
fn commands(out: &str) -> std::collections::BTreeMap<String, Vec<(f64, String)>> {
    let mut by_robot: std::collections::BTreeMap<String, Vec<(f64, String)>> = Default::default();
    for c in crate::common::json_commands(out) {
        let what = match c["kind"].as_str() {
            Some("stop") => format!("stop {}", c["reason"].as_str().unwrap()),
            _ => "drive".to_string(),
        };
        let robot = c["robot"].as_str().unwrap().to_string();
        by_robot
            .entry(robot)
            .or_default()
            .push((c["t"].as_f64().unwrap(), what));
    }
    by_robot
}

/// A copy of the demo config reading the stream at `url`, with `extra` lines in `[camera]`.
pub fn stream_config(dir: &std::path::Path, url: &str, extra: &str) -> std::path::PathBuf {
    let demo = std::fs::read_to_string(root().join("configs/demo.toml")).unwrap();
    let calibration = path("fixtures/default/camera.toml");
    let config = demo
        .replace(
            "source = \"../fixtures/default/video.avi\"",
            &format!("source = \"{url}\"\nfps = {FPS}\n{extra}"),
        )
        .replace(
            "\"../fixtures/default/camera.toml\"",
            &format!("\"{}\"", calibration.display()),
        );
    assert!(config.contains(url));
    crate::common::write(dir, "stream.toml", &config)
}

fn run_on(config: &std::path::Path) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_swarmrig"))
        .args([
            "run",
            "--config",
            config.to_str().unwrap(),
            "--dry-run",
            "--no-view",
            "--format",
            "json",
        ])
        .current_dir(root())
        .env("RUST_LOG", "warn")
        .stdin(Stdio::null())
        .output()
        .unwrap()
}

#[test]
fn a_stream_of_another_size_than_asked_is_refused_before_any_robot_moves() {
    let dir = tempfile::tempdir().unwrap();
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let url = format!("http://127.0.0.1:{}/stream.mjpg", listener.local_addr().unwrap().port());
    let config = stream_config(dir.path(), &url, "");
    let text = std::fs::read_to_string(&config)
        .unwrap()
        .replace("width = 1280\nheight = 720", "width = 640\nheight = 480");
    std::fs::write(&config, text).unwrap();
    let frames = footage();
    let server = std::thread::spawn(move || serve(listener, frames, vec![Phase::Play(Duration::from_secs(5))]));
    let out = run_on(&config);
    server.join().unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(
        stderr(&out).contains(
            "does not give what the config asks: camera.width, camera.height: asked 640x480, the camera gives 1280x720"
        ),
        "{}",
        stderr(&out)
    );
    assert!(!stdout(&out).contains(" drive"), "a robot moved: {}", stdout(&out));

    // The same camera as one of `[[cameras]]` (embedded): refused the same way, naming its entry.
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let url = format!("http://127.0.0.1:{}/stream.mjpg", listener.local_addr().unwrap().port());
    let calibration = path("fixtures/default/camera.toml");
    let text = std::fs::read_to_string(&config).unwrap()
        + &format!(
            "\n[[cameras]]\nname = \"top\"\nsource = \"{url}\"\ncalibration = \"{}\"\nwidth = 640\nheight = 480\n",
            calibration.display()
        );
    std::fs::write(&config, text).unwrap();
    let server = std::thread::spawn(move || serve(listener, footage(), vec![Phase::Play(Duration::from_secs(5))]));
    let out = run_on(&config);
    server.join().unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("cameras[0].width, cameras[0].height: asked 640x480, the camera gives 1280x720"),
        "{}",
        stderr(&out)
    );
    assert!(!stdout(&out).contains(" drive"), "a robot moved: {}", stdout(&out));
}

#[test]
fn a_live_stream_is_read_newest_first_stalls_stop_the_robots_and_its_end_ends_the_session() {
    let dir = tempfile::tempdir().unwrap();
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let url = format!(
        "http://127.0.0.1:{}/?action=stream",
        listener.local_addr().unwrap().port()
    );
    let config = stream_config(dir.path(), &url, "");
    // Localisation made slower than the capture thread's decoding on
    // purpose, whatever the machine's speed: a full sweep in line on every
    // frame (about 10 ms at 720p, against 3 ms for the windows). With
    // background sweeps, which at real time no frame waits for, localisation
    // keeps up with decoding and the burst below would leave no frame stale.
    let toml = std::fs::read_to_string(&config).unwrap();
    assert!(toml.contains("[detector]\n"));
    let toml = toml.replace(
        "[detector]\n",
        "[detector]\nsweep_in_background = false\nfull_sweep_every = 1\n",
    );
    std::fs::write(&config, toml).unwrap();

    let frames = footage();
    let phases = vec![
        Phase::Play(Duration::from_millis(2500)),
        Phase::Burst(40),
        Phase::Play(Duration::from_millis(1000)),
        Phase::Pause(Duration::from_millis(1500)),
        Phase::Play(Duration::from_millis(2000)),
    ];
    let server = std::thread::spawn(move || serve(listener, frames, phases));
    let out = run_on(&config);
    let sent = server.join().unwrap();
    let (text, err) = (stdout(&out), stderr(&out));

    // The camera unplugged ends the session, as a failure, with every robot stopped.
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("the stream ended and could not be reopened"), "{err}");
    let summary: serde_json::Value = serde_json::from_str(text.lines().last().unwrap()).unwrap();
    // The figures, for `cargo test --test it live_stream -- --nocapture`.
    eprintln!("{sent} frames sent; summary: {summary}");
    let by_robot = commands(&text);
    assert_eq!(by_robot.len(), 12, "{text}");
    for (robot, cmds) in &by_robot {
        let (_, last) = cmds.last().unwrap();
        assert!(last.starts_with("stop"), "{robot} was left with {last}");
    }

    // The pause stopped every robot for camera-stall, and its end resumed them.
    assert!(
        summary["safety_stops"]["camera-stall"].as_u64().unwrap_or(0) >= 1,
        "{summary}"
    );
    for (robot, cmds) in &by_robot {
        let stall = cmds.iter().position(|(_, c)| c == "stop camera-stall");
        let stall = stall.unwrap_or_else(|| panic!("{robot} was not stopped by the stall: {cmds:?}"));
        assert!(
            cmds[stall..].iter().any(|(_, c)| c == "drive"),
            "{robot} did not resume after the stall"
        );
    }

    // Newest first: frames replaced before they were read are counted, and
    // every frame sent is accounted for (processed, dropped or unreadable;
    // at most the two in the hand-off to control are neither).
    let n = |k: &str| summary[k].as_u64().unwrap();
    let stale = n("frames_stale");
    assert!(
        stale >= 1,
        "the burst of 40 frames outran localisation, yet none was stale: {summary}"
    );
    assert!(stale <= n("frames_dropped"), "{summary}");
    let accounted = n("frames") + n("frames_dropped") + n("frames_corrupt");
    assert!(
        accounted <= sent && accounted + 3 >= sent,
        "{accounted} frames accounted for, {sent} sent: {summary}"
    );

    // No frame waited between the capture thread and localisation for more
    // than a frame period plus a localisation (and scheduling slack). A
    // stream's frames are stamped when OpenCV returns them, so this bounds
    // the hand-off only; that nothing queued before OpenCV (in the socket or
    // FFmpeg) is what the stale count and the accounting above show: the
    // burst was drained newest first while localisation kept its pace.
    let age = summary["frame_age"]["p99_ms"].as_f64().unwrap();
    let processing = summary["latency"]["max_ms"].as_f64().unwrap();
    assert!(
        age <= 1000.0 / FPS + processing + 100.0,
        "frame age p99 {age} ms: {summary}"
    );
}
