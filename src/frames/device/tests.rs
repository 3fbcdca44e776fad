//! [`configure`] against a stand-in UVC camera. The stand-in behaves as the
//! Linux UVC driver does (torvalds/linux drivers/media/usb/uvc/):
//! - `uvc_v4l2_try_format`: an unsupported pixel format falls back to the
//!   default format; the frame size chosen is the supported one nearest the
//!   request by `w·h + rw·rh − 2·min(w,rw)·min(h,rh)`; no error.
//! - `uvc_v4l2_set_streamparm` (`uvc_try_frame_interval`): the supported
//!   frame interval nearest the one asked.
//! - `uvc_ctrl_set`: an integer is rounded to its step and clamped to its
//!   range without an error; a menu value outside the menu is `-ERANGE`; an
//!   unknown id `-EINVAL`; `uvc_ctrl_is_accessible`: a manual control while
//!   its automatic master is on is `-EACCES` (exposure, focus, white balance).
//!
//! The modes and controls are those a Logitech C920 lists (`v4l2-ctl
//! --list-formats-ext --list-ctrls`, abridged).

use super::*;
use crate::checks::Problems;
use crate::frames::request::{AutoOr, ControlsSection};

struct Uvc {
    /// (format, width, height, fps) the camera supports.
    modes: Vec<(FourCc, u32, u32, f64)>,
    controls: Vec<(ControlInfo, i64)>,
    mode: Mode,
}

fn int(id: u32, name: &str, min: i64, max: i64, step: u64, default: i64) -> (ControlInfo, i64) {
    let kind = if (min, max) == (0, 1) {
        ControlKind::Boolean
    } else {
        ControlKind::Integer
    };
    (
        ControlInfo {
            id,
            name: name.into(),
            kind,
            min,
            max,
            step,
            default,
            read_only: false,
        },
        default,
    )
}

fn menu(id: u32, name: &str, items: &[(i64, &str)], default: i64) -> (ControlInfo, i64) {
    let items: Vec<(i64, String)> = items.iter().map(|(i, n)| (*i, n.to_string())).collect();
    let (min, max) = (items[0].0, items[items.len() - 1].0);
    (
        ControlInfo {
            id,
            name: name.into(),
            kind: ControlKind::Menu(items),
            min,
            max,
            step: 1,
            default,
            read_only: false,
        },
        default,
    )
}

impl Uvc {
    fn c920() -> Self {
        let (mjpg, yuyv) = (FourCc(*b"MJPG"), FourCc(*b"YUYV"));
        Uvc {
            modes: vec![
                (yuyv, 640, 480, 30.0),
                (yuyv, 1280, 720, 10.0),
                (yuyv, 1920, 1080, 5.0),
                (mjpg, 640, 480, 30.0),
                (mjpg, 1280, 720, 30.0),
                (mjpg, 1280, 720, 15.0),
                (mjpg, 1920, 1080, 30.0),
            ],
            controls: vec![
                int(cid::GAIN, "gain", 0, 255, 1, 0),
                menu(
                    0x0098_0918,
                    "power_line_frequency",
                    &[(0, "Disabled"), (1, "50 Hz"), (2, "60 Hz")],
                    2,
                ),
                int(cid::AUTO_WHITE_BALANCE, "white_balance_automatic", 0, 1, 1, 1),
                int(
                    cid::WHITE_BALANCE_TEMPERATURE,
                    "white_balance_temperature",
                    2000,
                    6500,
                    1,
                    4000,
                ),
                menu(
                    cid::EXPOSURE_AUTO,
                    "auto_exposure",
                    &[(1, "Manual Mode"), (3, "Aperture Priority Mode")],
                    3,
                ),
                int(cid::EXPOSURE_ABSOLUTE, "exposure_time_absolute", 3, 2047, 1, 250),
                int(cid::FOCUS_AUTO, "focus_automatic_continuous", 0, 1, 1, 1),
                int(cid::FOCUS_ABSOLUTE, "focus_absolute", 0, 250, 5, 0),
            ],
            mode: Mode {
                width: 640,
                height: 480,
                fps: 30.0,
                format: yuyv,
            },
        }
    }

    fn value(&self, id: u32) -> Option<i64> {
        self.controls.iter().find(|(c, _)| c.id == id).map(|(_, v)| *v)
    }
}

