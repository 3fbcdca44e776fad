//! Known-answer tests of the Foxglove messages.

use std::path::PathBuf;
use std::time::{Duration, UNIX_EPOCH};

use super::*;
use crate::camera::{Calibration, CameraPose, Intrinsics};
use crate::record::msgs::{DetectionMsg, TrackMsg};
use crate::record::setup::{RobotInfo, TeamInfo};

fn setup() -> Setup {
    Setup {
        lab: "test".into(),
        config_path: PathBuf::from("lab.toml"),
        config_text: String::new(),
        arena: [2.0, 1.5],
        teams: vec![TeamInfo {
            name: "red".into(),
            colour: "#ff0000".into(),
            goal: [1.5, 0.5],
            goal_radius: 0.1,
        }],
        robots: ["a", "b", "c"]
            .iter()
            .enumerate()
            .map(|(i, n)| RobotInfo {
                name: n.to_string(),
                tag: i as u32,
                team: 0,
                radius: 0.035,
            })
            .collect(),
        cameras: Vec::new(),
        controller: "segclu".into(),
        start: UNIX_EPOCH + Duration::from_secs(1_766_000_000),
    }
}

fn track(robot: &str, pose: Option<[f64; 3]>, lost: bool) -> TrackMsg {
    TrackMsg {
        robot: robot.into(),
        x: pose.map(|p| p[0]),
        y: pose.map(|p| p[1]),
        theta: pose.map(|p| p[2]),
        seen: !lost,
        lost,
        vx: 0.0,
        vy: 0.0,
    }
}

/// Rotate `v` by the unit quaternion `q`.
fn rotate(q: &Quaternion, v: [f64; 3]) -> [f64; 3] {
    let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q.w, q.x, q.y, q.z));
    let r = q * nalgebra::Vector3::from(v);
    [r.x, r.y, r.z]
}

fn close(a: [f64; 3], b: [f64; 3]) -> bool {
    a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-9)
}

#[test]
fn colours_and_stamps() {
    let c = colour("#ff8000", 0.5);
    assert_eq!((c.r, c.b, c.a), (1.0, 0.0, 0.5));
    assert!((c.g - 128.0 / 255.0).abs() < 1e-12);
    assert_eq!(colour("red", 1.0).r, 0.5, "not #rrggbb: grey");
    let s = stamp(1_766_000_000_250_000_000);
    assert_eq!((s.sec(), s.nsec()), (1_766_000_000, 250_000_000));
}

#[test]
fn robots_are_drawn_with_heading_name_and_loss() {
    let mut scene = Scene::new(&setup());
    let frame = TracksMsg {
        t: 1.0,
        tracks: vec![
            track("a", Some([0.5, 0.5, std::f64::consts::FRAC_PI_2]), false),
            track("b", Some([1.0, 1.0, 0.0]), true),
            track("c", None, true),
        ],
    };
    let update = scene.robots(stamp(0), &frame, false);
    let ids: Vec<&str> = update.entities.iter().map(|e| e.id.as_str()).collect();
    assert_eq!(ids, ["robot/a", "robot/b"], "a robot never seen is not drawn");
    let a = &update.entities[0];
    assert_eq!(a.frame_id, FLOOR);
    assert_eq!(a.texts[0].text, "a");
    assert_eq!(a.cylinders[0].color.as_ref().map(|c| c.r), Some(1.0), "team colour");
    // The arrow points along the heading: +y for θ = π/2.
    let q = a.arrows[0].pose.as_ref().and_then(|p| p.orientation.as_ref()).unwrap();
    assert!(close(rotate(q, [1.0, 0.0, 0.0]), [0.0, 1.0, 0.0]));
    let b = &update.entities[1];
    assert_eq!(b.texts[0].text, "b (lost)");
    assert_eq!(b.cylinders[0].color.as_ref().map(|c| c.r), Some(0.5), "lost: grey");
}

#[test]
fn trails_keep_the_last_seconds_at_a_fixed_spacing() {
    let mut scene = Scene::new(&setup());
    let mut last = None;
    // 20 s at 30 fps along +x.
    for i in 0..600 {
        let t = i as f64 / 30.0;
        let frame = TracksMsg {
            t,
            tracks: vec![track("a", Some([t * 0.01, 0.5, 0.0]), false)],
        };
        last = Some(scene.robots(stamp(0), &frame, true));
    }
    let update = last.unwrap();
    let trail = update.entities.iter().find(|e| e.id == "trail/a").expect("a trail");
    let points = &trail.lines[0].points;
    // 10 s at 0.1 s spacing (frames at 1/30 s: every third one).
    assert!((95..=101).contains(&points.len()), "{}", points.len());
    assert!(points.first().unwrap().x > 0.09, "older points dropped");
    assert!(points.windows(2).all(|w| w[1].x > w[0].x));
}

