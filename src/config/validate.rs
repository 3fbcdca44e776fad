//! Schema check and cross-field validation of a lab file.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use super::error::{FieldPath, Location, Problem, Seg, SpanIndex};
use super::raw::RawConfig;
use super::validate_robots::validate_robots;
use super::*;
use crate::link::LinkKind;

/// Most active classic-Bluetooth links one adapter holds (one piconet).
pub const MAX_LINKS_PER_ADAPTER: usize = 7;

/// Deserialize with the schema, reporting the failing field and its place.
pub(super) fn deserialize(text: &str, spans: &SpanIndex<'_>) -> Result<RawConfig, Problem> {
    let de = toml::de::Deserializer::parse(text).map_err(|e| toml_problem(text, &e, None))?;
    serde_path_to_error::deserialize::<_, RawConfig>(de).map_err(|e| {
        let field = serde_field_path(e.path());
        let inner = e.into_inner();
        let mut problem = toml_problem(text, &inner, Some(field));
        if problem.location.is_none() {
            problem.location = spans.locate(&problem.field);
        }
        problem
    })
}

fn toml_problem(text: &str, e: &toml::de::Error, field: Option<FieldPath>) -> Problem {
    Problem {
        field: field.unwrap_or_default(),
        location: e.span().map(|s| Location::of_offset(text, s.start)),
        message: e.message().trim().to_string(),
    }
}

fn serde_field_path(path: &serde_path_to_error::Path) -> FieldPath {
    use serde_path_to_error::Segment;
    FieldPath(
        path.iter()
            .filter_map(|s| match s {
                Segment::Seq { index } => Some(Seg::Index(*index)),
                Segment::Map { key } => Some(Seg::Key(key.clone())),
                Segment::Enum { variant } => Some(Seg::Key(variant.clone())),
                Segment::Unknown => None,
            })
            .collect(),
    )
}

/// Collects problems with their locations.
pub(super) struct Report<'a, 'b> {
    spans: &'a SpanIndex<'b>,
    problems: Vec<Problem>,
}

impl Report<'_, '_> {
    pub(super) fn add(&mut self, field: &str, message: impl Into<String>) {
        let field = FieldPath::parse(field);
        let location = self.spans.locate(&field);
        self.problems.push(Problem {
            field,
            location,
            message: message.into(),
        });
    }

    pub(super) fn positive(&mut self, field: &str, value: f64) {
        if !(value.is_finite() && value > 0.0) {
            self.add(field, format!("must be a positive number, got {value}"));
        }
    }

    pub(super) fn non_negative(&mut self, field: &str, value: f64) {
        if !(value.is_finite() && value >= 0.0) {
            self.add(field, format!("must be zero or positive, got {value}"));
        }
    }

    pub(super) fn positive_ms(&mut self, field: &str, value: u64) -> Duration {
        if value == 0 {
            self.add(field, "must be a positive number of milliseconds");
        }
        Duration::from_millis(value)
    }
}

