//! `swarmrig capture` on a live stream ([`crate::mjpeg`]): chessboard views
//! rendered through the default scenario's camera, each held still for half
//! a second as a person holding a board would, are picked from the stream
//! and calibrate within the accuracy `calibrate_intrinsics.rs` requires of
//! the rendered views themselves; the bundled footage streamed gives a floor
//! image that calibrates the floor, and `calibrate floor --config` reads
//! the camera directly.

use std::net::TcpListener;
use std::time::Duration;

use opencv::imgcodecs;
use swarmrig::camera::Calibration;

use crate::common::{path, stderr, stdout, swarmrig};
use crate::live_stream::stream_config;
use crate::mjpeg::{footage, jpeg, serve, Phase, FPS};

/// Each rendered view repeated for `hold` at the stream's rate.
fn held_views(dir: &std::path::Path, n: usize, hold: Duration) -> Vec<Vec<u8>> {
    let out = swarmrig(&[
        "fixture",
        "chessboard",
        "--scenario",
        "fixtures/scenarios/default.toml",
        "--out",
        dir.to_str().unwrap(),
        "--views",
        &n.to_string(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let repeat = (hold.as_secs_f64() * FPS).round() as usize;
    let mut frames = Vec::new();
    for k in 0..n {
        let image = imgcodecs::imread(
            dir.join(format!("view_{k:02}.png")).to_str().unwrap(),
            imgcodecs::IMREAD_COLOR,
        )
        .unwrap();
        let bytes = jpeg(&image);
        frames.extend(std::iter::repeat_n(bytes, repeat));
    }
    frames
}

#[test]
fn chessboard_views_picked_from_a_live_stream_calibrate_the_camera() {
    let dir = tempfile::tempdir().unwrap();
    let rendered = dir.path().join("rendered");
    let frames = held_views(&rendered, 15, Duration::from_millis(500));
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let url = format!("http://127.0.0.1:{}/stream.mjpg", listener.local_addr().unwrap().port());
    let config = stream_config(dir.path(), &url, "");
    let play = Duration::from_secs_f64(frames.len() as f64 / FPS + 1.0);
    let server = std::thread::spawn(move || serve(listener, frames, vec![Phase::Play(play)]));
    let views = dir.path().join("views");
    let calibration = dir.path().join("intrinsics.toml");
    let out = swarmrig(&[
        "capture",
        "chessboard",
        "--config",
        config.to_str().unwrap(),
        "--out",
        views.to_str().unwrap(),
        "--board",
        "9x6",
        "--square",
        "0.03",
        "--views",
        "12",
        "--coverage",
        "0.4",
        "--calibrate",
        calibration.to_str().unwrap(),
    ]);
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
