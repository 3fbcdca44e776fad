//! Runtime: the async glue that runs the stages as a session.
//!
//! [`pipeline::run_session`] drives frames through vision, the control loop
//! and the links; [`shutdown`] carries signals to it; [`control_loop`] is the
//! pure per-tick core with the safety checks.

mod books;
pub mod control_loop;
mod feed;
pub mod operator;
pub mod pipeline;
pub mod shutdown;
pub mod summary;

use std::path::PathBuf;

pub use pipeline::{run_session, SessionOptions, Speed, StartupChecks, TrackLog};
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
    /// Camera nodes (zenoh) problems.
    #[error(transparent)]
    Nodes(#[from] crate::nodes::NodeError),
    /// A configured serial device does not exist.
    #[error("robot {robot}: serial device {} does not exist (is it bound with `rfcomm bind`, or plugged in?)", path.display())]
    MissingDevice {
        /// Robot.
        robot: String,
        /// Device path.
        path: PathBuf,
    },
    /// A BLE characteristic that is not a UUID.
    #[error("robot {robot}: characteristic `{uuid}` is not a UUID")]
    BadCharacteristic {
        /// Robot.
        robot: String,
        /// What was configured.
        uuid: String,
    },
    /// The start-up checks did not pass (and `--force` was not given).
    #[error("start-up checks failed: {}", problems.join("; "))]
    StartupRefused {
        /// What failed.
        problems: Vec<String>,
    },
    /// The virtual rig could not be set up.
    #[error(transparent)]
    Rig(#[from] crate::rig::RigError),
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
            RuntimeError::MissingDevice { .. } | RuntimeError::BadCharacteristic { .. } => true,
            RuntimeError::StartupRefused { .. } => true,
            RuntimeError::Camera(_) => true,
            RuntimeError::Rig(e) => !matches!(e, crate::rig::RigError::Render(_) | crate::rig::RigError::Truth { .. }),
            RuntimeError::Frames(crate::frames::FrameError::Open { .. }) => true,
            RuntimeError::Aborted { source, .. } => source.is_bad_input(),
            RuntimeError::Nodes(e) => e.is_bad_input(),
            _ => false,
        }
    }
}

/// The link manager's timing from the configuration.
pub fn link_timing(settings: &Settings) -> crate::link::manager::Timing {
    let l = &settings.links;
    crate::link::manager::Timing {
        connect: l.connect_timeout,
        write: l.write_timeout,
        read: l.read_timeout,
        staleness: l.staleness,
        ..Default::default()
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
    use crate::link::manager::{Connector, ManagedLink};
    use std::sync::Arc;
    let timing = link_timing(settings);
    let mut links: Vec<Box<dyn Link>> = Vec::with_capacity(settings.robots.len());
    let mut managed = Vec::new();
    for (i, robot) in settings.robots.iter().enumerate() {
        // Hardware links: a connector for the link manager, and the protocol.
        let (connector, protocol): (Arc<dyn Connector>, _) = match settings.effective_link(i) {
            LinkSpec::DryRun => {
                links.push(Box::new(dry_run::DryRunLink::new(&robot.name, sink.clone())));
                continue;
            }
            LinkSpec::Sim => {
                let w = world.get_or_insert_with(|| {
                    let models: Vec<_> = settings.robots.iter().map(|r| r.model.geometry()).collect();
                    let poses = vec![crate::geometry::Pose2::default(); models.len()];
                    crate::link::sim::SimWorld::new(&models, &poses, settings.sim).shared()
                });
                links.push(Box::new(crate::link::sim::SimLink::new(&robot.name, i, w.clone())));
                continue;
            }
            LinkSpec::Serial { path, baud, protocol } => {
                if !path.exists() {
                    return Err(RuntimeError::MissingDevice {
                        robot: robot.name.clone(),
                        path,
                    });
                }
                (Arc::new(crate::link::serial::SerialConnector { path, baud }), protocol)
            }
            LinkSpec::Rfcomm {
                address,
                channel,
                adapter,
                protocol,
            } => (
                Arc::new(crate::link::rfcomm::RfcommConnector {
                    address,
                    channel,
                    adapter,
                }),
                protocol,
            ),
            LinkSpec::Ble {
                name,
                address,
                characteristic,
                protocol,
            } => {
                let characteristic = characteristic.parse().map_err(|_| RuntimeError::BadCharacteristic {
                    robot: robot.name.clone(),
                    uuid: characteristic.clone(),
                })?;
                let connector = crate::link::ble::BleConnector {
                    name,
                    address,
                    characteristic,
                    scan: timing.connect.mul_f64(0.8),
                };
                (Arc::new(connector), protocol)
            }
        };
        let l = ManagedLink::spawn(&robot.name, connector, crate::link::protocol::codec(protocol), timing);
        managed.push(l.status());
        links.push(Box::new(l));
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
