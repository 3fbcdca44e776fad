//! Lab configuration: one TOML file plus command-line overrides, merged and
//! validated once into [`Settings`].
//!
//! [`load`] is the only way in. It reads the file, applies [`Overrides`] to
//! the raw document, checks the schema (unknown keys are errors) and every
//! cross-field rule, and reports *all* problems at once, each with the file,
//! line, column and field path.
//!
//! Each stage owns its section and its settings type, and validates its own
//! fields (`vision::DetectorSection`, `control::ControllerSection`,
//! `drive::DriveSection`, `link::{LinksSection, LinkSection, SimSection}`,
//! `frames::CameraSection`); this module is the only one that knows the file is
//! TOML. It composes the sections into [`Settings`], adds the rules that span
//! sections (robots against teams and the tag family, adapters, cameras) and
//! turns field paths into file positions. The session-wide settings (arena,
//! teams, robots, safety, view, network) are defined here.

mod error;
mod raw;
mod validate;
mod validate_cameras;
mod validate_robots;

pub use error::{ConfigError, FieldPath, Location, Problem, Seg, SpanIndex};
pub use raw::RawConfig;

use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::control::ControllerSettings;
use crate::drive::{DriveSettings, ModelKind};
use crate::frames::CameraSettings;
use crate::link::{sim::SimParams, LinkKind, LinkSettings, LinkSpec};
use crate::vision::{DetectorSettings, RobotMarker, VisionSettings};

/// Command-line values that replace the file's.
#[derive(Debug, Clone, Default)]
pub struct Overrides {
    /// Replaces `camera.source` (for example the VIDEO argument of `replay`).
    pub source: Option<String>,
    /// Replaces `camera.calibration`.
    pub calibration: Option<PathBuf>,
    /// Replaces `links.force` (`--dry-run`, `--sim`).
    pub force_link: Option<LinkKind>,
    /// Replaces `controller.kind`.
    pub controller: Option<String>,
    /// Replaces `view.port` (`--view-port`; 0 picks any free port).
    pub view_port: Option<u16>,
    /// Turns the live view off (`--no-view`).
    pub no_view: bool,
}

/// A validated lab configuration.
#[derive(Debug, Clone)]
pub struct Settings {
    /// The file it came from.
    pub path: PathBuf,
    /// Lab name.
    pub lab: String,
    /// The floor area.
    pub arena: Arena,
    /// Frame source and calibration.
    pub camera: CameraSettings,
    /// AprilTag detector settings.
    pub detector: DetectorSettings,
    /// Teams, in file order; robots refer to them by index.
    pub teams: Vec<Team>,
    /// Robots, in file order.
    pub robots: Vec<Robot>,
    /// Controller choice and parameters.
    pub controller: ControllerSettings,
    /// Velocity-to-wheel mapping.
    pub drive: DriveSettings,
    /// Settings shared by all links.
    pub links: LinkSettings,
    /// Safety limits.
    pub safety: SafetySettings,
    /// The simulated robots behind `sim` links.
    pub sim: SimParams,
    /// The live view; `None` when turned off.
    pub view: Option<ViewSettings>,
    /// Several cameras, fused (`[[cameras]]`), each embedded in the server
    /// or served by a camera node; empty: the one `[camera]`, as always.
    pub cameras: Vec<NamedCamera>,
    /// How camera nodes reach the server.
    pub network: NetworkSettings,
}

/// One `[[cameras]]` entry, validated.
#[derive(Debug, Clone)]
pub struct NamedCamera {
    /// Name, unique; part of its key expressions.
    pub name: String,
    /// Served by a camera node on another computer or process (`swarmrig
    /// camera-node`); otherwise the server runs it (embedded).
    pub remote: bool,
    /// Source, calibration and rate.
    pub camera: CameraSettings,
}

/// `[network]`, validated.
#[derive(Debug, Clone, PartialEq)]
pub struct NetworkSettings {
    /// The zenoh endpoint the server listens on and nodes connect to (`tcp/HOST:PORT`).
    pub endpoint: String,
    /// Let zenoh find peers by UDP multicast too (off: nothing leaves the
    /// configured endpoint).
    pub multicast_scouting: bool,
    /// The directory of the lab's certificate authority, the server's and
    /// each camera node's certificate and key (`swarmrig keys`); required
    /// with remote cameras.
    pub keys: Option<std::path::PathBuf>,
    /// How far a camera node's clock may be from the server's.
    pub clock_tolerance: std::time::Duration,
}

impl Settings {
    /// This lab's key-expression prefix of camera `name`: `swarmrig/<lab>/camera/<name>`.
    pub fn camera_key(&self, name: &str) -> String {
        format!("swarmrig/{}/camera/{name}", self.lab)
    }

    /// The settings a camera node works with: `[camera]` replaced by the named camera.
    pub fn for_camera(&self, name: &str) -> Option<Settings> {
        let cam = self.cameras.iter().find(|c| c.name == name)?;
        let mut one = self.clone();
        one.camera = cam.camera.clone();
        one.cameras.clear();
        Some(one)
    }
}

/// `[view]`, validated: where the live view is served and who may use it.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewSettings {
    /// Address and port to listen on (port 0: any free port).
    pub addr: std::net::SocketAddr,
    /// State updates per second on the WebSocket.
    pub rate_hz: f64,
    /// The token the page's data routes require.
    pub token: ViewToken,
    /// Further host names the `Host` header may carry.
    pub allowed_hosts: Vec<String>,
    /// WebSocket connections at once.
    pub max_connections: usize,
}

