//! The server's intake of camera-node messages: every message is checked
//! before it reaches fusion. A camera's identity is the key it arrives on
//! (`swarmrig/<lab>/camera/<name>/<kind>`, which access control lets only
//! that camera's node publish on), and the body must agree with it; the
//! node's clock must agree with the server's ([`super::clock`]); a poses
//! message holds only configured robots, each once, with finite values.
//! Anything else is refused, counted and logged once ([`Refusals`]). Pure:
//! bytes and the time of receipt in, a frame to fuse out.

use std::collections::HashMap;
use std::time::Duration;

use super::clock::{ClockOffset, Verdict};
use super::feed::CameraHealth;
use super::msg::{HealthMsg, PosesMsg, Stamped, MAX_MESSAGE};
use crate::config::Settings;
use crate::geometry::Pose2;
use crate::refusals::Refusals;
use crate::vision::fuse::{CameraFrame, Sighting};
use crate::vision::MarkerPose;

/// How far from the floor's origin a pose may be, metres: beyond it no
/// lab's floor is.
pub const MAX_FLOOR: f64 = 1_000.0;

/// What one message gave.
#[derive(Debug, Clone, PartialEq)]
pub enum Taken {
    /// A camera's frame, to fuse.
    Frame(CameraFrame),
    /// Camera `0` is alive (a health message).
    Heard(usize),
    /// Nothing to use (refused, or nothing new).
    Nothing,
}

/// What a camera's message must agree with to be used.
struct Rules {
    /// This lab's camera keys: `swarmrig/<lab>/camera/`.
    prefix: String,
    /// The configured robots: tag → name.
    robots: HashMap<u32, String>,
    /// How far a node's clock may be from the server's.
    clock_tolerance: Duration,
    /// The oldest a frame may be when it arrives.
    max_age: Duration,
}

/// The checks, with what they remember: each camera's clock.
pub struct Intake {
    rules: Rules,
    /// Each camera's health, in `[[cameras]]` order: also where its name is kept.
    health: CameraHealth,
    /// Session time zero on the lab clock, UNIX ns.
    start_ns: u64,
    /// Each camera's clock offset, in `[[cameras]]` order.
    clocks: Vec<ClockOffset>,
    /// Each camera's clock agreed at its last message.
    clock_ok: Vec<bool>,
    refusals: Refusals,
}

impl Intake {
    /// The intake of `settings`' cameras; `health` is updated from their
    /// health messages, refusals go to `refusals`.
    pub fn new(settings: &Settings, health: CameraHealth, start_ns: u64, refusals: Refusals) -> Self {
        Self {
            rules: Rules {
                prefix: format!("swarmrig/{}/camera/", settings.lab),
                robots: settings.robots.iter().map(|r| (r.tag, r.name.clone())).collect(),
                clock_tolerance: settings.network.clock_tolerance,
                max_age: settings.safety.camera_stall,
            },
            health,
            start_ns,
            clocks: vec![ClockOffset::default(); settings.cameras.len()],
            clock_ok: vec![true; settings.cameras.len()],
            refusals,
        }
    }

