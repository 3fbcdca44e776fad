//! How a robot is reached, as described by the configuration.

use std::fmt;
use std::path::PathBuf;
use std::str::FromStr;

/// The Nordic UART Service RX characteristic (the robot receives on it).
pub const NUS_RX_CHARACTERISTIC: &str = "6e400002-b5a3-f393-e0a9-e50e24dcca9e";

/// Link implementations.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum LinkKind {
    /// Print commands on stdout instead of transmitting.
    DryRun,
    /// In-process simulated robot.
    Sim,
    /// A tty: `/dev/rfcommN` or a USB cable.
    Serial,
    /// An RFCOMM socket through BlueZ.
    Rfcomm,
    /// BLE GATT writes through btleplug.
    Ble,
}

impl LinkKind {
    /// Config spelling.
    pub fn as_str(self) -> &'static str {
        match self {
            LinkKind::DryRun => "dry-run",
            LinkKind::Sim => "sim",
            LinkKind::Serial => "serial",
            LinkKind::Rfcomm => "rfcomm",
            LinkKind::Ble => "ble",
        }
    }
}

impl FromStr for LinkKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Ok(match s {
            "dry-run" => LinkKind::DryRun,
            "sim" => LinkKind::Sim,
            "serial" => LinkKind::Serial,
            "rfcomm" => LinkKind::Rfcomm,
            "ble" => LinkKind::Ble,
            other => {
                return Err(format!(
                    "unknown link kind `{other}`; expected dry-run, sim, serial, rfcomm or ble"
                ))
            }
        })
    }
}

/// Wire protocols.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Protocol {
    /// e-puck1 advanced sercom, ASCII lines.
    Epuck1Ascii,
    /// e-puck1 advanced sercom, binary.
    Epuck1Binary,
    /// e-puck2 advanced sercom v2.
    Epuck2,
    /// Text lines over the Nordic UART Service.
    NusLine,
}

impl Protocol {
    /// The protocol a link kind uses when none is configured.
    pub fn default_for(kind: LinkKind) -> Self {
        match kind {
            LinkKind::Ble => Protocol::NusLine,
            _ => Protocol::Epuck1Ascii,
        }
    }
}

impl FromStr for Protocol {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Ok(match s {
            "epuck1-ascii" => Protocol::Epuck1Ascii,
            "epuck1-binary" => Protocol::Epuck1Binary,
            "epuck2" => Protocol::Epuck2,
            "nus-line" => Protocol::NusLine,
            other => {
                return Err(format!(
                    "unknown protocol `{other}`; expected epuck1-ascii, epuck1-binary, epuck2 or nus-line"
                ))
            }
        })
    }
}

/// A Bluetooth device address.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct MacAddress(pub [u8; 6]);

impl FromStr for MacAddress {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || format!("malformed MAC address `{s}`; expected six hex pairs like 10:00:E8:AD:77:31");
        let parts: Vec<_> = s.split(':').collect();
        if parts.len() != 6 {
            return Err(bad());
        }
        let mut out = [0u8; 6];
        for (o, p) in out.iter_mut().zip(parts) {
            if p.len() != 2 {
                return Err(bad());
            }
            *o = u8::from_str_radix(p, 16).map_err(|_| bad())?;
        }
        Ok(MacAddress(out))
    }
}

impl fmt::Display for MacAddress {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let b = self.0;
        write!(
            f,
            "{:02X}:{:02X}:{:02X}:{:02X}:{:02X}:{:02X}",
            b[0], b[1], b[2], b[3], b[4], b[5]
        )
    }
}

/// One robot's link, validated.
#[derive(Debug, Clone, PartialEq)]
pub enum LinkSpec {
    /// Print instead of transmitting.
    DryRun,
    /// Simulated robot.
    Sim,
    /// Serial tty.
    Serial {
        /// Device path.
        path: PathBuf,
        /// Baud rate.
        baud: u32,
        /// Protocol.
        protocol: Protocol,
    },
    /// RFCOMM socket.
    Rfcomm {
        /// Robot address.
        address: MacAddress,
        /// RFCOMM channel.
        channel: u8,
        /// Local adapter, e.g. `hci0`.
        adapter: String,
        /// Protocol.
        protocol: Protocol,
    },
    /// BLE GATT.
    Ble {
        /// Advertised name.
        name: Option<String>,
        /// Address.
        address: Option<MacAddress>,
        /// Characteristic UUID to write.
        characteristic: String,
        /// Local adapter, if named (`robots[i].adapter`).
        adapter: Option<String>,
        /// Protocol.
        protocol: Protocol,
    },
}

impl LinkSpec {
    /// The kind of this link.
    pub fn kind(&self) -> LinkKind {
        match self {
            LinkSpec::DryRun => LinkKind::DryRun,
            LinkSpec::Sim => LinkKind::Sim,
            LinkSpec::Serial { .. } => LinkKind::Serial,
            LinkSpec::Rfcomm { .. } => LinkKind::Rfcomm,
            LinkSpec::Ble { .. } => LinkKind::Ble,
        }
    }

    /// The link used when every robot is forced onto `kind` (`--dry-run`, `--sim`).
    /// Forcing a hardware kind keeps the robot's own link when it is of that kind.
    pub fn forced(kind: LinkKind, own: &LinkSpec) -> LinkSpec {
        match kind {
            LinkKind::DryRun => LinkSpec::DryRun,
            LinkKind::Sim => LinkSpec::Sim,
            _ if own.kind() == kind => own.clone(),
            _ => LinkSpec::DryRun,
        }
    }

    /// Human description, e.g. `serial /dev/rfcomm0 @115200`.
    pub fn describe(&self) -> String {
        match self {
            LinkSpec::DryRun => "dry-run".into(),
            LinkSpec::Sim => "sim".into(),
            LinkSpec::Serial { path, baud, .. } => format!("serial {} @{baud}", path.display()),
            LinkSpec::Rfcomm {
                address,
                channel,
                adapter,
                ..
            } => format!("rfcomm {address} ch{channel} via {adapter}"),
            LinkSpec::Ble { name, address, .. } => format!(
                "ble {}",
                name.clone()
                    .or_else(|| address.map(|a| a.to_string()))
                    .unwrap_or_default()
            ),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mac_round_trip_and_errors() {
        let m: MacAddress = "10:00:e8:ad:77:31".parse().unwrap();
        assert_eq!(m.to_string(), "10:00:E8:AD:77:31");
        for bad in [
            "10:00:e8:ad:77",
            "10:00:e8:ad:77:3g",
            "1000e8ad7731",
            "10:00:e8:ad:77:311",
        ] {
            assert!(bad.parse::<MacAddress>().is_err(), "{bad}");
        }
    }
}
