//! The link stage's settings: `[links]` (shared by every robot), each robot's
//! `link` table, and `[sim]` (the simulated robots behind `sim` links).
//!
//! A new link kind adds a [`LinkKind`] and a [`LinkSpec`] variant, the fields it needs to
//! [`LinkSection`] and their check to [`LinkSection::validate`], and its connector to
//! `link::manager` (or its own `Link`).

use std::path::PathBuf;
use std::time::Duration;

use serde::Deserialize;

use super::sim::SimParams;
use super::{LinkKind, LinkSpec, MacAddress, Protocol, NUS_RX_CHARACTERISTIC};
use crate::checks::Problems;

/// Most active classic-Bluetooth links one adapter holds (one piconet).
pub const MAX_LINKS_PER_ADAPTER: usize = 7;

/// `[links]`, validated.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkSettings {
    /// Every robot forced onto this kind, if set.
    pub force: Option<LinkKind>,
    /// Connect timeout.
    pub connect_timeout: Duration,
    /// Write timeout.
    pub write_timeout: Duration,
    /// Read timeout.
    pub read_timeout: Duration,
    /// Commands older than this are not sent after a reconnect.
    pub staleness: Duration,
    /// Failed exchanges in a row (read windows of silence) that make a link reconnect.
    pub max_failed_exchanges: u32,
    /// A connection answered for this long resets the reconnect back-off.
    pub healthy_after: Duration,
}

/// `[links]` as written, every field defaulted.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LinksSection {
    /// Force every robot onto one link kind (for example `dry-run`).
    pub force: Option<String>,
    /// Connect timeout, ms.
    pub connect_timeout_ms: u64,
    /// Write timeout, ms.
    pub write_timeout_ms: u64,
    /// Read timeout, ms.
    pub read_timeout_ms: u64,
    /// Commands older than this are not sent after a reconnect, ms.
    pub staleness_ms: u64,
    /// Failed exchanges in a row that make a link reconnect.
    pub max_failed_exchanges: u32,
    /// A connection answered for this long resets the reconnect back-off, ms.
    pub healthy_after_ms: u64,
}

impl Default for LinksSection {
    fn default() -> Self {
        Self {
            force: None,
            connect_timeout_ms: 5000,
            write_timeout_ms: 200,
            read_timeout_ms: 500,
            staleness_ms: 100,
            max_failed_exchanges: 3,
            healthy_after_ms: 5000,
        }
    }
}

impl LinkSettings {
    /// The link manager's timing from these settings.
    pub fn timing(&self) -> super::manager::Timing {
        super::manager::Timing {
            connect: self.connect_timeout,
            // A tty bound with `rfcomm bind` pages the robot on the first write.
            first_answer: self.connect_timeout,
            write: self.write_timeout,
            read: self.read_timeout,
            max_failures: self.max_failed_exchanges,
            healthy_after: self.healthy_after,
            staleness: self.staleness,
            ..Default::default()
        }
    }
}

impl LinksSection {
    /// Check every field.
    pub fn validate(&self, p: &mut Problems) -> LinkSettings {
        let force = self
            .force
            .as_deref()
            .and_then(|k| k.parse::<LinkKind>().map_err(|e| p.add("force", e)).ok());
        LinkSettings {
            force,
            connect_timeout: p.ms_in("connect_timeout_ms", self.connect_timeout_ms, 1, 60_000),
            write_timeout: p.ms_in("write_timeout_ms", self.write_timeout_ms, 1, 10_000),
            read_timeout: p.ms_in("read_timeout_ms", self.read_timeout_ms, 1, 10_000),
            staleness: p.ms_in("staleness_ms", self.staleness_ms, 1, 10_000),
            max_failed_exchanges: {
                if !(1..=20).contains(&self.max_failed_exchanges) {
                    p.add("max_failed_exchanges", "must be between 1 and 20");
                }
                self.max_failed_exchanges.clamp(1, 20)
            },
            healthy_after: p.ms_in("healthy_after_ms", self.healthy_after_ms, 1, 600_000),
        }
    }
}

