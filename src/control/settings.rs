//! The controller stage's settings: the `[controller]` section of a lab file, the
//! lab-scale defaults of the swarm controllers, and `params` applied on top.
//!
//! A new controller adds a [`ControllerKind`] variant (its name in [`ControllerKind::NAMES`])
//! and, if it has parameters, a [`SwarmParams`] variant with its lab-scale defaults in
//! [`ControllerSection::validate`]; [`super::build`] constructs it.

use std::time::Duration;

use serde::Deserialize;

use super::external::{ExternalSection, ExternalSettings};
use super::{apf::ApfParams, hierarchical::HierParams, vo::VoParams};
use crate::checks::Problems;

/// Which controller drives the robots.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ControllerKind {
    /// Straight to the team goal (the walking skeleton's controller).
    GoToGoal,
    /// Virtual Group Velocity Obstacle (eqs. 4.9–4.15).
    Vgvo,
    /// VGVO with the keep-left social rule.
    VgvoSocial,
    /// `vgvo-social` tuned for completion time (weaker cohesion, bolder avoidance).
    VgvoFast,
    /// `vgvo-social` steering round the other teams (tangent steering, β 0.05, ω 3).
    VgvoSteer,
    /// Reciprocal Velocity Obstacle.
    Rvo,
    /// Attractive/repulsive potential field.
    Apf,
    /// Hierarchical abstraction.
    Hierarchical,
    /// A program outside the server (the Python API), over zenoh.
    External,
}

impl ControllerKind {
    /// Every controller with its config spelling.
    pub const NAMES: &'static [(&'static str, ControllerKind)] = &[
        ("go-to-goal", ControllerKind::GoToGoal),
        ("vgvo", ControllerKind::Vgvo),
        ("vgvo-social", ControllerKind::VgvoSocial),
        ("vgvo-fast", ControllerKind::VgvoFast),
        ("vgvo-steer", ControllerKind::VgvoSteer),
        ("rvo", ControllerKind::Rvo),
        ("apf", ControllerKind::Apf),
        ("hierarchical", ControllerKind::Hierarchical),
        ("external", ControllerKind::External),
    ];

    /// The simulations' parameters of a sampled-VO controller (`vgvo`, its
    /// variants, `rvo`); `None` for the others.
    pub fn vo_defaults(self) -> Option<VoParams> {
        match self {
            ControllerKind::Vgvo => Some(VoParams::vgvo()),
            ControllerKind::VgvoSocial => Some(VoParams::vgvo_social()),
            ControllerKind::VgvoFast => Some(VoParams::vgvo_fast()),
            ControllerKind::VgvoSteer => Some(VoParams::vgvo_steer()),
            ControllerKind::Rvo => Some(VoParams::rvo()),
            ControllerKind::GoToGoal
            | ControllerKind::Apf
            | ControllerKind::Hierarchical
            | ControllerKind::External => None,
        }
    }

    /// Config spelling.
    pub fn as_str(self) -> &'static str {
        Self::NAMES
            .iter()
            .find(|(_, k)| *k == self)
            .map(|(n, _)| *n)
            .unwrap_or("?")
    }
}

impl std::str::FromStr for ControllerKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Self::NAMES
            .iter()
            .find(|(n, _)| *n == s)
            .map(|(_, k)| *k)
            .ok_or_else(|| {
                let names: Vec<_> = Self::NAMES.iter().map(|(n, _)| *n).collect();
                format!("unknown controller `{s}`; expected {}", names.join(", "))
            })
    }
}

/// Validated parameters of a swarm controller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SwarmParams {
    /// VGVO or RVO.
    Vo(VoParams),
    /// APF.
    Apf(ApfParams),
    /// Hierarchical abstraction.
    Hierarchical(HierParams),
}

/// `[controller]`, validated.
#[derive(Debug, Clone, PartialEq)]
pub struct ControllerSettings {
    /// Controller.
    pub kind: ControllerKind,
    /// Control ticks per second.
    pub rate_hz: f64,
    /// Largest commanded speed, m/s.
    pub max_speed: f64,
    /// Largest commanded acceleration, m/s².
    pub max_accel: f64,
    /// Proportional gain towards the goal, 1/s.
    pub gain: f64,
    /// Virtual sensing radius, metres.
    pub sensing_radius: f64,
    /// Parameters of a swarm controller (`None` for go-to-goal).
    pub swarm: Option<SwarmParams>,
    /// `[controller.external]` (or its defaults with `kind = "external"`);
    /// see [`ControllerSettings::external`] for whether this session uses it.
    pub external_section: Option<ExternalSettings>,
}

