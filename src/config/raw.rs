//! The TOML schema of a lab file, exactly as written by a user.
//!
//! These types only mirror the file: every table rejects unknown keys, and
//! defaults are filled in here. Cross-field rules (unique tags, known teams,
//! goals inside the arena, …) live in [`super::validate`], which turns a
//! [`RawConfig`] into [`super::Settings`].

use serde::Deserialize;

/// The whole lab file.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawConfig {
    #[serde(default)]
    pub lab: RawLab,
    pub arena: RawArena,
    pub camera: RawCamera,
    #[serde(default)]
    pub detector: RawDetector,
    #[serde(default)]
    pub teams: Vec<RawTeam>,
    #[serde(default)]
    pub robots: Vec<RawRobot>,
    #[serde(default)]
    pub controller: RawController,
    #[serde(default)]
    pub drive: RawDrive,
    #[serde(default)]
    pub links: RawLinks,
    #[serde(default)]
    pub safety: RawSafety,
    #[serde(default)]
    pub sim: RawSim,
    #[serde(default)]
    pub view: RawView,
    #[serde(default)]
    pub cameras: Vec<RawNamedCamera>,
    #[serde(default)]
    pub network: RawNetwork,
}

/// `[[cameras]]`: one camera served by a camera node.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawNamedCamera {
    pub name: String,
    pub source: toml::Value,
    pub calibration: String,
    pub fps: Option<f64>,
    #[serde(default)]
    pub remote: bool,
}

/// `[network]`: how camera nodes reach the server (zenoh).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawNetwork {
    #[serde(default = "default_endpoint")]
    pub endpoint: String,
    #[serde(default)]
    pub multicast_scouting: bool,
}

impl Default for RawNetwork {
    fn default() -> Self {
        Self {
            endpoint: default_endpoint(),
            multicast_scouting: false,
        }
    }
}

fn default_endpoint() -> String {
    "tcp/127.0.0.1:7447".into()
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

/// `[camera]`: where frames come from and how they map to the floor.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawCamera {
    pub source: toml::Value,
    pub calibration: Option<String>,
    pub width: Option<u32>,
    pub height: Option<u32>,
    pub fps: Option<f64>,
}

/// `[detector]`: AprilTag settings.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawDetector {
    #[serde(default = "default_family")]
    pub family: String,
    #[serde(default = "one")]
    pub quad_decimate: f64,
    #[serde(default)]
    pub quad_sigma: f64,
    #[serde(default)]
    pub refine_edges: bool,
    #[serde(default = "default_threads")]
    pub threads: u32,
    #[serde(default = "default_bits")]
    pub bits_corrected: u32,
    #[serde(default = "default_max_hamming")]
    pub max_hamming: u32,
    #[serde(default = "default_min_margin")]
    pub min_decision_margin: f64,
    #[serde(default = "yes")]
    pub roi_tracking: bool,
    #[serde(default = "default_sweep")]
    pub full_sweep_every: u32,
    #[serde(default = "yes")]
    pub sweep_in_background: bool,
}

impl Default for RawDetector {
    fn default() -> Self {
        Self {
            family: default_family(),
            quad_decimate: 1.0,
            quad_sigma: 0.0,
            refine_edges: false,
            threads: default_threads(),
            bits_corrected: default_bits(),
            max_hamming: default_max_hamming(),
            min_decision_margin: default_min_margin(),
            roi_tracking: true,
            full_sweep_every: default_sweep(),
            sweep_in_background: true,
        }
    }
}

fn yes() -> bool {
    true
}
fn default_sweep() -> u32 {
    15
}

fn default_family() -> String {
    "tag36h11".into()
}
fn one() -> f64 {
    1.0
}
fn default_threads() -> u32 {
    2
}
fn default_bits() -> u32 {
    2
}
fn default_max_hamming() -> u32 {
    1
}
fn default_min_margin() -> f64 {
    20.0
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
    pub link: RawLink,
    pub adapter: Option<String>,
}

fn default_marker_height() -> f64 {
    0.05
}
fn default_model() -> String {
    "epuck1".into()
}

/// `robots[i].link`: how to reach one robot.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawLink {
    #[serde(default = "default_link_kind")]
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

