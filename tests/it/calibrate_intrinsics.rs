//! `swarmrig calibrate intrinsics` on chessboard views rendered through the
//! default scenario's camera: it recovers the true intrinsics, reports each
//! view, refuses too few views or a poor fit with exit 2, and imports ROS and
//! OpenCV files; `calibrate floor` accepts what it writes, and without
//! intrinsics falls back to a homography with a warning.

use crate::common;

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use common::{stderr, stdout, swarmrig, write};
use swarmrig::camera::Calibration;

/// The default fixture's floor references.
const REFERENCE: &str = "fixtures/default/reference.toml";

/// Chessboard views of the default scenario's camera, rendered once.
fn views() -> &'static Path {
    static DIR: OnceLock<(tempfile::TempDir, PathBuf)> = OnceLock::new();
    &DIR.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let views = dir.path().join("views");
        let out = swarmrig(&[
            "fixture",
            "chessboard",
            "--scenario",
            "fixtures/scenarios/default.toml",
            "--out",
            views.to_str().unwrap(),
            "--views",
            "12",
            "--format",
            "json",
        ]);
        assert!(out.status.success(), "{}", stderr(&out));
        let r: serde_json::Value = serde_json::from_str(stdout(&out).trim()).expect("one JSON object");
        assert_eq!(r["views"].as_array().map(Vec::len), Some(12), "{r}");
        assert_eq!(r["board"]["cols"], 9);
        (dir, views)
    })
    .1
}

