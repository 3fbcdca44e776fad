//! `swarmrig capture` on a live stream ([`crate::mjpeg`]): chessboard views
//! rendered through the default scenario's camera, each held still for half
//! a second as a person holding a board would, are picked from the stream
//! and calibrate within the accuracy `calibrate_intrinsics.rs` requires of
//! the rendered views themselves; the bundled footage streamed gives a floor
//! image that calibrates the floor, and `calibrate floor --config` reads
//! the camera directly.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{TcpListener, TcpStream};
use std::process::{Command, Stdio};
use std::time::Duration;

use opencv::imgcodecs;
use opencv::prelude::*;
use swarmrig::camera::Calibration;

use crate::common::{path, stderr, stdout, swarmrig};
use crate::live_stream::stream_config;
use crate::mjpeg::{footage, held_views, serve, Phase, FPS};

/// A plain HTTP GET: status and body.
fn get(addr: &str, path: &str) -> (u16, Vec<u8>) {
    let mut s = TcpStream::connect(addr).unwrap();
    write!(s, "GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n").unwrap();
    let mut reply = Vec::new();
    s.read_to_end(&mut reply).unwrap();
    let split = reply.windows(4).position(|w| w == b"\r\n\r\n").expect("headers end") + 4;
    let head = String::from_utf8_lossy(&reply[..split]).to_string();
    let status = head.split_whitespace().nth(1).unwrap().parse().unwrap();
    (status, reply[split..].to_vec())
}

