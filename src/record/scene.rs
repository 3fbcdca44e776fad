//! The recording's Foxglove messages, built from the session's own: the 3D
//! scene (`foxglove.SceneUpdate`: arena, team goals, each robot as a
//! team-coloured body with a heading arrow and its name, lost robots
//! marked, trails), the tracked poses (`foxglove.PosesInFrame`), each
//! camera's place on the floor (`foxglove.FrameTransform`) and calibration
//! (`foxglove.CameraCalibration`), and the tag outlines on the camera image
//! (`foxglove.ImageAnnotations`). Pure: messages in, messages out.
//!
//! Frames: `floor` is the floor frame of the config (metres, z up); each
//! camera's frame is OpenCV's optical frame (x right, y down, z forward),
//! as Foxglove's image panel expects.

use std::collections::VecDeque;

use foxglove::messages::{
    ArrowPrimitive, CameraCalibration, Color, CubePrimitive, CylinderPrimitive, FrameTransform, ImageAnnotations,
    LinePrimitive, Point2, Point3, PointsAnnotation, Pose, PosesInFrame, Quaternion, SceneEntity, SceneUpdate,
    TextAnnotation, TextPrimitive, Timestamp, Vector3,
};

use super::msgs::{DetectionsMsg, TracksMsg};
use super::setup::{CameraInfo, Setup};

/// The floor frame's id.
pub const FLOOR: &str = "floor";
/// Seconds of trail drawn behind each robot.
pub const TRAIL_S: f64 = 10.0;
/// Spacing of trail points, seconds.
const TRAIL_STEP_S: f64 = 0.1;
/// Height of a robot's body, metres (an e-puck is about 5 cm tall).
const BODY_HEIGHT: f64 = 0.05;

/// A Foxglove timestamp from UNIX nanoseconds.
pub fn stamp(unix_ns: u64) -> Timestamp {
    let sec = u32::try_from(unix_ns / 1_000_000_000).unwrap_or(u32::MAX);
    Timestamp::new(sec, (unix_ns % 1_000_000_000) as u32)
}

/// `#rrggbb` as a colour (grey when it is not one).
pub fn colour(hex: &str, alpha: f64) -> Color {
    let channel = |i: usize| {
        hex.get(i..i + 2)
            .and_then(|h| u8::from_str_radix(h, 16).ok())
            .map_or(0.5, |v| f64::from(v) / 255.0)
    };
    match hex.len() == 7 && hex.starts_with('#') {
        true => Color {
            r: channel(1),
            g: channel(3),
            b: channel(5),
            a: alpha,
        },
        false => grey(alpha),
    }
}

fn grey(a: f64) -> Color {
    Color {
        r: 0.5,
        g: 0.5,
        b: 0.5,
        a,
    }
}

fn yaw(theta: f64) -> Quaternion {
    Quaternion {
        x: 0.0,
        y: 0.0,
        z: (theta / 2.0).sin(),
        w: (theta / 2.0).cos(),
    }
}

fn pose(x: f64, y: f64, z: f64, theta: f64) -> Option<Pose> {
    Some(Pose {
        position: Some(Vector3 { x, y, z }),
        orientation: Some(yaw(theta)),
    })
}

fn entity(ts: Timestamp, id: String) -> SceneEntity {
    SceneEntity {
        timestamp: Some(ts),
        frame_id: FLOOR.into(),
        id,
        ..Default::default()
    }
}

/// The scene: what stays (arena, goals) and each robot's trail.
#[derive(Debug)]
pub struct Scene {
    setup: Setup,
    /// Per robot (config order): recent positions, oldest first, with times.
    trails: Vec<VecDeque<(f64, [f64; 2])>>,
}

impl Scene {
    /// The scene of a session.
    pub fn new(setup: &Setup) -> Self {
        Self {
            trails: vec![VecDeque::new(); setup.robots.len()],
            setup: setup.clone(),
        }
    }