/// One robot's `link` table as written: the fields of every kind, each optional.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LinkSection {
    /// Link kind.
    pub kind: String,
    /// Serial device path (`serial`).
    pub path: Option<String>,
    /// Baud rate (`serial`).
    pub baud: Option<u32>,
    /// Bluetooth MAC address (`rfcomm`, optionally `ble`).
    pub address: Option<String>,
    /// RFCOMM channel (`rfcomm`).
    pub channel: Option<u8>,
    /// Advertised name (`ble`).
    pub name: Option<String>,
    /// GATT characteristic UUID to write (`ble`).
    pub characteristic: Option<String>,
    /// Wire protocol: `epuck1-ascii`, `epuck1-binary`, `epuck2`, `nus-line`.
    pub protocol: Option<String>,
}

impl Default for LinkSection {
    fn default() -> Self {
        Self {
            kind: LinkKind::DryRun.as_str().into(),
            path: None,
            baud: None,
            address: None,
            channel: None,
            name: None,
            characteristic: None,
            protocol: None,
        }
    }
}

impl LinkSection {
    /// Check the table of robot `robot`, whose classic-Bluetooth links go through
    /// `adapter` (default `hci0`); a broken table validates to a dry-run link.
    pub fn validate(&self, robot: &str, adapter: Option<&str>, p: &mut Problems) -> LinkSpec {
        let kind = match self.kind.parse::<LinkKind>() {
            Ok(k) => k,
            Err(e) => {
                p.add("kind", format!("robot `{robot}`: {e}"));
                return LinkSpec::DryRun;
            }
        };
        let protocol = match &self.protocol {
            None => Protocol::default_for(kind),
            Some(s) => s.parse::<Protocol>().unwrap_or_else(|e| {
                p.add("protocol", format!("robot `{robot}`: {e}"));
                Protocol::default_for(kind)
            }),
        };
        let mut mac = |field: &str, value: &str| -> Option<MacAddress> {
            value
                .parse::<MacAddress>()
                .map_err(|e| p.add(field, format!("robot `{robot}`: {e}")))
                .ok()
        };
        match kind {
            LinkKind::DryRun => LinkSpec::DryRun,
            LinkKind::Sim => LinkSpec::Sim,
            LinkKind::Serial => match &self.path {
                Some(path) if !path.trim().is_empty() => LinkSpec::Serial {
                    path: PathBuf::from(path),
                    baud: self.baud.unwrap_or(115_200),
                    protocol,
                },
                _ => {
                    p.add(
                        "path",
                        format!("robot `{robot}`: a serial link needs `path`, e.g. /dev/rfcomm0"),
                    );
                    LinkSpec::DryRun
                }
            },
            LinkKind::Rfcomm => {
                let address = match &self.address {
                    Some(a) => mac("address", a),
                    None => {
                        p.add("address", format!("robot `{robot}`: an rfcomm link needs `address`"));
                        None
                    }
                };
                match address {
                    Some(address) => LinkSpec::Rfcomm {
                        address,
                        // e-puck2: the ESP32's RFCOMM channel 2 ("UART") reaches the
                        // main processor (channel 1 is its GDB server); e-puck1: 1.
                        channel: self.channel.unwrap_or(match protocol {
                            Protocol::Epuck2 => 2,
                            _ => 1,
                        }),
                        adapter: adapter.unwrap_or("hci0").to_string(),
                        protocol,
                    },
                    None => LinkSpec::DryRun,
                }
            }
            LinkKind::Ble => {
                let address = self.address.as_deref().and_then(|a| mac("address", a));
                if self.name.is_none() && self.address.is_none() {
                    p.add("name", format!("robot `{robot}`: a ble link needs `name` or `address`"));
                }
                LinkSpec::Ble {
                    name: self.name.clone(),
                    address,
                    characteristic: self
                        .characteristic
                        .clone()
                        .unwrap_or_else(|| NUS_RX_CHARACTERISTIC.to_string()),
                    adapter: adapter.map(String::from),
                    protocol,
                }
            }
        }
    }
}

