//! Validation of `[[robots]]` and their links: unique names and tags, a
//! known team, a well-formed link for each, and the per-adapter limit.

use std::collections::HashMap;
use std::path::PathBuf;

use super::raw::{RawConfig, RawLink};
use super::validate::Report;
use super::*;
use crate::drive::ModelKind;
use crate::link::{LinkKind, LinkSpec, MacAddress, Protocol};

pub(super) fn validate_robots(raw: &RawConfig, teams: &[Team], r: &mut Report<'_, '_>) -> Vec<Robot> {
    let family_size = crate::vision::detect::family_size(&raw.detector.family).unwrap_or(u32::MAX);
    let mut names: HashMap<&str, usize> = HashMap::new();
    let mut tags: HashMap<i64, usize> = HashMap::new();
    let mut adapters: HashMap<String, Vec<usize>> = HashMap::new();
    let mut robots = Vec::new();
    for (i, rb) in raw.robots.iter().enumerate() {
        let at = |f: &str| format!("robots[{i}].{f}");
        if rb.name.trim().is_empty() {
            r.add(&at("name"), "must not be empty");
        } else if let Some(j) = names.insert(rb.name.as_str(), i) {
            r.add(
                &at("name"),
                format!("duplicate robot name `{}` (also robots[{j}])", rb.name),
            );
        }
        if rb.tag < 0 || rb.tag >= family_size as i64 {
            r.add(
                &at("tag"),
                format!(
                    "robot `{}`: tag id {} is not in {} (0..{})",
                    rb.name, rb.tag, raw.detector.family, family_size
                ),
            );
        } else if let Some(j) = tags.insert(rb.tag, i) {
            r.add(
                &at("tag"),
                format!(
                    "robot `{}`: duplicate tag id {} (also robots[{j}] `{}`)",
                    rb.name, rb.tag, raw.robots[j].name
                ),
            );
        }
        let team = match &rb.team {
            None => {
                r.add(&at("team"), format!("robot `{}` has no team", rb.name));
                0
            }
            Some(t) => match teams.iter().position(|x| &x.name == t) {
                Some(k) => k,
                None => {
                    let known: Vec<_> = teams.iter().map(|t| t.name.as_str()).collect();
                    r.add(
                        &at("team"),
                        format!(
                            "robot `{}`: unknown team `{t}` (teams: {})",
                            rb.name,
                            if known.is_empty() {
                                "none defined".to_string()
                            } else {
                                known.join(", ")
                            }
                        ),
                    );
                    0
                }
            },
        };
        r.non_negative(&at("marker_height"), rb.marker_height);
        if rb.marker_height > 1.0 {
            r.add(&at("marker_height"), "above 1 m is not a robot marker");
        }
        let model = rb.model.parse::<ModelKind>().unwrap_or_else(|e| {
            r.add(&at("model"), format!("robot `{}`: {e}", rb.name));
            ModelKind::Epuck1
        });
        let link = validate_link(&rb.link, rb.adapter.as_deref(), &rb.name, i, r);
        // Classic-Bluetooth links occupy a slot on their adapter's piconet:
        // RFCOMM sockets always, serial ttys when bound through a named adapter.
        match (&link, &rb.adapter) {
            (LinkSpec::Rfcomm { adapter, .. }, _) | (LinkSpec::Serial { .. }, Some(adapter)) => {
                adapters.entry(adapter.clone()).or_default().push(i);
            }
            _ => {}
        }
        robots.push(Robot {
            name: rb.name.clone(),
            tag: rb.tag.clamp(0, u32::MAX as i64) as u32,
            team,
            marker_height: rb.marker_height,
            heading_offset: rb.heading_offset_deg.to_radians(),
            model,
            link,
        });
    }
    let mut over: Vec<_> = adapters
        .into_iter()
        .filter(|(_, v)| v.len() > MAX_LINKS_PER_ADAPTER)
        .collect();
    over.sort();
    for (adapter, users) in over {
        let names: Vec<_> = users.iter().map(|&i| raw.robots[i].name.as_str()).collect();
        r.add(
            &format!("robots[{}].adapter", users[MAX_LINKS_PER_ADAPTER]),
            format!(
                "adapter `{adapter}` has {} classic-Bluetooth robots ({}); one adapter keeps at most {MAX_LINKS_PER_ADAPTER}: assign some to another adapter",
                users.len(),
                names.join(", ")
            ),
        );
    }
    robots
}

fn validate_link(l: &RawLink, adapter: Option<&str>, robot: &str, i: usize, r: &mut Report<'_, '_>) -> LinkSpec {
    let at = |f: &str| format!("robots[{i}].link.{f}");
    let kind = match l.kind.parse::<LinkKind>() {
        Ok(k) => k,
        Err(e) => {
            r.add(&at("kind"), format!("robot `{robot}`: {e}"));
            return LinkSpec::DryRun;
        }
    };
    let protocol = match &l.protocol {
        None => Protocol::default_for(kind),
        Some(p) => p.parse::<Protocol>().unwrap_or_else(|e| {
            r.add(&at("protocol"), format!("robot `{robot}`: {e}"));
            Protocol::default_for(kind)
        }),
    };
    let mut mac = |field: &str, value: &str| -> Option<MacAddress> {
        match value.parse::<MacAddress>() {
            Ok(m) => Some(m),
            Err(e) => {
                r.add(&at(field), format!("robot `{robot}`: {e}"));
                None
            }
        }
    };
    match kind {
        LinkKind::DryRun => LinkSpec::DryRun,
        LinkKind::Sim => LinkSpec::Sim,
        LinkKind::Serial => match &l.path {
            Some(path) if !path.trim().is_empty() => LinkSpec::Serial {
                path: PathBuf::from(path),
                baud: l.baud.unwrap_or(115_200),
                protocol,
            },
            _ => {
                r.add(
                    &at("path"),
                    format!("robot `{robot}`: a serial link needs `path`, e.g. /dev/rfcomm0"),
                );
                LinkSpec::DryRun
            }
        },
        LinkKind::Rfcomm => {
            let address = match &l.address {
                Some(a) => mac("address", a),
                None => {
                    r.add(
                        &at("address"),
                        format!("robot `{robot}`: an rfcomm link needs `address`"),
                    );
                    None
                }
            };
            match address {
                Some(address) => LinkSpec::Rfcomm {
                    address,
                    channel: l.channel.unwrap_or(1),
                    adapter: adapter.unwrap_or("hci0").to_string(),
                    protocol,
                },
                None => LinkSpec::DryRun,
            }
        }
        LinkKind::Ble => {
            let address = l.address.as_deref().and_then(|a| mac("address", a));
            if l.name.is_none() && address.is_none() && l.address.is_none() {
                r.add(
                    &at("name"),
                    format!("robot `{robot}`: a ble link needs `name` or `address`"),
                );
            }
            LinkSpec::Ble {
                name: l.name.clone(),
                address,
                characteristic: l
                    .characteristic
                    .clone()
                    .unwrap_or_else(|| crate::link::NUS_RX_CHARACTERISTIC.to_string()),
                protocol,
            }
        }
    }
}