    /// Take one message that arrived on `key` at `received_ns` (server
    /// clock) with `payload`. A message is used
    /// only if its key names a configured camera, its body agrees with the
    /// key, the node's clock agrees with the server's and every pose is of a
    /// configured robot; anything else is refused and counted.
    pub fn take(&mut self, key: &str, payload: &[u8], received_ns: u64) -> Taken {
        let Some((name, kind)) = key
            .strip_prefix(self.rules.prefix.as_str())
            .and_then(|rest| rest.split_once('/'))
        else {
            self.refusals
                .refuse("unknown-key", key, &"not a camera key of this lab");
            return Taken::Nothing;
        };
        let Some(camera) = self.health.index_of(name) else {
            self.refusals
                .refuse("unknown-camera", name, &"a camera not in [[cameras]]");
            return Taken::Nothing;
        };
        if payload.len() > MAX_MESSAGE {
            let size = payload.len();
            self.refusals
                .refuse("oversized", name, &format!("{size} bytes (limit {MAX_MESSAGE})"));
            return Taken::Nothing;
        }
        match kind {
            "poses" => {
                let Some(msg) = self.open::<PosesMsg>(key, name, camera, payload, received_ns) else {
                    return Taken::Nothing;
                };
                let verdict = self.clocks[camera].judge(
                    msg.capture_ns,
                    received_ns,
                    self.rules.clock_tolerance,
                    self.rules.max_age,
                );
                match verdict {
                    Verdict::Fresh => {}
                    Verdict::Future => {
                        self.refusals
                            .refuse("capture-in-future", name, &"capture time later than now");
                        return Taken::Nothing;
                    }
                    Verdict::Stale | Verdict::ClockOff => {
                        self.refusals
                            .refuse("capture-stale", name, &"captured too long ago to use");
                        return Taken::Nothing;
                    }
                }
                if let Err(problem) = self.rules.check_poses(&msg) {
                    self.refusals.refuse("poses-invalid", name, &problem);
                    return Taken::Nothing;
                }
                let frame = CameraFrame {
                    camera,
                    capture: Duration::from_nanos(msg.capture_ns.saturating_sub(self.start_ns)),
                    sightings: msg
                        .poses
                        .iter()
                        .map(|p| Sighting {
                            marker: MarkerPose {
                                tag: p.tag,
                                pose: Pose2::new(p.x, p.y, p.theta),
                                decision_margin: p.decision_margin,
                                side: p.side,
                            },
                            edge: p.edge,
                        })
                        .collect(),
                };
                Taken::Frame(frame)
            }
            "health" => {
                let Some(msg) = self.open::<HealthMsg>(key, name, camera, payload, received_ns) else {
                    return Taken::Nothing;
                };
                self.health.update(camera, |h| {
                    h.frames = msg.frames;
                    h.dropped = msg.dropped;
                    h.fps = msg.fps;
                });
                Taken::Heard(camera)
            }
            _ => {
                self.refusals
                    .refuse("unknown-key", key, &"not a camera key of this lab");
                Taken::Nothing
            }
        }
    }

    /// A message of either kind from camera `camera` (`name`), arrived on
    /// `key` at `received_ns`: it must parse, name its key's camera, and come
    /// from a node whose clock (noted from this message too) agrees with the
    /// server's. Refusals are counted.
    fn open<T: Stamped>(
        &mut self,
        key: &str,
        name: &str,
        camera: usize,
        payload: &[u8],
        received_ns: u64,
    ) -> Option<T> {
        let msg: T = match serde_json::from_slice(payload) {
            Ok(m) => m,
            Err(e) => {
                self.refusals.refuse("malformed", name, &e);
                return None;
            }
        };
        if msg.camera() != name {
            let detail = format!("published on {key:?} as camera {:?}", msg.camera());
            self.refusals.refuse("camera-key-mismatch", name, &detail);
            return None;
        }
        self.clocks[camera].observe(received_ns, msg.sent_ns());
        self.clock_agrees(camera).then_some(msg)
    }

    /// Whether camera `camera`'s clock agrees with the server's within the
    /// tolerance; a change either way is logged, and a camera whose clock
    /// does not agree is not heard from (it goes down as if silent).
    fn clock_agrees(&mut self, camera: usize) -> bool {
        let offset = self.clocks[camera].offset_ns();
        let tol = i128::try_from(self.rules.clock_tolerance.as_nanos()).unwrap_or(i128::MAX);
        let ok = offset.is_some_and(|o| i128::from(o).abs() <= tol);
        let offset_ms = offset.map(|o| o as f64 / 1e6);
        self.health.update(camera, |h| h.clock_offset_ms = offset_ms);
        let name = self.health.name_of(camera);
        if ok != self.clock_ok[camera] {
            self.clock_ok[camera] = ok;
            match ok {
                true => tracing::info!(camera = %name, offset_ms, "camera clock agrees with the server's again"),
                false => tracing::warn!(
                    camera = %name,
                    offset_ms,
                    tolerance_ms = self.rules.clock_tolerance.as_secs_f64() * 1e3,
                    "camera clock disagrees with the server's: its frames are refused and it goes down"
                ),
            }
        }
        if !ok {
            self.refusals
                .refuse("clock-offset", &name, &format!("offset {offset_ms:?} ms"));
        }
        ok
    }
}