impl CameraDevice for Uvc {
    fn set_mode(&mut self, want: &ModeRequest) -> Result<(), DeviceError> {
        // OpenCV asks for a format only when the config names one; the
        // driver falls back to its default for one it lacks.
        let format = match want.format {
            Some(f) if self.modes.iter().any(|m| m.0 == f) => f,
            Some(_) => self.modes[0].0,
            None => self.mode.format,
        };
        let (rw, rh) = want.size.unwrap_or((self.mode.width, self.mode.height));
        let distance = |w: u32, h: u32| {
            let (w, h, rw, rh) = (w as i64, h as i64, rw as i64, rh as i64);
            w * h + rw * rh - 2 * w.min(rw) * h.min(rh)
        };
        let sizes = self.modes.iter().filter(|m| m.0 == format);
        let &(_, w, h, _) = sizes.min_by_key(|m| distance(m.1, m.2)).expect("the format has sizes");
        let want_fps = want.fps.unwrap_or(self.mode.fps);
        let rates = self.modes.iter().filter(|m| (m.0, m.1, m.2) == (format, w, h));
        // uvc_try_frame_interval: the nearest frame interval, not rate.
        let gap = |fps: f64| (1.0 / fps - 1.0 / want_fps).abs();
        let fps = rates.map(|m| m.3).min_by(|a, b| gap(*a).total_cmp(&gap(*b))).unwrap();
        self.mode = Mode {
            width: w,
            height: h,
            fps,
            format,
        };
        Ok(())
    }

    fn mode(&mut self) -> Result<Mode, DeviceError> {
        Ok(self.mode)
    }

    fn controls(&mut self) -> Result<Vec<ControlInfo>, DeviceError> {
        Ok(self.controls.iter().map(|(c, _)| c.clone()).collect())
    }

    fn set_control(&mut self, id: u32, value: i64) -> Result<(), DeviceError> {
        let masters = [
            (cid::EXPOSURE_ABSOLUTE, cid::EXPOSURE_AUTO, 1),
            (cid::FOCUS_ABSOLUTE, cid::FOCUS_AUTO, 0),
            (cid::WHITE_BALANCE_TEMPERATURE, cid::AUTO_WHITE_BALANCE, 0),
        ];
        for (slave, master, manual) in masters {
            if id == slave && self.value(master) != Some(manual) {
                return Err(DeviceError("Permission denied (os error 13)".into()));
            }
        }
        let Some((info, v)) = self.controls.iter_mut().find(|(c, _)| c.id == id) else {
            return Err(DeviceError("Invalid argument (os error 22)".into()));
        };
        *v = match &info.kind {
            ControlKind::Menu(items) if value < info.min || value > info.max => {
                return Err(DeviceError("Numerical result out of range (os error 34)".into()));
            }
            ControlKind::Menu(items) if !items.iter().any(|(i, _)| *i == value) => {
                return Err(DeviceError("Invalid argument (os error 22)".into()));
            }
            ControlKind::Menu(_) => value,
            _ => {
                let step = info.step.max(1) as i64;
                let rounded = info.min + ((value - info.min) as f64 / step as f64).round() as i64 * step;
                rounded.clamp(info.min, info.max)
            }
        };
        Ok(())
    }

    fn control(&mut self, id: u32) -> Result<i64, DeviceError> {
        self.value(id)
            .ok_or_else(|| DeviceError("Invalid argument (os error 22)".into()))
    }
}

fn request(toml: &str) -> Vec<ControlRequest> {
    let section: ControlsSection = toml::from_str(toml).unwrap();
    let mut p = Problems::new();
    let out = section.validate(&mut p);
    assert!(p.is_empty(), "{:?}", p.into_vec());
    out
}

fn mode(w: u32, h: u32, fps: f64, format: &str) -> ModeRequest {
    ModeRequest {
        size: Some((w, h)),
        fps: Some(fps),
        format: Some(FourCc::parse(format).unwrap()),
    }
}

fn refusal(cam: &mut Uvc, m: ModeRequest, controls: &str) -> Vec<String> {
    configure(cam, "camera", &m, &request(controls))
        .unwrap_err()
        .iter()
        .map(|m| m.to_string())
        .collect()
}

