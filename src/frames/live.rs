//! Opening live sources: a V4L2 camera set to the mode and controls the
//! config asks (and refused when it does not give them), or a network
//! stream, each read by a capture thread that keeps only the newest frame
//! ([`super::latest`]).
//!
//! Capture times: a V4L2 camera's frames carry the driver's buffer
//! timestamp (CLOCK_MONOTONIC, which `Instant` also reads; UVC stamps the
//! start of the frame's transfer); a stream's frames carry the instant
//! OpenCV returned them, as FFmpeg has no capture clock for an MJPEG stream.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use opencv::core::{Mat, Vector};
use opencv::prelude::*;
use opencv::videoio::{self, VideoCapture};

use super::device::{configure, Applied, CameraDevice, ControlInfo, DeviceError, Mode, ModeRequest};
use super::latest::{Grab, Grabbed};
use super::request::FourCc;
use super::v4l2::V4l2Device;
use super::{CameraSettings, CameraSource, FrameError};

/// A V4L2 camera opened through OpenCV (streaming, mode) with a second
/// handle for its controls.
struct OpenCvV4l2<'a> {
    cap: &'a mut VideoCapture,
    controls: Result<V4l2Device, DeviceError>,
}

impl OpenCvV4l2<'_> {
    fn ctl(&self) -> Result<&V4l2Device, DeviceError> {
        self.controls
            .as_ref()
            .map_err(|e| DeviceError(format!("cannot open the device for its controls: {e}")))
    }
}

fn cv(e: opencv::Error) -> DeviceError {
    DeviceError(e.message)
}

impl CameraDevice for OpenCvV4l2<'_> {
    fn set_mode(&mut self, want: &ModeRequest) -> Result<(), DeviceError> {
        // OpenCV's V4L2 backend applies each property at once (VIDIOC_S_FMT
        // on the height, S_PARM on the rate): format first, then size, then rate.
        if let Some(f) = want.format {
            self.cap.set(videoio::CAP_PROP_FOURCC, f.code() as f64).map_err(cv)?;
        }
        if let Some((w, h)) = want.size {
            self.cap.set(videoio::CAP_PROP_FRAME_WIDTH, w as f64).map_err(cv)?;
            self.cap.set(videoio::CAP_PROP_FRAME_HEIGHT, h as f64).map_err(cv)?;
        }
        if let Some(fps) = want.fps {
            self.cap.set(videoio::CAP_PROP_FPS, fps).map_err(cv)?;
        }
        Ok(())
    }

    fn mode(&mut self) -> Result<Mode, DeviceError> {
        let get = |p| self.cap.get(p).map_err(cv);
        Ok(Mode {
            width: get(videoio::CAP_PROP_FRAME_WIDTH)? as u32,
            height: get(videoio::CAP_PROP_FRAME_HEIGHT)? as u32,
            fps: get(videoio::CAP_PROP_FPS)?,
            format: FourCc::from_code(get(videoio::CAP_PROP_FOURCC)? as u32),
        })
    }

    fn controls(&mut self) -> Result<Vec<ControlInfo>, DeviceError> {
        self.ctl()?.controls()
    }

    fn set_control(&mut self, id: u32, value: i64) -> Result<(), DeviceError> {
        self.ctl()?.set(id, value)
    }

    fn control(&mut self, id: u32) -> Result<i64, DeviceError> {
        self.ctl()?.get(id)
    }
}

/// A V4L2 camera read through OpenCV, stamped with the driver's timestamps.
struct V4l2Grab {
    cap: VideoCapture,
}

/// CLOCK_MONOTONIC now, milliseconds.
fn monotonic_ms() -> f64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes the timespec it is given.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as f64 * 1e3 + ts.tv_nsec as f64 / 1e6
}

/// The instant a frame stamped `stamp_ms` (CLOCK_MONOTONIC) was captured,
/// read at `now`/`now_ms`; `now` when the stamp is missing or implausible
/// (zero, in the future, or more than 2 s old).
fn captured_at(stamp_ms: f64, now: Instant, now_ms: f64) -> Instant {
    let age = now_ms - stamp_ms;
    if stamp_ms > 0.0 && (0.0..2000.0).contains(&age) {
        now - Duration::from_secs_f64(age / 1e3)
    } else {
        now
    }
}

impl Grab for V4l2Grab {
    fn grab(&mut self) -> Result<Grabbed, FrameError> {
        let mut image = Mat::default();
        if !self.cap.read(&mut image).unwrap_or(false) || image.empty() {
            return Ok(Grabbed::Unreadable);
        }
        let (now, now_ms) = (Instant::now(), monotonic_ms());
        let stamp = self.cap.get(videoio::CAP_PROP_POS_MSEC).unwrap_or(0.0);
        Ok(Grabbed::Frame(image, captured_at(stamp, now, now_ms)))
    }
}

/// How long a stream may take to open, and to deliver a frame.
const STREAM_OPEN_TIMEOUT: Duration = Duration::from_secs(5);
const STREAM_READ_TIMEOUT: Duration = Duration::from_secs(5);
/// A stream that stops is reopened this many times, this far apart, before it counts as gone.
const STREAM_REOPENS: u32 = 3;
const STREAM_REOPEN_WAIT: Duration = Duration::from_millis(300);

/// Open a network stream with FFmpeg (explicitly: other backends retry
/// a refused URL noisily) and its timeouts.
fn open_stream(url: &str) -> Result<VideoCapture, String> {
    let params = Vector::from_slice(&[
        videoio::CAP_PROP_OPEN_TIMEOUT_MSEC,
        STREAM_OPEN_TIMEOUT.as_millis() as i32,
        videoio::CAP_PROP_READ_TIMEOUT_MSEC,
        STREAM_READ_TIMEOUT.as_millis() as i32,
    ]);
    let cap = VideoCapture::from_file_with_params(url, videoio::CAP_FFMPEG, &params).map_err(|e| e.message)?;
    if cap.is_opened().unwrap_or(false) {
        Ok(cap)
    } else {
        Err("FFmpeg could not open it (no server there, or not a video stream)".into())
    }
}