#[test]
fn statics_draw_the_arena_and_each_goal() {
    let s = Scene::new(&setup()).statics(stamp(0));
    let arena = &s.entities[0];
    assert_eq!(arena.lines[0].points.len(), 4);
    assert_eq!(arena.lines[0].points[2].x, 2.0);
    let goal = s.entities.iter().find(|e| e.id == "goal/red").expect("goal");
    let p = goal.cylinders[0]
        .pose
        .as_ref()
        .and_then(|p| p.position.as_ref())
        .unwrap();
    assert_eq!((p.x, p.y), (1.5, 0.5));
    assert_eq!(goal.cylinders[0].size.as_ref().map(|s| s.x), Some(0.2));
}

#[test]
fn tags_are_outlined_on_the_image_with_their_robot() {
    let d = DetectionsMsg {
        t: 0.0,
        detections: vec![
            DetectionMsg {
                id: 1,
                decision_margin: 50.0,
                corners: [[10.0, 20.0], [30.0, 20.0], [30.0, 40.0], [10.0, 40.0]],
            },
            DetectionMsg {
                id: 99,
                decision_margin: 50.0,
                corners: [[0.0; 2]; 4],
            },
        ],
    };
    let a = annotations(stamp(5), &setup(), &d);
    assert_eq!(a.points.len(), 2);
    assert_eq!(a.points[0].points[1].x, 30.0);
    assert_eq!(a.texts[0].text, "1 b");
    assert_eq!(a.texts[1].text, "99", "no robot carries tag 99");
    assert_eq!(a.points[0].outline_color.as_ref().map(|c| c.g), Some(0.0), "team red");
    assert_eq!(a.points[1].outline_color.as_ref().map(|c| c.g), Some(1.0), "white");
}

#[test]
fn a_camera_looking_down_sits_above_the_floor_looking_down() {
    let cal = Calibration {
        image_width: 1280,
        image_height: 720,
        rms_px: None,
        intrinsics: Some(Intrinsics {
            fx: 900.0,
            fy: 910.0,
            cx: 640.0,
            cy: 360.0,
            dist: [0.1, -0.2, 0.0, 0.0, 0.05],
        }),
        pose: Some(CameraPose::look_at([1.0, 0.75, 2.0], [1.0, 0.75, 0.0], 0.0)),
        homography: None,
        references: Vec::new(),
    };
    let cam = CameraInfo {
        name: "top".into(),
        calibration_path: None,
        calibration_text: None,
        calibration: Some(cal.clone()),
    };
    let tf = transform(stamp(0), &cam).expect("a pose");
    assert_eq!(
        (tf.parent_frame_id.as_str(), tf.child_frame_id.as_str()),
        (FLOOR, "top")
    );
    let t = tf.translation.as_ref().unwrap();
    assert!(close([t.x, t.y, t.z], [1.0, 0.75, 2.0]));
    // The optical axis (camera +z) points down the floor's −z; image +x is floor +x.
    let q = tf.rotation.as_ref().unwrap();
    assert!(close(rotate(q, [0.0, 0.0, 1.0]), [0.0, 0.0, -1.0]));
    assert!(close(rotate(q, [1.0, 0.0, 0.0]), [1.0, 0.0, 0.0]));
    let k = calibration(stamp(0), &cam).expect("intrinsics");
    assert_eq!(k.k, [900.0, 0.0, 640.0, 0.0, 910.0, 360.0, 0.0, 0.0, 1.0]);
    assert_eq!((k.width, k.height, k.d[4]), (1280, 720, 0.05));
    assert_eq!(k.p[5], 910.0);
    let homography_only = CameraInfo {
        calibration: Some(Calibration {
            intrinsics: None,
            pose: None,
            ..cal
        }),
        ..cam
    };
    assert!(transform(stamp(0), &homography_only).is_none());
    assert!(calibration(stamp(0), &homography_only).is_none());
}