#[test]
fn the_reference_mode_and_fixed_exposure_focus_and_white_balance_are_applied_and_read_back() {
    let mut cam = Uvc::c920();
    let applied = configure(
        &mut cam,
        "camera",
        &mode(1280, 720, 30.0, "MJPG"),
        &request("exposure = 8.0\nfocus = 30\nwhite_balance = 4600\npower_line_frequency = 1"),
    )
    .unwrap();
    assert_eq!(
        (applied.mode.width, applied.mode.height, applied.mode.fps),
        (1280, 720, 30.0)
    );
    let set: Vec<(&str, i64)> = applied.controls.iter().map(|(n, v)| (n.as_str(), *v)).collect();
    assert_eq!(
        set,
        [
            ("auto_exposure", 1),
            ("exposure_time_absolute", 80),
            ("focus_automatic_continuous", 0),
            ("focus_absolute", 30),
            ("white_balance_automatic", 0),
            ("white_balance_temperature", 4600),
            ("power_line_frequency", 1),
        ]
    );
    let auto = configure(
        &mut cam,
        "camera",
        &ModeRequest::default(),
        &request("exposure = \"auto\""),
    )
    .unwrap();
    assert_eq!(
        auto.controls,
        [("auto_exposure".to_string(), 3)],
        "aperture priority: the C920 has no full auto"
    );
    let _ = AutoOr::Auto;
}

#[test]
fn a_mode_the_camera_lacks_is_refused_with_what_it_gives_instead() {
    let mut cam = Uvc::c920();
    // YUYV at 720p: the C920's USB 2 bandwidth allows 10 fps.
    let e = refusal(&mut cam, mode(1280, 720, 30.0, "YUYV"), "");
    assert_eq!(
        e,
        ["camera.fps: asked 30 fps, the camera gives 10.000 fps at 1280x720 YUYV"]
    );
    let e = refusal(&mut cam, mode(1024, 768, 30.0, "MJPG"), "");
    assert_eq!(
        e,
        ["camera.width, camera.height: asked 1024x768, the camera gives 1280x720"]
    );
    let e = refusal(&mut cam, mode(1280, 720, 30.0, "H264"), "");
    assert!(
        e.contains(&"camera.format: asked H264, the camera gives YUYV".to_string()),
        "{e:?}"
    );
    // 21 fps: the nearest interval, 1/30 s (the nearest rate would be 15).
    let e = refusal(&mut cam, mode(1280, 720, 21.0, "MJPG"), "");
    assert_eq!(
        e,
        ["camera.fps: asked 21 fps, the camera gives 30.000 fps at 1280x720 MJPG"]
    );
}

#[test]
fn a_control_the_camera_changes_or_refuses_is_refused_with_both_values() {
    let mut cam = Uvc::c920();
    let m = mode(1280, 720, 30.0, "MJPG");
    // focus_absolute has step 5: the driver rounds 33 to 35.
    let e = refusal(&mut cam, m, "focus = 33");
    assert_eq!(
        e,
        ["camera.controls.focus = 33: asked focus_absolute = 33, the camera gives focus_absolute = 35"]
    );
    let e = refusal(&mut cam, m, "exposure = 500.0");
    assert_eq!(
        e,
        ["camera.controls.exposure = 500 ms: asked exposure_time_absolute = 5000, the camera takes 3..=2047 (step 1)"]
    );
    let e = refusal(&mut cam, m, "power_line_frequency = 5");
    assert_eq!(
        e,
        ["camera.controls.power_line_frequency = 5: asked power_line_frequency = 5, the camera offers 0 (Disabled), 1 (50 Hz), 2 (60 Hz)"]
    );
    // Setting the manual value alone, with automatic exposure still on (a
    // fresh camera: the refusal above already switched this one to manual).
    let e = refusal(&mut Uvc::c920(), m, "exposure_time_absolute = 100");
    assert_eq!(e.len(), 1);
    assert!(e[0].contains("refused it: Permission denied (os error 13)"), "{e:?}");
    let e = refusal(&mut cam, m, "zoom_absolute = 100");
    assert!(e[0].starts_with("camera.controls.zoom_absolute = 100: asked control zoom_absolute, the camera has no such control (it has: gain, power_line_frequency"), "{e:?}");
}

#[test]
fn every_difference_is_listed_at_once() {
    let mut cam = Uvc::c920();
    let e = refusal(&mut cam, mode(1920, 1080, 60.0, "MJPG"), "focus = 33\ngain = 300");
    assert_eq!(e.len(), 3, "{e:?}");
}
