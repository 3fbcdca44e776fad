//! The camera node (`swarmrig camera-node`): one camera's capture,
//! detection and localisation, its floor poses published every frame and
//! its health every 100 ms. Synchronous: zenoh's blocking API, one thread.

use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use zenoh::Wait;

use super::msg::{HealthMsg, PoseMsg, PosesMsg};
use super::{unix_ns_now, zenoh_config, zerr, NodeError, Role};
use crate::camera::Calibration;
use crate::config::Settings;
use crate::frames::{FrameSource, Pace, Pacer, Polled};
use crate::vision::Vision;

/// How a node runs.
#[derive(Debug, Clone)]
pub struct NodeOptions {
    /// Time zero of recorded footage on the lab clock (UNIX ns): frame `t`
    /// is published as captured at `start_ns + t`, at that moment. Lets
    /// several nodes replay their footage in step.
    pub start_ns: u64,
    /// Set to stop after the current frame.
    pub stop: Arc<AtomicBool>,
}

/// What a node did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct NodeReport {
    /// Frames published.
    pub frames: u64,
    /// Frames dropped (behind real time).
    pub dropped: u64,
}

const HEALTH_EVERY: Duration = Duration::from_millis(100);

/// One camera opened for publishing: its source and calibration read and
/// checked against each other, so that a bad camera fails before anything
/// runs.
pub struct CameraNode {
    name: String,
    settings: Settings,
    calib: Calibration,
    calib_path: PathBuf,
    source: FrameSource,
}

impl CameraNode {
    /// Open camera `name` of `settings`' `[[cameras]]`.
    pub fn open(settings: &Settings, name: &str) -> Result<Self, NodeError> {
        let one = settings.for_camera(name).ok_or_else(|| NodeError::UnknownCamera {
            name: name.to_string(),
            known: settings
                .cameras
                .iter()
                .map(|c| c.name.as_str())
                .collect::<Vec<_>>()
                .join(", "),
        })?;
        let calib_path = one.camera.calibration.clone().unwrap_or_default();
        let calib = Calibration::load(&calib_path)?;
        let source = FrameSource::open_camera(&one.camera)?;
        if let Some(size) = source.size() {
            calib
                .check_size(&calib_path, source.describe(), size)
                .map_err(|mismatch| NodeError::SizeMismatch {
                    camera: name.to_string(),
                    mismatch,
                })?;
        }
        Ok(Self {
            name: name.to_string(),
            settings: one,
            calib,
            calib_path,
            source,
        })
    }

