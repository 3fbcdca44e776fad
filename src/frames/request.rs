//! What a lab asks of a live camera beyond its source: pixel format and the
//! camera's controls (exposure, gain, focus, white balance, and any other
//! V4L2 control by the name `v4l2-ctl` gives it). Size and rate live in
//! [`super::CameraSettings`] as before.
//!
//! Values as written in `[camera]` (or a `[[cameras]]` entry):
//!
//! ```toml
//! [camera]
//! format = "MJPG"          # FOURCC
//! [camera.controls]
//! exposure = 8.0           # milliseconds, or "auto"
//! gain = 0
//! focus = 0                # the camera's focus_absolute units, or "auto"
//! white_balance = 4600     # kelvin, or "auto"
//! power_line_frequency = 1 # any other control by its v4l2-ctl name
//! ```

use std::collections::BTreeMap;
use std::fmt;

use serde::Deserialize;

use crate::checks::Problems;

/// A number, or `"auto"`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum AutoOr {
    /// Leave it to the camera.
    Auto,
    /// This value.
    Fixed(f64),
}

impl<'de> Deserialize<'de> for AutoOr {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Raw {
            Num(f64),
            Text(String),
        }
        match Raw::deserialize(d)? {
            Raw::Num(v) => Ok(AutoOr::Fixed(v)),
            Raw::Text(s) if s == "auto" => Ok(AutoOr::Auto),
            Raw::Text(s) => Err(serde::de::Error::custom(format!(
                "expected a number or \"auto\", got \"{s}\""
            ))),
        }
    }
}

/// `[camera.controls]` as written.
#[derive(Debug, Clone, Default, Deserialize)]
pub struct ControlsSection {
    /// Exposure, ms, or `"auto"`.
    pub exposure: Option<AutoOr>,
    /// Gain, the camera's units.
    pub gain: Option<i64>,
    /// Focus, the camera's `focus_absolute` units, or `"auto"`.
    pub focus: Option<AutoOr>,
    /// White balance, kelvin, or `"auto"`.
    pub white_balance: Option<AutoOr>,
    /// Any other control by its `v4l2-ctl` name: an integer (a menu's
    /// index) or a boolean.
    #[serde(flatten)]
    pub other: BTreeMap<String, toml::Value>,
}

/// A pixel format code (`MJPG`, `YUYV`, …).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct FourCc(pub [u8; 4]);

impl FourCc {
    /// Parse four printable ASCII characters.
    pub fn parse(s: &str) -> Result<Self, String> {
        let b = s.as_bytes();
        if b.len() != 4 || !b.iter().all(|c| c.is_ascii_graphic() || *c == b' ') {
            return Err(format!(
                "`{s}`: a pixel format is four characters, such as MJPG or YUYV"
            ));
        }
        Ok(FourCc([b[0], b[1], b[2], b[3]]))
    }

    /// As the little-endian integer V4L2 and OpenCV use.
    pub fn code(self) -> u32 {
        u32::from_le_bytes(self.0)
    }

    /// From that integer.
    pub fn from_code(code: u32) -> Self {
        FourCc(code.to_le_bytes())
    }
}

impl fmt::Display for FourCc {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for c in self.0 {
            let c = if c.is_ascii_graphic() || c == b' ' {
                c as char
            } else {
                '?'
            };
            write!(f, "{c}")?;
        }
        Ok(())
    }
}

/// V4L2 control ids of the controls `[camera]` names (linux/v4l2-controls.h).
pub mod cid {
    /// `V4L2_CID_AUTO_WHITE_BALANCE`.
    pub const AUTO_WHITE_BALANCE: u32 = 0x0098_090c;
    /// `V4L2_CID_GAIN`.
    pub const GAIN: u32 = 0x0098_0913;
    /// `V4L2_CID_WHITE_BALANCE_TEMPERATURE`.
    pub const WHITE_BALANCE_TEMPERATURE: u32 = 0x0098_091a;
    /// `V4L2_CID_EXPOSURE_AUTO` (a menu: 0 auto, 1 manual, 2 shutter priority, 3 aperture priority).
    pub const EXPOSURE_AUTO: u32 = 0x009a_0901;
    /// `V4L2_CID_EXPOSURE_ABSOLUTE`, in 100 µs units.
    pub const EXPOSURE_ABSOLUTE: u32 = 0x009a_0902;
    /// `V4L2_CID_FOCUS_ABSOLUTE`.
    pub const FOCUS_ABSOLUTE: u32 = 0x009a_090a;
    /// `V4L2_CID_FOCUS_AUTO`.
    pub const FOCUS_AUTO: u32 = 0x009a_090c;
    /// `V4L2_EXPOSURE_MANUAL`.
    pub const EXPOSURE_MANUAL: i64 = 1;
}

