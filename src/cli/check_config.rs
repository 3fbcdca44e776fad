//! `swarmrig check-config FILE [--format json]`: validate a lab file and
//! print a one-screen summary, as text or as one JSON object; both come
//! from the same [`Report`].

use std::fmt;
use std::path::PathBuf;

use anyhow::Result;
use serde::Serialize;

use super::Format;
use crate::config::{self, Overrides, Settings};

/// Arguments.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The lab config (TOML).
    pub file: PathBuf,
    /// Output format.
    #[arg(long, value_enum, default_value_t)]
    pub format: Format,
}

/// Run.
pub fn run(args: Args) -> Result<()> {
    let s = config::load(&args.file, &Overrides::default())?;
    let report = Report::of(&s);
    match args.format {
        Format::Text => print!("{report}"),
        Format::Json => println!("{}", serde_json::to_string_pretty(&report)?),
    }
    Ok(())
}

/// What a validated lab file says, as `check-config` shows it.
#[derive(Debug, Serialize)]
pub struct Report {
    file: PathBuf,
    lab: String,
    arena: ArenaReport,
    camera: CameraReport,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    cameras: Vec<NamedCameraReport>,
    #[serde(skip_serializing_if = "Option::is_none")]
    network: Option<NetworkReport>,
    #[serde(skip_serializing_if = "Option::is_none")]
    view: Option<ViewReport>,
    detector: DetectorReport,
    controller: ControllerReport,
    drive: DriveReport,
    safety: SafetyReport,
    #[serde(skip_serializing_if = "Option::is_none")]
    links_forced: Option<String>,
    teams: Vec<TeamReport>,
    robots: Vec<RobotReport>,
}

#[derive(Debug, Serialize)]
struct ArenaReport {
    width: f64,
    height: f64,
    margin: f64,
}

#[derive(Debug, Serialize)]
struct CameraReport {
    source: String,
    /// What is asked of the camera (mode, controls), in words.
    asked: String,
    calibration: Option<PathBuf>,
    calibration_present: bool,
}

#[derive(Debug, Serialize)]
struct NamedCameraReport {
    name: String,
    remote: bool,
    #[serde(flatten)]
    camera: CameraReport,
}

#[derive(Debug, Serialize)]
struct NetworkReport {
    endpoint: String,
    multicast_scouting: bool,
    clock_tolerance_ms: u128,
    #[serde(skip_serializing_if = "Option::is_none")]
    keys: Option<KeysReport>,
}

#[derive(Debug, Serialize)]
struct KeysReport {
    dir: PathBuf,
    /// `ok`, or what is wrong with the server's credentials.
    server: String,
    /// Each remote camera's credentials: `(camera-<name>, ok or what is wrong)`.
    cameras: Vec<(String, String)>,
}

#[derive(Debug, Serialize)]
struct ViewReport {
    addr: String,
    rate_hz: f64,
    token: String,
    max_connections: usize,
}

#[derive(Debug, Serialize)]
struct DetectorReport {
    family: String,
    quad_decimate: f32,
    /// The sweeps' decimation as used (`DetectorSettings::sweep_decimation`),
    /// with ROI tracking (without it every frame is detected whole).
    sweep_decimate: Option<f32>,
    quad_sigma: f32,
    refine_edges: bool,
    threads: u8,
}

#[derive(Debug, Serialize)]
struct ControllerReport {
    kind: String,
    rate_hz: f64,
    max_speed: f64,
    max_accel: f64,
    /// The external controller this lab runs, if any.
    #[serde(skip_serializing_if = "Option::is_none")]
    external: Option<ExternalReport>,
}

#[derive(Debug, Serialize)]
struct ExternalReport {
    /// The teams it drives (every team: all of them).
    teams: Vec<String>,
    deadline_ms: f64,
    /// Where it connects: the local socket's path, or the TLS endpoint.
    endpoint: String,
}

#[derive(Debug, Serialize)]
struct DriveReport {
    mapping: String,
    offset: f64,
}

#[derive(Debug, Serialize)]
struct SafetyReport {
    loss_timeout_ms: u128,
    camera_stall_ms: u128,
    min_separation: f64,
}

#[derive(Debug, Serialize)]
struct TeamReport {
    name: String,
    goal: [f64; 2],
    colour: String,
    robots: Vec<String>,
}

