//! Fusion of several cameras' floor poses into one set of markers, for labs
//! whose arena several cameras cover (Garcia et al.'s "one or more
//! computers"). It sits between [`super::localize`] (one per camera, each
//! calibrated against the same floor reference markers) and
//! [`super::track`], which it feeds as if one camera had seen everything.
//!
//! - **Time alignment.** Each camera's latest frame is kept with its capture
//!   time. A step fuses at the newest capture time among the cameras that
//!   are up; an older sighting (within [`FusionSettings::window`]) is moved
//!   forward along the marker's fused velocity to that time. Cameras that
//!   capture in step are fused frame with frame: [`Fusion::complete`] says
//!   when every camera's frame of the instant is in, and a caller waits for
//!   that up to [`Fusion::sync_wait`].
//! - **Quality weighting.** A sighting's weight falls smoothly from 1 in the
//!   middle of its image to nearly 0 at the image's corners, and with a low
//!   decision margin. Where fields of view overlap the cameras are averaged
//!   with these weights, so a robot crossing a seam hands over from one
//!   camera to the other continuously: no jump, and identities are the
//!   tags', so no swap.
//! - **Health.** A camera that has sent nothing for
//!   [`FusionSettings::camera_timeout`] is down and its sightings no longer
//!   count: robots only it saw stop being seen and go lost in the tracker,
//!   the others keep going.

use std::collections::HashMap;
use std::time::Duration;

use super::localize::MarkerPose;
use crate::geometry::{wrap_angle, Pose2, Vec2};

/// One camera's sighting of one marker.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sighting {
    /// The marker's floor pose as that camera's localiser found it.
    pub marker: MarkerPose,
    /// Distance of the marker's image centre from the principal point,
    /// relative to the half-diagonal of the image: 0 in the middle, 1 in a
    /// corner.
    pub edge: f64,
}

/// Everything one camera saw in one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraFrame {
    /// Index of the camera.
    pub camera: usize,
    /// Capture time on the lab's common clock.
    pub capture: Duration,
    /// Its sightings.
    pub sightings: Vec<Sighting>,
}

/// Fusion parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FusionSettings {
    /// Sightings older than the fusion time by more than this are left out.
    pub window: Duration,
    /// A camera silent for longer is down.
    pub camera_timeout: Duration,
    /// Capture times closer than this are the same instant (cameras
    /// capturing in step).
    pub sync_tolerance: Duration,
    /// The longest a fusion waits for the other cameras' frames of the same
    /// instant ([`Fusion::sync_wait`] also keeps it under a frame period).
    pub sync_wait: Duration,
}

impl Default for FusionSettings {
    fn default() -> Self {
        Self {
            window: Duration::from_millis(100),
            camera_timeout: Duration::from_millis(500),
            sync_tolerance: Duration::from_millis(2),
            sync_wait: Duration::from_millis(25),
        }
    }
}

/// A camera going down or coming back.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HealthChange {
    /// Camera index.
    pub camera: usize,
    /// Up now.
    pub up: bool,
}

/// The result of one fusion step.
#[derive(Debug, Clone, PartialEq)]
pub struct Fused {
    /// The fusion time (newest capture among the cameras up), if any camera
    /// has sent a frame.
    pub t: Option<Duration>,
    /// One fused marker per tag seen.
    pub markers: Vec<MarkerPose>,
    /// Cameras that went down or came back in this step.
    pub changes: Vec<HealthChange>,
}

#[derive(Debug, Clone, Default)]
struct Camera {
    /// When (on the step clock) its last frame arrived.
    heard: Option<Duration>,
    frame: Option<CameraFrame>,
    up: bool,
    /// Its frame period: the smallest recent gap between captures.
    period: Option<Duration>,
}

#[derive(Debug, Clone, Copy)]
struct Motion {
    at: Duration,
    position: Vec2,
    velocity: Vec2,
}

/// Fuses the cameras' frames; a pure core (`push`, then `step`).
#[derive(Debug, Clone)]
pub struct Fusion {
    settings: FusionSettings,
    cameras: Vec<Camera>,
    motion: HashMap<u32, Motion>,
}

/// Weight of a sighting: image position times decision margin.
pub fn weight(s: &Sighting) -> f64 {
    // Smoothstep from 1 at edge ≤ 0.5 to 0.01 at the corner.
    let x = ((s.edge - 0.5) / 0.5).clamp(0.0, 1.0);
    let fade = 1.0 - x * x * (3.0 - 2.0 * x);
    let edge = 0.01 + 0.99 * fade;
    let margin = (s.marker.decision_margin as f64 / 50.0).clamp(0.1, 1.0);
    edge * margin
}

impl Fusion {
    /// Fusion over `cameras` cameras.
    pub fn new(cameras: usize, settings: FusionSettings) -> Self {
        Self {
            settings,
            cameras: vec![Camera::default(); cameras],
            motion: HashMap::new(),
        }
    }

