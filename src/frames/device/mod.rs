//! Applying what the config asks of a live camera, and checking that the
//! camera did it. [`CameraDevice`] is the seam: the V4L2 camera
//! ([`super::v4l2`]) implements it, and so do tests' stand-ins.
//!
//! V4L2 drivers adjust rather than refuse: `VIDIOC_S_FMT` and
//! `VIDIOC_S_PARM` return the nearest size and interval they support, and
//! the UVC driver rounds an integer control to its step and clamps it to its
//! range without an error. So every value is read back after it is set, and
//! [`configure`] refuses the camera when what it gives differs from what was
//! asked, naming both.

use std::fmt;

use super::request::{cid, ControlKey, ControlRequest, FourCc, Target};

/// A capture mode: size, rate and pixel format.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mode {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Frames per second.
    pub fps: f64,
    /// Pixel format.
    pub format: FourCc,
}

/// What is asked of the mode; `None` leaves the camera's choice.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ModeRequest {
    /// Width and height, pixels.
    pub size: Option<(u32, u32)>,
    /// Frames per second.
    pub fps: Option<f64>,
    /// Pixel format.
    pub format: Option<FourCc>,
}

impl ModeRequest {
    /// What is asked, in words (`1280×720 @ 30 fps MJPG`); empty when nothing is.
    pub fn describe(&self) -> String {
        let mut parts = Vec::new();
        if let Some((w, h)) = self.size {
            parts.push(format!("{w}×{h}"));
        }
        if let Some(fps) = self.fps {
            parts.push(format!("@ {fps} fps"));
        }
        if let Some(f) = self.format {
            parts.push(f.to_string());
        }
        parts.join(" ")
    }
}

/// The kind of a control.
#[derive(Debug, Clone, PartialEq)]
pub enum ControlKind {
    /// An integer in `[min, max]` by `step`.
    Integer,
    /// 0 or 1.
    Boolean,
    /// One of the listed values (index, name).
    Menu(Vec<(i64, String)>),
    /// Something this program does not set (buttons, strings, …).
    Other,
}

/// A control as the camera describes it.
#[derive(Debug, Clone, PartialEq)]
pub struct ControlInfo {
    /// V4L2 control id.
    pub id: u32,
    /// Its name as `v4l2-ctl` prints it (`exposure_time_absolute`).
    pub name: String,
    /// Its kind.
    pub kind: ControlKind,
    /// Smallest value.
    pub min: i64,
    /// Largest value.
    pub max: i64,
    /// Step.
    pub step: u64,
    /// Default value.
    pub default: i64,
    /// It cannot be set.
    pub read_only: bool,
}

/// A device operation that failed (the OS error as text).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct DeviceError(pub String);

/// A live camera's mode and controls.
pub trait CameraDevice {
    /// Ask for a mode (the device may choose another: read it back).
    fn set_mode(&mut self, want: &ModeRequest) -> Result<(), DeviceError>;
    /// The mode it is in.
    fn mode(&mut self) -> Result<Mode, DeviceError>;
    /// Its controls.
    fn controls(&mut self) -> Result<Vec<ControlInfo>, DeviceError>;
    /// Set a control.
    fn set_control(&mut self, id: u32, value: i64) -> Result<(), DeviceError>;
    /// A control's current value.
    fn control(&mut self, id: u32) -> Result<i64, DeviceError>;
}

/// Something the camera did not do as asked.
#[derive(Debug, Clone, PartialEq)]
pub struct Mismatch {
    /// The config field (`camera.width`, `controls.exposure = 8 ms`).
    pub field: String,
    /// What was asked.
    pub asked: String,
    /// What the camera gave or said.
    pub got: String,
}

impl fmt::Display for Mismatch {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: asked {}, the camera {}", self.field, self.asked, self.got)
    }
}

/// What the camera was set to: its mode and each control as read back.
#[derive(Debug, Clone, PartialEq)]
pub struct Applied {
    /// The mode.
    pub mode: Mode,
    /// `(control name, value)` for every control set.
    pub controls: Vec<(String, i64)>,
}

/// How far a camera's frame rate may be from the one asked (V4L2 intervals
/// are fractions: 30 fps may come back as 30/1 or 10000000/333333).
const FPS_TOLERANCE: f64 = 0.005;

