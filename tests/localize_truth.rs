//! Floor poses from the vision stage agree with the renderer's ground truth
//! when the true calibration is used (a check of the pixel convention, the
//! corner order and the marker-height ray intersection).

mod common;

use swarmrig::camera::Calibration;
use swarmrig::config::{self, Overrides};
use swarmrig::fixture::read_truth;
use swarmrig::frames::FrameSource;
use swarmrig::geometry::wrap_angle;
use swarmrig::vision::Vision;

fn percentile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1]
}

/// Localise the default fixture with `calib` and check the accuracy targets.
fn check_accuracy(calib: Calibration) {
    let settings = config::load(&common::path("configs/demo.toml"), &Overrides::default()).unwrap();
    let cal_path = common::path("fixtures/default/camera.toml");
    let mut vision = Vision::new(&settings, calib, &cal_path).unwrap();
    let truth = read_truth(&common::path("fixtures/default/truth.csv")).unwrap();
    let mut src = FrameSource::open_video(&common::path("fixtures/default/video.avi")).unwrap();
    let (mut pos_mm, mut head_deg) = (Vec::new(), Vec::new());
    let mut visible = 0;
    while let Some(f) = src.next_frame().unwrap() {
        let out = vision.step(&f.gray, f.t).unwrap();
        for row in truth.iter().filter(|r| r.frame == f.index) {
            let robot = settings.robots.iter().position(|r| r.name == row.robot).unwrap();
            let tr = &out.tracks[robot];
            if row.visible == 0 {
                assert!(!tr.seen, "{} seen while hidden in frame {}", row.robot, row.frame);
                continue;
            }
            visible += 1;
            if !tr.seen {
                continue;
            }
            let p = tr.pose.unwrap();
            pos_mm.push(((p.x - row.x).powi(2) + (p.y - row.y).powi(2)).sqrt() * 1000.0);
            head_deg.push(wrap_angle(p.theta - row.theta).abs().to_degrees());
        }
    }
    let localised = pos_mm.len() as f64 / visible as f64;
    let median = percentile(&mut pos_mm, 0.5);
    let p95 = percentile(&mut pos_mm, 0.95);
    let head = percentile(&mut head_deg, 0.5);
    eprintln!("localised {localised:.3}, median {median:.2} mm, p95 {p95:.2} mm, heading median {head:.2} deg");
    assert!(localised >= 0.98, "{localised}");
    assert!(median <= 3.0, "median {median} mm");
    assert!(p95 <= 8.0, "p95 {p95} mm");
    assert!(head <= 1.5, "heading median {head} deg");
}

#[test]
fn default_fixture_poses_match_ground_truth() {
    check_accuracy(Calibration::load(&common::path("fixtures/default/camera.toml")).unwrap());
}

#[test]
fn floor_calibrated_pose_meets_the_accuracy_targets() {
    // True intrinsics, pose from `calibrate floor` on the first frame.
    let truth = Calibration::load(&common::path("fixtures/default/camera.toml")).unwrap();
    let mut src = FrameSource::open_video(&common::path("fixtures/default/video.avi")).unwrap();
    let frame = src.next_frame().unwrap().unwrap();
    let dets = swarmrig::vision::TagDetector::new(&swarmrig::config::DetectorSettings::default())
        .unwrap()
        .detect(&frame.gray)
        .unwrap();
    let mut intrinsics_only = truth.clone();
    intrinsics_only.pose = None;
    let fitted =
        swarmrig::vision::floor_calib::calibrate_floor(&intrinsics_only, &truth.references, &dets, 5.0).unwrap();
    check_accuracy(fitted.calibration);
}
