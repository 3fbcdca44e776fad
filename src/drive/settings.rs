//! The drive stage's settings: the `[drive]` section of a lab file.

use serde::Deserialize;

use crate::checks::Problems;

/// How planar velocities become unicycle commands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mapping {
    /// Static offset-point mapping.
    OffsetPoint,
    /// Dynamic feedback linearisation.
    Dfl,
}

impl std::str::FromStr for Mapping {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "offset-point" => Ok(Mapping::OffsetPoint),
            "dfl" => Ok(Mapping::Dfl),
            other => Err(format!("unknown mapping `{other}`; expected offset-point or dfl")),
        }
    }
}

impl Mapping {
    /// Config spelling.
    pub fn as_str(self) -> &'static str {
        match self {
            Mapping::OffsetPoint => "offset-point",
            Mapping::Dfl => "dfl",
        }
    }
}

/// `[drive]` as written, every field defaulted.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DriveSection {
    /// `offset-point` or `dfl`.
    pub mapping: String,
    /// Offset of the controlled point ahead of the axle, metres.
    pub offset: f64,
    /// DFL velocity gain, 1/s.
    pub kd: f64,
    /// DFL floor on ξ, m/s.
    pub xi_min: f64,
}

impl Default for DriveSection {
    fn default() -> Self {
        Self {
            mapping: Mapping::OffsetPoint.as_str().into(),
            offset: 0.03,
            kd: 4.0,
            xi_min: 0.01,
        }
    }
}

impl DriveSection {
    /// Check every field.
    pub fn validate(&self, p: &mut Problems) -> DriveSettings {
        let mapping = self.mapping.parse().unwrap_or_else(|e| {
            p.add("mapping", e);
            Mapping::OffsetPoint
        });
        p.positive("offset", self.offset);
        p.positive("kd", self.kd);
        p.positive("xi_min", self.xi_min);
        DriveSettings {
            mapping,
            offset: self.offset,
            kd: self.kd,
            xi_min: self.xi_min,
        }
    }
}

/// `[drive]`, validated.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveSettings {
    /// Mapping.
    pub mapping: Mapping,
    /// Offset of the controlled point ahead of the axle, metres.
    pub offset: f64,
    /// DFL velocity gain, 1/s.
    pub kd: f64,
    /// DFL floor on ξ, m/s.
    pub xi_min: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mapping_names_round_trip_and_unknown_ones_are_named() {
        for m in [Mapping::OffsetPoint, Mapping::Dfl] {
            assert_eq!(m.as_str().parse::<Mapping>(), Ok(m));
        }
        let mut p = Problems::new();
        let section = DriveSection {
            mapping: "pid".into(),
            kd: -1.0,
            ..Default::default()
        };
        section.validate(&mut p);
        let found = p.into_vec();
        assert_eq!(found[0].field, "mapping");
        assert!(found[0].message.contains("unknown mapping `pid`"));
        assert_eq!(found[1].field, "kd");
    }
}