    /// The arena's outline (and its margin) and each team's goal.
    pub fn statics(&self, ts: Timestamp) -> SceneUpdate {
        let [w, h] = self.setup.arena;
        let outline = |corners: [[f64; 2]; 4], thickness: f64, c: Color| LinePrimitive {
            r#type: foxglove::messages::line_primitive::Type::LineLoop as i32,
            pose: pose(0.0, 0.0, 0.0, 0.0),
            thickness,
            points: corners
                .iter()
                .map(|p| Point3 {
                    x: p[0],
                    y: p[1],
                    z: 0.0,
                })
                .collect(),
            color: Some(c),
            ..Default::default()
        };
        let mut arena = entity(ts, "arena".into());
        arena
            .lines
            .push(outline([[0.0, 0.0], [w, 0.0], [w, h], [0.0, h]], 0.01, grey(1.0)));
        arena.cubes.push(CubePrimitive {
            pose: pose(w / 2.0, h / 2.0, -0.001, 0.0),
            size: Some(Vector3 { x: w, y: h, z: 0.001 }),
            color: Some(grey(0.15)),
        });
        let mut entities = vec![arena];
        for team in &self.setup.teams {
            let mut e = entity(ts, format!("goal/{}", team.name));
            let [x, y] = team.goal;
            let d = 2.0 * team.goal_radius;
            e.cylinders.push(CylinderPrimitive {
                pose: pose(x, y, 0.001, 0.0),
                size: Some(Vector3 { x: d, y: d, z: 0.002 }),
                bottom_scale: 1.0,
                top_scale: 1.0,
                color: Some(colour(&team.colour, 0.3)),
            });
            e.texts.push(TextPrimitive {
                pose: pose(x, y, 0.02, 0.0),
                billboard: true,
                font_size: 14.0,
                scale_invariant: true,
                color: Some(colour(&team.colour, 1.0)),
                text: format!("goal {}", team.name),
            });
            entities.push(e);
        }
        SceneUpdate {
            deletions: Vec::new(),
            entities,
        }
    }

    /// The robots of one frame: body, heading arrow and name (a lost robot
    /// grey, at its last pose, named "lost"); a robot never seen is not drawn.
    /// With `trails`, each robot's trail too (they change slowly: the
    /// writer sends them less often).
    pub fn robots(&mut self, ts: Timestamp, tracks: &TracksMsg, trails: bool) -> SceneUpdate {
        let mut entities = Vec::new();
        for tr in &tracks.tracks {
            let Some(i) = self.setup.robots.iter().position(|r| r.name == tr.robot) else {
                continue;
            };
            let (Some(x), Some(y), Some(theta)) = (tr.x, tr.y, tr.theta) else {
                continue;
            };
            if !(x.is_finite() && y.is_finite() && theta.is_finite()) {
                continue;
            }
            let trail = &mut self.trails[i];
            // (A nanosecond's slack: 3 frames at 30 fps are 0.1 s apart, in floating point a hair less.)
            if trail.back().is_none_or(|&(t, _)| tracks.t - t >= TRAIL_STEP_S - 1e-9) {
                trail.push_back((tracks.t, [x, y]));
            }
            while trail.front().is_some_and(|&(t, _)| tracks.t - t > TRAIL_S) {
                trail.pop_front();
            }
            let robot = &self.setup.robots[i];
            let team = self.setup.teams.get(robot.team);
            let body = match (tr.lost, team) {
                (false, Some(team)) => colour(&team.colour, 1.0),
                (false, None) => grey(1.0),
                (true, _) => grey(0.4),
            };
            let mut e = entity(ts, format!("robot/{}", tr.robot));
            let d = 2.0 * robot.radius;
            e.cylinders.push(CylinderPrimitive {
                pose: pose(x, y, BODY_HEIGHT / 2.0, theta),
                size: Some(Vector3 {
                    x: d,
                    y: d,
                    z: BODY_HEIGHT,
                }),
                bottom_scale: 1.0,
                top_scale: 1.0,
                color: Some(body),
            });
            e.arrows.push(ArrowPrimitive {
                pose: pose(x, y, BODY_HEIGHT + 0.005, theta),
                shaft_length: robot.radius,
                shaft_diameter: robot.radius / 4.0,
                head_length: robot.radius / 2.0,
                head_diameter: robot.radius / 2.0,
                color: Some(Color {
                    r: 1.0,
                    g: 1.0,
                    b: 1.0,
                    a: 1.0,
                }),
            });
            e.texts.push(TextPrimitive {
                pose: pose(x, y, BODY_HEIGHT + 0.04, 0.0),
                billboard: true,
                font_size: 12.0,
                scale_invariant: true,
                color: Some(match tr.lost {
                    true => colour("#d62728", 1.0),
                    false => grey(1.0),
                }),
                text: match tr.lost {
                    true => format!("{} (lost)", tr.robot),
                    false => tr.robot.clone(),
                },
            });
            entities.push(e);
            if trails && trail.len() >= 2 {
                let mut e = entity(ts, format!("trail/{}", tr.robot));
                e.lines.push(LinePrimitive {
                    r#type: foxglove::messages::line_primitive::Type::LineStrip as i32,
                    pose: pose(0.0, 0.0, 0.0, 0.0),
                    thickness: 0.005,
                    points: trail
                        .iter()
                        .map(|(_, p)| Point3 {
                            x: p[0],
                            y: p[1],
                            z: 0.002,
                        })
                        .collect(),
                    color: Some(match team {
                        Some(team) => colour(&team.colour, 0.6),
                        None => grey(0.6),
                    }),
                    ..Default::default()
                });
                entities.push(e);
            }
        }
        SceneUpdate {
            deletions: Vec::new(),
            entities,
        }
    }
}