impl Rules {
    /// Every pose finite and of a configured robot, each robot at most once.
    fn check_poses(&self, msg: &PosesMsg) -> Result<(), String> {
        if msg.poses.len() > self.robots.len() {
            return Err(format!(
                "{} poses for {} configured robots",
                msg.poses.len(),
                self.robots.len()
            ));
        }
        let mut seen = std::collections::HashSet::new();
        for p in &msg.poses {
            match self.robots.get(&p.tag) {
                Some(robot) if *robot == p.robot => {}
                Some(robot) => return Err(format!("tag {} is robot {robot}, not {:?}", p.tag, p.robot)),
                None => return Err(format!("tag {} is no configured robot's", p.tag)),
            }
            if !seen.insert(p.tag) {
                return Err(format!("tag {} twice in one frame", p.tag));
            }
            let finite =
                [p.x, p.y, p.theta, p.side, p.edge].iter().all(|v| v.is_finite()) && p.decision_margin.is_finite();
            if !finite {
                return Err(format!("robot {:?}: a value is not finite", p.robot));
            }
            if p.x.abs() > MAX_FLOOR || p.y.abs() > MAX_FLOOR || !(p.side > 0.0 && p.side <= 1.0) {
                return Err(format!(
                    "robot {:?}: at ({}, {}) with a {} m marker: on no lab's floor",
                    p.robot, p.x, p.y, p.side
                ));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nodes::msg::PoseMsg;
    use crate::vision::fuse::{Fusion, FusionSettings};
    use proptest::prelude::*;

    const T0: u64 = 1_700_000_000_000_000_000;

    fn settings() -> Settings {
        let mut text = String::from(
            "[lab]\nname = \"lab\"\n[arena]\nwidth = 2.0\nheight = 1.0\n[camera]\nsource = \"x.avi\"\n\
             [[teams]]\nname = \"A\"\ngoal = [1.0, 0.5]\n",
        );
        for i in 0..4 {
            text.push_str(&format!("[[robots]]\nname = \"r{i}\"\ntag = {i}\nteam = \"A\"\n"));
        }
        for c in ["left", "right"] {
            text.push_str(&format!(
                "[[cameras]]\nname = \"{c}\"\nsource = \"/dev/video0\"\ncalibration = \"c.toml\"\nremote = true\n"
            ));
        }
        text.push_str("[network]\nendpoint = \"tls/127.0.0.1:7447\"\nkeys = \"keys\"\n");
        crate::config::parse(&text, std::path::Path::new("lab.toml"), &Default::default()).expect("valid")
    }

    fn intake() -> (Intake, Refusals) {
        let s = settings();
        let refusals = Refusals::new();
        (Intake::new(&s, CameraHealth::of(&s), T0, refusals.clone()), refusals)
    }

    fn pose(tag: u32, x: f64, y: f64) -> PoseMsg {
        PoseMsg {
            tag,
            robot: format!("r{tag}"),
            x,
            y,
            theta: 0.1,
            decision_margin: 60.0,
            side: 0.03,
            edge: 0.2,
        }
    }

    fn poses(camera: &str, capture_ns: u64, sent_ns: u64, poses: Vec<PoseMsg>) -> Vec<u8> {
        let msg = PosesMsg {
            camera: camera.into(),
            frame: 1,
            capture_ns,
            sent_ns,
            poses,
        };
        serde_json::to_vec(&msg).unwrap()
    }

    fn take(i: &mut Intake, key: &str, body: &[u8], at: u64) -> Taken {
        i.take(key, body, at)
    }

    #[test]
    fn a_good_frame_passes_and_each_bad_one_is_refused_by_reason() {
        let (mut i, r) = intake();
        let key = "swarmrig/lab/camera/left/poses";
        let now = T0 + 1_000_000_000;
        let good = poses("left", now - 5_000_000, now - 1_000_000, vec![pose(0, 0.5, 0.5)]);
        assert!(matches!(take(&mut i, key, &good, now), Taken::Frame(f) if f.camera == 0 && f.sightings.len() == 1));
        let cases: Vec<(&str, Vec<u8>, &str)> = vec![
            (
                "swarmrig/lab/camera/left/poses",
                poses("right", now, now, vec![]),
                "camera-key-mismatch",
            ),
            (
                "swarmrig/lab/camera/middle/poses",
                poses("middle", now, now, vec![]),
                "unknown-camera",
            ),
            (
                "swarmrig/other/camera/left/poses",
                poses("left", now, now, vec![]),
                "unknown-key",
            ),
            (key, b"{not json".to_vec(), "malformed"),
            (
                key,
                poses("left", now + 3_600_000_000_000, now, vec![]),
                "capture-in-future",
            ),
            (key, poses("left", now - 2_000_000_000, now, vec![]), "capture-stale"),
            (key, poses("left", now, now, vec![pose(9, 0.5, 0.5)]), "poses-invalid"),
            (
                key,
                poses("left", now, now, vec![pose(1, 0.5, 0.5), pose(1, 0.6, 0.5)]),
                "poses-invalid",
            ),
            (key, poses("left", now, now, vec![pose(1, 1e300, 0.5)]), "poses-invalid"),
            (key, vec![b' '; MAX_MESSAGE + 1], "oversized"),
        ];
        for (key, body, reason) in cases {
            let before = r.count(reason);
            assert_eq!(take(&mut i, key, &body, now), Taken::Nothing, "{reason}");
            assert_eq!(r.count(reason), before + 1, "{reason}");
        }
    }

    #[test]
    fn a_node_whose_clock_is_off_is_not_heard_until_it_agrees() {
        let (mut i, r) = intake();
        let key = "swarmrig/lab/camera/right/health";
        let health = |sent_ns: u64| {
            let msg = HealthMsg {
                camera: "right".into(),
                frames: 1,
                dropped: 0,
                fps: 30.0,
                last_capture_ns: None,
                sent_ns,
            };
            serde_json::to_vec(&msg).unwrap()
        };
        let now = T0 + 1_000_000_000;
        assert_eq!(take(&mut i, key, &health(now - 1_000_000), now), Taken::Heard(1));
        // Its clock jumps 200 ms ahead: refused at once.
        assert_eq!(take(&mut i, key, &health(now + 200_000_000), now), Taken::Nothing);
        assert_eq!(r.count("clock-offset"), 1);
        // Back in agreement only once the fast samples have left the window.
        for k in 0..super::super::clock::WINDOW as u64 {
            take(&mut i, key, &health(now + k), now + k + 1_000_000);
        }
        assert_eq!(take(&mut i, key, &health(now), now + 1_000_000), Taken::Heard(1));
    }

    fn any_f64() -> impl Strategy<Value = f64> {
        prop_oneof![
            Just(f64::MAX),
            Just(f64::MIN),
            Just(1e300),
            Just(-0.0),
            Just(f64::MIN_POSITIVE),
            -10.0..10.0f64,
            any::<f64>().prop_filter("JSON numbers are finite", |v| v.is_finite()),
        ]
    }

    proptest! {
        /// Any bytes on any key: never a panic; nothing but a frame of
        /// configured robots' finite poses gets through.
        #[test]
        fn arbitrary_messages_never_panic(
            key in prop_oneof![
                Just("swarmrig/lab/camera/left/poses".to_string()),
                Just("swarmrig/lab/camera/right/health".to_string()),
                "[a-z/]{0,40}",
            ],
            body in proptest::collection::vec(any::<u8>(), 0..300),
        ) {
            let (mut i, _) = intake();
            if let Taken::Frame(f) = take(&mut i, &key, &body, T0) {
                prop_assert!(f.sightings.iter().all(|s| s.marker.pose.x.is_finite() && s.marker.tag < 4));
            }
        }

        /// Well-formed messages with extreme values, through the intake and
        /// fusion: never a panic, and what is fused is finite and on a floor.
        #[test]
        fn extreme_values_never_reach_fusion_as_anything_but_finite(
            received in T0..T0 + 1_000_000_000_000,
            delay in 0u64..10_000_000,
            age in 0u64..1_000_000_000,
            values in proptest::collection::vec((0u32..6, any_f64(), any_f64(), any_f64()), 0..6),
        ) {
            // Clocks that agree (a few ms of delay), frames up to a second old.
            let (sent, capture) = (received - delay, received - delay - age);
            let (mut i, _) = intake();
            let mut fusion = Fusion::new(2, FusionSettings::default());
            let ps = values.iter().map(|&(tag, x, y, side)| PoseMsg { side, ..pose(tag, x, y) }).collect();
            let body = poses("left", capture, sent, ps);
            let now = Duration::from_nanos(received.saturating_sub(T0));
            if let Taken::Frame(f) = take(&mut i, "swarmrig/lab/camera/left/poses", &body, received) {
                fusion.push(f, now);
            }
            let out = fusion.step(now);
            for m in out.markers {
                prop_assert!(m.pose.x.is_finite() && m.pose.y.is_finite() && m.pose.x.abs() <= MAX_FLOOR);
            }
        }
    }
}
