//! The messages of the recording's own (`swarmrig.*`) channels. Their JSON
//! schemas are derived from these structs (`schemas.rs`), so a schema cannot
//! drift from what is written.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::link::manager::LinkStatus;

/// `/config`.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct ConfigMsg {
    /// The lab file.
    pub path: String,
    /// Its text.
    pub toml: String,
}

/// `/detections`.
#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct DetectionsMsg {
    /// Capture time, seconds of session time.
    pub t: f64,
    /// The detections.
    pub detections: Vec<DetectionMsg>,
}

/// One detection.
#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct DetectionMsg {
    /// Tag id.
    pub id: u32,
    /// Decision margin.
    pub decision_margin: f32,
    /// Corners, pixels (AprilTag convention: the origin is the top-left
    /// corner of the top-left pixel).
    pub corners: [[f64; 2]; 4],
}

/// `/tracks`.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct TracksMsg {
    /// Capture time, seconds of session time.
    pub t: f64,
    /// One per robot.
    pub tracks: Vec<TrackMsg>,
}

/// One robot's track.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct TrackMsg {
    /// Robot name.
    pub robot: String,
    /// Floor position, metres (absent if never seen).
    pub x: Option<f64>,
    /// Floor position, metres.
    pub y: Option<f64>,
    /// Heading, radians.
    pub theta: Option<f64>,
    /// Seen in this frame.
    pub seen: bool,
    /// Lost (unseen for longer than the loss timeout).
    pub lost: bool,
    /// Velocity estimate, m/s.
    pub vx: f64,
    /// Velocity estimate, m/s.
    pub vy: f64,
}

/// `/commands`.
#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct CommandsMsg {
    /// Tick time, seconds of session time.
    pub t: f64,
    /// One per robot.
    pub commands: Vec<CommandMsg>,
}

/// Drive or stop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum CommandKind {
    /// Wheel speeds.
    Drive,
    /// Both wheels stopped.
    Stop,
}

/// One robot's command.
#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct CommandMsg {
    /// Robot name.
    pub robot: String,
    /// `drive` or `stop`.
    pub kind: CommandKind,
    /// Left wheel, steps/s.
    pub left: i32,
    /// Right wheel, steps/s.
    pub right: i32,
    /// Forward speed, m/s.
    pub v: f64,
    /// Turn rate, rad/s.
    pub w: f64,
    /// Why it is stopped (stops only).
    pub reason: Option<&'static str>,
}

/// `/safety`.
#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct SafetyMsg {
    /// Tick time, seconds of session time.
    pub t: f64,
    /// Robot name.
    pub robot: String,
    /// The stop reason it entered, or `driving` when it moves again.
    pub state: &'static str,
}

/// `/links`.
#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct LinkMsg {
    /// Session time, seconds.
    pub t: f64,
    /// The status.
    #[serde(flatten)]
    pub status: LinkStatus,
}
