//! The server's side: every configured camera's poses and health, received
//! over zenoh and fused into the tracks the control loop runs on.

use std::collections::BTreeSet;
use std::time::{Duration, Instant};

use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::Subscriber;
use zenoh::sample::Sample;
use zenoh::Wait;

use super::msg::{HealthMsg, PosesMsg};
use super::{unix_ns_now, zenoh_config, zerr, NodeError, Role};
use crate::config::Settings;
use crate::geometry::Pose2;
use crate::vision::fuse::{CameraFrame, Fusion, FusionSettings, Sighting};
use crate::vision::{MarkerPose, Tracker, VisionOutput};

/// The remote cameras of a session.
pub struct RemoteCameras {
    _session: zenoh::Session,
    subscriber: Subscriber<FifoChannelHandler<Sample>>,
    names: Vec<String>,
    fusion: Fusion,
    tracker: Tracker,
    start_ns: u64,
    last_t: Option<Duration>,
    unknown: BTreeSet<String>,
}

impl RemoteCameras {
    /// Listen on the configured endpoint for the cameras of `settings`;
    /// session time zero is `start_ns` on the lab clock.
    pub fn open(settings: &Settings, start_ns: u64) -> Result<Self, NodeError> {
        let session = zenoh::open(zenoh_config(&settings.network, Role::Server)?)
            .wait()
            .map_err(zerr("open session"))?;
        let key = format!("swarmrig/{}/camera/*/*", settings.lab);
        let subscriber = session
            .declare_subscriber(key.clone())
            .wait()
            .map_err(zerr("declare subscriber"))?;
        tracing::info!(key = %key, endpoint = %settings.network.endpoint, cameras = settings.cameras.len(), "listening for camera nodes");
        let tags: Vec<u32> = settings.robots.iter().map(|r| r.tag).collect();
        let offsets: Vec<f64> = settings.robots.iter().map(|r| r.heading_offset).collect();
        Ok(Self {
            _session: session,
            subscriber,
            names: settings.cameras.iter().map(|c| c.name.clone()).collect(),
            fusion: Fusion::new(settings.cameras.len(), FusionSettings::default()),
            tracker: Tracker::new(&tags, &offsets, &[], settings.safety.loss_timeout),
            start_ns,
            last_t: None,
            unknown: BTreeSet::new(),
        })
    }

    fn session_time(&self, ns: u64) -> Duration {
        Duration::from_nanos(ns.saturating_sub(self.start_ns))
    }

    /// Wait up to `timeout` for the next fused frame: its tracks, and the
    /// time from the newest capture to now. `None` when nothing new came.
    pub fn next(&mut self, timeout: Duration) -> Result<Option<(VisionOutput, Duration)>, NodeError> {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let got = self.subscriber.recv_timeout(left).map_err(zerr("receive"))?;
            let now = self.session_time(unix_ns_now());
            let mut fresh = false;
            if let Some(sample) = got.as_ref() {
                fresh = self.take(sample, now);
            }
            let out = self.fusion.step(now);
            for c in &out.changes {
                let camera = self.names.get(c.camera).map(String::as_str).unwrap_or("?");
                if c.up {
                    tracing::info!(camera, "camera node up");
                } else {
                    tracing::warn!(camera, "camera node silent for 500 ms: left out; robots only it saw go lost");
                }
            }
            if let Some(t) = out.t.filter(|t| fresh && self.last_t.is_none_or(|l| *t >= l)) {
                self.last_t = Some(t);
                let (tracks, events) = self.tracker.step(t, &out.markers);
                let latency = now.saturating_sub(t);
                let output = VisionOutput {
                    t,
                    detections: Vec::new(),
                    markers: out.markers,
                    tracks,
                    events,
                };
                return Ok(Some((output, latency)));
            }
            if got.is_none() {
                return Ok(None);
            }
        }
    }

    /// Take one message; whether it was a camera's frame.
    fn take(&mut self, sample: &Sample, now: Duration) -> bool {
        let key = sample.key_expr().as_str();
        let bytes = sample.payload().to_bytes();
        let camera_of = |name: &str| self.names.iter().position(|n| n == name);
        if key.ends_with("/poses") {
            let msg: PosesMsg = match serde_json::from_slice(&bytes) {
                Ok(m) => m,
                Err(e) => {
                    tracing::warn!(key, error = %e, "malformed poses message ignored");
                    return false;
                }
            };
            let Some(camera) = camera_of(&msg.camera) else {
                if self.unknown.insert(msg.camera.clone()) {
                    tracing::warn!(camera = %msg.camera, "poses from a camera not in [[cameras]] ignored");
                }
                return false;
            };
            let frame = CameraFrame {
                camera,
                capture: self.session_time(msg.capture_ns),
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
            self.fusion.push(frame, now);
            true
        } else if key.ends_with("/health") {
            if let Ok(msg) = serde_json::from_slice::<HealthMsg>(&bytes) {
                if let Some(camera) = camera_of(&msg.camera) {
                    self.fusion.heard(camera, now);
                }
            }
            false
        } else {
            false
        }
    }
}
