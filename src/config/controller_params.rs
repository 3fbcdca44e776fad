//! Parameters of the swarm controllers in a lab file: lab-scale defaults
//! and the `controller.params` table applied on top.

use super::validate::Report;
use super::{ControllerKind, SwarmParams};

/// Lab-scale defaults of the swarm controllers (distances scaled from the
/// simulations' 0.5 m robots to e-pucks), then `controller.params` on top.
pub(super) fn swarm_params(
    kind: ControllerKind,
    c: &super::raw::RawController,
    r: &mut Report<'_, '_>,
) -> Option<SwarmParams> {
    use crate::control::{apf::ApfParams, hierarchical::HierParams, vo::VoParams};
    let vo = |base: VoParams| VoParams {
        max_speed: c.max_speed,
        pref_speed: c.max_speed,
        max_accel: c.max_accel,
        sensing_radius: c.sensing_radius,
        fade_distance: 0.1,
        horizon: 5.0,
        ..base
    };
    let out = match kind {
        ControllerKind::GoToGoal => {
            if let Some(k) = c.params.keys().next() {
                r.add(&format!("controller.params.{k}"), "go-to-goal takes no params");
            }
            return None;
        }
        ControllerKind::Vgvo => apply_table(vo(VoParams::vgvo()), &c.params).map(SwarmParams::Vo),
        ControllerKind::Rvo => apply_table(vo(VoParams::rvo()), &c.params).map(SwarmParams::Vo),
        ControllerKind::Apf => apply_table(
            ApfParams {
                attract_distance: 0.1,
                influence: 0.05,
                repel_gain: 0.0005,
                sensing_radius: c.sensing_radius,
                max_speed: c.max_speed,
                max_accel: c.max_accel,
                ..Default::default()
            },
            &c.params,
        )
        .map(SwarmParams::Apf),
        ControllerKind::Hierarchical => apply_table(
            HierParams {
                team_speed: 0.75 * c.max_speed,
                clearance: 0.07,
                lookahead: 5.0,
                shape_gain: c.max_speed,
                max_speed: c.max_speed,
                max_accel: c.max_accel,
                sensing_radius: c.sensing_radius,
                ..Default::default()
            },
            &c.params,
        )
        .map(SwarmParams::Hierarchical),
    };
    match out {
        Ok(p) => {
            if let SwarmParams::Vo(v) = &p {
                if let Err(e) = v.check() {
                    r.add("controller.params", e);
                }
            }
            Some(p)
        }
        Err((key, e)) => {
            r.add(&format!("controller.params{key}"), e);
            None
        }
    }
}

/// Override fields of `base` from a TOML table; errors name the key.
pub fn apply_table<T: serde::Serialize + serde::de::DeserializeOwned>(
    base: T,
    table: &toml::Table,
) -> Result<T, (String, String)> {
    let mut value = toml::Table::try_from(&base).map_err(|e| (String::new(), e.to_string()))?;
    let known: Vec<String> = value.keys().cloned().collect();
    for (k, v) in table {
        // Optional fields that are unset are absent from the serialised base.
        let optional = matches!(k.as_str(), "max_neighbours");
        if !value.contains_key(k) && !optional {
            return Err((
                format!(".{k}"),
                format!("unknown parameter; known: {}", known.join(", ")),
            ));
        }
        value.insert(k.clone(), v.clone());
    }
    value
        .try_into()
        .map_err(|e: toml::de::Error| (String::new(), e.message().to_string()))
}
