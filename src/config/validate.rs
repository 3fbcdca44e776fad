//! Schema check and cross-field validation of a lab file.

use std::collections::HashMap;
use std::path::Path;

use super::error::{FieldPath, Location, Problem, Seg, SpanIndex};
use super::raw::RawConfig;
use super::validate_robots::validate_robots;
use super::*;
use crate::checks::{parse_colour, Problems};
use crate::frames::SourceValue;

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

/// Turn a schema-valid file into [`Settings`], or list every problem with its place.
pub(super) fn validate(
    raw: RawConfig,
    overrides: &Overrides,
    base: &Path,
    path: &Path,
    spans: &SpanIndex<'_>,
) -> Result<Settings, Vec<Problem>> {
    let mut p = Problems::new();
    let settings = compose(raw, overrides, base, path, &mut p);
    if p.is_empty() {
        return Ok(settings);
    }
    Err(p
        .into_vec()
        .into_iter()
        .map(|f| {
            let field = FieldPath::parse(&f.field);
            Problem {
                location: spans.locate(&field),
                field,
                message: f.message,
            }
        })
        .collect())
}

/// Each stage validates its own section; the rules that span sections are checked here.
fn compose(mut raw: RawConfig, overrides: &Overrides, base: &Path, path: &Path, p: &mut Problems) -> Settings {
    if let Some(src) = &overrides.source {
        raw.camera.source = SourceValue::Text(src.clone());
        // The lab's pixel format and controls are its camera's: footage or a
        // stream given instead has its own, and they do not apply to it.
        let camera = matches!(
            raw.camera.source.classify(Path::new("")),
            Ok(crate::frames::CameraSource::Device(_) | crate::frames::CameraSource::V4l2(_))
        );
        if !camera {
            raw.camera.format = None;
            raw.camera.controls = None;
        }
    }
    if let Some(kind) = &overrides.controller {
        raw.controller.kind = kind.clone();
    }

    let a = &raw.arena;
    p.positive("arena.width", a.width);
    p.positive("arena.height", a.height);
    p.non_negative("arena.margin", a.margin);
    if a.margin.is_finite() && a.margin * 2.0 >= a.width.min(a.height) && a.width > 0.0 {
        p.add("arena.margin", "margin leaves no room inside the arena");
    }
    let arena = Arena {
        width: a.width,
        height: a.height,
        margin: a.margin,
    };

    // Overrides come from the command line, so they resolve against the
    // working directory, not the config's folder.
    let source_base = if overrides.source.is_some() {
        Path::new("")
    } else {
        base
    };
    let mut camera = p.scoped("camera", |p| raw.camera.validate(source_base, base, p));
    for (field, set) in [
        ("camera.name", raw.camera.name.is_some()),
        ("camera.remote", raw.camera.remote.is_some()),
    ] {
        if set {
            p.add(field, "names and remote cameras belong in [[cameras]] entries");
        }
    }
    if let Some(c) = &overrides.calibration {
        camera.calibration = Some(c.clone());
    }
    let detector = p.scoped("detector", |p| raw.detector.validate(p));
    let teams = validate_teams(&raw, &arena, p);
    let robots = validate_robots(&raw, &teams, p);
    // The controllers' defaults are scaled from the simulations' robots to the
    // lab's: its largest planning radius and its top speed.
    let radius = robots
        .iter()
        .map(|r| crate::control::planning_radius(r.model.geometry().body_radius, raw.safety.min_separation))
        .fold(crate::drive::ModelKind::Epuck1.geometry().body_radius, f64::max);
    let scale = crate::control::LabScale::of(radius, raw.controller.max_speed);
    let controller = p.scoped("controller", |p| raw.controller.validate(scale, p));
    if let Some(ext) = &controller.external_section {
        if !super::validate_cameras::key_safe(&raw.lab.name) {
            p.add(
                "lab.name",
                format!(
                    "`{}`: with an external controller use letters, digits, `-` or `_` (it is part of the key expressions)",
                    raw.lab.name
                ),
            );
        }
        for (i, name) in ext.team_names.iter().enumerate() {
            if !teams.iter().any(|t| &t.name == name) {
                let known: Vec<&str> = teams.iter().map(|t| t.name.as_str()).collect();
                p.add(
                    &format!("controller.external.teams[{i}]"),
                    format!("no team `{name}` (teams: {})", known.join(", ")),
                );
            }
        }
        if let crate::control::external::Endpoint::Tls(e) = &ext.endpoint {
            if raw.network.keys.is_none() {
                p.add(
                    "controller.external.endpoint",
                    format!(
                        "`{e}`: a controller on another computer authenticates with the lab's keys: set network.keys"
                    ),
                );
            }
            let port = |s: &str| s.rsplit_once(':').map(|(_, p)| p.to_string());
            if port(e).is_some() && port(e) == port(&raw.network.endpoint) {
                p.add(
                    "controller.external.endpoint",
                    format!(
                        "`{e}` has the port of network.endpoint `{}`, where camera nodes connect: give the controller its own",
                        raw.network.endpoint
                    ),
                );
            }
        }
    }
    let drive = p.scoped("drive", |p| raw.drive.validate(p));
    let mut links = p.scoped("links", |p| raw.links.validate(p));
    if overrides.force_link.is_some() {
        links.force = overrides.force_link;
    }

    let s = &raw.safety;
    p.non_negative("safety.min_separation", s.min_separation);
    let safety = SafetySettings {
        loss_timeout: p.ms_in("safety.loss_timeout_ms", s.loss_timeout_ms, 1, 10_000),
        camera_stall: p.ms_in("safety.camera_stall_ms", s.camera_stall_ms, 1, 10_000),
        min_separation: s.min_separation,
        stop_latency: p.ms_in("safety.stop_latency_ms", s.stop_latency_ms, 0, 2_000),
    };

    let sim = p.scoped("sim", |p| raw.sim.validate(p));
    let view = validate_view(&raw.view, base, overrides, p);
    let (cameras, network) = super::validate_cameras::validate_cameras(&raw, base, &raw.lab.name, p);

    Settings {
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
    }
}

