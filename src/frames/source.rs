//! Where frames come from: the camera source a lab file names, and the
//! `[camera]` section (source, calibration file, size, rate, and for a V4L2
//! camera its pixel format and controls).
//!
//! A new kind of source adds a [`CameraSource`] variant, its spelling to
//! [`SourceValue::classify`], and its opening to [`super::FrameSource::open`] (or a
//! [`super::Producer`]).

use std::fmt;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::device::ModeRequest;
use super::request::{ControlRequest, ControlsSection, FourCc};
use crate::checks::Problems;

/// Where frames come from.
#[derive(Debug, Clone, PartialEq)]
pub enum CameraSource {
    /// A camera by OpenCV device index.
    Device(i32),
    /// A V4L2 device path such as `/dev/video0`.
    V4l2(PathBuf),
    /// A stream URL (`rtsp://…`, `http://…`).
    Url(String),
    /// A video file.
    Video(PathBuf),
    /// A folder of images, read in name order.
    Images(PathBuf),
    /// The closed-loop virtual rig: frames rendered from the simulated
    /// robots' true poses through this scenario's camera (`virtual:FILE`).
    Virtual(PathBuf),
}

impl fmt::Display for CameraSource {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CameraSource::Device(i) => write!(f, "camera device {i}"),
            CameraSource::V4l2(p) => write!(f, "V4L2 device {}", p.display()),
            CameraSource::Url(u) => write!(f, "stream {u}"),
            CameraSource::Video(p) => write!(f, "video file {}", p.display()),
            CameraSource::Images(p) => write!(f, "image folder {}", p.display()),
            CameraSource::Virtual(p) => write!(f, "virtual camera of {}", p.display()),
        }
    }
}

/// A source as written: a device index or a path/URL string.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SourceValue {
    /// A device index (any integer; negative ones are refused by [`SourceValue::classify`]).
    Index(i64),
    /// A path, URL or `virtual:SCENARIO`.
    Text(String),
    /// Something else (its type), refused by [`SourceValue::classify`] with the other problems.
    Other(&'static str),
}

impl<'de> Deserialize<'de> for SourceValue {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Visitor;
        impl<'de> serde::de::Visitor<'de> for Visitor {
            type Value = SourceValue;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a device index or a path/URL string")
            }
            fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<SourceValue, E> {
                Ok(SourceValue::Index(v))
            }
            fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<SourceValue, E> {
                Ok(SourceValue::Index(i64::try_from(v).unwrap_or(i64::MAX)))
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<SourceValue, E> {
                Ok(SourceValue::Text(v.to_string()))
            }
            fn visit_f64<E: serde::de::Error>(self, _: f64) -> Result<SourceValue, E> {
                Ok(SourceValue::Other("float"))
            }
            fn visit_bool<E: serde::de::Error>(self, _: bool) -> Result<SourceValue, E> {
                Ok(SourceValue::Other("boolean"))
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(self, mut map: A) -> Result<SourceValue, A::Error> {
                while map
                    .next_entry::<serde::de::IgnoredAny, serde::de::IgnoredAny>()?
                    .is_some()
                {}
                Ok(SourceValue::Other("table"))
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(self, mut seq: A) -> Result<SourceValue, A::Error> {
                while seq.next_element::<serde::de::IgnoredAny>()?.is_some() {}
                Ok(SourceValue::Other("array"))
            }
        }
        d.deserialize_any(Visitor)
    }
}

/// `p` resolved against `base` unless it is absolute.
pub fn resolve(base: &Path, p: &str) -> PathBuf {
    let p = Path::new(p);
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        base.join(p)
    }
}

impl SourceValue {
    /// Interpret the value: an integer is a device index; a string is a URL
    /// (`scheme://`), a V4L2 path (`/dev/…`), the virtual rig
    /// (`virtual:SCENARIO`), a folder of images, or a video. Relative paths
    /// resolve against `base`.
    pub fn classify(&self, base: &Path) -> Result<CameraSource, String> {
        match self {
            SourceValue::Index(i) if (0..=i32::MAX as i64).contains(i) => Ok(CameraSource::Device(*i as i32)),
            SourceValue::Index(i) => Err(format!("device index must be 0 or more, got {i}")),
            SourceValue::Other(kind) => Err(format!("expected a device index or a path/URL string, got {kind}")),
            SourceValue::Text(s) if s.trim().is_empty() => Err("must not be empty".into()),
            SourceValue::Text(s) => Ok(if let Some(scenario) = s.strip_prefix("virtual:") {
                CameraSource::Virtual(resolve(base, scenario))
            } else if s.contains("://") {
                CameraSource::Url(s.clone())
            } else if s.starts_with("/dev/") {
                CameraSource::V4l2(PathBuf::from(s))
            } else {
                let p = resolve(base, s);
                if p.is_dir() || s.ends_with('/') {
                    CameraSource::Images(p)
                } else {
                    CameraSource::Video(p)
                }
            }),
        }
    }
}

/// `[camera]` as written, and each `[[cameras]]` entry.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraSection {
    /// The camera's name (`[[cameras]]` only).
    pub name: Option<String>,
    /// Served by a camera node (`[[cameras]]` only).
    pub remote: Option<bool>,
    /// Device index, device path, URL, video, image folder or `virtual:SCENARIO`.
    pub source: SourceValue,
    /// Calibration file, relative to the config's folder.
    pub calibration: Option<String>,
    /// Frame width, pixels.
    pub width: Option<u32>,
    /// Frame height, pixels.
    pub height: Option<u32>,
    /// Frame rate.
    pub fps: Option<f64>,
    /// Pixel format of a V4L2 camera (`MJPG`, `YUYV`, …).
    pub format: Option<String>,
    /// A V4L2 camera's controls.
    pub controls: Option<ControlsSection>,
}