impl LinkSpec {
    /// The classic-Bluetooth adapter whose piconet this link occupies, if any:
    /// an RFCOMM socket always; a serial tty bound with `rfcomm bind`
    /// (`/dev/rfcommN`) or through a named adapter, on that adapter (`hci0`
    /// unless named). A USB cable occupies none.
    pub fn classic_adapter(&self, robot_adapter: Option<&str>) -> Option<String> {
        match self {
            LinkSpec::Rfcomm { adapter, .. } => Some(adapter.clone()),
            LinkSpec::Serial { path, .. } => {
                let bound = path
                    .file_name()
                    .is_some_and(|n| n.to_string_lossy().starts_with("rfcomm"));
                match robot_adapter {
                    Some(a) => Some(a.to_string()),
                    None if bound => Some("hci0".to_string()),
                    None => None,
                }
            }
            _ => None,
        }
    }
}

/// `[sim]` as written: the simulated robots behind `sim` links.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimSection {
    /// Delay from hand-off to the wheels turning, ms.
    pub latency_ms: u64,
    /// Relative standard deviation of each wheel's speed.
    pub noise: f64,
    /// Seed of the noise.
    pub seed: u64,
}

impl Default for SimSection {
    fn default() -> Self {
        let d = SimParams::default();
        Self {
            latency_ms: d.latency.as_millis() as u64,
            noise: d.noise,
            seed: d.seed,
        }
    }
}

impl SimSection {
    /// Check every field.
    pub fn validate(&self, p: &mut Problems) -> SimParams {
        p.in_range("noise", self.noise, 0.0, 0.5);
        SimParams {
            latency: p.ms_in("latency_ms", self.latency_ms, 0, 10_000),
            noise: self.noise,
            seed: self.seed,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fields(p: Problems) -> Vec<String> {
        p.into_vec().into_iter().map(|f| f.field).collect()
    }

    #[test]
    fn each_kind_names_what_it_lacks() {
        let mut p = Problems::new();
        let only = |kind: &str| LinkSection {
            kind: kind.into(),
            ..Default::default()
        };
        assert_eq!(only("serial").validate("r", None, &mut p), LinkSpec::DryRun);
        assert_eq!(only("rfcomm").validate("r", None, &mut p), LinkSpec::DryRun);
        assert_eq!(only("pigeon").validate("r", None, &mut p), LinkSpec::DryRun);
        assert!(matches!(
            only("ble").validate("r", None, &mut p),
            LinkSpec::Ble { name: None, .. }
        ));
        assert_eq!(fields(p), ["path", "address", "kind", "name"]);
    }

    #[test]
    fn rfcomm_takes_the_robot_adapter_and_occupies_it() {
        let section = LinkSection {
            kind: "rfcomm".into(),
            address: Some("10:00:e8:ad:77:31".into()),
            ..Default::default()
        };
        let mut p = Problems::new();
        let spec = section.validate("r", Some("hci1"), &mut p);
        assert!(p.is_empty());
        assert_eq!(spec.classic_adapter(None).as_deref(), Some("hci1"));
        assert!(matches!(spec, LinkSpec::Rfcomm { channel: 1, .. }));
        let e2 = LinkSection {
            protocol: Some("epuck2".into()),
            ..section.clone()
        };
        let spec = e2.validate("r", None, &mut p);
        assert!(
            matches!(spec, LinkSpec::Rfcomm { channel: 2, .. }),
            "e-puck2's UART channel: {spec:?}"
        );
        assert_eq!(LinkSpec::Sim.classic_adapter(Some("hci0")), None);
        let serial = |path: &str| LinkSpec::Serial {
            path: path.into(),
            baud: 115_200,
            protocol: Protocol::Epuck1Ascii,
        };
        assert_eq!(serial("/dev/rfcomm3").classic_adapter(None).as_deref(), Some("hci0"));
        assert_eq!(
            serial("/dev/rfcomm3").classic_adapter(Some("hci1")).as_deref(),
            Some("hci1")
        );
        assert_eq!(serial("/dev/ttyUSB0").classic_adapter(None), None, "a cable");
    }

    #[test]
    fn timeouts_and_noise_are_bounded() {
        let mut p = Problems::new();
        LinksSection {
            read_timeout_ms: 0,
            force: Some("teleport".into()),
            ..Default::default()
        }
        .validate(&mut p);
        SimSection {
            noise: f64::NAN,
            ..Default::default()
        }
        .validate(&mut p);
        assert_eq!(fields(p), ["force", "read_timeout_ms", "noise"]);
    }
}
