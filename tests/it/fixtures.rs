//! The bundled fixtures match their manifest, and the renderer's output is
//! what it claims: every visible tag is detected where OpenCV projects it,
//! and no hidden tag is.

use crate::common;

use std::path::Path;

use serde::Deserialize;
use swarmrig::camera::{Calibration, ReferenceMarker};
use swarmrig::fixture::{read_truth, Scenario, TruthRow};
use swarmrig::frames::FrameSource;
use swarmrig::vision::DetectorSettings;
use swarmrig::vision::TagDetector;

#[derive(Deserialize)]
struct Manifest {
    fixture: Vec<Entry>,
}

#[derive(Deserialize)]
struct Entry {
    name: String,
    kind: String,
    file: String,
    scenario: String,
    truth: String,
    calibration: String,
    reference: String,
    expect: Expect,
}

#[derive(Deserialize)]
struct Expect {
    frames: u64,
    robots: usize,
    max_bytes: u64,
    hidden_robot_frames: usize,
    all_visible_detected: bool,
    max_corner_error_px: f64,
    max_corner_bias_px: f64,
}

#[derive(Deserialize)]
struct References {
    marker: Vec<ReferenceMarker>,
}

/// Outcome of detecting over a rendered video against its truth.
struct Check {
    frames: u64,
    missed: Vec<(u64, String)>,
    seen_hidden: Vec<(u64, String)>,
    worst_corner_px: f64,
    /// Sum, then mean, of detected − projected corner offsets (x, y), pixels.
    bias: [f64; 2],
    corners: usize,
}

/// Detect every frame and compare with ground truth and OpenCV's projection
/// of each robot's true tag corners (converted to AprilTag's pixel convention).
fn check_video(dir: &Path, video: &Path, truth: &[TruthRow], calib: &Calibration, scenario: &Scenario) -> Check {
    let pose = calib.pose.expect("true pose");
    let mut det = TagDetector::new(&DetectorSettings::default()).unwrap();
    let mut src = FrameSource::open_video(video).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
    let mut out = Check {
        frames: 0,
        missed: vec![],
        seen_hidden: vec![],
        worst_corner_px: 0.0,
        bias: [0.0; 2],
        corners: 0,
    };
    while let Some(frame) = src.next_frame().unwrap() {
        let found = det.detect(&frame.gray).unwrap();
        for row in truth.iter().filter(|r| r.frame == frame.index) {
            let hit = found.iter().find(|d| d.id == row.tag);
            match (row.visible == 1, hit) {
                (true, None) => out.missed.push((row.frame, row.robot.clone())),
                (false, Some(_)) if row.visible_fraction < 0.5 => out.seen_hidden.push((row.frame, row.robot.clone())),
                (true, Some(d)) => {
                    let r = scenario.robots.iter().find(|r| r.tag == row.tag).unwrap();
                    let h = r.marker_size / 2.0;
                    let (s, c) = row.theta.sin_cos();
                    // AprilTag order: printed bottom-left, bottom-right, top-right, top-left.
                    let local = [(-h, -h), (h, -h), (h, h), (-h, h)];
                    let world: Vec<[f64; 3]> = local
                        .iter()
                        .map(|(lx, ly)| [row.x + c * lx - s * ly, row.y + s * lx + c * ly, r.marker_height])
                        .collect();
                    let px = calib.project(&pose, &world).unwrap();
                    for (p, q) in px.iter().zip(&d.corners) {
                        let e = ((p[0] + 0.5 - q[0]).powi(2) + (p[1] + 0.5 - q[1]).powi(2)).sqrt();
                        out.worst_corner_px = out.worst_corner_px.max(e);
                        out.bias[0] += q[0] - p[0] - 0.5;
                        out.bias[1] += q[1] - p[1] - 0.5;
                        out.corners += 1;
                    }
                }
                _ => {}
            }
        }
        out.frames += 1;
    }
    let n = out.corners.max(1) as f64;
    out.bias = out.bias.map(|b| b / n);
    out
}