/// Set the mode and controls asked, read them back, and list every
/// difference; `Ok` only when the camera gives exactly what was asked.
/// `table` names the config table asked from in the mismatches (`camera`,
/// `cameras[1]`).
pub fn configure(
    dev: &mut dyn CameraDevice,
    table: &str,
    mode: &ModeRequest,
    controls: &[ControlRequest],
) -> Result<Applied, Vec<Mismatch>> {
    let mut bad = Vec::new();
    if let Err(e) = dev.set_mode(mode) {
        bad.push(Mismatch {
            field: format!("{table} mode"),
            asked: describe_mode(mode),
            got: format!("refused it: {e}"),
        });
    }
    let got = match dev.mode() {
        Ok(m) => m,
        Err(e) => {
            bad.push(Mismatch {
                field: format!("{table} mode"),
                asked: describe_mode(mode),
                got: format!("could not say which mode it is in: {e}"),
            });
            return Err(bad);
        }
    };
    if let Some((w, h)) = mode.size {
        if (got.width, got.height) != (w, h) {
            bad.push(Mismatch {
                field: format!("{table}.width, {table}.height"),
                asked: format!("{w}x{h}"),
                got: format!("gives {}x{}", got.width, got.height),
            });
        }
    }
    if let Some(fps) = mode.fps {
        if (got.fps - fps).abs() > FPS_TOLERANCE * fps {
            bad.push(Mismatch {
                field: format!("{table}.fps"),
                asked: format!("{fps} fps"),
                got: format!(
                    "gives {:.3} fps at {}x{} {}",
                    got.fps, got.width, got.height, got.format
                ),
            });
        }
    }
    if let Some(f) = mode.format {
        if got.format != f {
            bad.push(Mismatch {
                field: format!("{table}.format"),
                asked: f.to_string(),
                got: format!("gives {}", got.format),
            });
        }
    }
    let mut applied = Vec::new();
    if !controls.is_empty() {
        match dev.controls() {
            Ok(infos) => {
                for req in controls {
                    match set_one(dev, &infos, req, table) {
                        Ok(done) => applied.push(done),
                        Err(m) => bad.push(m),
                    }
                }
            }
            Err(e) => bad.push(Mismatch {
                field: format!("{table}.controls"),
                asked: format!("{} controls", controls.len()),
                got: format!("could not list its controls: {e}"),
            }),
        }
    }
    if bad.is_empty() {
        Ok(Applied {
            mode: got,
            controls: applied,
        })
    } else {
        Err(bad)
    }
}

fn describe_mode(m: &ModeRequest) -> String {
    let d = m.describe();
    if d.is_empty() {
        "its default mode".into()
    } else {
        d
    }
}

/// Find, check, set and read back one control.
fn set_one(
    dev: &mut dyn CameraDevice,
    infos: &[ControlInfo],
    req: &ControlRequest,
    table: &str,
) -> Result<(String, i64), Mismatch> {
    let mismatch = |asked: String, got: String| Mismatch {
        field: format!("{table}.{}", req.field),
        asked,
        got,
    };
    let info = match &req.key {
        ControlKey::Id(id, _) => infos.iter().find(|c| c.id == *id),
        ControlKey::Name(n) => infos.iter().find(|c| &c.name == n),
    };
    let Some(info) = info else {
        let names: Vec<&str> = infos
            .iter()
            .filter(|c| c.kind != ControlKind::Other)
            .map(|c| c.name.as_str())
            .collect();
        return Err(mismatch(
            format!("control {}", req.key),
            format!(
                "has no such control (it has: {})",
                if names.is_empty() {
                    "none".into()
                } else {
                    names.join(", ")
                }
            ),
        ));
    };
    let value = match &req.target {
        Target::Value(v) => *v,
        // Aperture priority (automatic exposure, fixed iris) is what UVC
        // cameras offer; fully automatic where the menu has no entry 3.
        Target::ExposureAuto => match &info.kind {
            ControlKind::Menu(items) if items.iter().any(|(i, _)| *i == 3) => 3,
            _ => 0,
        },
    };
    let asked = format!("{} = {value}", info.name);
    if info.read_only {
        return Err(mismatch(asked, "has it read-only".into()));
    }
    match &info.kind {
        ControlKind::Menu(items) if !items.iter().any(|(i, _)| *i == value) => {
            let menu: Vec<String> = items.iter().map(|(i, n)| format!("{i} ({n})")).collect();
            return Err(mismatch(asked, format!("offers {}", menu.join(", "))));
        }
        ControlKind::Integer if value < info.min || value > info.max => {
            return Err(mismatch(
                asked,
                format!("takes {}..={} (step {})", info.min, info.max, info.step),
            ));
        }
        ControlKind::Boolean if !(0..=1).contains(&value) => {
            return Err(mismatch(asked, "takes 0 or 1".into()));
        }
        ControlKind::Other => {
            return Err(mismatch(
                asked,
                "has a control of a kind that cannot be set this way".into(),
            ))
        }
        _ => {}
    }
    if let Err(e) = dev.set_control(info.id, value) {
        return Err(mismatch(asked, format!("refused it: {e}")));
    }
    let now = dev
        .control(info.id)
        .map_err(|e| mismatch(asked.clone(), format!("could not read it back: {e}")))?;
    if now != value {
        let hint = if info.id == cid::EXPOSURE_ABSOLUTE {
            format!(" ({:.1} ms)", now as f64 / 10.0)
        } else {
            String::new()
        };
        return Err(mismatch(asked, format!("gives {} = {now}{hint}", info.name)));
    }
    Ok((info.name.clone(), now))
}

#[cfg(test)]
mod tests;
