//! Floor poses from the vision stage agree with the renderer's ground truth:
//! with the true calibration (a check of the pixel convention, the corner
//! order and the marker-height ray intersection), with the true intrinsics
//! and a floor pose from `calibrate floor`, and through the whole chain a lab
//! uses: intrinsics from `calibrate intrinsics` on rendered chessboard views,
//! then `calibrate floor`. The default fixture has a robot spinning in place
//! and one hidden by a hand; a fresh render adds one leaving the view.

use crate::common;

use opencv::prelude::*;
use swarmrig::camera::Calibration;
use swarmrig::config::{self, Overrides};
use swarmrig::fixture::read_truth;
use swarmrig::frames::FrameSource;
use swarmrig::geometry::wrap_angle;
use swarmrig::vision::Vision;

/// The accuracy figures of one localisation run.
#[derive(Debug)]
struct Figures {
    localised: f64,
    median_mm: f64,
    p95_mm: f64,
    heading_deg: f64,
    /// `(frame, robot)` pairs that were seen.
    seen: Vec<(u64, String)>,
}

/// Localise the default fixture with `calib` and check the accuracy targets.
fn check_accuracy(calib: Calibration) -> Figures {
    check_accuracy_in(&common::path("fixtures/default"), calib, Default::default())
}

/// Localise the fixture in `dir` and check the accuracy targets: no robot
/// reported seen while hidden or out of view, ≥ 98 % of visible
/// robot-frames localised, median ≤ 3 mm, p95 ≤ 8 mm, heading median ≤ 1.5°.
fn check_accuracy_in(
    dir: &std::path::Path,
    calib: Calibration,
    detector: swarmrig::vision::DetectorSettings,
) -> Figures {
    let mut settings = config::load(&common::path("configs/demo.toml"), &Overrides::default()).unwrap();
    settings.detector = detector;
    let cal_path = dir.join("camera.toml");
    let mut vision = Vision::new(&settings.vision(), calib, &cal_path).unwrap();
    let truth = read_truth(&dir.join("truth.csv")).unwrap();
    let mut src = FrameSource::open_video(&dir.join("video.avi")).unwrap();
    let mut seen = Vec::new();
    let (mut pos_mm, mut head_deg) = (Vec::new(), Vec::new());
    // Fully visible robot-frames, and how many of them were localised.
    let (mut visible, mut visible_seen) = (0, 0);
    while let Some(f) = src.next_frame().unwrap() {
        let out = vision.step(&f.gray, f.t).unwrap();
        for row in truth.iter().filter(|r| r.frame == f.index) {
            let robot = settings.robots.iter().position(|r| r.name == row.robot).unwrap();
            let tr = &out.tracks[robot];
            // Partly in view (its white border cut by the image edge or a
            // hand): seeing it is allowed, and then its pose must be right.
            // Less than the black square's worth in view: never seen.
            if row.visible == 0 {
                assert!(
                    !tr.seen || row.visible_fraction >= 0.36,
                    "{} seen while hidden in frame {} (fraction {})",
                    row.robot,
                    row.frame,
                    row.visible_fraction
                );
            } else {
                visible += 1;
            }
            if !tr.seen {
                if row.visible == 1 {
                    eprintln!("missed {} in frame {}", row.robot, row.frame);
                }
                continue;
            }
            visible_seen += usize::from(row.visible == 1);
            seen.push((row.frame, row.robot.clone()));
            let p = tr.pose.unwrap();
            pos_mm.push(((p.x - row.x).powi(2) + (p.y - row.y).powi(2)).sqrt() * 1000.0);
            head_deg.push(wrap_angle(p.theta - row.theta).abs().to_degrees());
        }
    }
    let localised = visible_seen as f64 / visible as f64;
    let median = common::percentile(&mut pos_mm, 0.5);
    let p95 = common::percentile(&mut pos_mm, 0.95);
    let head = common::percentile(&mut head_deg, 0.5);
    eprintln!("localised {localised:.3}, median {median:.2} mm, p95 {p95:.2} mm, heading median {head:.2} deg");
    assert!(localised >= 0.98, "{localised}");
    assert!(median <= 3.0, "median {median} mm");
    assert!(p95 <= 8.0, "p95 {p95} mm");
    assert!(head <= 1.5, "heading median {head} deg");
    Figures {
        localised,
        median_mm: median,
        p95_mm: p95,
        heading_deg: head,
        seen,
    }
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
    let dets = swarmrig::vision::TagDetector::new(&swarmrig::vision::DetectorSettings::default())
        .unwrap()
        .detect(&frame.gray)
        .unwrap();
    let mut intrinsics_only = truth.clone();
    intrinsics_only.pose = None;
    let fitted =
        swarmrig::vision::floor_calib::calibrate_floor(&intrinsics_only, &truth.references, &dets, 5.0).unwrap();
    check_accuracy(fitted.calibration);
}

