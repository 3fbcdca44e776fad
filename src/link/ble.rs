//! The `ble` link's transport: btleplug (BlueZ over D-Bus on Linux). The
//! robot is found by advertised name or address, connected, its services
//! discovered, and commands are written without response to the configured
//! characteristic (by default the Nordic UART Service's RX).
//!
//! btleplug calls can hang inside BlueZ; every one runs under the link
//! manager's connect or write timeout. A robot that is not found is
//! reported with the list of devices that were seen.

use std::time::Duration;

use btleplug::api::{Central, Characteristic, Manager as _, Peripheral as _, ScanFilter, WriteType};
use btleplug::platform::{Adapter, Manager, Peripheral};

use super::manager::{to_io_error as err, Connector, Transport};
use super::MacAddress;

/// Finds and connects one BLE robot.
#[derive(Debug, Clone)]
pub struct BleConnector {
    /// Advertised name to look for.
    pub name: Option<String>,
    /// Address to look for.
    pub address: Option<MacAddress>,
    /// Characteristic to write.
    pub characteristic: uuid::Uuid,
    /// How long to scan before giving up (keep it below the connect timeout).
    pub scan: Duration,
    /// The local adapter to use (`hci1`); the first one when not named.
    pub adapter: Option<String>,
}

struct BleTransport {
    peripheral: Peripheral,
    characteristic: Characteristic,
}

#[async_trait::async_trait]
impl Transport for BleTransport {
    async fn write_all(&mut self, bytes: &[u8]) -> std::io::Result<()> {
        if !self.peripheral.is_connected().await.map_err(err)? {
            return Err(std::io::Error::new(
                std::io::ErrorKind::NotConnected,
                "BLE robot disconnected",
            ));
        }
        self.peripheral
            .write(&self.characteristic, bytes, WriteType::WithoutResponse)
            .await
            .map_err(err)
    }

    async fn read(&mut self, _buf: &mut [u8]) -> std::io::Result<usize> {
        // Written without response: nothing to read. Wait while connected.
        loop {
            if !self.peripheral.is_connected().await.map_err(err)? {
                return Ok(0);
            }
            tokio::time::sleep(Duration::from_millis(200)).await;
        }
    }
}

impl BleConnector {
    fn wanted(&self) -> String {
        match (&self.name, &self.address) {
            (Some(n), _) => format!("named `{n}`"),
            (None, Some(a)) => format!("at {a}"),
            (None, None) => "(no name or address configured)".into(),
        }
    }

    async fn find(&self, central: &Adapter) -> std::io::Result<Peripheral> {
        central.start_scan(ScanFilter::default()).await.map_err(err)?;
        let deadline = tokio::time::Instant::now() + self.scan;
        let mut seen: Vec<String> = Vec::new();
        loop {
            seen.clear();
            for p in central.peripherals().await.map_err(err)? {
                let props = p.properties().await.map_err(err)?.unwrap_or_default();
                let addr = p.address().to_string();
                let name = props.local_name.clone().unwrap_or_default();
                let by_name = self.name.as_deref().is_some_and(|n| n == name);
                let by_addr = self.address.is_some_and(|a| a.to_string().eq_ignore_ascii_case(&addr));
                if by_name || by_addr {
                    let _ = central.stop_scan().await;
                    return Ok(p);
                }
                seen.push(if name.is_empty() {
                    addr
                } else {
                    format!("{name} ({addr})")
                });
            }
            if tokio::time::Instant::now() >= deadline {
                let _ = central.stop_scan().await;
                let found = if seen.is_empty() {
                    "nothing".to_string()
                } else {
                    seen.join(", ")
                };
                return Err(std::io::Error::new(
                    std::io::ErrorKind::NotFound,
                    format!(
                        "no BLE device {} after scanning {:?}; found: {found}",
                        self.wanted(),
                        self.scan
                    ),
                ));
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    }
}

#[async_trait::async_trait]
impl Connector for BleConnector {
    async fn connect(&self) -> std::io::Result<Box<dyn Transport>> {
        let manager = Manager::new().await.map_err(err)?;
        let mut central = None;
        let mut names = Vec::new();
        for a in manager.adapters().await.map_err(err)? {
            let Some(want) = self.adapter.as_deref() else {
                central = Some(a);
                break;
            };
            // BlueZ describes an adapter as `hci0 (…)`.
            let info = a.adapter_info().await.map_err(err)?;
            let name = info.split_whitespace().next().unwrap_or_default().to_string();
            if want == name {
                central = Some(a);
                break;
            }
            names.push(name);
        }
        let central = central.ok_or_else(|| {
            let wanted = self.adapter.as_deref().map_or("no Bluetooth adapter".to_string(), |a| {
                format!(
                    "no Bluetooth adapter `{a}` (found: {})",
                    if names.is_empty() {
                        "none".into()
                    } else {
                        names.join(", ")
                    }
                )
            });
            std::io::Error::new(std::io::ErrorKind::NotFound, wanted)
        })?;
        let peripheral = self.find(&central).await?;
        if !peripheral.is_connected().await.map_err(err)? {
            peripheral.connect().await.map_err(err)?;
        }
        peripheral.discover_services().await.map_err(err)?;
        let chars = peripheral.characteristics();
        let characteristic = chars
            .iter()
            .find(|c| c.uuid == self.characteristic)
            .cloned()
            .ok_or_else(|| {
                let found: Vec<String> = chars.iter().map(|c| c.uuid.to_string()).collect();
                std::io::Error::new(
                    std::io::ErrorKind::NotFound,
                    format!(
                        "the robot has no characteristic {}; it offers: {}",
                        self.characteristic,
                        if found.is_empty() {
                            "none".into()
                        } else {
                            found.join(", ")
                        }
                    ),
                )
            })?;
        Ok(Box::new(BleTransport {
            peripheral,
            characteristic,
        }))
    }

    fn describe(&self) -> String {
        format!("ble {}", self.wanted())
    }
}
