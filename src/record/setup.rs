//! What a recording knows of its session besides the messages: the arena,
//! teams, robots and cameras (drawn in Foxglove by `scene.rs`), and what
//! goes into the file's metadata record and attachments.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use crate::camera::Calibration;

/// One team.
#[derive(Debug, Clone, PartialEq)]
pub struct TeamInfo {
    /// Name.
    pub name: String,
    /// Display colour, `#rrggbb`.
    pub colour: String,
    /// Goal on the floor, metres.
    pub goal: [f64; 2],
    /// Radius around the goal that counts as arrived, metres.
    pub goal_radius: f64,
}

/// One robot.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotInfo {
    /// Name.
    pub name: String,
    /// Tag id of its marker.
    pub tag: u32,
    /// Index into [`Setup::teams`].
    pub team: usize,
    /// Body radius, metres.
    pub radius: f64,
}

/// One camera.
#[derive(Debug, Clone)]
pub struct CameraInfo {
    /// Frame id in the recording (`camera` for the one `[camera]`).
    pub name: String,
    /// Its calibration file, if any.
    pub calibration_path: Option<PathBuf>,
    /// That file's text as read (attached to the recording).
    pub calibration_text: Option<String>,
    /// The calibration read from it.
    pub calibration: Option<Calibration>,
}

/// The session a recording is of.
#[derive(Debug, Clone)]
pub struct Setup {
    /// Lab name.
    pub lab: String,
    /// The lab file.
    pub config_path: PathBuf,
    /// Its text as read at the start.
    pub config_text: String,
    /// Floor extent, metres (width along +x, height along +y).
    pub arena: [f64; 2],
    /// Teams, in config order.
    pub teams: Vec<TeamInfo>,
    /// Robots, in config order.
    pub robots: Vec<RobotInfo>,
    /// Cameras.
    pub cameras: Vec<CameraInfo>,
    /// The controller's name.
    pub controller: String,
    /// Where the session's time zero is on the wall clock: a recording's
    /// log times are this plus the session time (a replay: its start plus
    /// the footage's own time).
    pub start: SystemTime,
}

impl Setup {
    /// UNIX nanoseconds of session time `t`.
    pub fn unix_ns(&self, t: Duration) -> u64 {
        let start = self.start.duration_since(UNIX_EPOCH).unwrap_or_default();
        u64::try_from((start + t).as_nanos()).unwrap_or(u64::MAX)
    }

    /// The robot names in order.
    pub fn names(&self) -> Vec<String> {
        self.robots.iter().map(|r| r.name.clone()).collect()
    }

    /// The metadata record's key/value pairs.
    pub fn metadata(&self, host: &str) -> BTreeMap<String, String> {
        let start_ns = self.unix_ns(Duration::ZERO);
        let mut m = BTreeMap::from([
            ("swarmrig_version".to_string(), env!("CARGO_PKG_VERSION").to_string()),
            ("lab".into(), self.lab.clone()),
            ("config".into(), self.config_path.display().to_string()),
            ("controller".into(), self.controller.clone()),
            ("start_unix_ns".into(), start_ns.to_string()),
            ("start_utc".into(), utc(start_ns)),
            ("host".into(), host.to_string()),
            ("robots".into(), self.robots.len().to_string()),
            (
                "command_line".into(),
                std::env::args_os()
                    .map(|a| a.to_string_lossy().into_owned())
                    .collect::<Vec<_>>()
                    .join(" "),
            ),
        ]);
        for c in &self.cameras {
            let file = c
                .calibration_path
                .as_ref()
                .map_or_else(|| "none".to_string(), |p| p.display().to_string());
            m.insert(format!("calibration.{}", c.name), file);
        }
        m
    }
}

/// UNIX nanoseconds as an RFC 3339 UTC time (`2026-12-18T11:25:52.123Z`).
pub fn utc(ns: u64) -> String {
    let secs = ns / 1_000_000_000;
    let ms = (ns % 1_000_000_000) / 1_000_000;
    let (days, rem) = (secs / 86_400, secs % 86_400);
    // Days since 1970-01-01 to a civil date (Howard Hinnant's algorithm).
    let z = days as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}-{month:02}-{day:02}T{:02}:{:02}:{:02}.{ms:03}Z",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utc_times_are_civil_dates() {
        assert_eq!(utc(0), "1970-01-01T00:00:00.000Z");
        // `date -u -d @1766057152` (a leap-year February too).
        assert_eq!(utc(1_766_057_152_123_000_000), "2025-12-18T11:25:52.123Z");
        assert_eq!(utc(951_782_400_000_000_000), "2000-02-29T00:00:00.000Z");
    }
}
