//! Runtime: the async glue that runs the stages as a session.
//!
//! [`pipeline::run_session`] drives frames through vision, the control loop
//! and the links; [`shutdown`] carries signals to it; [`control_loop`] is the
//! pure per-tick core with the safety checks.

mod books;
pub mod control_loop;
mod external;
mod feed;
mod operator_feed;
pub mod pipeline;
pub mod shutdown;
mod sim_feed;
pub mod summary;
mod track_log;

pub use pipeline::{run_session, SessionOptions, Speed, StartupChecks};
pub use shutdown::{Shutdown, ShutdownController, ShutdownKind};
pub use summary::Summary;
pub use track_log::{TrackLog, TrackStream};

use crate::config::Settings;
use crate::link::{dry_run, InProcess, Link, Opened};

/// Why a session could not start or had to stop.
#[derive(Debug, thiserror::Error)]
pub enum RuntimeError {
    /// No calibration configured or given.
    #[error("no calibration: set camera.calibration in the config or pass --calibration")]
    NoCalibration,
    /// The calibration does not belong to this camera.
    #[error(transparent)]
    SizeMismatch(#[from] crate::camera::SizeMismatch),
    /// Calibration problems.
    #[error(transparent)]
    Camera(#[from] crate::camera::CameraError),
    /// Frame source problems.
    #[error(transparent)]
    Frames(#[from] crate::frames::FrameError),
    /// Vision problems.
    #[error(transparent)]
    Vision(#[from] crate::vision::VisionError),
    /// Camera nodes (zenoh) problems.
    #[error(transparent)]
    Nodes(#[from] crate::nodes::NodeError),
    /// A configured link cannot be opened as written.
    #[error(transparent)]
    Link(#[from] crate::link::OpenError),
    /// The start-up checks did not pass (and `--force` was not given).
    #[error("start-up checks failed: {}", problems.join("; "))]
    StartupRefused {
        /// What failed.
        problems: Vec<String>,
    },
    /// The external controller's listener could not open.
    #[error(transparent)]
    Bridge(#[from] crate::bridge::BridgeError),
    /// The virtual rig could not be set up.
    #[error(transparent)]
    Rig(#[from] crate::rig::RigError),
    /// A thread could not be started.
    #[error("cannot start a thread")]
    Thread(#[source] std::io::Error),
    /// The vision thread ended before its stage was built (it panicked:
    /// the panic's message).
    #[error("the vision thread ended before the vision stage was built: {0}")]
    VisionGone(String),
    /// A recording's tracks (`replay --log`) went wrong part-way.
    #[error("{0}")]
    Log(String),
    /// A track log's frames were already read by another session.
    #[error("the recorded tracks were already replayed by another session")]
    LogTaken,
    /// The session stopped on an error after robots were stopped.
    #[error("session aborted after {} frames; every robot was sent stop", summary.frames)]
    Aborted {
        /// What the session did before.
        summary: Box<Summary>,
        /// The error.
        #[source]
        source: Box<RuntimeError>,
    },
}

impl RuntimeError {
    /// Whether the error is about bad input (exit code 2) rather than a failure.
    pub fn is_bad_input(&self) -> bool {
        match self {
            RuntimeError::NoCalibration | RuntimeError::SizeMismatch(_) => true,
            RuntimeError::Log(_) => true,
            RuntimeError::Link(_) => true,
            RuntimeError::StartupRefused { .. } => true,
            RuntimeError::Camera(_) => true,
            RuntimeError::Rig(e) => !matches!(e, crate::rig::RigError::Render(_) | crate::rig::RigError::Truth { .. }),
            RuntimeError::Frames(e) => e.is_bad_input(),
            RuntimeError::Aborted { source, .. } => source.is_bad_input(),
            RuntimeError::Nodes(e) => e.is_bad_input(),
            RuntimeError::Bridge(e) => e.is_bad_input(),
            _ => false,
        }
    }
}

/// Open one link per robot, as configured (after `links.force`). Hardware
/// links are managed ([`crate::link::manager`]); they connect in the
/// background, and this waits up to the connect timeout for them to come up,
/// then logs a start-up report of what connected and what did not.
///
/// `sim` links drive `world` when given (the virtual rig's); otherwise one
/// world is made for them, its robots at the arena's origin facing +x.
pub async fn open_links(
    settings: &Settings,
    sink: &dry_run::Sink,
    mut world: Option<crate::link::sim::SharedWorld>,
) -> Result<Vec<Box<dyn Link>>, RuntimeError> {
    let timing = settings.links.timing();
    let mut links: Vec<Box<dyn Link>> = Vec::with_capacity(settings.robots.len());
    let mut managed = Vec::new();
    for (i, robot) in settings.robots.iter().enumerate() {
        match crate::link::open(settings.effective_link(i), &robot.name, timing)? {
            Opened::Managed(l) => {
                managed.push(l.status());
                links.push(l);
            }
            Opened::InProcess(InProcess::DryRun) => {
                links.push(Box::new(dry_run::DryRunLink::new(&robot.name, sink.clone())));
            }
            Opened::InProcess(InProcess::Sim) => {
                let w = world.get_or_insert_with(|| {
                    let models: Vec<_> = settings.robots.iter().map(|r| r.model.geometry()).collect();
                    let poses = vec![crate::geometry::Pose2::default(); models.len()];
                    crate::link::sim::SimWorld::new(&models, &poses, settings.sim).shared()
                });
                links.push(Box::new(crate::link::sim::SimLink::new(&robot.name, i, w.clone())));
            }
        }
    }
    if !managed.is_empty() {
        let deadline = tokio::time::Instant::now() + timing.connect;
        for rx in &mut managed {
            let _ = tokio::time::timeout_at(deadline, rx.wait_for(|s| s.connected || s.connect_failures > 0)).await;
        }
        for rx in &managed {
            let s = rx.borrow();
            if s.connected {
                tracing::info!(robot = %s.robot, target = %s.target, "start-up: link connected");
            } else {
                tracing::warn!(
                    robot = %s.robot,
                    target = %s.target,
                    error = s.last_error.as_deref().unwrap_or("no answer yet"),
                    "start-up: link not connected; retrying in the background"
                );
            }
        }
    }
    Ok(links)
}