impl ControllerSettings {
    /// The external controller this session runs: for every team (`kind =
    /// "external"`), or beside the built-in one for the teams it names.
    pub fn external(&self) -> Option<&ExternalSettings> {
        self.external_section
            .as_ref()
            .filter(|e| self.kind == ControllerKind::External || !e.team_names.is_empty())
    }

    /// The control period.
    pub fn period(&self) -> Duration {
        Duration::from_secs_f64(1.0 / self.rate_hz)
    }
}

/// How the lab compares with the dissertation's simulations, whose robots
/// have radius 0.5 m and a top speed of 1 m/s: lengths scale by `length`,
/// speeds by `speed`, times by `length / speed`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LabScale {
    /// The lab's planning radius / 0.5 m.
    pub length: f64,
    /// The lab's top speed / 1 m/s.
    pub speed: f64,
}

impl LabScale {
    /// The simulations' own scale.
    pub const SIMULATION: LabScale = LabScale {
        length: 1.0,
        speed: 1.0,
    };
    /// The simulations' robot radius, metres.
    pub const SIM_RADIUS: f64 = 0.5;
    /// The simulations' top speed, m/s.
    pub const SIM_SPEED: f64 = 1.0;

    /// The scale of robots planned with `radius` driving at most `max_speed`.
    pub fn of(radius: f64, max_speed: f64) -> Self {
        Self {
            length: radius / Self::SIM_RADIUS,
            speed: max_speed / Self::SIM_SPEED,
        }
    }

    /// Seconds in the lab for `t` seconds of the simulations.
    pub fn time(&self, t: f64) -> f64 {
        t * self.length / self.speed
    }
}

/// `[controller]` as written, every field defaulted.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerSection {
    /// Controller name.
    pub kind: String,
    /// Control ticks per second.
    pub rate_hz: f64,
    /// Largest commanded speed, m/s.
    pub max_speed: f64,
    /// Largest commanded acceleration, m/s².
    pub max_accel: f64,
    /// Proportional gain towards the goal, 1/s.
    pub gain: f64,
    /// Virtual sensing radius, metres.
    pub sensing_radius: f64,
    /// Parameters of the swarm controllers (docs/controllers.md), by name, in file order.
    #[serde(deserialize_with = "in_order")]
    pub params: Vec<(String, serde_json::Value)>,
    /// The external controller (docs/controllers-python.md).
    pub external: Option<ExternalSection>,
}

impl Default for ControllerSection {
    fn default() -> Self {
        Self {
            kind: ControllerKind::GoToGoal.as_str().into(),
            rate_hz: 20.0,
            max_speed: 0.08,
            max_accel: 0.3,
            gain: 1.0,
            sensing_radius: 0.5,
            params: Default::default(),
            external: None,
        }
    }
}

impl ControllerSection {
    /// Check every field; a swarm controller's parameters are its defaults
    /// scaled to the lab (`scale`) with `params` on top.
    pub fn validate(&self, scale: LabScale, p: &mut Problems) -> ControllerSettings {
        let kind = self.kind.parse().unwrap_or_else(|e| {
            p.add("kind", e);
            ControllerKind::GoToGoal
        });
        // Below 1 Hz the camera-stall and separation checks act too late to
        // protect anything; above 1000 Hz is not a control rate.
        p.in_range("rate_hz", self.rate_hz, 1.0, 1000.0);
        p.positive("max_speed", self.max_speed);
        p.positive("max_accel", self.max_accel);
        p.positive("gain", self.gain);
        p.positive("sensing_radius", self.sensing_radius);
        let base_ok = [self.max_speed, self.max_accel, self.sensing_radius]
            .iter()
            .all(|v| v.is_finite() && *v > 0.0);
        // Parameters built on broken base values would only repeat their problems.
        let scale_ok = scale.length.is_finite() && scale.length > 0.0 && scale.speed.is_finite() && scale.speed > 0.0;
        let swarm = if base_ok && scale_ok {
            self.swarm_params(kind, scale, p)
        } else {
            None
        };
        // A rate refused above (NaN included) still gives the external section a period to check against.
        let rate = if self.rate_hz.is_finite() {
            self.rate_hz.clamp(1.0, 1000.0)
        } else {
            20.0
        };
        let period = Duration::from_secs_f64(1.0 / rate);
        let external = match (&self.external, kind) {
            (section, ControllerKind::External) => Some(section.clone().unwrap_or_default().validate(period, true, p)),

            // Teams named: it drives them beside the built-in controller; none:
            // the section waits for `--controller external`.
            (Some(section), _) => Some(section.validate(period, false, p)),
            (None, _) => None,
        };
        ControllerSettings {
            kind,
            external_section: external,
            rate_hz: self.rate_hz,
            max_speed: self.max_speed,
            max_accel: self.max_accel,
            gain: self.gain,
            sensing_radius: self.sensing_radius,
            swarm,
        }
    }

