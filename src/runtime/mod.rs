//! Runtime: the async glue that runs the stages as a session.
//!
//! [`pipeline::run_session`] drives frames through vision, the control loop
//! and the links; [`shutdown`] carries signals to it; [`control_loop`] is the
//! pure per-tick core with the safety checks.

pub mod control_loop;
pub mod pipeline;
pub mod shutdown;
pub mod summary;

use std::path::PathBuf;

pub use pipeline::{run_session, SessionOptions, Speed};
pub use shutdown::{Shutdown, ShutdownController, ShutdownKind};
pub use summary::Summary;

use crate::config::Settings;
use crate::link::{dry_run, Link, LinkSpec};

/// Why a session could not start or had to stop.
#[derive(Debug, thiserror::Error)]
pub enum RuntimeError {
    /// No calibration configured or given.
    #[error("no calibration: set camera.calibration in the config or pass --calibration")]
    NoCalibration,
    /// The calibration does not belong to this camera.
    #[error(
        "calibration {calibration} is for {}×{} but {source_desc} delivers {}×{}; recalibrate or pick the matching file",
        calib_size.0, calib_size.1, source_size.0, source_size.1
    )]
    ResolutionMismatch {
        /// Calibration file.
        calibration: PathBuf,
        /// Its image size.
        calib_size: (u32, u32),
        /// The frame source.
        source_desc: String,
        /// Its frame size.
        source_size: (u32, u32),
    },
    /// Calibration problems.
    #[error(transparent)]
    Camera(#[from] crate::camera::CameraError),
    /// Frame source problems.
    #[error(transparent)]
    Frames(#[from] crate::frames::FrameError),
    /// Vision problems.
    #[error(transparent)]
    Vision(#[from] crate::vision::VisionError),
    /// A link kind that this build cannot open yet.
    #[error("robot {robot}: link kind `{kind}` is not available yet; use --dry-run")]
    LinkUnavailable {
        /// Robot.
        robot: String,
        /// Kind.
        kind: &'static str,
    },
    /// A thread could not be started.
    #[error("cannot start a thread")]
    Thread(#[source] std::io::Error),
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
            RuntimeError::NoCalibration | RuntimeError::ResolutionMismatch { .. } => true,
            RuntimeError::Camera(_) => true,
            RuntimeError::Frames(crate::frames::FrameError::Open { .. }) => true,
            RuntimeError::Aborted { source, .. } => source.is_bad_input(),
            _ => false,
        }
    }
}

/// Open one link per robot, as configured (after `links.force`).
pub fn open_links(settings: &Settings, sink: &dry_run::Sink) -> Result<Vec<Box<dyn Link>>, RuntimeError> {
    (0..settings.robots.len())
        .map(|i| {
            let robot = &settings.robots[i];
            match settings.effective_link(i) {
                LinkSpec::DryRun => Ok(Box::new(dry_run::DryRunLink::new(&robot.name, sink.clone())) as Box<dyn Link>),
                other => Err(RuntimeError::LinkUnavailable {
                    robot: robot.name.clone(),
                    kind: other.kind().as_str(),
                }),
            }
        })
        .collect()
}
