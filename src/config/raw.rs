//! The TOML schema of a lab file, exactly as written by a user.
//!
//! The sections a stage owns are the stage's own types (`[detector]` is
//! [`crate::vision::DetectorSection`], `[drive]` [`crate::drive::DriveSection`], …); the
//! sections of the session as a whole (lab, arena, teams, robots, safety, view, cameras,
//! network) are defined here. Every table rejects unknown keys and fills in its defaults.
//! Cross-field rules (unique tags, known teams, goals inside the arena, …) live in
//! [`super::validate`], which turns a [`RawConfig`] into [`super::Settings`].

use serde::Deserialize;

use crate::control::ControllerSection;
use crate::drive::DriveSection;
use crate::frames::CameraSection;
use crate::link::{LinkSection, LinksSection, SimSection};
use crate::vision::DetectorSection;

/// The whole lab file.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawConfig {
    #[serde(default)]
    pub lab: RawLab,
    pub arena: RawArena,
    pub camera: CameraSection,
    #[serde(default)]
    pub detector: DetectorSection,
    #[serde(default)]
    pub teams: Vec<RawTeam>,
    #[serde(default)]
    pub robots: Vec<RawRobot>,
    #[serde(default)]
    pub controller: ControllerSection,
    #[serde(default)]
    pub drive: DriveSection,
    #[serde(default)]
    pub links: LinksSection,
    #[serde(default)]
    pub safety: RawSafety,
    #[serde(default)]
    pub sim: SimSection,
    #[serde(default)]
    pub view: RawView,
    #[serde(default)]
    pub cameras: Vec<CameraSection>,
    #[serde(default)]
    pub network: RawNetwork,
}

/// `[network]`: how camera nodes reach the server (zenoh).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawNetwork {
    #[serde(default = "default_endpoint")]
    pub endpoint: String,
    #[serde(default)]
    pub multicast_scouting: bool,
    /// The directory of the lab's certificates and keys (`swarmrig keys`).
    #[serde(default)]
    pub keys: Option<String>,
    #[serde(default = "default_clock_tolerance")]
    pub clock_tolerance_ms: u64,
}

impl Default for RawNetwork {
    fn default() -> Self {
        Self {
            endpoint: default_endpoint(),
            multicast_scouting: false,
            keys: None,
            clock_tolerance_ms: default_clock_tolerance(),
        }
    }
}

fn default_endpoint() -> String {
    "tls/127.0.0.1:7447".into()
}

fn default_clock_tolerance() -> u64 {
    50
}

/// `[lab]`: naming only.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawLab {
    #[serde(default = "default_lab_name")]
    pub name: String,
}

impl Default for RawLab {
    fn default() -> Self {
        Self {
            name: default_lab_name(),
        }
    }
}

fn default_lab_name() -> String {
    "lab".into()
}

/// `[arena]`: the floor area robots may use, in metres, origin at a corner.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawArena {
    pub width: f64,
    pub height: f64,
    #[serde(default = "default_margin")]
    pub margin: f64,
}

fn default_margin() -> f64 {
    0.05
}

/// `[[teams]]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawTeam {
    pub name: String,
    pub goal: [f64; 2],
    #[serde(default = "default_colour")]
    pub colour: String,
    #[serde(default = "default_goal_radius")]
    pub goal_radius: f64,
}

fn default_colour() -> String {
    "#808080".into()
}
fn default_goal_radius() -> f64 {
    0.05
}

/// `[[robots]]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawRobot {
    pub name: String,
    pub tag: i64,
    pub team: Option<String>,
    #[serde(default = "default_marker_height")]
    pub marker_height: f64,
    #[serde(default)]
    pub heading_offset_deg: f64,
    #[serde(default = "default_model")]
    pub model: String,
    #[serde(default)]
    pub link: LinkSection,
    pub adapter: Option<String>,
}

fn default_marker_height() -> f64 {
    0.05
}
fn default_model() -> String {
    "epuck1".into()
}

/// `[safety]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawSafety {
    #[serde(default = "default_loss_ms")]
    pub loss_timeout_ms: u64,
    #[serde(default = "default_stall_ms")]
    pub camera_stall_ms: u64,
    #[serde(default = "default_min_sep")]
    pub min_separation: f64,
    #[serde(default = "default_stop_latency_ms")]
    pub stop_latency_ms: u64,
}

impl Default for RawSafety {
    fn default() -> Self {
        Self {
            loss_timeout_ms: default_loss_ms(),
            camera_stall_ms: default_stall_ms(),
            min_separation: default_min_sep(),
            stop_latency_ms: default_stop_latency_ms(),
        }
    }
}

fn default_loss_ms() -> u64 {
    250
}
fn default_stall_ms() -> u64 {
    500
}
fn default_min_sep() -> f64 {
    0.075
}
fn default_stop_latency_ms() -> u64 {
    100
}

/// `[view]`: the live view served during `run` and `replay`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawView {
    #[serde(default = "default_true")]
    pub enabled: bool,
    #[serde(default = "default_view_bind")]
    pub bind: String,
    #[serde(default = "default_view_port")]
    pub port: u16,
    #[serde(default = "default_view_rate")]
    pub rate_hz: f64,
    /// `"session"`: a new token each start, printed in the page's URL.
    #[serde(default)]
    pub token: Option<String>,
    /// A file holding the token (readable by its owner only).
    #[serde(default)]
    pub token_file: Option<String>,
    /// Further host names the machine is reached by (for the Host check).
    #[serde(default)]
    pub allowed_hosts: Vec<String>,
    #[serde(default = "default_view_connections")]
    pub max_connections: usize,
}

impl Default for RawView {
    fn default() -> Self {
        Self {
            enabled: true,
            bind: default_view_bind(),
            port: default_view_port(),
            rate_hz: default_view_rate(),
            token: None,
            token_file: None,
            allowed_hosts: Vec::new(),
            max_connections: default_view_connections(),
        }
    }
}

fn default_view_connections() -> usize {
    8
}

fn default_view_bind() -> String {
    "127.0.0.1".into()
}
fn default_view_port() -> u16 {
    8765
}
fn default_view_rate() -> f64 {
    25.0
}
fn default_true() -> bool {
    true
}