/// Intrinsics from chessboard views rendered through the fixture's camera.
fn calibrated_intrinsics() -> Calibration {
    use swarmrig::camera::chessboard::{calibrate_intrinsics, Board, Limits};
    let scenario = swarmrig::fixture::Scenario::load(&common::path("fixtures/scenarios/default.toml")).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let board = Board::parse("9x6", 0.03).unwrap();
    let paths = swarmrig::fixture::chessboard::render_chessboard_views(&scenario, &board, 12, dir.path()).unwrap();
    let views: Vec<_> = paths
        .into_iter()
        .map(|p| {
            let g = opencv::imgcodecs::imread(p.as_os_str(), opencv::imgcodecs::IMREAD_GRAYSCALE).unwrap();
            (p, g)
        })
        .collect();
    let limits = Limits {
        min_views: 8,
        max_rms_px: 1.0,
    };
    calibrate_intrinsics(&views, &board, &limits).unwrap().calibration
}

/// The floor pose by `calibrate floor` on the first frame of `dir`'s video.
fn floor_pose(dir: &std::path::Path, intrinsics: &Calibration) -> Calibration {
    let refs = Calibration::load(&dir.join("camera.toml")).unwrap().references;
    let mut src = FrameSource::open_video(&dir.join("video.avi")).unwrap();
    let frame = src.next_frame().unwrap().unwrap();
    let dets = swarmrig::vision::TagDetector::new(&swarmrig::vision::DetectorSettings::default())
        .unwrap()
        .detect(&frame.gray)
        .unwrap();
    swarmrig::vision::floor_calib::calibrate_floor(intrinsics, &refs, &dets, 5.0)
        .unwrap()
        .calibration
}

#[test]
fn the_lab_calibration_chain_meets_the_accuracy_targets() {
    let intrinsics = calibrated_intrinsics();
    // The bundled fixture: a spinner and a robot under a hand.
    let dir = common::path("fixtures/default");
    let f = check_accuracy(floor_pose(&dir, &intrinsics));
    eprintln!(
        "chain, default fixture: {:?}",
        (f.localised, f.median_mm, f.p95_mm, f.heading_deg)
    );
    // A fresh render in which epuck-02 drives out of the view at an
    // e-puck2's top speed (0.155 m/s), waits, and comes back.
    let mut scenario = swarmrig::fixture::Scenario::load(&common::path("fixtures/scenarios/default.toml")).unwrap();
    scenario.duration = 4.0;
    scenario.robots[1].motion = swarmrig::fixture::Motion::Waypoints {
        points: vec![
            [0.0, 0.0, 0.6, 180.0],
            [1.8, -0.28, 0.6, 180.0],
            [2.2, -0.28, 0.6, 0.0],
            [4.0, 0.0, 0.6, 0.0],
        ],
    };
    let tmp = tempfile::tempdir().unwrap();
    swarmrig::fixture::render_to_dir(&scenario, tmp.path()).unwrap();
    let truth = read_truth(&tmp.path().join("truth.csv")).unwrap();
    let out_of_view = truth.iter().filter(|r| r.robot == "epuck-02" && r.visible == 0).count();
    assert!(out_of_view >= 5, "epuck-02 leaves the view ({out_of_view} frames)");
    let f = check_accuracy_in(tmp.path(), floor_pose(tmp.path(), &intrinsics), Default::default());
    let back = f
        .seen
        .iter()
        .filter(|(frame, r)| r == "epuck-02" && *frame > 20)
        .count();
    assert!(back > 0, "epuck-02 is found again when it returns");
    eprintln!(
        "chain, leaving the view: {:?}",
        (f.localised, f.median_mm, f.p95_mm, f.heading_deg)
    );
}