impl Default for RawLink {
    fn default() -> Self {
        Self {
            kind: default_link_kind(),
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

fn default_link_kind() -> String {
    "dry-run".into()
}

/// `[controller]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawController {
    #[serde(default = "default_controller")]
    pub kind: String,
    #[serde(default = "default_rate")]
    pub rate_hz: f64,
    #[serde(default = "default_max_speed")]
    pub max_speed: f64,
    #[serde(default = "default_max_accel")]
    pub max_accel: f64,
    #[serde(default = "default_gain")]
    pub gain: f64,
    #[serde(default = "default_sensing_radius")]
    pub sensing_radius: f64,
    /// Parameters of the swarm controllers (docs/controllers.md), by name.
    #[serde(default)]
    pub params: toml::Table,
}

impl Default for RawController {
    fn default() -> Self {
        Self {
            kind: default_controller(),
            rate_hz: default_rate(),
            max_speed: default_max_speed(),
            max_accel: default_max_accel(),
            gain: default_gain(),
            sensing_radius: default_sensing_radius(),
            params: toml::Table::new(),
        }
    }
}

fn default_controller() -> String {
    "go-to-goal".into()
}
fn default_rate() -> f64 {
    20.0
}
fn default_max_speed() -> f64 {
    0.08
}
fn default_max_accel() -> f64 {
    0.3
}
fn default_gain() -> f64 {
    1.0
}
fn default_sensing_radius() -> f64 {
    0.5
}

/// `[drive]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawDrive {
    #[serde(default = "default_mapping")]
    pub mapping: String,
    #[serde(default = "default_offset")]
    pub offset: f64,
    #[serde(default = "default_kp")]
    pub kp: f64,
    #[serde(default = "default_kd")]
    pub kd: f64,
    #[serde(default = "default_xi_min")]
    pub xi_min: f64,
}

impl Default for RawDrive {
    fn default() -> Self {
        Self {
            mapping: default_mapping(),
            offset: default_offset(),
            kp: default_kp(),
            kd: default_kd(),
            xi_min: default_xi_min(),
        }
    }
}

fn default_mapping() -> String {
    "offset-point".into()
}
fn default_offset() -> f64 {
    0.03
}
fn default_kp() -> f64 {
    4.0
}
fn default_kd() -> f64 {
    4.0
}
fn default_xi_min() -> f64 {
    0.01
}

/// `[links]`: settings shared by every robot link.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawLinks {
    /// Force every robot onto one link kind (for example `dry-run`).
    pub force: Option<String>,
    #[serde(default = "default_connect_ms")]
    pub connect_timeout_ms: u64,
    #[serde(default = "default_write_ms")]
    pub write_timeout_ms: u64,
    #[serde(default = "default_read_ms")]
    pub read_timeout_ms: u64,
    #[serde(default = "default_stale_ms")]
    pub staleness_ms: u64,
}

impl Default for RawLinks {
    fn default() -> Self {
        Self {
            force: None,
            connect_timeout_ms: default_connect_ms(),
            write_timeout_ms: default_write_ms(),
            read_timeout_ms: default_read_ms(),
            staleness_ms: default_stale_ms(),
        }
    }
}

fn default_connect_ms() -> u64 {
    5000
}
fn default_write_ms() -> u64 {
    200
}
fn default_read_ms() -> u64 {
    500
}
fn default_stale_ms() -> u64 {
    100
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
}

impl Default for RawSafety {
    fn default() -> Self {
        Self {
            loss_timeout_ms: default_loss_ms(),
            camera_stall_ms: default_stall_ms(),
            min_separation: default_min_sep(),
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

/// `[sim]`: the simulated robots behind `sim` links.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawSim {
    #[serde(default = "default_sim_latency_ms")]
    pub latency_ms: u64,
    #[serde(default = "default_sim_noise")]
    pub noise: f64,
    #[serde(default = "default_sim_seed")]
    pub seed: u64,
}

impl Default for RawSim {
    fn default() -> Self {
        Self {
            latency_ms: default_sim_latency_ms(),
            noise: default_sim_noise(),
            seed: default_sim_seed(),
        }
    }
}

fn default_sim_latency_ms() -> u64 {
    30
}
fn default_sim_noise() -> f64 {
    0.02
}
fn default_sim_seed() -> u64 {
    1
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
}

impl Default for RawView {
    fn default() -> Self {
        Self {
            enabled: true,
            bind: default_view_bind(),
            port: default_view_port(),
            rate_hz: default_view_rate(),
        }
    }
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