/// `[view]`: an IP address to bind, and a rate of at least 20 Hz (the
/// page's plots and trails are drawn from the stream). A bind that is not
/// loopback lets any host on the network reach the e-stop's release: it
/// needs a token.
fn validate_view(
    v: &super::raw::RawView,
    base: &Path,
    overrides: &Overrides,
    r: &mut Problems,
) -> Option<ViewSettings> {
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
    if !(1..=64).contains(&v.max_connections) {
        r.add(
            "view.max_connections",
            format!("must be in [1, 64], got {}", v.max_connections),
        );
    }
    for (i, h) in v.allowed_hosts.iter().enumerate() {
        let ok = !h.is_empty() && h.chars().all(|c| c.is_ascii_alphanumeric() || "-.[]:".contains(c));
        if !ok {
            r.add(
                &format!("view.allowed_hosts[{i}]"),
                format!("expected a host name, got `{h}`"),
            );
        }
    }
    let token = match (v.token.as_deref(), &v.token_file) {
        (None, None) => ViewToken::None,
        (Some("session"), None) => ViewToken::PerSession,
        (None, Some(f)) => {
            let path = base.join(f);
            match crate::checks::read_private(&path) {
                Ok(t) => {
                    if let Err(e) = crate::checks::check_token(t.trim()) {
                        r.add("view.token_file", format!("{}: {e}", path.display()));
                    }
                }
                Err(e) => r.add("view.token_file", e),
            }
            ViewToken::File(path)
        }
        (Some(t), None) => {
            r.add(
                "view.token",
                format!(
                    "expected \"session\" (a new token each start), got `{t}`; a fixed token goes in view.token_file"
                ),
            );
            ViewToken::None
        }
        (Some(_), Some(_)) => {
            r.add("view.token", "give view.token or view.token_file, not both");
            ViewToken::None
        }
    };
    if let Some(ip) = ip {
        if !ip.is_loopback() && token == ViewToken::None && v.enabled && !overrides.no_view {
            r.add(
                "view.bind",
                format!(
                    "{ip} is not a loopback address: any host that reaches it could release an e-stop; \
                     set view.token = \"session\" (a new token in the page's URL each start) or \
                     view.token_file = \"FILE\", or bind 127.0.0.1"
                ),
            );
        }
    }
    let port = overrides.view_port.unwrap_or(v.port);
    (v.enabled && !overrides.no_view).then_some(())?;
    Some(ViewSettings {
        addr: std::net::SocketAddr::new(ip?, port),
        rate_hz: v.rate_hz,
        token,
        allowed_hosts: v.allowed_hosts.clone(),
        max_connections: v.max_connections,
    })
}

fn validate_teams(raw: &RawConfig, arena: &Arena, r: &mut Problems) -> Vec<Team> {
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
