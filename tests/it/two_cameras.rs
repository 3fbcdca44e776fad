//! Two overlapping cameras, fused: the renderer films one scene through two
//! cameras (`fixtures/scenarios/two-cameras.toml`), each view goes through
//! the real vision stage with its own calibration, and `vision::fuse`
//! merges the two. Measured against the renderer's ground truth: the fused
//! poses meet the single-camera accuracy targets across the whole arena,
//! the overlap included; no robot jumps at the seam; and when one camera
//! goes silent only the robot that camera alone saw disappears.

use crate::common;

use std::collections::BTreeMap;
use std::time::Duration;

use swarmrig::camera::Calibration;
use swarmrig::config::{self, Overrides};
use swarmrig::fixture::{read_truth, render_to_dir, Scenario, TruthRow};
use swarmrig::frames::FrameSource;
use swarmrig::geometry::wrap_angle;
use swarmrig::vision::fuse::{CameraFrame, Fusion, FusionSettings, Sighting};
use swarmrig::vision::Vision;

/// Every frame of one view as the camera node would send it: the robot
/// markers it localised, each with its place in the image.
fn view_frames(dir: &std::path::Path, camera: usize) -> Vec<CameraFrame> {
    let settings = config::load(&common::path("configs/demo.toml"), &Overrides::default()).unwrap();
    let cal_path = dir.join("camera.toml");
    let calib = Calibration::load(&cal_path).unwrap();
    let k = calib.intrinsics.unwrap();
    let half_diagonal = 0.5 * (calib.image_width as f64).hypot(calib.image_height as f64);
    let robot_tags: Vec<u32> = settings.robots.iter().map(|r| r.tag).collect();
    let mut vision = Vision::new(&settings.vision(), calib, &cal_path).unwrap();
    let mut src = FrameSource::open_video(&dir.join("video.avi")).unwrap();
    let mut frames = Vec::new();
    while let Some(f) = src.next_frame().unwrap() {
        let out = vision.step(&f.gray, f.t).unwrap();
        let sightings = out
            .markers
            .iter()
            .filter(|m| robot_tags.contains(&m.tag))
            .map(|m| {
                let d = out.detections.iter().find(|d| d.id == m.tag).expect("its detection");
                let edge = (d.center[0] - k.cx).hypot(d.center[1] - k.cy) / half_diagonal;
                Sighting { marker: *m, edge }
            })
            .collect();
        frames.push(CameraFrame {
            camera,
            capture: f.t,
            sightings,
        });
    }
    frames
}