#[test]
fn roi_tracking_sees_what_full_frame_detection_sees() {
    let dir = common::path("fixtures/default");
    let calib = Calibration::load(&dir.join("camera.toml")).unwrap();
    let roi = check_accuracy_in(&dir, calib.clone(), Default::default());
    let full = check_accuracy_in(
        &dir,
        calib,
        swarmrig::vision::DetectorSettings {
            roi_tracking: false,
            ..Default::default()
        },
    );
    assert_eq!(roi.seen, full.seen, "the same robot-frames localised");
    assert!((roi.median_mm - full.median_mm).abs() < 0.2, "{roi:?} vs {full:?}");
}

/// The first frame is swept whole at `sweep_decimate`: at the default (2)
/// it finds every robot of the bundled fixture; at 16 (its tags about 1 px
/// wide after decimation) none, and the windows, which only look where a
/// sweep found something, find none either.
#[test]
fn the_first_frame_is_swept_at_the_sweep_decimation() {
    let (dir, mut settings, calib, cal_path) = default_fixture();
    let robots = settings.robots.len();
    let mut seen_in_first_frame = |sweep_decimate: f32| {
        settings.detector.sweep_decimate = sweep_decimate;
        let mut vision = Vision::new(&settings.vision(), calib.clone(), &cal_path).unwrap();
        let f = FrameSource::open_video(&dir.join("video.avi"))
            .unwrap()
            .next_frame()
            .unwrap()
            .unwrap();
        vision
            .step(&f.gray, f.t)
            .unwrap()
            .tracks
            .iter()
            .filter(|t| t.seen)
            .count()
    };
    assert_eq!(seen_in_first_frame(2.0), robots);
    assert_eq!(seen_in_first_frame(16.0), 0);
}

/// A first frame swept at the windows' decimation is measured by its sweep:
/// its detections are the whole-frame detector's, to the last digit, where
/// a window pass after the sweep (the sweep coarser than the windows)
/// measures them again in its mosaic, a little differently. One thread, so
/// that the sweep is the library's detector on the whole frame, as the
/// reference is.
#[test]
fn a_first_frame_swept_at_the_windows_decimation_is_measured_by_its_sweep() {
    use swarmrig::vision::{Detection, TagDetector};
    let (dir, mut settings, calib, cal_path) = default_fixture();
    settings.detector.threads = 1;
    let f = FrameSource::open_video(&dir.join("video.avi"))
        .unwrap()
        .next_frame()
        .unwrap()
        .unwrap();
    let by_id = |mut found: Vec<Detection>| {
        found.sort_by_key(|d| d.id);
        found
    };
    let reference = by_id(TagDetector::new(&settings.detector).unwrap().detect(&f.gray).unwrap());
    let robots = settings.robots.len();
    let first_frame = |sweep_decimate: f32| {
        let mut s = settings.clone();
        s.detector.sweep_decimate = sweep_decimate;
        let mut vision = Vision::new(&s.vision(), calib.clone(), &cal_path).unwrap();
        vision.warm_up().unwrap();
        let out = vision.step(&f.gray, f.t).unwrap();
        assert_eq!(
            out.tracks.iter().filter(|t| t.seen).count(),
            robots,
            "at {sweep_decimate}"
        );
        by_id(out.detections)
    };
    let ids = |found: &[Detection]| found.iter().map(|d| d.id).collect::<Vec<_>>();

    assert_eq!(first_frame(settings.detector.quad_decimate), reference);
    let coarse = first_frame(2.0 * settings.detector.quad_decimate);
    assert_eq!(ids(&coarse), ids(&reference), "the same tags");
    assert_ne!(coarse, reference, "measured again in the windows");
}