#[test]
fn bundled_fixtures_match_the_manifest() {
    let root = common::path("fixtures");
    let text = std::fs::read_to_string(root.join("manifest.toml")).unwrap();
    let manifest: Manifest = toml::from_str(&text).unwrap();
    assert!(!manifest.fixture.is_empty());
    for f in &manifest.fixture {
        assert_eq!(f.kind, "rendered", "{}: unknown kind", f.name);
        let video = root.join(&f.file);
        let bytes = std::fs::metadata(&video).unwrap().len();
        assert!(
            bytes <= f.expect.max_bytes,
            "{}: {bytes} bytes > {}",
            f.name,
            f.expect.max_bytes
        );
        let scenario = Scenario::load(&root.join(&f.scenario)).unwrap();
        assert_eq!(scenario.robots.len(), f.expect.robots, "{}", f.name);
        let truth = read_truth(&root.join(&f.truth)).unwrap();
        assert_eq!(
            truth.len() as u64,
            f.expect.frames * f.expect.robots as u64,
            "{}",
            f.name
        );
        let hidden = truth.iter().filter(|r| r.visible == 0).count();
        assert_eq!(hidden, f.expect.hidden_robot_frames, "{}", f.name);
        let calib = Calibration::load(&root.join(&f.calibration)).unwrap();
        assert_eq!(
            calib,
            scenario.camera.calibration(&scenario.references),
            "{}: stale calibration",
            f.name
        );
        let refs: References = toml::from_str(&std::fs::read_to_string(root.join(&f.reference)).unwrap()).unwrap();
        assert_eq!(refs.marker, scenario.references, "{}", f.name);

        let c = check_video(&root, &video, &truth, &calib, &scenario);
        assert_eq!(c.frames, f.expect.frames, "{}", f.name);
        if f.expect.all_visible_detected {
            assert!(c.missed.is_empty(), "{}: visible tags missed: {:?}", f.name, c.missed);
            assert!(
                c.seen_hidden.is_empty(),
                "{}: hidden tags seen: {:?}",
                f.name,
                c.seen_hidden
            );
        }
        assert!(
            c.worst_corner_px <= f.expect.max_corner_error_px,
            "{}: corner error {:.3} px",
            f.name,
            c.worst_corner_px
        );
        assert!(
            c.bias[0].abs() <= f.expect.max_corner_bias_px && c.bias[1].abs() <= f.expect.max_corner_bias_px,
            "{}: mean corner offset {:?} px: renderer and OpenCV projection disagree",
            f.name,
            c.bias
        );
    }
}

#[test]
fn fresh_render_detects_every_visible_tag_including_leaving_view() {
    // A short scenario rendered now through the binary: one robot drives out
    // of the view, one is hidden by a passing hand, one spins.
    let mut scenario = Scenario::load(&common::path("fixtures/scenarios/default.toml")).unwrap();
    scenario.duration = 1.0;
    scenario.fps = 8.0;
    scenario.occluders[0].t_start = 0.3;
    scenario.occluders[0].t_end = 0.7;
    scenario.robots[1].motion = swarmrig::fixture::Motion::Waypoints {
        points: vec![[0.0, 0.3, 0.6, 180.0], [1.0, -0.6, 0.6, 180.0]],
    };
    let dir = tempfile::tempdir().unwrap();
    let scen_path = dir.path().join("s.toml");
    std::fs::write(&scen_path, toml::to_string(&scenario).unwrap()).unwrap();
    let out_dir = dir.path().join("out");
    let out = common::swarmrig(&[
        "fixture",
        "render",
        "--scenario",
        scen_path.to_str().unwrap(),
        "--out",
        out_dir.to_str().unwrap(),
        "--format",
        "json",
    ]);
    assert!(out.status.success(), "{}", common::stderr(&out));
    let r: serde_json::Value = serde_json::from_str(common::stdout(&out).trim()).expect("one JSON object");
    assert_eq!(
        (r["frames"].as_u64(), r["out"].as_str()),
        (Some(8), out_dir.to_str()),
        "{r}"
    );
    for f in [
        "video.avi",
        "truth.csv",
        "reference.toml",
        "camera.toml",
        "scenario.toml",
    ] {
        assert!(out_dir.join(f).is_file(), "{f} missing");
    }
    let truth = read_truth(&out_dir.join("truth.csv")).unwrap();
    let leaving: Vec<_> = truth
        .iter()
        .filter(|r| r.robot == "epuck-02")
        .map(|r| r.visible)
        .collect();
    assert_eq!(leaving.first(), Some(&1));
    assert_eq!(leaving.last(), Some(&0), "epuck-02 leaves the view");
    assert!(
        truth.iter().any(|r| r.robot == "epuck-07" && r.visible == 0),
        "hand hides epuck-07"
    );
    let calib = Calibration::load(&out_dir.join("camera.toml")).unwrap();
    let c = check_video(&out_dir, &out_dir.join("video.avi"), &truth, &calib, &scenario);
    assert_eq!(c.frames, 8);
    assert!(c.missed.is_empty(), "missed {:?}", c.missed);
    assert!(c.seen_hidden.is_empty(), "seen while hidden {:?}", c.seen_hidden);
    assert!(c.worst_corner_px <= 1.0, "corner error {:.3} px", c.worst_corner_px);
    assert!(
        c.bias[0].abs() <= 0.1 && c.bias[1].abs() <= 0.1,
        "mean corner offset {:?} px",
        c.bias
    );
}

#[test]
fn bad_scenarios_are_refused_with_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let p = common::write(dir.path(), "bad.toml", "name = \"x\"\nfps = -1.0\nduration = 1.0\n");
    let out = common::swarmrig(&[
        "fixture",
        "render",
        "--scenario",
        p.to_str().unwrap(),
        "--out",
        "/tmp/never",
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(common::stderr(&out).contains("bad.toml"), "{}", common::stderr(&out));
}
