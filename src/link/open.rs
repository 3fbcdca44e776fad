//! From a robot's validated link ([`LinkSpec`]) to the link that drives it.
//!
//! Hardware kinds (`serial`, `rfcomm`, `ble`) become a [`ManagedLink`]: a
//! connector for the link manager and the kind's wire protocol. The in-process
//! kinds (`dry-run`, `sim`) need the session's own resources (the dry-run sink,
//! the simulated world), so the session builds those itself.

use std::path::PathBuf;
use std::sync::Arc;

use super::manager::{Connector, ManagedLink, Timing};
use super::LinkSpec;

/// A configured hardware link that cannot be opened as written.
#[derive(Debug, thiserror::Error)]
pub enum OpenError {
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
}

/// The link kinds that run inside the server and need the session's own
/// resources (the dry-run sink, the simulated world).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InProcess {
    /// Print instead of transmitting.
    DryRun,
    /// A robot of the session's simulated world.
    Sim,
}

/// What a robot's link became.
pub enum Opened {
    /// A hardware link, connecting in the background.
    Managed(Box<ManagedLink>),
    /// An in-process kind, for the session to build.
    InProcess(InProcess),
}

/// Start robot `robot`'s link: a managed link for a hardware kind (it
/// connects in the background), or which in-process kind to build.
pub fn open(spec: LinkSpec, robot: &str, timing: Timing) -> Result<Opened, OpenError> {
    let (connector, protocol): (Arc<dyn Connector>, _) = match spec {
        LinkSpec::DryRun => return Ok(Opened::InProcess(InProcess::DryRun)),
        LinkSpec::Sim => return Ok(Opened::InProcess(InProcess::Sim)),
        LinkSpec::Serial { path, baud, protocol } => {
            if !path.exists() {
                return Err(OpenError::MissingDevice {
                    robot: robot.to_string(),
                    path,
                });
            }
            (Arc::new(super::serial::SerialConnector { path, baud }), protocol)
        }
        LinkSpec::Rfcomm {
            address,
            channel,
            adapter,
            protocol,
        } => (
            Arc::new(super::rfcomm::RfcommConnector {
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
            adapter,
            protocol,
        } => {
            let uuid = characteristic.parse().map_err(|_| OpenError::BadCharacteristic {
                robot: robot.to_string(),
                uuid: characteristic.clone(),
            })?;
            let connector = super::ble::BleConnector {
                name,
                address,
                characteristic: uuid,
                scan: timing.connect.mul_f64(0.8),
                adapter,
            };
            (Arc::new(connector), protocol)
        }
    };
    Ok(Opened::Managed(Box::new(ManagedLink::spawn(
        robot,
        connector,
        super::protocol::codec(protocol),
        timing,
    ))))
}