/// The default fixture's folder, the demo settings, and its calibration with its path.
fn default_fixture() -> (std::path::PathBuf, config::Settings, Calibration, std::path::PathBuf) {
    let dir = common::path("fixtures/default");
    let settings = config::load(&common::path("configs/demo.toml"), &Overrides::default()).unwrap();
    let cal_path = dir.join("camera.toml");
    let calib = Calibration::load(&cal_path).unwrap();
    (dir, settings, calib, cal_path)
}

/// The rows a frame's windows need, decoded alone (recorded MJPG read in
/// line, as a session at real time reads it; the sweeps from the frames'
/// JPEG images), give the vision stage exactly what whole frames give it,
/// and leave most rows undecoded. The bundled fixture has no restart
/// markers (libjpeg skips the rows between spans).
#[test]
fn decoding_only_the_windows_rows_localises_as_whole_frames_do() {
    let (dir, settings, calib, cal_path) = default_fixture();
    rows_against_whole_frames(&dir, &settings, &calib, &cal_path, false);
}

/// The same with footage as the renderer writes it now, a restart marker
/// every MCU row: only the bands holding wanted rows are decoded.
#[test]
fn decoding_only_the_windows_bands_localises_as_whole_frames_do() {
    let (_, settings, calib, cal_path) = default_fixture();
    let scenario = swarmrig::fixture::Scenario::load(&common::path("fixtures/scenarios/default.toml")).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    swarmrig::fixture::render_to_dir(&scenario, tmp.path()).unwrap();
    rows_against_whole_frames(tmp.path(), &settings, &calib, &cal_path, true);
}

/// Run the vision stage over `dir`'s video twice, on whole frames and on
/// frames decoded only in their windows' rows, and compare every frame;
/// `restarts`: whether the video's frames have restart markers.
fn rows_against_whole_frames(
    dir: &std::path::Path,
    settings: &config::Settings,
    calib: &Calibration,
    cal_path: &std::path::Path,
    restarts: bool,
) {
    let mut whole = Vision::new(&settings.vision(), calib.clone(), cal_path).unwrap();
    let mut parts = Vision::new(&settings.vision(), calib.clone(), cal_path).unwrap();
    let open = || {
        let mut s = FrameSource::open_video(&dir.join("video.avi")).unwrap();
        s.set_gray_only(true);
        s
    };
    let (mut a, mut b) = (open(), open());
    let (mut frames, mut partial, mut rows_decoded, mut rows_total) = (0, 0, 0, 0);
    while let Some(fa) = a.next_frame().unwrap() {
        let spans = match b.size() {
            Some((w, h)) => parts.plan_rows(w as i32, h as i32).unwrap(),
            None => None,
        };
        let fb = match &spans {
            Some(spans) => b.next_frame_rows(spans).unwrap().unwrap(),
            None => b.next_frame().unwrap().unwrap(),
        };
        assert_eq!((fa.index, fa.t), (fb.index, fb.t));
        frames += 1;
        if let Some(spans) = &spans {
            partial += 1;
            let jpeg = fb.jpeg.as_ref().expect("a frame decoded in part keeps its JPEG image");
            let layout = swarmrig::frames::restart::Layout::parse(jpeg.data_bytes().unwrap());
            assert_eq!(layout.is_some(), restarts, "frame {}: restart markers", fa.index);
            for y in 0..fb.gray.rows() {
                let (ours, theirs) = (fb.gray.at_row::<u8>(y).unwrap(), fa.gray.at_row::<u8>(y).unwrap());
                if spans.iter().any(|s| s.contains(&y)) {
                    assert_eq!(ours, theirs, "frame {} row {y}", fa.index);
                    rows_decoded += 1;
                } else {
                    assert!(ours.iter().all(|&v| v == 128), "frame {} row {y} is flat", fa.index);
                }
                rows_total += 1;
            }
        }
        let oa = whole.step(&fa.gray, fa.t).unwrap();
        // A sweep due at a frame decoded in part decodes its JPEG image whole.
        let ob = match &fb.jpeg {
            Some(jpeg) => parts.step_rows(&fb.gray, jpeg, fb.t).unwrap(),
            None => parts.step(&fb.gray, fb.t).unwrap(),
        };
        assert_eq!(fb.jpeg.is_some(), spans.is_some());
        assert_eq!(oa.detections, ob.detections, "frame {}", fa.index);
        assert_eq!(oa.tracks, ob.tracks, "frame {}", fa.index);
    }
    // Only the first frame, swept in line with nothing to track yet, is
    // decoded whole; the frames handed to background sweeps (periodic, and
    // while the hand hides a robot) go with their JPEG images (that a sweep
    // decodes them whole is the sweeper's own test).
    assert_eq!(partial, frames - 1, "{partial} of {frames} frames decoded in part");
    let fraction = f64::from(rows_decoded) / f64::from(rows_total);
    assert!(fraction < 0.8, "{:.0} % of their rows decoded", fraction * 100.0);
    eprintln!(
        "{partial} of {frames} frames decoded in part, {:.0} % of their rows",
        fraction * 100.0
    );
}