    /// The swarm controllers' defaults at the lab's scale, then `params` on
    /// top. VGVO and RVO are scaled consistently from the dissertation's
    /// values (docs/controllers.md, "In the lab"): lengths (`fade_distance`,
    /// and `omega`, the length that weighs ω/T against a speed) by
    /// `scale.length`, `alpha_radius` too, times (`horizon`, `inside_scale`) by `length / speed`,
    /// `side_bias` (a speed, added to ‖v_flock − v‖) by `speed`; the speeds,
    /// acceleration and sensing radius are the section's own.
    fn swarm_params(&self, kind: ControllerKind, scale: LabScale, p: &mut Problems) -> Option<SwarmParams> {
        let vo = |base: VoParams| VoParams {
            max_speed: self.max_speed,
            pref_speed: self.max_speed,
            max_accel: self.max_accel,
            sensing_radius: self.sensing_radius,
            fade_distance: base.fade_distance * scale.length,
            alpha_radius: base.alpha_radius * scale.length,
            omega: base.omega * scale.length,
            horizon: scale.time(base.horizon),
            inside_scale: scale.time(base.inside_scale),
            // Added to ‖v_flock − v‖: a speed.
            side_bias: base.side_bias * scale.speed,
            ..base
        };
        let out = match kind {
            ControllerKind::GoToGoal | ControllerKind::External => {
                if let Some((k, _)) = self.params.first() {
                    p.add(&format!("params.{k}"), format!("{} takes no params", kind.as_str()));
                }
                return None;
            }
            _ if self.params.iter().any(|(_, v)| v.is_null()) => {
                // A lab file has no null: a NaN or an infinity becomes one (JSON cannot hold them).
                for (k, _) in self.params.iter().filter(|(_, v)| v.is_null()) {
                    p.add(&format!("params.{k}"), "must be a finite number");
                }
                return None;
            }
            ControllerKind::Vgvo
            | ControllerKind::VgvoSocial
            | ControllerKind::VgvoFast
            | ControllerKind::VgvoSteer
            | ControllerKind::Rvo => {
                let base = kind.vo_defaults().expect("a sampled-VO controller");
                apply_params(vo(base), &self.params).map(SwarmParams::Vo)
            }
            ControllerKind::Apf => apply_params(
                ApfParams {
                    attract_distance: 0.1,
                    influence: 0.05,
                    repel_gain: 0.0005,
                    sensing_radius: self.sensing_radius,
                    max_speed: self.max_speed,
                    max_accel: self.max_accel,
                    ..Default::default()
                },
                &self.params,
            )
            .map(SwarmParams::Apf),
            ControllerKind::Hierarchical => apply_params(
                HierParams {
                    team_speed: 0.75 * self.max_speed,
                    clearance: 0.07,
                    lookahead: 5.0,
                    shape_gain: self.max_speed,
                    max_speed: self.max_speed,
                    max_accel: self.max_accel,
                    sensing_radius: self.sensing_radius,
                    ..Default::default()
                },
                &self.params,
            )
            .map(SwarmParams::Hierarchical),
        };
        match out {
            Ok(params) => {
                if let SwarmParams::Vo(v) = &params {
                    if let Err(e) = v.check() {
                        p.add("params", e);
                    }
                }
                Some(params)
            }
            Err(e) => {
                p.add(&e.field(), e.message);
                None
            }
        }
    }
}

/// A parameter override that does not fit its parameter struct.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ParamError {
    /// The parameter, if one is to blame.
    pub name: Option<String>,
    /// What is wrong.
    pub message: String,
}

impl ParamError {
    /// The field path below the controller section: `params.NAME`, or `params`.
    pub fn field(&self) -> String {
        match &self.name {
            Some(n) => format!("params.{n}"),
            None => "params".into(),
        }
    }
}