#[derive(Debug, Serialize)]
struct RobotReport {
    name: String,
    tag: u32,
    team: String,
    model: String,
    marker_height: f64,
    link: String,
}

fn camera_report(c: &crate::frames::CameraSettings) -> CameraReport {
    CameraReport {
        source: c.source.to_string(),
        asked: c.asked(),
        calibration: c.calibration.clone(),
        calibration_present: c.calibration.as_deref().is_some_and(|p| p.is_file()),
    }
}

impl Report {
    /// The report of `s`.
    pub fn of(s: &Settings) -> Self {
        let remote = s.cameras.iter().any(|c| c.remote);
        let network = remote.then(|| NetworkReport {
            endpoint: s.network.endpoint.clone(),
            multicast_scouting: s.network.multicast_scouting,
            clock_tolerance_ms: s.network.clock_tolerance.as_millis(),
            keys: s.network.keys.as_ref().map(|dir| {
                use crate::keys::{Credentials, Identity};
                let status = |who: &Identity| match Credentials::of(dir, who).check() {
                    Ok(()) => "ok".to_string(),
                    Err(e) => e.to_string(),
                };
                KeysReport {
                    dir: dir.clone(),
                    server: status(&Identity::Server),
                    cameras: s
                        .cameras
                        .iter()
                        .filter(|c| c.remote)
                        .map(|c| (format!("camera-{}", c.name), status(&Identity::Camera(c.name.clone()))))
                        .collect(),
                }
            }),
        });
        let view = s.view.as_ref().map(|v| ViewReport {
            addr: v.addr.to_string(),
            rate_hz: v.rate_hz,
            token: match &v.token {
                config::ViewToken::None => "no token".to_string(),
                config::ViewToken::PerSession => "a new token each start".to_string(),
                config::ViewToken::File(p) => format!("token from {}", p.display()),
            },
            max_connections: v.max_connections,
        });
        let d = &s.detector;
        let c = &s.controller;
        Self {
            file: s.path.clone(),
            lab: s.lab.clone(),
            arena: ArenaReport {
                width: s.arena.width,
                height: s.arena.height,
                margin: s.arena.margin,
            },
            camera: camera_report(&s.camera),
            cameras: s
                .cameras
                .iter()
                .map(|c| NamedCameraReport {
                    name: c.name.clone(),
                    remote: c.remote,
                    camera: camera_report(&c.camera),
                })
                .collect(),
            network,
            view,
            detector: DetectorReport {
                family: d.family.clone(),
                quad_decimate: d.quad_decimate,
                sweep_decimate: d.roi_tracking.then(|| d.sweep_decimation()),
                quad_sigma: d.quad_sigma,
                refine_edges: d.refine_edges,
                threads: d.threads,
            },
            controller: ControllerReport {
                kind: format!("{:?}", c.kind),
                rate_hz: c.rate_hz,
                max_speed: c.max_speed,
                max_accel: c.max_accel,
                external: c.external().map(|e| ExternalReport {
                    teams: match e.team_names.is_empty() {
                        true => s.teams.iter().map(|t| t.name.clone()).collect(),
                        false => e.team_names.clone(),
                    },
                    deadline_ms: e.deadline.as_secs_f64() * 1e3,
                    endpoint: match &e.endpoint {
                        crate::control::external::Endpoint::Local => {
                            format!("local socket {}", crate::bridge::socket_path(&s.lab).display())
                        }
                        crate::control::external::Endpoint::Tls(t) => format!("{t} (mutual TLS, controller.pem)"),
                    },
                }),
            },
            drive: DriveReport {
                mapping: format!("{:?}", s.drive.mapping),
                offset: s.drive.offset,
            },
            safety: SafetyReport {
                loss_timeout_ms: s.safety.loss_timeout.as_millis(),
                camera_stall_ms: s.safety.camera_stall.as_millis(),
                min_separation: s.safety.min_separation,
            },
            links_forced: s.links.force.map(|k| k.as_str().to_string()),
            teams: s
                .teams
                .iter()
                .enumerate()
                .map(|(k, t)| TeamReport {
                    name: t.name.clone(),
                    goal: [t.goal[0], t.goal[1]],
                    colour: t.colour.clone(),
                    robots: s
                        .robots
                        .iter()
                        .filter(|r| r.team == k)
                        .map(|r| r.name.clone())
                        .collect(),
                })
                .collect(),
            robots: s
                .robots
                .iter()
                .enumerate()
                .map(|(i, r)| RobotReport {
                    name: r.name.clone(),
                    tag: r.tag,
                    team: s.teams[r.team].name.clone(),
                    model: r.model.as_str().to_string(),
                    marker_height: r.marker_height,
                    link: s.effective_link(i).describe(),
                })
                .collect(),
        }
    }
}