fn intrinsics(extra: &[&str], out: &Path) -> std::process::Output {
    let mut args = vec![
        "calibrate",
        "intrinsics",
        "--images",
        views().to_str().unwrap(),
        "--board",
        "9x6",
        "--square",
        "0.03",
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    swarmrig(&args)
}

#[test]
fn recovers_the_rendered_camera_and_reports_every_view() {
    let dir = tempfile::tempdir().unwrap();
    let out_path = dir.path().join("intrinsics.toml");
    // The report as JSON (its text form: tests/it/capture.rs, `capture chessboard --calibrate`).
    let out = intrinsics(&["--format", "json"], &out_path);
    assert!(out.status.success(), "{}", stderr(&out));
    let r: serde_json::Value = serde_json::from_str(stdout(&out).trim()).expect("one JSON object");
    let reported = r["views"].as_array().expect("views");
    for (k, v) in reported.iter().enumerate() {
        assert_eq!(v["file"], format!("view_{k:02}.png"), "{r}");
        assert!(
            v["found"] == true && v["rms_px"].as_f64().is_some_and(|e| e < 1.0),
            "{v}"
        );
    }
    assert_eq!(reported.len(), 12);
    assert!(r["rms_px"].as_f64().is_some_and(|e| e < 0.3), "{r}");
    let got = Calibration::load(&out_path).unwrap();
    let truth = Calibration::load(&views().join("camera.toml")).unwrap();
    let (g, t) = (got.intrinsics.unwrap(), truth.intrinsics.unwrap());
    assert_eq!((got.image_width, got.image_height), (1280, 720));
    assert!(got.rms_px.unwrap() < 0.3, "rms {:?}", got.rms_px);
    assert!(
        (g.fx / t.fx - 1.0).abs() < 0.01 && (g.fy / t.fy - 1.0).abs() < 0.01,
        "{g:?} vs {t:?}"
    );
    assert!((g.cx - t.cx).abs() < 3.0 && (g.cy - t.cy).abs() < 3.0, "{g:?} vs {t:?}");
    // Distortion: the same viewing rays within 2 px (about 4 mm on the
    // floor from 1.6 m) to 5 % of the image edges, within 3 px at the very
    // corners, where no board reached. (The localisation accuracy through
    // these intrinsics is checked in tests/it/localize_truth.rs.)
    let inner = [
        [64.0, 36.0],
        [1215.0, 36.0],
        [64.0, 683.0],
        [1215.0, 683.0],
        [640.0, 360.0],
    ];
    let corners = [[0.0, 0.0], [1279.0, 719.0]];
    for (pts, limit) in [(&inner[..], 2.0), (&corners[..], 3.0)] {
        let (a, b) = (got.undistort(pts).unwrap(), truth.undistort(pts).unwrap());
        for (p, q) in a.iter().zip(&b) {
            let d = ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt() * t.fx;
            assert!(d < limit, "ray off by {d} px at {q:?}");
        }
    }
}

#[test]
fn too_few_views_or_a_poor_fit_are_refused_with_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let out_path = dir.path().join("x.toml");
    let out = intrinsics(&["--min-views", "20"], &out_path);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("only 12 of 12 views"), "{}", stderr(&out));
    let out = intrinsics(&["--max-rms-px", "0.001"], &out_path);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("exceeds the limit") && stderr(&out).contains("worst view"),
        "{}",
        stderr(&out)
    );
    // The wrong board: no view shows a 12x3 pattern.
    let out = swarmrig(&[
        "calibrate",
        "intrinsics",
        "--images",
        views().to_str().unwrap(),
        "--board",
        "12x3",
        "--square",
        "0.03",
        "--out",
        out_path.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(!out_path.exists(), "nothing written on refusal");
    // A folder with an unreadable image names it.
    let bad = tempfile::tempdir().unwrap();
    write(bad.path(), "view_00.png", "not a png");
    let out = swarmrig(&[
        "calibrate",
        "intrinsics",
        "--images",
        bad.path().to_str().unwrap(),
        "--board",
        "9x6",
        "--square",
        "0.03",
        "--out",
        out_path.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("view_00.png"), "{}", stderr(&out));
}

#[test]
fn ros_and_opencv_files_are_imported_and_usable_for_the_floor() {
    let dir = tempfile::tempdir().unwrap();
    let ros = write(
        dir.path(),
        "overhead.yaml",
        "image_width: 1280\nimage_height: 720\ncamera_name: overhead\ncamera_matrix:\n  rows: 3\n  cols: 3\n  \
         data: [820.0, 0, 642.3, 0, 820.0, 357.9, 0, 0, 1]\ndistortion_model: plumb_bob\ndistortion_coefficients:\n  \
         rows: 1\n  cols: 5\n  data: [-0.08, 0.02, 0.0005, -0.0003, 0]\n",
    );
    let ocv = write(
        dir.path(),
        "camera.yml",
        "%YAML:1.0\n---\nimage_width: 1280\nimage_height: 720\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   \
         dt: d\n   data: [ 820., 0., 642.3, 0., 820., 357.9, 0., 0., 1. ]\ndistortion_coefficients: !!opencv-matrix\n   \
         rows: 5\n   cols: 1\n   dt: d\n   data: [ -0.08, 0.02, 5.0e-04, -3.0e-04, 0. ]\n",
    );
    for (src, kind) in [(&ros, "ROS camera_info"), (&ocv, "OpenCV FileStorage")] {
        let converted = dir.path().join("converted.toml");
        let import = |format: &str| {
            let (from, to) = (src.to_str().unwrap(), converted.to_str().unwrap());
            swarmrig(&[
                "calibrate",
                "intrinsics",
                "--from",
                from,
                "--out",
                to,
                "--format",
                format,
            ])
        };
        let out = import("text");
        assert!(out.status.success(), "{}", stderr(&out));
        assert!(stdout(&out).contains(kind), "{}", stdout(&out));
        // The same report as JSON.
        let out = import("json");
        let r: serde_json::Value = serde_json::from_str(stdout(&out).trim()).expect("one JSON object");
        assert!(r["imported_as"].as_str().unwrap().starts_with(kind), "{r}");
        assert_eq!(
            (r["image_width"].as_u64(), r["intrinsics"]["fx"].as_f64()),
            (Some(1280), Some(820.0))
        );
        assert_eq!(r["wrote"], converted.to_str().unwrap());
        assert_eq!(Calibration::load(&converted).unwrap().intrinsics.unwrap().fx, 820.0);
        // `calibrate floor` takes the foreign file directly.
        let floor = dir.path().join("floor.toml");
        let out = common::calibrate_floor(REFERENCE, Some(src), &floor);
        assert!(out.status.success(), "{}", stderr(&out));
        assert!(Calibration::load(&floor).unwrap().pose.is_some());
    }
    // Intrinsics for another resolution are refused.
    let small = write(
        dir.path(),
        "small.yaml",
        &std::fs::read_to_string(&ros).unwrap().replace("1280", "640"),
    );
    let out = common::calibrate_floor(REFERENCE, Some(&small), &dir.path().join("f.toml"));
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("640×720") && stderr(&out).contains("small.yaml"),
        "{}",
        stderr(&out)
    );
}

#[test]
fn without_intrinsics_the_floor_homography_is_estimated_with_a_warning() {
    let dir = tempfile::tempdir().unwrap();
    let floor = dir.path().join("floor.toml");
    let out = common::calibrate_floor(REFERENCE, None, &floor);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("distortion") && stderr(&out).contains("parallax"),
        "{}",
        stderr(&out)
    );
    assert!(stdout(&out).contains("RMS"), "{}", stdout(&out));
    let cal = Calibration::load(&floor).unwrap();
    assert!(cal.intrinsics.is_none() && cal.pose.is_none() && cal.homography.is_some());
    // It localises, with parallax error but no gross one.
    let out = swarmrig(&[
        "localize",
        "fixtures/default/video.avi",
        "--calibration",
        floor.to_str().unwrap(),
        "--config",
        "configs/demo.toml",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(stderr(&out).contains("homography"), "{}", stderr(&out));
    let truth = swarmrig::fixture::read_truth(&common::path("fixtures/default/truth.csv")).unwrap();
    let first: serde_json::Value = serde_json::from_str(stdout(&out).lines().next().unwrap()).unwrap();
    for r in first["robots"].as_array().unwrap() {
        let name = r["robot"].as_str().unwrap();
        let t = truth.iter().find(|t| t.frame == 0 && t.robot == name).unwrap();
        let err = ((r["x"].as_f64().unwrap() - t.x).powi(2) + (r["y"].as_f64().unwrap() - t.y).powi(2)).sqrt();
        assert!(err < 0.05, "{name}: {err} m");
    }
}