/// Turn a schema-valid file into [`Settings`], or list every problem.
pub(super) fn validate(
    mut raw: RawConfig,
    overrides: &Overrides,
    base: &Path,
    path: &Path,
    spans: &SpanIndex<'_>,
) -> Result<Settings, Vec<Problem>> {
    if let Some(src) = &overrides.source {
        raw.camera.source = toml::Value::String(src.clone());
    }
    if let Some(kind) = &overrides.controller {
        raw.controller.kind = kind.clone();
    }
    let mut r = Report {
        spans,
        problems: Vec::new(),
    };

    let a = &raw.arena;
    r.positive("arena.width", a.width);
    r.positive("arena.height", a.height);
    r.non_negative("arena.margin", a.margin);
    if a.margin.is_finite() && a.margin * 2.0 >= a.width.min(a.height) && a.width > 0.0 {
        r.add("arena.margin", "margin leaves no room inside the arena");
    }
    let arena = Arena {
        width: a.width,
        height: a.height,
        margin: a.margin,
    };

    let camera = validate_camera(&raw, overrides, base, &mut r);
    let detector = validate_detector(&raw, &mut r);
    let teams = validate_teams(&raw, &arena, &mut r);
    let robots = validate_robots(&raw, &teams, &mut r);

    let c = &raw.controller;
    let kind = match c.kind.as_str() {
        "go-to-goal" => ControllerKind::GoToGoal,
        "vgvo" => ControllerKind::Vgvo,
        "rvo" => ControllerKind::Rvo,
        "apf" => ControllerKind::Apf,
        "hierarchical" => ControllerKind::Hierarchical,
        other => {
            r.add(
                "controller.kind",
                format!("unknown controller `{other}`; expected go-to-goal, vgvo, rvo, apf or hierarchical"),
            );
            ControllerKind::GoToGoal
        }
    };
    r.positive("controller.rate_hz", c.rate_hz);
    if c.rate_hz > 1000.0 {
        r.add("controller.rate_hz", "above 1000 Hz is not a control rate");
    }
    r.positive("controller.max_speed", c.max_speed);
    r.positive("controller.max_accel", c.max_accel);
    r.positive("controller.gain", c.gain);
    r.positive("controller.sensing_radius", c.sensing_radius);
    let swarm = super::controller_params::swarm_params(kind, c, &mut r);
    let controller = ControllerSettings {
        kind,
        rate_hz: c.rate_hz,
        max_speed: c.max_speed,
        max_accel: c.max_accel,
        gain: c.gain,
        sensing_radius: c.sensing_radius,
        swarm,
    };

    let d = &raw.drive;
    let mapping = match d.mapping.as_str() {
        "offset-point" => Mapping::OffsetPoint,
        "dfl" => Mapping::Dfl,
        other => {
            r.add(
                "drive.mapping",
                format!("unknown mapping `{other}`; expected offset-point or dfl"),
            );
            Mapping::OffsetPoint
        }
    };
    r.positive("drive.offset", d.offset);
    r.positive("drive.kp", d.kp);
    r.positive("drive.kd", d.kd);
    r.positive("drive.xi_min", d.xi_min);
    let drive = DriveSettings {
        mapping,
        offset: d.offset,
        kp: d.kp,
        kd: d.kd,
        xi_min: d.xi_min,
    };

    let l = &raw.links;
    let mut force = match &l.force {
        None => None,
        Some(k) => match k.parse::<LinkKind>() {
            Ok(kind) => Some(kind),
            Err(e) => {
                r.add("links.force", e);
                None
            }
        },
    };
    if overrides.force_link.is_some() {
        force = overrides.force_link;
    }
    let links = LinkSettings {
        force,
        connect_timeout: r.positive_ms("links.connect_timeout_ms", l.connect_timeout_ms),
        write_timeout: r.positive_ms("links.write_timeout_ms", l.write_timeout_ms),
        read_timeout: r.positive_ms("links.read_timeout_ms", l.read_timeout_ms),
        staleness: r.positive_ms("links.staleness_ms", l.staleness_ms),
    };

    let s = &raw.safety;
    r.non_negative("safety.min_separation", s.min_separation);
    let safety = SafetySettings {
        loss_timeout: r.positive_ms("safety.loss_timeout_ms", s.loss_timeout_ms),
        camera_stall: r.positive_ms("safety.camera_stall_ms", s.camera_stall_ms),
        min_separation: s.min_separation,
    };

    let sim = crate::link::sim::SimParams {
        latency: std::time::Duration::from_millis(raw.sim.latency_ms),
        noise: raw.sim.noise,
        seed: raw.sim.seed,
    };
    if !(0.0..=0.5).contains(&sim.noise) {
        r.add("sim.noise", format!("must be in [0, 0.5], got {}", sim.noise));
    }

    let view = validate_view(&raw.view, overrides, &mut r);
    let (cameras, network) = super::validate_cameras::validate_cameras(&raw, base, &raw.lab.name, &mut r);

    if !r.problems.is_empty() {
        return Err(r.problems);
    }
    Ok(Settings {
        path: path.to_path_buf(),
        lab: raw.lab.name,
        arena,
        camera,
        detector,
        teams,
        robots,
        controller,
        drive,
        links,
        safety,
        sim,
        view,
        cameras,
        network,
    })
}

