//! Validation of `[[cameras]]` (cameras served by camera nodes) and
//! `[network]` (the zenoh endpoint they reach the server on).

use std::path::Path;

use super::raw::RawConfig;
use super::*;
use crate::checks::Problems;
use crate::frames::resolve;

/// Characters a lab or camera name may use: they become key-expression chunks.
pub(super) fn key_safe(s: &str) -> bool {
    !s.is_empty() && s.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
}

pub(super) fn validate_cameras(
    raw: &RawConfig,
    base: &Path,
    lab: &str,
    r: &mut Problems,
) -> (Vec<NamedCamera>, NetworkSettings) {
    let mut cameras: Vec<NamedCamera> = Vec::new();
    for (i, c) in raw.cameras.iter().enumerate() {
        let at = |f: &str| format!("cameras[{i}].{f}");
        let name = c.name.clone().unwrap_or_default();
        if c.name.is_none() {
            r.add(&at("name"), "every [[cameras]] entry needs a name");
        } else if !key_safe(&name) {
            r.add(
                &at("name"),
                format!("`{name}`: use letters, digits, `-` or `_` (it is part of the camera's key expressions)"),
            );
        }
        if cameras.iter().any(|o| o.name == name) {
            r.add(&at("name"), format!("camera `{name}` is defined twice"));
        }
        if c.calibration.is_none() {
            r.add(&at("calibration"), "every [[cameras]] entry needs its calibration file");
        }
        let mut camera = r.scoped(&format!("cameras[{i}]"), |p| c.validate(base, base, p));
        camera.fps = camera.fps.or(raw.camera.fps);
        camera.table = format!("cameras[{i}]");
        cameras.push(NamedCamera {
            name,
            remote: c.remote.unwrap_or(false),
            camera,
        });
    }
    if !cameras.is_empty() && !key_safe(lab) {
        r.add(
            "lab.name",
            format!("`{lab}`: with [[cameras]] use letters, digits, `-` or `_` (it is part of the key expressions)"),
        );
    }
    let n = &raw.network;
    let remote = cameras.iter().any(|c| c.remote);
    let host_port = |rest: &str| {
        rest.rsplit_once(':')
            .is_some_and(|(host, port)| !host.is_empty() && port.parse::<u16>().is_ok_and(|p| p > 0))
    };
    match n.endpoint.split_once('/') {
        Some(("tls", rest)) if host_port(rest) => {}
        Some(("tcp", rest)) if host_port(rest) && !remote => {}
        Some(("tcp", rest)) if host_port(rest) => r.add(
            "network.endpoint",
            format!(
                "`{}`: camera nodes must authenticate, so their endpoint is TLS: use tls/{rest} with network.keys \
                 (`swarmrig keys --config FILE` makes them)",
                n.endpoint
            ),
        ),
        _ => r.add(
            "network.endpoint",
            format!(
                "expected `tls/HOST:PORT` such as tls/127.0.0.1:7447, got `{}`",
                n.endpoint
            ),
        ),
    }
    let keys = n.keys.as_deref().map(|k| resolve(base, k));
    if keys.is_none() && remote {
        r.add(
            "network.keys",
            "remote cameras need the lab's keys: set network.keys = \"DIR\" (relative to this file), \
             then `swarmrig keys --config FILE` makes them there",
        );
    }
    let clock_tolerance = r.ms_in("network.clock_tolerance_ms", n.clock_tolerance_ms, 1, 10_000);
    (
        cameras,
        NetworkSettings {
            endpoint: n.endpoint.clone(),
            multicast_scouting: n.multicast_scouting,
            keys,
            clock_tolerance,
        },
    )
}