#[test]
fn two_overlapping_cameras_fuse_into_one_floor_frame_without_seams() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = Scenario::load(&common::path("fixtures/scenarios/two-cameras.toml")).unwrap();
    assert_eq!(scenario.views.len(), 2);
    render_to_dir(&scenario, dir.path()).unwrap();
    let left = view_frames(&dir.path().join("left"), 0);
    let right = view_frames(&dir.path().join("right"), 1);
    assert_eq!(left.len(), right.len());
    let truth: Vec<TruthRow> = read_truth(&dir.path().join("left/truth.csv")).unwrap();
    let tag_of: BTreeMap<String, u32> = truth.iter().map(|r| (r.robot.clone(), r.tag)).collect();

    // The overlap: robots both cameras saw in the same frame.
    let both: usize = left
        .iter()
        .zip(&right)
        .map(|(l, r)| {
            l.sightings
                .iter()
                .filter(|s| r.sightings.iter().any(|o| o.marker.tag == s.marker.tag))
                .count()
        })
        .sum();
    assert!(both >= 30, "robot-frames in the overlap: {both}");

    let mut fusion = Fusion::new(2, FusionSettings::default());
    let (mut pos_mm, mut head_deg) = (Vec::new(), Vec::new());
    let mut last: BTreeMap<u32, ([f64; 2], [f64; 2])> = BTreeMap::new();
    let mut worst_jump: f64 = 0.0;
    for (frame, (l, r)) in left.iter().zip(&right).enumerate() {
        let now = l.capture;
        fusion.push(l.clone(), now);
        fusion.push(r.clone(), now);
        let fused = fusion.step(now);
        for row in truth.iter().filter(|t| t.frame == frame as u64) {
            let tag = tag_of[&row.robot];
            let m = fused.markers.iter().find(|m| m.tag == tag);
            // Every robot is inside one view or both: always fused.
            let Some(m) = m else {
                let seen = |f: &CameraFrame| f.sightings.iter().map(|s| s.marker.tag).collect::<Vec<_>>();
                panic!(
                    "{} (tag {tag}) not fused in frame {frame}: left saw {:?}, right {:?}; truth {row:?}",
                    row.robot,
                    seen(l),
                    seen(r)
                );
            };
            let err = [m.pose.x - row.x, m.pose.y - row.y];
            pos_mm.push(err[0].hypot(err[1]) * 1000.0);
            head_deg.push(wrap_angle(m.pose.theta - row.theta).abs().to_degrees());
            // A jump: the fused motion between frames differs from the true motion.
            if let Some((prev_fused, prev_true)) = last.get(&tag) {
                let df = [m.pose.x - prev_fused[0], m.pose.y - prev_fused[1]];
                let dt = [row.x - prev_true[0], row.y - prev_true[1]];
                worst_jump = worst_jump.max((df[0] - dt[0]).hypot(df[1] - dt[1]));
            }
            last.insert(tag, ([m.pose.x, m.pose.y], [row.x, row.y]));
        }
    }
    let median = common::percentile(&mut pos_mm, 0.5);
    let p95 = common::percentile(&mut pos_mm, 0.95);
    let head = common::percentile(&mut head_deg, 0.5);
    eprintln!(
        "fused: median {median:.2} mm, p95 {p95:.2} mm, heading median {head:.2} deg, worst jump {:.2} mm, {both} robot-frames in the overlap",
        worst_jump * 1000.0
    );
    // The single-camera targets (tests/it/localize_truth.rs).
    assert!(median <= 3.0, "median {median} mm");
    assert!(p95 <= 8.0, "p95 {p95} mm");
    assert!(head <= 1.5, "heading median {head} deg");
    // Crossing the seam: nothing beyond the per-frame noise.
    assert!(worst_jump <= 0.006, "worst jump {worst_jump} m");

    // The right camera goes silent after frame 24. Its last sightings age
    // out of the fusion window at once; within 500 ms the camera itself is
    // down. From then on only epuck-12 (tag 11, right only) is missing, and
    // epuck-06 (tag 5, left only) is there throughout.
    let mut fusion = Fusion::new(2, FusionSettings::default());
    let mut down_at = None;
    for (frame, (l, r)) in left.iter().zip(&right).enumerate() {
        let now = l.capture;
        fusion.push(l.clone(), now);
        if frame <= 24 {
            fusion.push(r.clone(), now);
        }
        let fused = fusion.step(now);
        if fused.changes.iter().any(|c| c.camera == 1 && !c.up) {
            down_at = Some(now);
        }
        let tags: Vec<u32> = fused.markers.iter().map(|m| m.tag).collect();
        assert!(tags.contains(&5), "epuck-06 (left only) stays, frame {frame}");
        if now.saturating_sub(left[24].capture) > FusionSettings::default().window {
            assert!(
                !tags.contains(&11),
                "epuck-12 (right only) is not carried on, frame {frame}"
            );
        }
        if down_at.is_some() {
            assert!(!fusion.is_up(1) && fusion.is_up(0));
            // Whatever the left camera sees is still fused.
            assert_eq!(tags.len(), l.sightings.len(), "frame {frame}");
        }
    }
    let down_at = down_at.expect("the silent camera is noticed");
    let noticed = down_at - left[24].capture;
    assert!(
        noticed > Duration::from_millis(400) && noticed <= Duration::from_millis(600),
        "noticed after {noticed:?} (frames every 83 ms)"
    );
}
