//! Validation of `[[robots]]` and their links: unique names and tags, a
//! known team, a well-formed link for each, and the per-adapter limit.

use std::collections::HashMap;

use super::raw::RawConfig;
use super::*;
use crate::checks::Problems;
use crate::link::MAX_LINKS_PER_ADAPTER;

pub(super) fn validate_robots(raw: &RawConfig, teams: &[Team], r: &mut Problems) -> Vec<Robot> {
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
        r.finite(&at("heading_offset_deg"), rb.heading_offset_deg);
        let model = rb.model.parse::<ModelKind>().unwrap_or_else(|e| {
            r.add(&at("model"), format!("robot `{}`: {e}", rb.name));
            ModelKind::Epuck1
        });
        let link = r.scoped(&at("link"), |r| rb.link.validate(&rb.name, rb.adapter.as_deref(), r));
        // Classic-Bluetooth links occupy a slot on their adapter's piconet.
        if let Some(adapter) = link.classic_adapter(rb.adapter.as_deref()) {
            adapters.entry(adapter).or_default().push(i);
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