/// Lost robots searched for on the sweep thread (as at real time) are found
/// again a frame later: every robot-frame that detection in line sees is
/// seen, except the first frame the hidden robot shows again, which the
/// search finds for the frame after. (Without the search the next back-off
/// sweep would find it, several frames later.)
#[test]
fn lost_robots_searched_apart_are_found_a_frame_later_at_most() {
    let (dir, settings, calib, cal_path) = default_fixture();
    let seen_by = |apart: bool| {
        let mut vision = Vision::new(&settings.vision(), calib.clone(), &cal_path).unwrap();
        if apart {
            vision.search_lost_apart();
        }
        let mut src = FrameSource::open_video(&dir.join("video.avi")).unwrap();
        let mut seen = std::collections::BTreeSet::new();
        while let Some(f) = src.next_frame().unwrap() {
            let out = vision.step(&f.gray, f.t).unwrap();
            for (robot, t) in settings.robots.iter().zip(&out.tracks) {
                if t.seen {
                    seen.insert((f.index, robot.name.clone()));
                }
            }
        }
        seen
    };
    let (in_line, apart) = (seen_by(false), seen_by(true));
    // The first frame epuck-07 shows again after the hand, in line.
    let back = in_line
        .iter()
        .filter(|(f, r)| r == "epuck-07" && *f > 0 && !in_line.contains(&(f - 1, r.clone())))
        .map(|(f, _)| *f)
        .min()
        .expect("epuck-07 is hidden, then seen again");
    let late: Vec<_> = in_line.difference(&apart).cloned().collect();
    eprintln!(
        "searched apart: {} robot-frames seen, {} in line; late: {late:?}",
        apart.len(),
        in_line.len()
    );
    assert_eq!(late, [(back, "epuck-07".to_string())]);
    assert!(apart.contains(&(back + 1, "epuck-07".to_string())));
    assert!(
        apart.is_subset(&in_line),
        "nothing seen that detection in line did not see"
    );
}

/// A packet the row decoder will not decode (here: rows asked past the
/// frame's end) is decoded whole instead, as `next_frame` decodes it.
#[test]
#[allow(clippy::single_range_in_vec_init)] // lists of row spans, of one span here
fn a_frame_the_row_decoder_refuses_is_decoded_whole() {
    let video = common::path("fixtures/default/video.avi");
    let open = || {
        let mut s = FrameSource::open_video(&video).unwrap();
        s.set_gray_only(true);
        s
    };
    let (mut whole, mut rows) = (open(), open());
    // The first frame finds out whether libjpeg reads the packets.
    whole.next_frame().unwrap().unwrap();
    rows.next_frame().unwrap().unwrap();
    assert!(rows.decodes_rows());
    let a = whole.next_frame().unwrap().unwrap();
    let b = rows.next_frame_rows(&[0..10_000]).unwrap().unwrap();
    assert!(b.jpeg.is_none(), "decoded whole");
    assert_eq!(a.index, b.index);
    assert_eq!(opencv::core::norm2_def(&a.gray, &b.gray).unwrap(), 0.0);
    // Rows it can decode: decoded in part, with the JPEG kept.
    let c = rows.next_frame_rows(&[100..200]).unwrap().unwrap();
    assert!(c.jpeg.is_some());
}
