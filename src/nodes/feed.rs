//! The server's side of `[[cameras]]`: the embedded cameras run on threads
//! of the server and publish on its zenoh session, the remote ones arrive
//! from camera nodes; every camera's poses and health are received the same
//! way and fused into the tracks the control loop runs on.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::Subscriber;
use zenoh::sample::Sample;
use zenoh::Wait;

use super::intake::{Intake, Taken};
use super::node::{CameraNode, NodeOptions, NodeReport};
use super::watch::ZenohRefusals;
use super::{unix_ns_now, zenoh_config, zerr, NodeError, Role};
use crate::config::Settings;
use crate::refusals::Refusals;
use crate::vision::fuse::{Fusion, FusionSettings, HealthChange};
use crate::vision::{Tracker, VisionOutput};

/// What [`FusedCameras::next`] got.
#[derive(Debug)]
pub enum Fused {
    /// A fused frame: its tracks, and the time from the newest capture to now.
    Frame(Box<VisionOutput>, Duration),
    /// Nothing new within the timeout.
    Idle,
    /// Every camera is embedded and their footage has ended.
    Ended,
}

/// One camera of a multi-camera session, as its health messages told.
#[derive(Debug, Clone, Default, serde::Serialize, PartialEq)]
pub struct CameraSummary {
    /// Camera name.
    pub name: String,
    /// Served by a camera node (otherwise embedded in the server).
    pub remote: bool,
    /// Frames it published.
    pub frames: u64,
    /// Frames it dropped (behind real time).
    pub dropped: u64,
    /// Its frame rate over its last second, as last reported.
    pub fps: f64,
    /// Times it went silent (500 ms without a message) and was left out.
    pub silences: u64,
    /// Up at the end.
    pub up: bool,
    /// Its clock's offset from the server's as last estimated (server
    /// minus node, including the network's smallest delay), ms.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub clock_offset_ms: Option<f64>,
}

/// The cameras' health as the server sees it, shared with the session
/// (its summary).
#[derive(Debug, Clone, Default)]
pub struct CameraHealth(Arc<Mutex<Vec<CameraSummary>>>);

impl CameraHealth {
    /// Every configured camera, nothing heard yet.
    pub fn of(settings: &Settings) -> Self {
        let cameras = settings
            .cameras
            .iter()
            .map(|c| CameraSummary {
                name: c.name.clone(),
                remote: c.remote,
                ..Default::default()
            })
            .collect();
        Self(Arc::new(Mutex::new(cameras)))
    }

    /// Every camera's health now.
    pub fn snapshot(&self) -> Vec<CameraSummary> {
        self.0.lock().map(|c| c.clone()).unwrap_or_default()
    }

    /// The index of camera `name` in `[[cameras]]`.
    pub(super) fn index_of(&self, name: &str) -> Option<usize> {
        let all = self.0.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        all.iter().position(|c| c.name == name)
    }

    /// The name of camera `i`.
    pub(super) fn name_of(&self, i: usize) -> String {
        let all = self.0.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        all.get(i).map_or_else(|| "?".into(), |c| c.name.clone())
    }

    pub(super) fn update(&self, camera: usize, f: impl FnOnce(&mut CameraSummary)) {
        if let Ok(mut all) = self.0.lock() {
            if let Some(c) = all.get_mut(camera) {
                f(c);
            }
        }
    }
}

type CameraThread = (String, JoinHandle<Result<NodeReport, NodeError>>);

/// The cameras of a multi-camera session, fused.
pub struct FusedCameras {
    session: zenoh::Session,
    subscriber: Subscriber<FifoChannelHandler<Sample>>,
    /// The embedded cameras still running.
    embedded: Vec<CameraThread>,
    /// Tells the embedded cameras to stop.
    stop: Arc<AtomicBool>,
    /// Whether any camera is a remote node (then the session never ends by itself).
    any_remote: bool,
    /// The first embedded camera's failure, reported when all have ended.
    failure: Option<NodeError>,
    /// Each camera's health, in `[[cameras]]` order: also where its name is kept.
    health: CameraHealth,
    fusion: Fusion,
    tracker: Tracker,
    start_ns: u64,
    last_t: Option<Duration>,
    /// When the oldest frame not fused yet arrived.
    pending: Option<Instant>,
    /// Checks every message before it is used.
    intake: Intake,
    refusals: Refusals,
    /// zenoh's own refusals counted so far ([`super::watch`]).
    zenoh_seen: ZenohRefusals,
}