/// `[view]`: an IP address to bind, and a rate of at least 20 Hz (the
/// page's plots and trails are drawn from the stream).
fn validate_view(v: &super::raw::RawView, overrides: &Overrides, r: &mut Report<'_, '_>) -> Option<ViewSettings> {
    let ip: Option<std::net::IpAddr> = match v.bind.parse() {
        Ok(ip) => Some(ip),
        Err(_) => {
            r.add(
                "view.bind",
                format!("expected an IP address such as 127.0.0.1, got `{}`", v.bind),
            );
            None
        }
    };
    if !(20.0..=60.0).contains(&v.rate_hz) {
        r.add("view.rate_hz", format!("must be in [20, 60], got {}", v.rate_hz));
    }
    let port = overrides.view_port.unwrap_or(v.port);
    (v.enabled && !overrides.no_view).then_some(())?;
    Some(ViewSettings {
        addr: std::net::SocketAddr::new(ip?, port),
        rate_hz: v.rate_hz,
    })
}

pub(super) fn resolve(base: &Path, p: &str) -> PathBuf {
    let p = Path::new(p);
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        base.join(p)
    }
}

/// Interpret `camera.source`: an integer is a device index; a string is a
/// URL (`scheme://`), a V4L2 path (`/dev/…`), the virtual rig
/// (`virtual:SCENARIO`), a folder of images, or a video.
pub fn classify_source(value: &toml::Value, base: &Path) -> Result<CameraSource, String> {
    match value {
        toml::Value::Integer(i) if *i >= 0 && *i <= i32::MAX as i64 => Ok(CameraSource::Device(*i as i32)),
        toml::Value::Integer(i) => Err(format!("device index must be 0 or more, got {i}")),
        toml::Value::String(s) if s.trim().is_empty() => Err("must not be empty".into()),
        toml::Value::String(s) => Ok(if let Some(scenario) = s.strip_prefix("virtual:") {
            CameraSource::Virtual(resolve(base, scenario))
        } else if s.contains("://") {
            CameraSource::Url(s.clone())
        } else if s.starts_with("/dev/") {
            CameraSource::V4l2(PathBuf::from(s))
        } else {
            let p = resolve(base, s);
            if p.is_dir() || s.ends_with('/') {
                CameraSource::Images(p)
            } else {
                CameraSource::Video(p)
            }
        }),
        other => Err(format!(
            "expected a device index or a path/URL string, got {}",
            other.type_str()
        )),
    }
}

fn validate_camera(raw: &RawConfig, overrides: &Overrides, base: &Path, r: &mut Report<'_, '_>) -> CameraSettings {
    let c = &raw.camera;
    // Overrides come from the command line, so they resolve against the
    // working directory, not the config's folder.
    let source_base = if overrides.source.is_some() {
        Path::new("")
    } else {
        base
    };
    let source = classify_source(&c.source, source_base).unwrap_or_else(|e| {
        r.add("camera.source", e);
        CameraSource::Device(0)
    });
    let calibration = match &overrides.calibration {
        Some(p) => Some(p.clone()),
        None => c.calibration.as_deref().map(|p| resolve(base, p)),
    };
    let size = match (c.width, c.height) {
        (Some(w), Some(h)) => {
            if w == 0 {
                r.add("camera.width", "must be positive");
            }
            if h == 0 {
                r.add("camera.height", "must be positive");
            }
            Some((w, h))
        }
        (None, None) => None,
        (Some(_), None) => {
            r.add("camera.height", "give width and height together");
            None
        }
        (None, Some(_)) => {
            r.add("camera.width", "give width and height together");
            None
        }
    };
    if let Some(fps) = c.fps {
        r.positive("camera.fps", fps);
    }
    CameraSettings {
        source,
        calibration,
        size,
        fps: c.fps,
    }
}