/// Which control a request sets.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ControlKey {
    /// A standard control by id (its name differs between kernel versions).
    Id(u32, &'static str),
    /// A control by its `v4l2-ctl` name.
    Name(String),
}

impl fmt::Display for ControlKey {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ControlKey::Id(_, name) => f.write_str(name),
            ControlKey::Name(n) => f.write_str(n),
        }
    }
}

/// What one control should be set to.
#[derive(Debug, Clone, PartialEq)]
pub enum Target {
    /// Exactly this value.
    Value(i64),
    /// Automatic exposure: aperture priority where the camera has it (UVC
    /// cameras), else fully automatic.
    ExposureAuto,
}

/// One control to set, in order, and the `[camera]` field it comes from.
#[derive(Debug, Clone, PartialEq)]
pub struct ControlRequest {
    /// The control.
    pub key: ControlKey,
    /// Its value.
    pub target: Target,
    /// The field as written, for messages (`camera.exposure = 8 ms`).
    pub field: String,
}

impl ControlsSection {
    /// Check the fields and turn them into the controls to set, in the order
    /// they must be set (an automatic mode off before its manual value).
    pub fn validate(&self, p: &mut Problems) -> Vec<ControlRequest> {
        use cid::*;
        let mut out = Vec::new();
        let mut push = |key: ControlKey, target: Target, field: String| out.push(ControlRequest { key, target, field });
        match self.exposure {
            Some(AutoOr::Auto) => push(
                ControlKey::Id(EXPOSURE_AUTO, "auto_exposure"),
                Target::ExposureAuto,
                "controls.exposure = \"auto\"".into(),
            ),
            Some(AutoOr::Fixed(ms)) => {
                p.in_range("exposure", ms, 0.1, 10_000.0);
                let field = format!("controls.exposure = {ms} ms");
                push(
                    ControlKey::Id(EXPOSURE_AUTO, "auto_exposure"),
                    Target::Value(EXPOSURE_MANUAL),
                    field.clone(),
                );
                let units = (ms * 10.0).round().clamp(1.0, 100_000.0) as i64;
                push(
                    ControlKey::Id(EXPOSURE_ABSOLUTE, "exposure_time_absolute"),
                    Target::Value(units),
                    field,
                );
            }
            None => {}
        }
        if let Some(g) = self.gain {
            if g < 0 {
                p.add("gain", format!("{g}: must be 0 or more"));
            }
            push(
                ControlKey::Id(GAIN, "gain"),
                Target::Value(g),
                format!("controls.gain = {g}"),
            );
        }
        let mut auto_or_fixed = |name: &str,
                                 v: AutoOr,
                                 auto: (u32, &'static str),
                                 fixed: (u32, &'static str),
                                 lo: f64,
                                 hi: f64,
                                 p: &mut Problems| {
            match v {
                AutoOr::Auto => push(
                    ControlKey::Id(auto.0, auto.1),
                    Target::Value(1),
                    format!("controls.{name} = \"auto\""),
                ),
                AutoOr::Fixed(x) => {
                    p.in_range(name, x, lo, hi);
                    if x.fract() != 0.0 {
                        p.add(name, format!("{x}: must be a whole number"));
                    }
                    let field = format!("controls.{name} = {x}");
                    push(ControlKey::Id(auto.0, auto.1), Target::Value(0), field.clone());
                    push(ControlKey::Id(fixed.0, fixed.1), Target::Value(x as i64), field);
                }
            }
        };
        if let Some(v) = self.focus {
            let (auto, fixed) = (
                (FOCUS_AUTO, "focus_automatic_continuous"),
                (FOCUS_ABSOLUTE, "focus_absolute"),
            );
            auto_or_fixed("focus", v, auto, fixed, 0.0, 1e6, p);
        }
        if let Some(v) = self.white_balance {
            let (auto, fixed) = (
                (AUTO_WHITE_BALANCE, "white_balance_automatic"),
                (WHITE_BALANCE_TEMPERATURE, "white_balance_temperature"),
            );
            auto_or_fixed("white_balance", v, auto, fixed, 1000.0, 15_000.0, p);
        }
        let named: Vec<String> = out.iter().map(|c| c.key.to_string()).collect();
        for (name, value) in &self.other {
            let field = name.as_str();
            if name.is_empty()
                || !name
                    .chars()
                    .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_')
            {
                p.add(
                    field,
                    "use the control's name as `v4l2-ctl --list-ctrls` or `swarmrig camera list` prints it",
                );
            }
            if named.contains(name)
                || LEGACY
                    .iter()
                    .any(|(old, new)| old == name && named.iter().any(|n| n == new))
            {
                p.add(
                    field,
                    "this control is already set by exposure, gain, focus or white_balance; set it once",
                );
            }
            let value = match value {
                toml::Value::Integer(v) => *v,
                toml::Value::Boolean(b) => *b as i64,
                other => {
                    p.add(
                        field,
                        format!(
                            "expected an integer or a boolean, got {} (exposure, focus and white_balance take \"auto\")",
                            other.type_str()
                        ),
                    );
                    continue;
                }
            };
            out.push(ControlRequest {
                key: ControlKey::Name(name.clone()),
                target: Target::Value(value),
                field: format!("controls.{name} = {value}"),
            });
        }
        out
    }

    /// Whether anything is asked of the camera's controls.
    pub fn is_empty(&self) -> bool {
        self.exposure.is_none()
            && self.gain.is_none()
            && self.focus.is_none()
            && self.white_balance.is_none()
            && self.other.is_empty()
    }
}

/// Control names of kernels before 5.15 (`exposure_auto`, …) and their
/// current names: the same controls.
const LEGACY: &[(&str, &str)] = &[
    ("exposure_auto", "auto_exposure"),
    ("exposure_absolute", "exposure_time_absolute"),
    ("focus_auto", "focus_automatic_continuous"),
    ("white_balance_temperature_auto", "white_balance_automatic"),
];

#[cfg(test)]
mod tests {
    use super::*;

    fn section(toml: &str) -> ControlsSection {
        toml::from_str(toml).unwrap()
    }

    #[test]
    fn fixed_values_switch_the_automatic_mode_off_first() {
        let mut p = Problems::new();
        let req = section("exposure = 8.0\nfocus = 30\nwhite_balance = \"auto\"").validate(&mut p);
        assert!(p.is_empty());
        let steps: Vec<(String, Target)> = req.iter().map(|r| (r.key.to_string(), r.target.clone())).collect();
        assert_eq!(
            steps,
            [
                ("auto_exposure".into(), Target::Value(1)),
                ("exposure_time_absolute".into(), Target::Value(80)),
                ("focus_automatic_continuous".into(), Target::Value(0)),
                ("focus_absolute".into(), Target::Value(30)),
                ("white_balance_automatic".into(), Target::Value(1)),
            ]
        );
    }

    #[test]
    fn bad_values_name_their_field() {
        let mut p = Problems::new();
        section("exposure = -1.0\nwhite_balance = 100\ngain = -2\n\"Bad Name\" = 1\nexposure_absolute = 3\nexposre = \"auto\"")
            .validate(&mut p);
        let fields: Vec<String> = p.into_vec().into_iter().map(|f| f.field).collect();
        assert_eq!(
            fields,
            [
                "exposure",
                "gain",
                "white_balance",
                "Bad Name",
                "exposre",
                "exposure_absolute"
            ]
        );
        assert!(toml::from_str::<ControlsSection>("focus = \"manual\"").is_err());
    }

    #[test]
    fn fourcc_codes_are_little_endian() {
        let f = FourCc::parse("MJPG").unwrap();
        assert_eq!(f.code(), 0x4750_4a4d);
        assert_eq!(FourCc::from_code(f.code()).to_string(), "MJPG");
        assert!(FourCc::parse("MJPEG").is_err());
    }
}
