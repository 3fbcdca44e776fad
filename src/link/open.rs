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

/// Start robot `robot`'s managed link when `spec` is a hardware kind (it
/// connects in the background); `None` for the in-process kinds.
pub fn spawn_managed(spec: LinkSpec, robot: &str, timing: Timing) -> Result<Option<ManagedLink>, OpenError> {
    let (connector, protocol): (Arc<dyn Connector>, _) = match spec {
        LinkSpec::DryRun | LinkSpec::Sim => return Ok(None),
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
            };
            (Arc::new(connector), protocol)
        }
    };
    Ok(Some(ManagedLink::spawn(
        robot,
        connector,
        super::protocol::codec(protocol),
        timing,
    )))
}