/// Poll the view until it has a camera image and a note; both.
fn watch_view(addr: &str, token: &str) -> (Vec<u8>, String) {
    let deadline = std::time::Instant::now() + Duration::from_secs(20);
    loop {
        assert!(std::time::Instant::now() < deadline, "no camera image in the view");
        let (status, jpeg) = get(addr, &format!("/api/camera.jpg?token={token}"));
        let (_, state) = get(addr, &format!("/api/state?token={token}"));
        let state: serde_json::Value = serde_json::from_slice(&state).unwrap_or_default();
        if let (200, Some(note)) = (status, state["note"].as_str()) {
            assert_eq!(get(addr, "/api/camera.jpg").0, 403, "the image needs the token");
            return (jpeg, note.to_string());
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

#[test]
fn chessboard_views_picked_from_a_live_stream_calibrate_the_camera() {
    let dir = tempfile::tempdir().unwrap();
    let rendered = dir.path().join("rendered");
    let frames = held_views(&rendered, 15, Duration::from_millis(500));
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let url = format!("http://127.0.0.1:{}/stream.mjpg", listener.local_addr().unwrap().port());
    let config = stream_config(dir.path(), &url, "");
    // The page's data needs a token, as on the lab network.
    let text = std::fs::read_to_string(&config).unwrap() + "\n[view]\ntoken = \"session\"\n";
    std::fs::write(&config, text).unwrap();
    let play = Duration::from_secs_f64(frames.len() as f64 / FPS + 1.0);
    let server = std::thread::spawn(move || serve(listener, frames, vec![Phase::Play(play)]));
    let views = dir.path().join("views");
    let calibration = dir.path().join("intrinsics.toml");
    let mut child = Command::new(env!("CARGO_BIN_EXE_swarmrig"))
        .args([
            "capture",
            "chessboard",
            "--config",
            config.to_str().unwrap(),
            "--out",
            views.to_str().unwrap(),
        ])
        .args([
            "--board",
            "9x6",
            "--square",
            "0.03",
            "--views",
            "12",
            "--coverage",
            "0.4",
        ])
        .args(["--calibrate", calibration.to_str().unwrap(), "--view-port", "0"])
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The live view shows the camera with the board drawn, and the progress.
    let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
    let url = lines
        .by_ref()
        .map_while(Result::ok)
        .find_map(|l| l.strip_prefix("live view at ").map(str::to_string))
        .expect("the live view's address");
    let err = std::thread::spawn(move || lines.map_while(Result::ok).collect::<Vec<_>>().join("\n"));
    let (addr, token) = url
        .trim_start_matches("http://")
        .split_once("/?token=")
        .expect("a token in the URL");
    let (jpeg, note) = watch_view(addr, token);
    let image = imgcodecs::imdecode(&opencv::core::Vector::from_slice(&jpeg), imgcodecs::IMREAD_COLOR).unwrap();
    assert_eq!(
        (image.cols(), image.rows()),
        (960, 540),
        "the 1280x720 camera, scaled for the page"
    );
    assert!(
        note.contains("views,") && note.contains("% of the image covered"),
        "{note}"
    );
    let out = child.wait_with_output().unwrap();
    let stderr_text = err.join().unwrap();
    assert!(!stderr_text.contains("ERROR"), "{stderr_text}");
    server.join().unwrap();
    let text = stdout(&out);
    assert!(out.status.success(), "{text}\n{}", stderr(&out));
    assert!(
        text.contains("kept view 12/12") && text.contains("enough views: 12"),
        "{text}"
    );
    let kept = std::fs::read_dir(&views).unwrap().count();
    assert_eq!(kept, 12, "{text}");
    assert!(text.contains("over 12 of 12 views"), "{text}");
    let got = Calibration::load(&calibration).unwrap();
    let truth = Calibration::load(&rendered.join("camera.toml")).unwrap();
    let (g, t) = (got.intrinsics.unwrap(), truth.intrinsics.unwrap());
    assert!(got.rms_px.unwrap() < 0.3, "rms {:?}", got.rms_px);
    assert!(
        (g.fx / t.fx - 1.0).abs() < 0.01 && (g.fy / t.fy - 1.0).abs() < 0.01,
        "{g:?} vs {t:?}"
    );
    assert!((g.cx - t.cx).abs() < 3.0 && (g.cy - t.cy).abs() < 3.0, "{g:?} vs {t:?}");
}

#[test]
fn a_stream_that_ends_before_enough_views_says_how_far_it_got() {
    let dir = tempfile::tempdir().unwrap();
    let frames = held_views(&dir.path().join("rendered"), 3, Duration::from_millis(400));
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let url = format!("http://127.0.0.1:{}/stream.mjpg", listener.local_addr().unwrap().port());
    let config = stream_config(dir.path(), &url, "");
    let play = Duration::from_secs_f64(frames.len() as f64 / FPS);
    let server = std::thread::spawn(move || serve(listener, frames, vec![Phase::Play(play)]));
    let views = dir.path().join("views");
    let args = [
        "capture",
        "chessboard",
        "--config",
        config.to_str().unwrap(),
        "--out",
        views.to_str().unwrap(),
    ];
    let out = swarmrig(&[&args[..], &["--board", "9x6", "--square", "0.03", "--views", "5"]].concat());
    server.join().unwrap();
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    assert!(stderr(&out).contains("ended after 3 of 5 views"), "{}", stderr(&out));
    // The folder now holds views: a second session is refused rather than mixed in.
    let out = swarmrig(&[&args[..], &["--board", "9x6", "--square", "0.03"]].concat());
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("already holds views"), "{}", stderr(&out));
}

#[test]
fn a_floor_image_from_the_stream_calibrates_the_floor_and_so_does_the_camera_itself() {
    let dir = tempfile::tempdir().unwrap();
    let reference = path("fixtures/default/reference.toml");
    let intrinsics = path("fixtures/default/camera.toml");
    let start = |dir: &std::path::Path| {
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        let url = format!("http://127.0.0.1:{}/stream.mjpg", listener.local_addr().unwrap().port());
        let config = stream_config(dir, &url, "");
        let server = std::thread::spawn(move || serve(listener, footage(), vec![Phase::Play(Duration::from_secs(3))]));
        (config, server)
    };
    let (config, server) = start(dir.path());
    let image = dir.path().join("floor.png");
    let out = swarmrig(&[
        "capture",
        "floor",
        "--config",
        config.to_str().unwrap(),
        "--reference",
        reference.to_str().unwrap(),
        "--out",
        image.to_str().unwrap(),
        "--frames",
        "10",
    ]);
    server.join().unwrap();
    let text = stdout(&out);
    assert!(out.status.success(), "{text}\n{}", stderr(&out));
    for id in [20, 21, 22, 23] {
        assert!(
            text.contains(&format!("ref   {id} at")) && !text.contains("NOT FOUND"),
            "{text}"
        );
    }
    assert!(dir.path().join("floor.markers.png").is_file());
    let from_image = dir.path().join("from-image.toml");
    let o = swarmrig(&[
        "calibrate",
        "floor",
        "--image",
        image.to_str().unwrap(),
        "--reference",
        reference.to_str().unwrap(),
        "--intrinsics",
        intrinsics.to_str().unwrap(),
        "--out",
        from_image.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));

    let (config, server) = start(dir.path());
    let direct = dir.path().join("direct.toml");
    let o = swarmrig(&[
        "calibrate",
        "floor",
        "--config",
        config.to_str().unwrap(),
        "--frames",
        "10",
        "--reference",
        reference.to_str().unwrap(),
        "--out",
        direct.to_str().unwrap(),
    ]);
    server.join().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    // Without --intrinsics, a config whose calibration file is not there yet is refused.
    let text = std::fs::read_to_string(&config).unwrap();
    let missing = dir.path().join("missing.toml");
    std::fs::write(
        &config,
        text.replace(&intrinsics.display().to_string(), &missing.display().to_string()),
    )
    .unwrap();
    let args = [
        "calibrate",
        "floor",
        "--config",
        config.to_str().unwrap(),
        "--reference",
        reference.to_str().unwrap(),
    ];
    let o = swarmrig(&[&args[..], &["--out", dir.path().join("x.toml").to_str().unwrap()]].concat());
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("missing.toml") && stderr(&o).contains("pass --intrinsics"),
        "{}",
        stderr(&o)
    );
    // Both agree with the calibration the footage was rendered through:
    // the camera centre within 2 cm.
    let truth = Calibration::load(&intrinsics).unwrap().pose.unwrap().centre();
    for file in [&from_image, &direct] {
        let c = Calibration::load(file).unwrap();
        assert!(
            c.intrinsics.is_some(),
            "{}: the config's intrinsics were used",
            file.display()
        );
        let d = (c.pose.unwrap().centre() - truth).norm();
        assert!(d < 0.02, "{}: camera centre {d:.3} m from the truth", file.display());
    }
}