/// Override fields of a parameter struct by name through its serde form; an
/// unknown name is refused with the known ones listed.
pub fn apply_params<T: serde::Serialize + serde::de::DeserializeOwned>(
    base: T,
    overrides: &[(String, serde_json::Value)],
) -> Result<T, ParamError> {
    let plain = |message: String| ParamError { name: None, message };
    let mut value = serde_json::to_value(&base).map_err(|e| plain(e.to_string()))?;
    let obj = value
        .as_object_mut()
        .ok_or_else(|| plain("parameters are not a table".into()))?;
    let known: Vec<String> = obj.keys().cloned().collect();
    for (k, v) in overrides {
        if !obj.contains_key(k) {
            return Err(ParamError {
                name: Some(k.clone()),
                message: format!("unknown parameter; known: {}", known.join(", ")),
            });
        }

        obj.insert(k.clone(), v.clone());
    }
    serde_json::from_value(value).map_err(|e| plain(e.to_string()))
}

/// A table's entries in the order written.
fn in_order<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Vec<(String, serde_json::Value)>, D::Error> {
    struct Entries;
    impl<'de> serde::de::Visitor<'de> for Entries {
        type Value = Vec<(String, serde_json::Value)>;
        fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.write_str("a table of parameters")
        }
        fn visit_map<A: serde::de::MapAccess<'de>>(self, mut map: A) -> Result<Self::Value, A::Error> {
            let mut out = Vec::new();
            while let Some(entry) = map.next_entry()? {
                out.push(entry);
            }
            Ok(out)
        }
    }
    d.deserialize_map(Entries)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kinds_round_trip_and_unknown_ones_list_the_choices() {
        for &(name, kind) in ControllerKind::NAMES {
            assert_eq!(name.parse::<ControllerKind>(), Ok(kind));
            assert_eq!(kind.as_str(), name);
        }
        let e = "vgv0".parse::<ControllerKind>().unwrap_err();
        assert!(
            e.contains("unknown controller `vgv0`") && e.contains("hierarchical"),
            "{e}"
        );
    }

    #[test]
    fn params_override_lab_defaults_and_unknown_names_are_refused() {
        let mut section = ControllerSection {
            kind: "vgvo".into(),
            ..Default::default()
        };
        section.params.push(("omega".into(), serde_json::json!(5.0)));
        section.params.push(("max_neighbours".into(), serde_json::json!(8)));
        let mut p = Problems::new();
        let scale = LabScale::of(0.0625, 0.08);
        let s = section.validate(scale, &mut p);
        assert!(p.is_empty(), "{:?}", p.into_vec());
        let Some(SwarmParams::Vo(vo)) = s.swarm else {
            panic!("VO params")
        };
        assert_eq!((vo.omega, vo.max_neighbours, vo.max_speed), (5.0, Some(8), 0.08));
        // Not overridden: scaled from the simulations' values.
        let base = VoParams::vgvo();
        assert!((vo.fade_distance - base.fade_distance * 0.125).abs() < 1e-12);
        assert!((vo.horizon - base.horizon * 0.125 / 0.08).abs() < 1e-12);
        assert!((vo.inside_scale - base.inside_scale * 0.125 / 0.08).abs() < 1e-12);
        assert!((vo.alpha_radius - base.alpha_radius * 0.125).abs() < 1e-12);
        // The social rule's bias is a speed.
        section.kind = "vgvo-social".into();
        let Some(SwarmParams::Vo(social)) = section.validate(scale, &mut Problems::new()).swarm else {
            panic!("VO params")
        };
        assert!((social.side_bias - VoParams::vgvo_social().side_bias * 0.08).abs() < 1e-12);
        section.kind = "vgvo".into();

        section.params.push(("omgea".into(), serde_json::json!(5.0)));
        let mut p = Problems::new();
        section.validate(scale, &mut p);
        let found = p.into_vec();
        assert_eq!(found[0].field, "params.omgea");
        assert!(found[0].message.starts_with("unknown parameter; known: "));
        // NaN arrives as null: named, not "invalid type".
        section.params.retain(|(k, _)| k != "omgea");
        section.params.push(("alpha".into(), serde_json::Value::Null));
        let mut p = Problems::new();
        section.validate(scale, &mut p);
        let found = p.into_vec();
        assert_eq!(
            (found[0].field.as_str(), found[0].message.as_str()),
            ("params.alpha", "must be a finite number")
        );
    }
}