    /// Take a camera's frame, arrived at `now` (step clock). A frame older
    /// than the one held for that camera is ignored.
    pub fn push(&mut self, frame: CameraFrame, now: Duration) {
        let Some(cam) = self.cameras.get_mut(frame.camera) else {
            return;
        };
        cam.heard = Some(now);
        match &cam.frame {
            Some(f) if frame.capture < f.capture => {}
            Some(f) => {
                // A dropped frame widens one gap: follow gaps down at once, up slowly.
                let gap = frame.capture - f.capture;
                if !gap.is_zero() {
                    cam.period = Some(match cam.period {
                        Some(p) if gap > p => p.mul_f64(0.95) + gap.mul_f64(0.05),
                        _ => gap,
                    });
                }
                cam.frame = Some(frame);
            }
            None => cam.frame = Some(frame),
        }
    }

    fn is_up_at(&self, cam: &Camera, now: Duration) -> bool {
        cam.heard
            .is_some_and(|h| now.saturating_sub(h) <= self.settings.camera_timeout)
    }

    /// Whether the frames held are all there is to fuse at the newest
    /// capture time, as of `now`: every camera that is up has sent its frame
    /// of that instant, or will capture none near it (its next frame is due
    /// later). Until then a caller may wait, up to [`Fusion::sync_wait`],
    /// rather than fuse one camera's new frame with another's old one moved
    /// forward.
    pub fn complete(&self, now: Duration) -> bool {
        let up: Vec<&Camera> = self.cameras.iter().filter(|c| self.is_up_at(c, now)).collect();
        let Some(t) = up.iter().filter_map(|c| c.frame.as_ref()).map(|f| f.capture).max() else {
            return true;
        };
        let tol = self.settings.sync_tolerance;
        up.iter().all(|c| match (&c.frame, c.period) {
            (None, _) => true,
            (Some(f), _) if t.saturating_sub(f.capture) <= tol => true,
            (Some(f), Some(p)) => f.capture + p > t + tol,
            (Some(_), None) => false,
        })
    }

    /// How long to wait for a fusion to be [`complete`](Fusion::complete):
    /// `sync_wait`, but under three quarters of the shortest frame period.
    pub fn sync_wait(&self) -> Duration {
        let shortest = self.cameras.iter().filter_map(|c| c.period).min();
        shortest.map_or(self.settings.sync_wait, |p| {
            self.settings.sync_wait.min(p.mul_f64(0.75))
        })
    }

    /// Note that camera `camera` is alive at `now` (a health message)
    /// without a new frame.
    pub fn heard(&mut self, camera: usize, now: Duration) {
        if let Some(cam) = self.cameras.get_mut(camera) {
            cam.heard = Some(now);
        }
    }

    /// Whether camera `i` is up.
    pub fn is_up(&self, i: usize) -> bool {
        self.cameras.get(i).is_some_and(|c| c.up)
    }

    /// Fuse what the cameras that are up at `now` last sent.
    pub fn step(&mut self, now: Duration) -> Fused {
        let mut changes = Vec::new();
        let timeout = self.settings.camera_timeout;
        for (i, cam) in self.cameras.iter_mut().enumerate() {
            let up = cam.heard.is_some_and(|h| now.saturating_sub(h) <= timeout);
            if up != cam.up {
                cam.up = up;
                changes.push(HealthChange { camera: i, up });
            }
        }
        let frames: Vec<&CameraFrame> = self
            .cameras
            .iter()
            .filter(|c| c.up)
            .filter_map(|c| c.frame.as_ref())
            .collect();
        let Some(t) = frames.iter().map(|f| f.capture).max() else {
            return Fused {
                t: None,
                markers: Vec::new(),
                changes,
            };
        };
        // Per tag: Σw·p, Σw·(cos, sin), Σw, Σw·side, best margin.
        #[derive(Default)]
        struct Acc {
            p: Vec2,
            c: f64,
            s: f64,
            w: f64,
            side: f64,
            margin: f32,
        }
        let mut acc: HashMap<u32, Acc> = HashMap::new();
        for f in frames
            .iter()
            .filter(|f| t.saturating_sub(f.capture) <= self.settings.window)
        {
            let lag = t.saturating_sub(f.capture).as_secs_f64();
            for s in &f.sightings {
                let w = weight(s);
                let m = &s.marker;
                let v = self.motion.get(&m.tag).map_or(Vec2::zeros(), |mo| mo.velocity);
                let a = acc.entry(m.tag).or_default();
                a.p += w * (m.pose.position() + v * lag);
                a.c += w * m.pose.theta.cos();
                a.s += w * m.pose.theta.sin();
                a.w += w;
                a.side += w * m.side;
                a.margin = a.margin.max(m.decision_margin);
            }
        }
        let mut markers: Vec<MarkerPose> = acc
            .into_iter()
            .filter(|(_, a)| a.w > 0.0)
            .map(|(tag, a)| {
                let p = a.p / a.w;
                MarkerPose {
                    tag,
                    pose: Pose2::new(p.x, p.y, wrap_angle(a.s.atan2(a.c))),
                    decision_margin: a.margin,
                    side: a.side / a.w,
                }
            })
            .collect();
        markers.sort_by_key(|m| m.tag);
        self.update_motion(t, &markers);
        Fused {
            t: Some(t),
            markers,
            changes,
        }
    }

