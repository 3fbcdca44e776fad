//! `swarmrig check-config FILE`: validate a lab file and print a one-screen summary.

use std::path::PathBuf;

use anyhow::Result;

use crate::config::{self, Overrides, Settings};

/// Arguments.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The lab config (TOML).
    pub file: PathBuf,
}

/// Run.
pub fn run(args: Args) -> Result<()> {
    let s = config::load(&args.file, &Overrides::default())?;
    print!("{}", summary(&s));
    Ok(())
}

/// The one-screen summary.
pub fn summary(s: &Settings) -> String {
    let mut out = String::new();
    let mut line = |l: String| {
        out.push_str(&l);
        out.push('\n');
    };
    line(format!("{}: OK (lab `{}`)", s.path.display(), s.lab));
    line(format!(
        "arena      {} m × {} m, margin {} m",
        s.arena.width, s.arena.height, s.arena.margin
    ));
    let asked = s.camera.asked();
    line(format!(
        "camera     {}{}{}",
        s.camera.source,
        if asked.is_empty() {
            String::new()
        } else {
            format!(", {asked}")
        },
        match &s.camera.calibration {
            Some(p) if p.is_file() => format!(", calibration {}", p.display()),
            Some(p) => format!(", calibration {} (missing!)", p.display()),
            None => ", no calibration".into(),
        }
    ));
    for c in &s.cameras {
        let calibration = c.camera.calibration.as_deref().unwrap_or(std::path::Path::new(""));
        let asked = c.camera.asked();
        line(format!(
            "  camera {} {}: {}{}, calibration {}{}",
            c.name,
            if c.remote { "(node)" } else { "(embedded)" },
            c.camera.source,
            if asked.is_empty() {
                String::new()
            } else {
                format!(" ({asked})")
            },
            calibration.display(),
            if calibration.is_file() { "" } else { " (missing!)" }
        ));
    }
    if s.cameras.iter().any(|c| c.remote) {
        line(format!(
            "network    zenoh {}, multicast scouting {}, clock tolerance {} ms",
            s.network.endpoint,
            if s.network.multicast_scouting { "on" } else { "off" },
            s.network.clock_tolerance.as_millis()
        ));
        if let Some(dir) = &s.network.keys {
            use crate::keys::{Credentials, Identity};
            let status = |who: &Identity| match Credentials::of(dir, who).check() {
                Ok(()) => "ok".to_string(),
                Err(e) => e.to_string(),
            };
            line(format!(
                "  keys {}: server {}",
                dir.display(),
                status(&Identity::Server)
            ));
            for c in s.cameras.iter().filter(|c| c.remote) {
                line(format!(
                    "    camera-{}: {}",
                    c.name,
                    status(&Identity::Camera(c.name.clone()))
                ));
            }
        }
    }
    if let Some(v) = &s.view {
        let token = match &v.token {
            config::ViewToken::None => "no token".to_string(),
            config::ViewToken::PerSession => "a new token each start".to_string(),
            config::ViewToken::File(p) => format!("token from {}", p.display()),
        };
        line(format!(
            "view       http://{} at {} Hz, {token}, at most {} pages",
            v.addr, v.rate_hz, v.max_connections
        ));
    }
    let d = &s.detector;
    line(format!(
        "detector   {} decimate {} sigma {} refine_edges {} threads {}",
        d.family, d.quad_decimate, d.quad_sigma, d.refine_edges, d.threads
    ));
    let c = &s.controller;
    line(format!(
        "controller {:?} at {} Hz, max speed {} m/s, max accel {} m/s²",
        c.kind, c.rate_hz, c.max_speed, c.max_accel
    ));
    line(format!("drive      {:?}, offset {} m", s.drive.mapping, s.drive.offset));
    line(format!(
        "safety     loss {} ms, camera stall {} ms, min separation {} m",
        s.safety.loss_timeout.as_millis(),
        s.safety.camera_stall.as_millis(),
        s.safety.min_separation
    ));
    if let Some(k) = s.links.force {
        line(format!("links      all forced to {}", k.as_str()));
    }
    for (k, t) in s.teams.iter().enumerate() {
        let members: Vec<_> = s
            .robots
            .iter()
            .filter(|r| r.team == k)
            .map(|r| r.name.as_str())
            .collect();
        line(format!(
            "team {:<6} goal ({}, {}) colour {} — {} robots: {}",
            t.name,
            t.goal[0],
            t.goal[1],
            t.colour,
            members.len(),
            members.join(" ")
        ));
    }
    line(format!("robots     {}", s.robots.len()));
    for (i, r) in s.robots.iter().enumerate() {
        line(format!(
            "  {:<10} tag {:>3} team {:<4} {:<7} marker {:.3} m  {}",
            r.name,
            r.tag,
            s.teams[r.team].name,
            r.model.as_str(),
            r.marker_height,
            s.effective_link(i).describe()
        ));
    }
    out
}