/// A network stream; reopened when it ends (FFmpeg gives up on a stream
/// for good after a read fails), gone when it cannot be.
struct StreamGrab {
    url: String,
    desc: String,
    cap: Option<VideoCapture>,
}

impl Grab for StreamGrab {
    fn grab(&mut self) -> Result<Grabbed, FrameError> {
        let mut attempts = 0;
        let mut reason = String::new();
        loop {
            if let Some(cap) = &mut self.cap {
                let mut image = Mat::default();
                if cap.read(&mut image).unwrap_or(false) && !image.empty() {
                    return Ok(Grabbed::Frame(image, Instant::now()));
                }
                tracing::warn!(source = %self.desc, "stream ended; reopening");
                self.cap = None;
                if attempts > 0 {
                    reason = "it opened again but gave no frame".into();
                }
            }
            if attempts == STREAM_REOPENS {
                return Err(FrameError::Gone {
                    source_desc: self.desc.clone(),
                    attempts,
                    reason,
                });
            }
            attempts += 1;
            std::thread::sleep(STREAM_REOPEN_WAIT);
            match open_stream(&self.url) {
                Ok(cap) => self.cap = Some(cap),
                Err(e) => {
                    tracing::warn!(source = %self.desc, attempt = attempts, reason = %e, "stream did not reopen");
                    reason = e;
                }
            }
        }
    }
}

/// The device node of a camera source.
fn node_of(source: &CameraSource) -> Option<PathBuf> {
    match source {
        CameraSource::Device(i) => Some(PathBuf::from(format!("/dev/video{i}"))),
        CameraSource::V4l2(p) => Some(p.clone()),
        _ => None,
    }
}

/// A live source opened: the thread's reader, the mode it delivers and
/// (for a camera) what it was set to.
pub(super) struct Opened {
    pub grab: Box<dyn Grab>,
    pub fps: f64,
    pub size: Option<(u32, u32)>,
    pub applied: Option<Applied>,
}

/// Open a camera or stream as `settings` asks.
pub(super) fn open(settings: &CameraSettings, desc: &str) -> Result<Opened, FrameError> {
    let open_err = |reason: String| FrameError::Open {
        source_desc: desc.to_string(),
        reason,
    };
    if let CameraSource::Url(url) = &settings.source {
        let cap = open_stream(url).map_err(open_err)?;
        let w = cap.get(videoio::CAP_PROP_FRAME_WIDTH).unwrap_or(0.0) as u32;
        let h = cap.get(videoio::CAP_PROP_FRAME_HEIGHT).unwrap_or(0.0) as u32;
        // A stream's size is the sender's choice: one that is not the size
        // asked is refused here, before any frame reaches the session.
        if let Some((aw, ah)) = settings.size.filter(|s| *s != (w, h)) {
            return Err(FrameError::Refused {
                source_desc: desc.to_string(),
                mismatches: vec![super::device::Mismatch {
                    field: format!("{0}.width, {0}.height", settings.table),
                    asked: format!("{aw}x{ah}"),
                    got: format!("gives {w}x{h}"),
                }],
            });
        }
        // FFmpeg reports 25 fps for any MJPEG stream: the config's rate is the truth.
        return Ok(Opened {
            grab: Box::new(StreamGrab {
                url: url.clone(),
                desc: desc.to_string(),
                cap: Some(cap),
            }),
            fps: settings.fps.unwrap_or(30.0),
            size: (w > 0 && h > 0).then_some((w, h)),
            applied: None,
        });
    }
    let node = node_of(&settings.source).expect("only cameras and streams are live");
    let mut cap = match &settings.source {
        CameraSource::Device(i) => VideoCapture::new(*i, videoio::CAP_V4L2),
        _ => VideoCapture::from_file(node.as_os_str().to_str().unwrap_or_default(), videoio::CAP_V4L2),
    }
    .map_err(|e| open_err(e.message))?;
    if !cap.is_opened().unwrap_or(false) {
        return Err(open_err(
            "OpenCV's V4L2 backend could not open it (no such device, or in use)".into(),
        ));
    }
    let applied = {
        let mut dev = OpenCvV4l2 {
            cap: &mut cap,
            controls: V4l2Device::open(&node),
        };
        configure(&mut dev, &settings.table, &settings.mode(), &settings.controls)
    }
    .map_err(|mismatches| FrameError::Refused {
        source_desc: desc.to_string(),
        mismatches,
    })?;
    let m = applied.mode;
    tracing::info!(
        source = %desc, width = m.width, height = m.height, fps = m.fps, format = %m.format,
        controls = ?applied.controls, "camera set"
    );
    Ok(Opened {
        grab: Box::new(V4l2Grab { cap }),
        fps: m.fps,
        size: Some((m.width, m.height)),
        applied: Some(applied),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn driver_timestamps_place_the_capture_in_the_past_and_bad_ones_are_ignored() {
        let now = Instant::now();
        assert_eq!(
            captured_at(10_000.0 - 12.5, now, 10_000.0),
            now - Duration::from_micros(12_500)
        );
        assert_eq!(
            captured_at(0.0, now, 10_000.0),
            now,
            "OpenCV's 0 before the first frame"
        );
        assert_eq!(captured_at(10_050.0, now, 10_000.0), now, "in the future");
        assert_eq!(
            captured_at(5_000.0, now, 10_000.0),
            now,
            "five seconds old: not this clock"
        );
    }
}