impl FusedCameras {
    /// Open the embedded cameras of `settings` and start them, and listen on
    /// the configured endpoint for the remote ones (only if there are any);
    /// session time zero is `start_ns` on the lab clock.
    pub fn open(settings: &Settings, start_ns: u64, refusals: Refusals) -> Result<Self, NodeError> {
        // Open every embedded camera first: a bad one fails before anything runs.
        let nodes = settings
            .cameras
            .iter()
            .filter(|c| !c.remote)
            .map(|c| CameraNode::open(settings, &c.name))
            .collect::<Result<Vec<_>, _>>()?;
        let any_remote = settings.cameras.iter().any(|c| c.remote);
        let role = match any_remote {
            true => Role::Server {
                lab: settings.lab.clone(),
                cameras: settings
                    .cameras
                    .iter()
                    .filter(|c| c.remote)
                    .map(|c| c.name.clone())
                    .collect(),
            },
            false => Role::Local,
        };
        let session = zenoh::open(zenoh_config(&settings.network, &role)?)
            .wait()
            .map_err(zerr("open session"))?;
        let key = format!("swarmrig/{}/camera/*/*", settings.lab);
        let subscriber = session
            .declare_subscriber(key.clone())
            .wait()
            .map_err(zerr("declare subscriber"))?;
        match any_remote {
            true => tracing::info!(key = %key, endpoint = %settings.network.endpoint, "listening for camera nodes"),
            false => tracing::info!(key = %key, "embedded cameras only: no network"),
        }
        let tags: Vec<u32> = settings.robots.iter().map(|r| r.tag).collect();
        let offsets: Vec<f64> = settings.robots.iter().map(|r| r.heading_offset).collect();
        let health = CameraHealth::of(settings);
        let mut this = Self {
            session,
            subscriber,
            embedded: Vec::new(),
            stop: Arc::new(AtomicBool::new(false)),
            any_remote,
            failure: None,
            health: health.clone(),
            fusion: Fusion::new(settings.cameras.len(), FusionSettings::default()),
            tracker: Tracker::new(&tags, &offsets, &[], settings.safety.loss_timeout),
            start_ns,
            last_t: None,
            pending: None,
            intake: Intake::new(settings, health.clone(), start_ns, refusals.clone()),
            refusals,
            zenoh_seen: super::watch::counts(),
        };
        // On an error the cameras already started are stopped by `drop`.
        for node in nodes {
            let name = node.name().to_string();
            let key = settings.camera_key(&name);
            let opts = NodeOptions {
                start_ns,
                stop: this.stop.clone(),
            };
            let session = this.session.clone();
            let thread = std::thread::Builder::new()
                .name(format!("camera-{name}"))
                .spawn(move || node.publish(&session, &key, &opts))
                .map_err(NodeError::Thread)?;
            this.embedded.push((name, thread));
        }
        Ok(this)
    }

    fn session_time(&self, ns: u64) -> Duration {
        Duration::from_nanos(ns.saturating_sub(self.start_ns))
    }

    /// Join the embedded cameras that have ended; whether all have.
    fn reap(&mut self) -> bool {
        let mut i = 0;
        while i < self.embedded.len() {
            if !self.embedded[i].1.is_finished() {
                i += 1;
                continue;
            }
            let (camera, thread) = self.embedded.swap_remove(i);
            match thread.join() {
                Ok(Ok(r)) => tracing::info!(camera, frames = r.frames, dropped = r.dropped, "camera footage ended"),
                Ok(Err(e)) => {
                    tracing::error!(camera, error = %crate::errors::chain(&e), "camera failed; robots only it saw go lost");
                    self.failure.get_or_insert(e);
                }
                Err(_) => tracing::error!(camera, "camera thread panicked; robots only it saw go lost"),
            }
        }
        self.embedded.is_empty()
    }