    /// The camera's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Capture, detect, localise and publish on `session` until the source
    /// ends or `opts.stop` is set. `key` is the camera's key-expression
    /// prefix ([`Settings::camera_key`]).
    #[tracing::instrument(name = "camera", skip_all, fields(camera = %self.name))]
    pub fn publish(self, session: &zenoh::Session, key: &str, opts: &NodeOptions) -> Result<NodeReport, NodeError> {
        let Self {
            name,
            settings: one,
            calib,
            calib_path,
            mut source,
        } = self;
        let name = name.as_str();
        let (cx, cy) = match calib.intrinsics {
            Some(k) => (k.cx, k.cy),
            None => (0.5 * calib.image_width as f64, 0.5 * calib.image_height as f64),
        };
        let half_diagonal = 0.5 * (calib.image_width as f64).hypot(calib.image_height as f64);
        let mut vision = Vision::new(&one.vision(), calib, &calib_path)?;
        // A node always plays at real time: its first frame comes on the
        // lab clock, so the detectors are warmed before it.
        vision.in_real_time();
        vision.warm_up()?;
        let robots: HashMap<u32, String> = one.robots.iter().map(|r| (r.tag, r.name.clone())).collect();
        let poses = session
            .declare_publisher(format!("{key}/poses"))
            .wait()
            .map_err(zerr("declare poses publisher"))?;
        let health = session
            .declare_publisher(format!("{key}/health"))
            .wait()
            .map_err(zerr("declare health publisher"))?;
        tracing::info!(key = %key, source = %source.describe(), "camera publishing");
        // Recorded footage plays on the lab clock from `start_ns`.
        // A node started late joins in: the frames already due are dropped.
        let start = super::instant_at(opts.start_ns);
        let mut report = NodeReport::default();
        let live = source.is_live();
        let mut pacer = Pacer::new(live, source.fps(), Some(1.0));
        let mut last_capture = None;
        let mut last_health = Instant::now() - HEALTH_EVERY;
        let mut recent: std::collections::VecDeque<Instant> = Default::default();
        let send_health = |report: &NodeReport, recent: &std::collections::VecDeque<Instant>, last: Option<u64>| {
            let msg = HealthMsg {
                camera: name.to_string(),
                frames: report.frames,
                dropped: report.dropped,
                fps: recent.len() as f64,
                last_capture_ns: last,
                sent_ns: unix_ns_now(),
            };
            if let Err(e) = health.put(serde_json::to_vec(&msg).unwrap_or_default()).wait() {
                tracing::warn!(error = %e, "health not published");
            }
        };
        while !opts.stop.load(Ordering::Relaxed) {
            // Bounded waits, so that a stalled camera does not keep the node
            // (or the server's embedded camera thread) from stopping.
            let frame = match source.poll_frame(Duration::from_millis(100))? {
                Polled::Frame(f) => f,
                Polled::Waiting => continue,
                Polled::Ended => break,
            };
            // A live source is stamped on its own clock; footage on the lab clock from `start`.
            let zero = if live { source.epoch() } else { start };
            let pace = pacer.admit(frame.index, frame.t, zero.elapsed());
            report.dropped = pacer.dropped();
            let due = match pace {
                Pace::Late => continue,
                Pace::Process { due } => due,
            };
            let capture_ns = if live {
                // The frame's capture instant (a V4L2 camera's driver
                // timestamp) on the lab clock.
                let age = (source.epoch() + frame.t).elapsed();
                unix_ns_now().saturating_sub(age.as_nanos() as u64)
            } else {
                // Wait for the frame's time, keeping the health beat.
                let due = start + due.unwrap_or_default();
                while Instant::now() < due && !opts.stop.load(Ordering::Relaxed) {
                    if last_health.elapsed() >= HEALTH_EVERY && report.frames > 0 {
                        send_health(&report, &recent, last_capture);
                        last_health = Instant::now();
                    }
                    std::thread::sleep(due.saturating_duration_since(Instant::now()).min(HEALTH_EVERY));
                }
                opts.start_ns + frame.t.as_nanos() as u64
            };
            let out = vision.step(&frame.gray, frame.t)?;
            let msg = PosesMsg {
                camera: name.to_string(),
                frame: frame.index,
                capture_ns,
                sent_ns: unix_ns_now(),
                poses: out
                    .markers
                    .iter()
                    .filter_map(|m| {
                        let robot = robots.get(&m.tag)?;
                        let d = out.detections.iter().find(|d| d.id == m.tag)?;
                        Some(PoseMsg {
                            tag: m.tag,
                            robot: robot.clone(),
                            x: m.pose.x,
                            y: m.pose.y,
                            theta: m.pose.theta,
                            decision_margin: m.decision_margin,
                            side: m.side,
                            edge: (d.center[0] - cx).hypot(d.center[1] - cy) / half_diagonal,
                        })
                    })
                    .collect(),
            };
            poses
                .put(serde_json::to_vec(&msg).unwrap_or_default())
                .wait()
                .map_err(zerr("publish poses"))?;
            vision.after_frame();
            report.frames += 1;
            last_capture = Some(capture_ns);
            let now = Instant::now();
            recent.push_back(now);
            while recent
                .front()
                .is_some_and(|t| now.duration_since(*t) > Duration::from_secs(1))
            {
                recent.pop_front();
            }
            if last_health.elapsed() >= HEALTH_EVERY {
                send_health(&report, &recent, last_capture);
                last_health = now;
            }
        }
        // The last word: the final counts.
        send_health(&report, &recent, last_capture);
        Ok(report)
    }
}

/// Run camera `name` of `settings` as a camera node: its own zenoh session,
/// connected to the server's endpoint, until its source ends or `opts.stop`
/// is set.
pub fn run(settings: &Settings, name: &str, opts: &NodeOptions) -> Result<NodeReport, NodeError> {
    if settings.cameras.iter().any(|c| c.name == name && !c.remote) {
        return Err(NodeError::NotRemote { name: name.to_string() });
    }
    let node = CameraNode::open(settings, name)?;
    let role = Role::Node {
        camera: name.to_string(),
    };
    let session = zenoh::open(zenoh_config(&settings.network, &role)?)
        .wait()
        .map_err(zerr("open session"))?;
    tracing::info!(endpoint = %settings.network.endpoint, "camera node connected");
    let report = node.publish(&session, &settings.camera_key(name), opts);
    let _ = session.close().wait();
    report
}
