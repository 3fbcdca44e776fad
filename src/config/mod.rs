//! Lab configuration: one TOML file plus command-line overrides, merged and
//! validated once into [`Settings`].
//!
//! [`load`] is the only way in. It reads the file, applies [`Overrides`] to
//! the raw document, checks the schema (unknown keys are errors) and every
//! cross-field rule, and reports *all* problems at once, each with the file,
//! line, column and field path.

mod controller_params;
mod error;
mod raw;
mod validate;
mod validate_cameras;
mod validate_robots;

pub use controller_params::apply_table;
pub use error::{ConfigError, FieldPath, Location, Problem, Seg, SpanIndex};
pub use raw::RawConfig;
pub use validate::{classify_source, parse_colour, MAX_LINKS_PER_ADAPTER};

use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::drive::ModelKind;
use crate::link::{LinkKind, LinkSpec};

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
    pub sim: crate::link::sim::SimParams,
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

/// `[view]`, validated: where the live view is served.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViewSettings {
    /// Address and port to listen on (port 0: any free port).
    pub addr: std::net::SocketAddr,
    /// State updates per second on the WebSocket.
    pub rate_hz: f64,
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

/// Where frames come from.
#[derive(Debug, Clone, PartialEq)]
pub enum CameraSource {
    /// A camera by OpenCV device index.
    Device(i32),
    /// A V4L2 device path such as `/dev/video0`.
    V4l2(PathBuf),
    /// A stream URL (`rtsp://…`, `http://…`).
    Url(String),
    /// A video file.
    Video(PathBuf),
    /// A folder of images, read in name order.
    Images(PathBuf),
    /// The closed-loop virtual rig: frames rendered from the simulated
    /// robots' true poses through this scenario's camera (`virtual:FILE`).
    Virtual(PathBuf),
}

impl std::fmt::Display for CameraSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            CameraSource::Device(i) => write!(f, "camera device {i}"),
            CameraSource::V4l2(p) => write!(f, "V4L2 device {}", p.display()),
            CameraSource::Url(u) => write!(f, "stream {u}"),
            CameraSource::Video(p) => write!(f, "video file {}", p.display()),
            CameraSource::Images(p) => write!(f, "image folder {}", p.display()),
            CameraSource::Virtual(p) => write!(f, "virtual camera of {}", p.display()),
        }
    }
}

/// `[camera]`, validated.
#[derive(Debug, Clone)]
pub struct CameraSettings {
    /// Frame source.
    pub source: CameraSource,
    /// Calibration file (intrinsics + floor pose), resolved against the config's folder.
    pub calibration: Option<PathBuf>,
    /// Expected frame size, if stated.
    pub size: Option<(u32, u32)>,
    /// Requested or assumed frame rate.
    pub fps: Option<f64>,
}

/// `[detector]`, validated.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectorSettings {
    /// Tag family name, e.g. `tag36h11`.
    pub family: String,
    /// AprilTag `quad_decimate`.
    pub quad_decimate: f32,
    /// AprilTag `quad_sigma`.
    pub quad_sigma: f32,
    /// AprilTag `refine_edges`.
    pub refine_edges: bool,
    /// Worker threads.
    pub threads: u8,
    /// Bits the decoder may correct.
    pub bits_corrected: usize,
    /// Largest accepted Hamming distance.
    pub max_hamming: u32,
    /// Smallest accepted decision margin.
    pub min_decision_margin: f32,
    /// Detect in windows around the predicted markers between full sweeps.
    pub roi_tracking: bool,
    /// Full-frame sweep every this many frames (every 3 while a robot is missing).
    pub full_sweep_every: u32,
    /// Run the sweeps on their own thread, off the frames' critical path
    /// (a sweep's tags join the next frame's windows).
    pub sweep_in_background: bool,
}

impl Default for DetectorSettings {
    fn default() -> Self {
        Self {
            family: "tag36h11".into(),
            quad_decimate: 1.0,
            quad_sigma: 0.0,
            refine_edges: false,
            threads: 2,
            bits_corrected: 2,
            max_hamming: 1,
            min_decision_margin: 20.0,
            roi_tracking: true,
            full_sweep_every: 15,
            sweep_in_background: true,
        }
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

/// Which controller drives the robots.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ControllerKind {
    /// Straight to the team goal (the walking skeleton's controller).
    GoToGoal,
    /// Virtual Group Velocity Obstacle.
    Vgvo,
    /// Reciprocal Velocity Obstacle.
    Rvo,
    /// Attractive/repulsive potential field.
    Apf,
    /// Hierarchical abstraction.
    Hierarchical,
}

/// Validated parameters of a swarm controller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SwarmParams {
    /// VGVO or RVO.
    Vo(crate::control::vo::VoParams),
    /// APF.
    Apf(crate::control::apf::ApfParams),
    /// Hierarchical abstraction.
    Hierarchical(crate::control::hierarchical::HierParams),
}

/// `[controller]`, validated.
#[derive(Debug, Clone, PartialEq)]
pub struct ControllerSettings {
    /// Controller.
    pub kind: ControllerKind,
    /// Control ticks per second.
    pub rate_hz: f64,
    /// Largest commanded speed, m/s.
    pub max_speed: f64,
    /// Largest commanded acceleration, m/s².
    pub max_accel: f64,
    /// Proportional gain towards the goal, 1/s.
    pub gain: f64,
    /// Virtual sensing radius, metres.
    pub sensing_radius: f64,
    /// Parameters of a swarm controller (`None` for go-to-goal).
    pub swarm: Option<SwarmParams>,
}

impl ControllerSettings {
    /// The control period.
    pub fn period(&self) -> Duration {
        Duration::from_secs_f64(1.0 / self.rate_hz)
    }
}

/// How planar velocities become unicycle commands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mapping {
    /// Static offset-point mapping.
    OffsetPoint,
    /// Dynamic feedback linearisation.
    Dfl,
}

/// `[drive]`, validated.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveSettings {
    /// Mapping.
    pub mapping: Mapping,
    /// Offset of the controlled point ahead of the axle, metres.
    pub offset: f64,
    /// DFL position gain.
    pub kp: f64,
    /// DFL velocity gain.
    pub kd: f64,
    /// DFL floor on ξ, m/s.
    pub xi_min: f64,
}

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