    /// Wait up to `timeout` for the next fused frame. A frame that
    /// arrives is fused once every camera's frame of the same instant is in
    /// ([`Fusion::complete`]), or after [`Fusion::sync_wait`]; a fusion
    /// never goes back in time, nor repeats one.
    pub fn next(&mut self, timeout: Duration) -> Result<Fused, NodeError> {
        let deadline = Instant::now() + timeout;
        loop {
            let until = match self.pending {
                Some(p) => deadline.min(p + self.fusion.sync_wait()),
                None => deadline,
            };
            let got = self
                .subscriber
                .recv_timeout(until.saturating_duration_since(Instant::now()))
                .map_err(zerr("receive"))?;
            let now = self.session_time(unix_ns_now());
            self.note_zenoh_refusals();
            if let Some(sample) = got.as_ref() {
                if self.take(sample, now) && self.pending.is_none() {
                    self.pending = Some(Instant::now());
                }
            }
            let due = self
                .pending
                .is_some_and(|p| self.fusion.complete(now) || p.elapsed() >= self.fusion.sync_wait());
            if due || self.pending.is_none() {
                let out = self.fusion.step(now);
                self.log_health(&out.changes);
                if due {
                    self.pending = None;
                    if let Some(t) = out.t.filter(|t| self.last_t.is_none_or(|l| *t > l)) {
                        self.last_t = Some(t);
                        let (tracks, events) = self.tracker.step(t, &out.markers);
                        let output = VisionOutput {
                            t,
                            detections: Vec::new(),
                            markers: out.markers,
                            tracks,
                            events,
                        };
                        return Ok(Fused::Frame(Box::new(output), now.saturating_sub(t)));
                    }
                }
            }
            if Instant::now() >= deadline {
                if got.is_none() && self.pending.is_none() && self.reap() && !self.any_remote {
                    return match self.failure.take() {
                        Some(e) => Err(e),
                        None => Ok(Fused::Ended),
                    };
                }
                return Ok(Fused::Idle);
            }
        }
    }

    /// Count what zenoh refused since the last look.
    fn note_zenoh_refusals(&mut self) {
        let now = super::watch::counts();
        let seen = self.zenoh_seen;
        let (tls, acl) = (now.tls - seen.tls, now.acl - seen.acl);
        let stranger = now.stranger - seen.stranger;
        self.zenoh_seen = now;
        self.refusals.refuse_n(
            "tls-refused",
            "network",
            tls,
            &"a peer's TLS handshake failed: no certificate, or one the lab's authority did not sign",
        );
        self.refusals.refuse_n(
            "acl-denied",
            "network",
            acl,
            &"a node published on keys that are not its camera's (access control)",
        );
        self.refusals.refuse_n(
            "acl-stranger",
            "network",
            stranger,
            &"a peer with a lab certificate that names no remote camera of this config: all it sends is denied",
        );
    }

    /// The cameras' health, kept up to date from here on.
    pub fn health(&self) -> CameraHealth {
        self.health.clone()
    }

    fn log_health(&self, changes: &[HealthChange]) {
        for c in changes {
            self.health.update(c.camera, |h| {
                h.up = c.up;
                h.silences += u64::from(!c.up);
            });
            let camera = self.health.name_of(c.camera);
            let camera = camera.as_str();
            if c.up {
                tracing::info!(camera, "camera up");
            } else {
                tracing::warn!(camera, "camera silent for 500 ms: left out; robots only it saw go lost");
            }
        }
    }

    /// Take one message; whether it was a camera's frame (checked by the
    /// intake first: [`Intake::take`]).
    fn take(&mut self, sample: &Sample, now: Duration) -> bool {
        // Borrowed unless zenoh holds it in fragments (at most 1 MiB, its limit).
        let bytes = sample.payload().to_bytes();
        let taken = self.intake.take(sample.key_expr().as_str(), &bytes, unix_ns_now());
        match taken {
            Taken::Frame(frame) => {
                self.fusion.push(frame, now);
                true
            }
            Taken::Heard(camera) => {
                self.fusion.heard(camera, now);
                false
            }
            Taken::Nothing => false,
        }
    }
}

impl Drop for FusedCameras {
    /// Stop the embedded cameras and wait for them to finish their frame,
    /// so that no native code runs on after the session.
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for (_, thread) in self.embedded.drain(..) {
            let _ = thread.join();
        }
        let _ = self.session.close().wait();
    }
}