    /// Velocity of each fused marker (smoothed finite differences); a
    /// marker unseen for over half a second starts again from rest.
    fn update_motion(&mut self, t: Duration, markers: &[MarkerPose]) {
        for m in markers {
            let p = m.pose.position();
            let next = match self.motion.get(&m.tag) {
                Some(prev) if t > prev.at && (t - prev.at) <= Duration::from_millis(500) => {
                    let raw = (p - prev.position) / (t - prev.at).as_secs_f64();
                    Motion {
                        at: t,
                        position: p,
                        velocity: 0.5 * prev.velocity + 0.5 * raw,
                    }
                }
                Some(prev) if t == prev.at => *prev,
                _ => Motion {
                    at: t,
                    position: p,
                    velocity: Vec2::zeros(),
                },
            };
            self.motion.insert(m.tag, next);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sighting(tag: u32, x: f64, y: f64, edge: f64) -> Sighting {
        Sighting {
            marker: MarkerPose {
                tag,
                pose: Pose2::new(x, y, 0.3),
                decision_margin: 60.0,
                side: 0.03,
            },
            edge,
        }
    }

    fn ms(n: u64) -> Duration {
        Duration::from_millis(n)
    }

    /// Camera 0 sees x < 1.2 (its edge at 1.2), camera 1 sees x > 0.8 (its
    /// edge at 0.8); each is biased by ±4 mm.
    fn frames(x: f64, t: Duration) -> Vec<CameraFrame> {
        let mut out = Vec::new();
        if x < 1.2 {
            let edge = 0.3 + 0.7 * (x / 1.2).clamp(0.0, 1.0);
            out.push(CameraFrame {
                camera: 0,
                capture: t,
                sightings: vec![sighting(7, x + 0.004, 0.5, edge)],
            });
        }
        if x > 0.8 {
            let edge = 0.3 + 0.7 * ((2.0 - x) / 1.2).clamp(0.0, 1.0);
            out.push(CameraFrame {
                camera: 1,
                capture: t,
                sightings: vec![sighting(7, x - 0.004, 0.5, edge)],
            });
        }
        out
    }

    #[test]
    fn crossing_the_seam_hands_over_without_a_jump() {
        let mut f = Fusion::new(2, FusionSettings::default());
        let mut last: Option<f64> = None;
        // 0.1 m/s across the arena at 30 fps; both cameras keep publishing.
        for k in 0..600 {
            let t = Duration::from_secs_f64(k as f64 / 30.0);
            let x = 0.2 + 0.1 * t.as_secs_f64();
            for fr in frames(x, t) {
                f.push(fr, t);
            }
            // The other camera's empty frame keeps it up.
            for cam in 0..2 {
                if f.cameras[cam].frame.as_ref().is_none_or(|fr| fr.capture != t) {
                    f.push(
                        CameraFrame {
                            camera: cam,
                            capture: t,
                            sightings: Vec::new(),
                        },
                        t,
                    );
                }
            }
            let out = f.step(t);
            assert_eq!(out.markers.len(), 1, "seen at x = {x}");
            let fx = out.markers[0].pose.x;
            assert!((fx - x).abs() <= 0.0041, "x = {x}: fused {fx}");
            if let Some(prev) = last {
                // Motion per frame is 3.3 mm; a hard switch would add 8 mm.
                let step = fx - prev;
                assert!((step - 0.1 / 30.0).abs() < 0.0012, "x = {x}: step {step}");
            }
            last = Some(fx);
        }
    }

    #[test]
    fn an_older_sighting_is_moved_forward_along_the_fused_velocity() {
        let mut f = Fusion::new(2, FusionSettings::default());
        // Both cameras see the marker moving at 0.2 m/s, in sync.
        for k in 0..10u64 {
            let t = ms(33 * k);
            let x = 0.2 * t.as_secs_f64();
            for cam in 0..2 {
                f.push(
                    CameraFrame {
                        camera: cam,
                        capture: t,
                        sightings: vec![sighting(1, x, 0.0, 0.2)],
                    },
                    t,
                );
            }
            f.step(t);
        }
        // Now camera 1's frame is 33 ms older than camera 0's.
        let t = ms(330);
        f.push(
            CameraFrame {
                camera: 0,
                capture: t,
                sightings: vec![sighting(1, 0.066, 0.0, 0.2)],
            },
            t,
        );
        let out = f.step(t);
        assert_eq!(out.t, Some(t));
        assert!((out.markers[0].pose.x - 0.066).abs() < 0.001, "{:?}", out.markers[0]);
    }

    #[test]
    fn a_silent_camera_goes_down_and_only_its_robots_disappear() {
        let mut f = Fusion::new(2, FusionSettings::default());
        let both = |f: &mut Fusion, t: Duration, cams: &[usize]| {
            for &cam in cams {
                f.push(
                    CameraFrame {
                        camera: cam,
                        capture: t,
                        sightings: vec![sighting(cam as u32, 0.5, 0.5, 0.2), sighting(9, 1.0, 0.5, 0.8)],
                    },
                    t,
                );
            }
        };
        both(&mut f, ms(0), &[0, 1]);
        let out = f.step(ms(0));
        assert_eq!(out.changes.len(), 2);
        assert_eq!(out.markers.iter().map(|m| m.tag).collect::<Vec<_>>(), vec![0, 1, 9]);
        // Camera 1 stops; within its timeout it still counts …
        for k in 1..=15u64 {
            both(&mut f, ms(33 * k), &[0]);
            let out = f.step(ms(33 * k));
            assert!(out.changes.is_empty());
        }
        // … after it, it is down: tag 1 (only camera 1) is gone, tag 9 (both) stays.
        both(&mut f, ms(33 * 16), &[0]);
        let out = f.step(ms(33 * 16));
        assert_eq!(out.changes, vec![HealthChange { camera: 1, up: false }]);
        assert!(!f.is_up(1) && f.is_up(0));
        assert_eq!(out.markers.iter().map(|m| m.tag).collect::<Vec<_>>(), vec![0, 9]);
        // It comes back.
        both(&mut f, ms(33 * 17), &[0, 1]);
        let out = f.step(ms(33 * 17));
        assert_eq!(out.changes, vec![HealthChange { camera: 1, up: true }]);
        assert_eq!(out.markers.len(), 3);
    }

    #[test]
    fn weights_fade_towards_the_corners_and_with_low_margins() {
        let centre = weight(&sighting(0, 0.0, 0.0, 0.0));
        let half = weight(&sighting(0, 0.0, 0.0, 0.5));
        let corner = weight(&sighting(0, 0.0, 0.0, 1.0));
        assert_eq!(centre, half);
        assert!(corner > 0.0 && corner < 0.02 * centre);
        let mut weak = sighting(0, 0.0, 0.0, 0.0);
        weak.marker.decision_margin = 10.0;
        assert!(weight(&weak) < 0.25 * centre);
    }

    fn empty(camera: usize, capture: Duration) -> CameraFrame {
        CameraFrame {
            camera,
            capture,
            sightings: Vec::new(),
        }
    }

    #[test]
    fn cameras_in_step_are_complete_only_when_both_frames_of_an_instant_are_in() {
        let mut f = Fusion::new(2, FusionSettings::default());
        f.push(empty(0, ms(0)), ms(0));
        f.push(empty(1, ms(0)), ms(10));
        for k in 1..4 {
            let t = ms(83 * k);
            f.push(empty(0, t), t);
            // Until the second camera's period is known, and while its frame
            // of this instant is missing, the fusion is not complete.
            assert!(!f.complete(t + ms(10)), "frame {k}: only camera 0's frame is in");
            f.push(empty(1, t), t + ms(10));
            assert!(f.complete(t + ms(10)), "frame {k}: both are in");
        }
        assert_eq!(f.sync_wait(), ms(25));
    }

    #[test]
    fn cameras_out_of_step_do_not_wait_for_each_other() {
        let mut f = Fusion::new(2, FusionSettings::default());
        for k in 0..4 {
            let t = ms(100 * k);
            f.push(empty(0, t), t);
            f.push(empty(1, t + ms(50)), t + ms(50));
        }
        // Camera 1's last frame is at 350 ms, its next due at 450 ms:
        // camera 0's frame at 400 ms has no partner to wait for.
        f.push(empty(0, ms(400)), ms(400));
        assert!(f.complete(ms(400)));
        // A silent camera is not waited for either.
        f.push(empty(0, ms(1000)), ms(1000));
        assert!(f.complete(ms(1000)));
    }

    #[test]
    fn the_wait_stays_under_a_frame_period() {
        let mut f = Fusion::new(1, FusionSettings::default());
        // 60 fps, with one dropped frame: the period is the short gap.
        for t in [0, 17, 50, 67] {
            f.push(empty(0, ms(t)), ms(t));
        }
        assert_eq!(f.sync_wait(), ms(17).mul_f64(0.75));
    }
}