impl CameraSection {
    /// Check every field; the source resolves against `source_base`, the
    /// calibration against `base` (they differ when the source comes from the
    /// command line).
    pub fn validate(&self, source_base: &Path, base: &Path, p: &mut Problems) -> CameraSettings {
        let source = self.source.classify(source_base).unwrap_or_else(|e| {
            p.add("source", e);
            CameraSource::Device(0)
        });
        let size = match (self.width, self.height) {
            (Some(w), Some(h)) => {
                if w == 0 {
                    p.add("width", "must be positive");
                }
                if h == 0 {
                    p.add("height", "must be positive");
                }
                Some((w, h))
            }
            (None, None) => None,
            (Some(_), None) => {
                p.add("height", "give width and height together");
                None
            }
            (None, Some(_)) => {
                p.add("width", "give width and height together");
                None
            }
        };
        if let Some(fps) = self.fps {
            p.in_range("fps", fps, 1.0, 1000.0);
        }
        let camera = matches!(source, CameraSource::Device(_) | CameraSource::V4l2(_));
        let format = self.format.as_deref().and_then(|f| match FourCc::parse(f) {
            Ok(f) => Some(f),
            Err(e) => {
                p.add("format", e);
                None
            }
        });
        if format.is_some() && !camera {
            p.add(
                "format",
                format!(
                    "only a V4L2 camera (a device index or /dev/video…) takes a pixel format; {source} has its own"
                ),
            );
        }
        let controls = match &self.controls {
            Some(c) if !c.is_empty() && !camera => {
                p.add(
                    "controls",
                    format!("only a V4L2 camera (a device index or /dev/video…) has controls; {source} has none"),
                );
                Vec::new()
            }
            Some(c) => p.scoped("controls", |p| c.validate(p)),
            None => Vec::new(),
        };
        CameraSettings {
            source,
            calibration: self.calibration.as_deref().map(|c| resolve(base, c)),
            size,
            fps: self.fps,
            format,
            controls,
            table: "camera".into(),
        }
    }
}

/// `[camera]`, validated.
#[derive(Debug, Clone)]
pub struct CameraSettings {
    /// Frame source.
    pub source: CameraSource,
    /// Calibration file (intrinsics + floor pose), resolved against the config's folder.
    pub calibration: Option<PathBuf>,
    /// Expected frame size, if stated (a camera is asked for it).
    pub size: Option<(u32, u32)>,
    /// Requested or assumed frame rate.
    pub fps: Option<f64>,
    /// The pixel format a camera is asked for.
    pub format: Option<FourCc>,
    /// The controls a camera is set to, in order.
    pub controls: Vec<ControlRequest>,
    /// The config table these come from (`camera`, `cameras[1]`), for messages.
    pub table: String,
}

impl CameraSettings {
    /// Settings for `source` with nothing else asked of it.
    pub fn of(source: CameraSource) -> Self {
        Self {
            source,
            calibration: None,
            size: None,
            fps: None,
            format: None,
            controls: Vec::new(),
            table: "camera".into(),
        }
    }

    /// What is asked of the camera, in words: `1280×720 @ 30 fps MJPG;
    /// controls exposure = 8 ms, gain = 0` (empty when nothing is).
    pub fn asked(&self) -> String {
        let mut controls: Vec<&str> = Vec::new();
        for c in &self.controls {
            let field = c.field.strip_prefix("controls.").unwrap_or(&c.field);
            if !controls.contains(&field) {
                controls.push(field);
            }
        }
        let mut text = self.mode().describe();
        if !controls.is_empty() {
            text.push_str(&format!("; controls {}", controls.join(", ")));
        }
        text
    }

    /// The mode asked of a camera.
    pub fn mode(&self) -> ModeRequest {
        ModeRequest {
            size: self.size,
            fps: self.fps,
            format: self.format,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sources_are_classified_by_spelling() {
        let base = Path::new("/lab");
        let text = |s: &str| SourceValue::Text(s.into()).classify(base);
        assert_eq!(SourceValue::Index(2).classify(base), Ok(CameraSource::Device(2)));
        assert!(SourceValue::Index(-1).classify(base).is_err());
        assert_eq!(text("rtsp://cam/1"), Ok(CameraSource::Url("rtsp://cam/1".into())));
        assert_eq!(text("/dev/video0"), Ok(CameraSource::V4l2("/dev/video0".into())));
        assert_eq!(text("virtual:s.toml"), Ok(CameraSource::Virtual("/lab/s.toml".into())));
        assert_eq!(text("shots/"), Ok(CameraSource::Images("/lab/shots/".into())));
        assert_eq!(text("run.avi"), Ok(CameraSource::Video("/lab/run.avi".into())));
        assert!(text(" ").is_err());
        let err = SourceValue::Other("float").classify(base).unwrap_err();
        assert_eq!(err, "expected a device index or a path/URL string, got float");
    }

    #[test]
    fn width_and_height_come_together() {
        let section = CameraSection {
            name: None,
            remote: None,
            source: SourceValue::Index(0),
            calibration: None,
            width: Some(1280),
            height: None,
            fps: Some(f64::NAN),
            format: Some("MJPEG".into()),
            controls: None,
        };
        let mut p = Problems::new();
        section.validate(Path::new(""), Path::new(""), &mut p);
        let fields: Vec<_> = p.into_vec().into_iter().map(|f| f.field).collect();
        assert_eq!(fields, ["height", "fps", "format"]);
    }
}