fn validate_detector(raw: &RawConfig, r: &mut Report<'_, '_>) -> DetectorSettings {
    let d = &raw.detector;
    if crate::vision::detect::family_size(&d.family).is_none() {
        r.add("detector.family", format!("unknown tag family `{}`", d.family));
    }
    if !(d.quad_decimate.is_finite() && d.quad_decimate >= 1.0) {
        r.add("detector.quad_decimate", "must be 1 or more");
    }
    r.non_negative("detector.quad_sigma", d.quad_sigma);
    if d.threads == 0 || d.threads > 64 {
        r.add("detector.threads", "must be between 1 and 64");
    }
    if d.bits_corrected > 3 {
        r.add("detector.bits_corrected", "must be between 0 and 3");
    }
    if d.max_hamming > d.bits_corrected {
        r.add("detector.max_hamming", "cannot exceed detector.bits_corrected");
    }
    r.non_negative("detector.min_decision_margin", d.min_decision_margin);
    if d.full_sweep_every == 0 {
        r.add("detector.full_sweep_every", "must be at least 1");
    }
    DetectorSettings {
        family: d.family.clone(),
        quad_decimate: d.quad_decimate as f32,
        quad_sigma: d.quad_sigma as f32,
        refine_edges: d.refine_edges,
        threads: d.threads.clamp(1, 64) as u8,
        bits_corrected: d.bits_corrected as usize,
        max_hamming: d.max_hamming,
        min_decision_margin: d.min_decision_margin as f32,
        roi_tracking: d.roi_tracking,
        full_sweep_every: d.full_sweep_every.max(1),
        sweep_in_background: d.sweep_in_background,
    }
}

fn validate_teams(raw: &RawConfig, arena: &Arena, r: &mut Report<'_, '_>) -> Vec<Team> {
    let mut seen: HashMap<&str, usize> = HashMap::new();
    let mut teams = Vec::new();
    for (i, t) in raw.teams.iter().enumerate() {
        let at = |f: &str| format!("teams[{i}].{f}");
        if t.name.trim().is_empty() {
            r.add(&at("name"), "must not be empty");
        } else if let Some(j) = seen.insert(t.name.as_str(), i) {
            r.add(
                &at("name"),
                format!("duplicate team name `{}` (also teams[{j}])", t.name),
            );
        }
        let [gx, gy] = t.goal;
        let arena_ok = arena.width > 0.0 && arena.height > 0.0;
        if arena_ok && !(gx.is_finite() && gy.is_finite())
            || arena_ok && (gx < 0.0 || gy < 0.0 || gx > arena.width || gy > arena.height)
        {
            r.add(
                &at("goal"),
                format!(
                    "goal ({gx}, {gy}) lies outside the arena [0, {}] × [0, {}]",
                    arena.width, arena.height
                ),
            );
        }
        if parse_colour(&t.colour).is_none() {
            r.add(
                &at("colour"),
                format!("expected a colour like #1f77b4, got `{}`", t.colour),
            );
        }
        r.positive(&at("goal_radius"), t.goal_radius);
        teams.push(Team {
            name: t.name.clone(),
            goal: t.goal,
            colour: t.colour.clone(),
            goal_radius: t.goal_radius,
        });
    }
    teams
}

/// Parse `#rrggbb` into RGB bytes.
pub fn parse_colour(s: &str) -> Option<[u8; 3]> {
    let hex = s.strip_prefix('#')?;
    if hex.len() != 6 || !hex.chars().all(|c| c.is_ascii_hexdigit()) {
        return None;
    }
    let byte = |i: usize| u8::from_str_radix(&hex[i..i + 2], 16).ok();
    Some([byte(0)?, byte(2)?, byte(4)?])
}