/// The tracked poses of one frame on the floor (robots with a pose, in
/// config order).
pub fn poses(ts: Timestamp, tracks: &TracksMsg) -> PosesInFrame {
    PosesInFrame {
        timestamp: Some(ts),
        frame_id: FLOOR.into(),
        poses: tracks
            .tracks
            .iter()
            .filter_map(|tr| match (tr.x, tr.y, tr.theta) {
                (Some(x), Some(y), Some(th)) if x.is_finite() && y.is_finite() && th.is_finite() => pose(x, y, 0.0, th),
                _ => None,
            })
            .collect(),
    }
}

/// One frame's tags on the image of camera `frame_id`: each outlined (in
/// its robot's team colour, white when it is no robot's) and labelled with
/// its id and robot. `ts` must be the image's timestamp: Foxglove draws an
/// annotation on the image with the same one.
pub fn annotations(ts: Timestamp, setup: &Setup, detections: &DetectionsMsg) -> ImageAnnotations {
    let mut out = ImageAnnotations {
        timestamp: Some(ts),
        ..Default::default()
    };
    for d in &detections.detections {
        let robot = setup.robots.iter().find(|r| r.tag == d.id);
        let c = match robot.and_then(|r| setup.teams.get(r.team)) {
            Some(team) => colour(&team.colour, 1.0),
            None => Color {
                r: 1.0,
                g: 1.0,
                b: 1.0,
                a: 1.0,
            },
        };
        // AprilTag corners already have Foxglove's origin (the top-left
        // corner of the top-left pixel).
        out.points.push(PointsAnnotation {
            timestamp: Some(ts),
            r#type: foxglove::messages::points_annotation::Type::LineLoop as i32,
            points: d.corners.iter().map(|p| Point2 { x: p[0], y: p[1] }).collect(),
            outline_color: Some(c),
            thickness: 2.0,
            ..Default::default()
        });
        let label = match robot {
            Some(r) => format!("{} {}", d.id, r.name),
            None => d.id.to_string(),
        };
        let [x, y] = d
            .corners
            .iter()
            .fold([f64::INFINITY; 2], |m, p| [m[0].min(p[0]), m[1].min(p[1])]);
        out.texts.push(TextAnnotation {
            timestamp: Some(ts),
            position: Some(Point2 { x, y: y - 4.0 }),
            text: label,
            font_size: 14.0,
            text_color: Some(c),
            background_color: Some(Color {
                r: 0.0,
                g: 0.0,
                b: 0.0,
                a: 0.6,
            }),
            ..Default::default()
        });
    }
    out
}

/// Where camera `c` is on the floor (parent `floor`, child the camera's
/// optical frame), from its calibration's floor pose; `None` without one (a
/// homography-only calibration places no camera in 3D).
pub fn transform(ts: Timestamp, c: &CameraInfo) -> Option<FrameTransform> {
    let pose = c.calibration.as_ref()?.pose?;
    // The calibration maps floor → camera (x_c = R x_f + t); the transform
    // is the camera's frame in the floor's: centre −Rᵀt, rotation Rᵀ.
    let r = pose.rotation().transpose();
    let q = nalgebra::UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(r));
    let centre = pose.centre();
    Some(FrameTransform {
        timestamp: Some(ts),
        parent_frame_id: FLOOR.into(),
        child_frame_id: c.name.clone(),
        translation: Some(Vector3 {
            x: centre.x,
            y: centre.y,
            z: centre.z,
        }),
        rotation: Some(Quaternion {
            x: q.i,
            y: q.j,
            z: q.k,
            w: q.w,
        }),
    })
}

/// Camera `c`'s intrinsics as Foxglove (and ROS) write them: plumb-bob
/// distortion (OpenCV's k1, k2, p1, p2, k3); `None` without intrinsics.
pub fn calibration(ts: Timestamp, c: &CameraInfo) -> Option<CameraCalibration> {
    let cal = c.calibration.as_ref()?;
    let k = cal.intrinsics?;
    Some(CameraCalibration {
        timestamp: Some(ts),
        frame_id: c.name.clone(),
        width: cal.image_width,
        height: cal.image_height,
        distortion_model: "plumb_bob".into(),
        d: k.dist.to_vec(),
        k: vec![k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0],
        r: vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: vec![k.fx, 0.0, k.cx, 0.0, 0.0, k.fy, k.cy, 0.0, 0.0, 0.0, 1.0, 0.0],
    })
}

#[cfg(test)]
mod tests;