/// Where the live view's token comes from.
#[derive(Debug, Clone, PartialEq)]
pub enum ViewToken {
    /// No token (only on a loopback bind).
    None,
    /// A new random token each start, printed in the page's URL.
    PerSession,
    /// The contents of a file only its owner can read.
    File(std::path::PathBuf),
}

/// The arena: `[0, width] × [0, height]` metres in the floor frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Arena {
    /// Extent along floor +x, metres.
    pub width: f64,
    /// Extent along floor +y, metres.
    pub height: f64,
    /// Distance from the edge inside which a robot counts as leaving, metres.
    pub margin: f64,
}

impl Arena {
    /// Whether a point lies inside the arena shrunk by its margin.
    pub fn contains_with_margin(&self, x: f64, y: f64) -> bool {
        x >= self.margin && y >= self.margin && x <= self.width - self.margin && y <= self.height - self.margin
    }
}

/// A team of robots.
#[derive(Debug, Clone, PartialEq)]
pub struct Team {
    /// Name.
    pub name: String,
    /// Goal on the floor, metres.
    pub goal: [f64; 2],
    /// Display colour, `#rrggbb`.
    pub colour: String,
    /// Radius around the goal that counts as arrived, metres.
    pub goal_radius: f64,
}

/// One robot.
#[derive(Debug, Clone, PartialEq)]
pub struct Robot {
    /// Unique name, e.g. `epuck-01`.
    pub name: String,
    /// Tag id of its marker.
    pub tag: u32,
    /// Index into [`Settings::teams`].
    pub team: usize,
    /// Height of the marker above the floor, metres.
    pub marker_height: f64,
    /// Robot heading minus marker +x direction, radians.
    pub heading_offset: f64,
    /// Hardware model.
    pub model: ModelKind,
    /// How to reach it.
    pub link: LinkSpec,
}

/// `[safety]`, validated.
#[derive(Debug, Clone, PartialEq)]
pub struct SafetySettings {
    /// A robot unseen for longer is stopped.
    pub loss_timeout: Duration,
    /// No frame for longer stops everyone.
    pub camera_stall: Duration,
    /// Two robots closer than this (centre to centre, metres) are stopped.
    pub min_separation: f64,
    /// How long a stop decided at a tick takes to reach the wheels (the
    /// link's latency and the wait for the next tick): with the newest
    /// frame's age, how far ahead the separation stop looks.
    pub stop_latency: Duration,
}

impl Settings {
    /// The team of robot `i`.
    pub fn team_of(&self, i: usize) -> &Team {
        &self.teams[self.robots[i].team]
    }

    /// The robot carrying `tag`, if any.
    pub fn robot_by_tag(&self, tag: u32) -> Option<usize> {
        self.robots.iter().position(|r| r.tag == tag)
    }

    /// What the vision stage needs: the detector, each robot's marker, the loss timeout.
    pub fn vision(&self) -> VisionSettings {
        VisionSettings {
            detector: self.detector.clone(),
            markers: self
                .robots
                .iter()
                .map(|r| RobotMarker {
                    tag: r.tag,
                    height: r.marker_height,
                    heading_offset: r.heading_offset,
                })
                .collect(),
            loss_timeout: self.safety.loss_timeout,
        }
    }

    /// The link kind robot `i` actually uses, after `links.force`.
    pub fn effective_link(&self, i: usize) -> LinkSpec {
        match self.links.force {
            Some(kind) => LinkSpec::forced(kind, &self.robots[i].link),
            None => self.robots[i].link.clone(),
        }
    }
}

/// Read, merge and validate a lab file.
pub fn load(path: &Path, overrides: &Overrides) -> Result<Settings, ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    parse(&text, path, overrides)
}

/// Validate configuration text; `path` names it in messages and anchors relative paths.
pub fn parse(text: &str, path: &Path, overrides: &Overrides) -> Result<Settings, ConfigError> {
    let spans = SpanIndex::new(text);
    let invalid = |problems: Vec<Problem>| ConfigError::Invalid {
        path: path.to_path_buf(),
        problems,
    };
    let raw = validate::deserialize(text, &spans).map_err(|p| invalid(vec![p]))?;
    let base = path.parent().map(Path::to_path_buf).unwrap_or_default();
    validate::validate(raw, overrides, &base, path, &spans).map_err(invalid)
}

/// The teams (in file order) and each robot's team of a lab file's text, read
/// leniently: a recorded config is read back even when this version of
/// swarmrig would refuse it otherwise.
pub fn roster(text: &str) -> Result<crate::record::report::Roster, String> {
    #[derive(serde::Deserialize)]
    struct Named {
        name: Option<toml::Value>,
        team: Option<toml::Value>,
    }
    #[derive(serde::Deserialize)]
    struct Lists {
        #[serde(default)]
        teams: Vec<Named>,
        #[serde(default)]
        robots: Vec<Named>,
    }
    let lists: Lists = toml::from_str(text).map_err(|e| e.message().to_string())?;
    let text_of = |v: Option<toml::Value>| v.and_then(|v| v.as_str().map(String::from));
    let teams = lists.teams.into_iter().filter_map(|t| text_of(t.name)).collect();
    let robots: Vec<(String, String)> = lists
        .robots
        .into_iter()
        .filter_map(|r| Some((text_of(r.name)?, text_of(r.team)?)))
        .collect();
    crate::record::report::Roster::new(teams, &robots)
}

#[cfg(test)]
mod tests;