impl fmt::Display for Report {
    /// The one-screen summary.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let calibration = |c: &CameraReport| match (&c.calibration, c.calibration_present) {
            (Some(p), true) => format!("calibration {}", p.display()),
            (Some(p), false) => format!("calibration {} (missing!)", p.display()),
            (None, _) => "no calibration".into(),
        };
        writeln!(f, "{}: OK (lab `{}`)", self.file.display(), self.lab)?;
        let a = &self.arena;
        writeln!(f, "arena      {} m × {} m, margin {} m", a.width, a.height, a.margin)?;
        let c = &self.camera;
        let asked = if c.asked.is_empty() {
            String::new()
        } else {
            format!(", {}", c.asked)
        };
        writeln!(f, "camera     {}{asked}, {}", c.source, calibration(c))?;
        for n in &self.cameras {
            let c = &n.camera;
            let asked = if c.asked.is_empty() {
                String::new()
            } else {
                format!(" ({})", c.asked)
            };
            let kind = if n.remote { "(node)" } else { "(embedded)" };
            writeln!(f, "  camera {} {kind}: {}{asked}, {}", n.name, c.source, calibration(c))?;
        }
        if let Some(n) = &self.network {
            writeln!(
                f,
                "network    zenoh {}, multicast scouting {}, clock tolerance {} ms",
                n.endpoint,
                if n.multicast_scouting { "on" } else { "off" },
                n.clock_tolerance_ms
            )?;
            if let Some(k) = &n.keys {
                writeln!(f, "  keys {}: server {}", k.dir.display(), k.server)?;
                for (who, status) in &k.cameras {
                    writeln!(f, "    {who}: {status}")?;
                }
            }
        }
        if let Some(v) = &self.view {
            writeln!(
                f,
                "view       http://{} at {} Hz, {}, at most {} pages",
                v.addr, v.rate_hz, v.token, v.max_connections
            )?;
        }
        let d = &self.detector;
        writeln!(
            f,
            "detector   {} decimate {}{} sigma {} refine_edges {} threads {}",
            d.family,
            d.quad_decimate,
            d.sweep_decimate.map(|s| format!(" (sweeps {s})")).unwrap_or_default(),
            d.quad_sigma,
            d.refine_edges,
            d.threads
        )?;
        let c = &self.controller;
        writeln!(
            f,
            "controller {} at {} Hz, max speed {} m/s, max accel {} m/s²",
            c.kind, c.rate_hz, c.max_speed, c.max_accel
        )?;
        if let Some(e) = &c.external {
            writeln!(
                f,
                "external   drives team {}, deadline {:.1} ms, via {}",
                e.teams.join(", "),
                e.deadline_ms,
                e.endpoint
            )?;
        }
        writeln!(f, "drive      {}, offset {} m", self.drive.mapping, self.drive.offset)?;
        let s = &self.safety;
        writeln!(
            f,
            "safety     loss {} ms, camera stall {} ms, min separation {} m",
            s.loss_timeout_ms, s.camera_stall_ms, s.min_separation
        )?;
        if let Some(k) = &self.links_forced {
            writeln!(f, "links      all forced to {k}")?;
        }
        for t in &self.teams {
            writeln!(
                f,
                "team {:<6} goal ({}, {}) colour {} — {} robots: {}",
                t.name,
                t.goal[0],
                t.goal[1],
                t.colour,
                t.robots.len(),
                t.robots.join(" ")
            )?;
        }
        writeln!(f, "robots     {}", self.robots.len())?;
        for r in &self.robots {
            writeln!(
                f,
                "  {:<10} tag {:>3} team {:<4} {:<7} marker {:.3} m  {}",
                r.name, r.tag, r.team, r.model, r.marker_height, r.link
            )?;
        }
        Ok(())
    }
}
