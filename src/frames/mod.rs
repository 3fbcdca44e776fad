//! Frames: the edge where pixels enter. Cameras, streams and video files are
//! read through OpenCV `VideoCapture`; image folders are read in name order.
//! A live camera is first set to what `[camera]` asks ([`device`],
//! [`v4l2`]) and then read by a capture thread that keeps only the newest
//! frame ([`latest`]).
//!
//! Every frame carries its capture time. For recorded footage that is the
//! frame index divided by the frame rate (virtual time); for live sources it
//! is the capture instant ([`live`]: the driver's timestamp where there is
//! one) since the source was opened. Frames that fail to decode are skipped
//! and counted, never fatal on their own. Rendered footage leaves the same
//! way it comes in, as MJPG AVI ([`avi`]).

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use opencv::core::Mat;
use opencv::imgproc;
use opencv::prelude::*;
use opencv::videoio::{self, VideoCapture};

mod average;
pub mod avi;
pub mod device;
pub mod jpeg;
mod latest;
mod live;
mod mjpg;
mod pace;
mod read;
pub mod request;
pub mod restart;
mod source;
pub mod v4l2;
mod video;

pub use pace::{Pace, Pacer};
pub use source::{resolve, CameraSection, CameraSettings, CameraSource, SourceValue};

/// A decoded frame.
#[derive(Debug)]
pub struct Frame {
    /// Index in the source, counting skipped frames too.
    pub index: u64,
    /// Capture time since the start of the source.
    pub t: Duration,
    /// The frame as decoded (usually BGR); empty when the source was set
    /// to grayscale only ([`FrameSource::set_gray_only`]) and could decode
    /// without it.
    pub image: Mat,
    /// 8-bit grayscale copy for detection.
    pub gray: Mat,
    /// The JPEG image `gray` was decoded from, when it was decoded only in
    /// some rows ([`FrameSource::next_frame_rows`]; `image` is then empty):
    /// what needs the whole frame decodes it from this ([`jpeg`]).
    pub jpeg: Option<Mat>,
}

/// What a bounded wait for a frame gave ([`FrameSource::poll_frame`]).
#[derive(Debug)]
pub enum Polled {
    /// A frame.
    Frame(Frame),
    /// None yet: a live source delivered nothing within the wait.
    Waiting,
    /// Recorded input ended.
    Ended,
}

/// Frame source errors.
#[derive(Debug, thiserror::Error)]
pub enum FrameError {
    /// The source could not be opened.
    #[error("cannot open {source_desc}: {reason}")]
    Open {
        /// Which source.
        source_desc: String,
        /// Why.
        reason: String,
    },
    /// Too many consecutive frames failed; the source is considered gone.
    #[error("{source_desc}: {count} consecutive frames could not be read; source lost")]
    Lost {
        /// Which source.
        source_desc: String,
        /// How many.
        count: u32,
    },
    /// A stream ended and could not be reopened.
    #[error("{source_desc}: the stream ended and could not be reopened ({attempts} attempts): {reason}")]
    Gone {
        /// Which source.
        source_desc: String,
        /// Reopening attempts made.
        attempts: u32,
        /// Why the last one failed.
        reason: String,
    },
    /// A frame of an image folder vanished while the session ran (the
    /// folder was removed or its disk unmounted): the source is gone.
    #[error("{source_desc}: {} disappeared while reading; source lost", path.display())]
    Vanished {
        /// Which source.
        source_desc: String,
        /// The missing file.
        path: PathBuf,
    },
    /// A producer (the virtual camera) could not make a frame.
    #[error("{source_desc}: {reason}")]
    Produce {
        /// Which source.
        source_desc: String,
        /// Why.
        reason: String,
    },
    /// A camera does not give what the config asks (mode or controls).
    #[error("{source_desc} does not give what the config asks: {}", .mismatches.iter().map(|m| m.to_string()).collect::<Vec<_>>().join("; "))]
    Refused {
        /// Which camera.
        source_desc: String,
        /// Every difference.
        mismatches: Vec<device::Mismatch>,
    },
    /// OpenCV failed.
    #[error("OpenCV: {0}")]
    OpenCv(#[from] opencv::Error),
}

impl FrameError {
    /// Whether the error is the lab's input (a source that cannot be opened,
    /// a camera that does not give what the config asks), not a failure.
    pub fn is_bad_input(&self) -> bool {
        matches!(self, FrameError::Open { .. } | FrameError::Refused { .. })
    }
}

/// How many consecutive unreadable frames mean the source is gone.
const MAX_CONSECUTIVE_FAILURES: u32 = 25;

enum Backend {
    /// A video file, read in line.
    Capture(video::Video),
    /// A video file decoded ahead on its own thread.
    Ahead(video::Ahead),
    Latest(latest::Latest),
    Images {
        files: Vec<PathBuf>,
        next: usize,
    },
    Producer(Box<dyn Producer>),
}

/// A live source that makes its own frames (the virtual rig's camera): it
/// blocks until its next frame is due, like a camera, and stamps it.
pub trait Producer: Send {
    /// Frame size.
    fn size(&self) -> (u32, u32);
    /// Frames per second.
    fn fps(&self) -> f64;
    /// When its clock started: capture times count from here.
    fn epoch(&self) -> Instant;
    /// The next frame: its index (a live source that fell behind skips
    /// indices, as a camera loses the exposures nobody read), its capture
    /// time since the epoch, and the image; `None` when the source has ended.
    fn next(&mut self) -> Result<Option<(u64, Duration, Mat)>, FrameError>;
}

/// A source of frames.
pub struct FrameSource {
    desc: String,
    backend: Backend,
    fps: f64,
    started: Instant,
    index: u64,
    skipped: u64,
    skipped_indices: Vec<u64>,
    size: Option<(u32, u32)>,
    applied: Option<device::Applied>,
    gray_only: bool,
    /// How long decoding the last frame took, where this source decodes.
    last_decode: Option<Duration>,
}

/// Image file extensions read from folders.
const IMAGE_EXTS: &[&str] = &["png", "jpg", "jpeg", "bmp", "tif", "tiff", "pgm", "ppm", "webp"];

/// Whether a path names an image file (by extension) rather than a video.
pub fn is_image_path(p: &Path) -> bool {
    p.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| IMAGE_EXTS.contains(&e.to_ascii_lowercase().as_str()))
}

impl FrameSource {
    /// Open the source of `[camera]`: a camera is set to the mode and
    /// controls asked and refused when it does not give them; a camera or
    /// stream is read by a capture thread that keeps only the newest frame.
    /// Recorded sources open as [`FrameSource::open`] opens them.
    pub fn open_camera(settings: &CameraSettings) -> Result<Self, FrameError> {
        if !matches!(
            settings.source,
            CameraSource::Device(_) | CameraSource::V4l2(_) | CameraSource::Url(_)
        ) {
            return Self::open(&settings.source, settings.fps);
        }
        let desc = settings.source.to_string();
        let opened = live::open(settings, &desc)?;
        let applied = opened.applied.clone();
        // The clock starts before the first frame can be stamped.
        let started = Instant::now();
        Ok(Self {
            backend: Backend::Latest(latest::Latest::start(&desc, opened.grab)?),
            desc,
            fps: opened.fps,
            started,
            index: 0,
            skipped: 0,
            skipped_indices: Vec::new(),
            size: opened.size,
            applied,
            gray_only: false,
            last_decode: None,
        })
    }

    /// What a camera was set to (mode and controls, read back), when it is one.
    pub fn applied(&self) -> Option<&device::Applied> {
        self.applied.as_ref()
    }

    /// Frames a live source delivered that a newer one replaced before they
    /// were read.
    pub fn stale(&self) -> u64 {
        match &self.backend {
            Backend::Latest(l) => l.stale(),
            _ => 0,
        }
    }

    /// Open a source; `fps` is used for image folders and when a video does not state its rate.
    pub fn open(source: &CameraSource, fps: Option<f64>) -> Result<Self, FrameError> {
        let desc = source.to_string();
        let open_err = |reason: String| FrameError::Open {
            source_desc: desc.clone(),
            reason,
        };
        let (backend, fps) = match source {
            CameraSource::Images(dir) => {
                let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
                    .map_err(|e| open_err(e.to_string()))?
                    .filter_map(|e| e.ok().map(|e| e.path()))
                    .filter(|p| is_image_path(p))
                    .collect();
                files.sort();
                if files.is_empty() {
                    return Err(open_err("no image files in the folder".into()));
                }
                (Backend::Images { files, next: 0 }, fps.unwrap_or(30.0))
            }
            other => {
                let (cap, path) = match other {
                    CameraSource::Device(_) | CameraSource::V4l2(_) | CameraSource::Url(_) => {
                        return Self::open_camera(&CameraSettings::of(other.clone()))
                    }
                    CameraSource::Video(p) => {
                        if !p.is_file() {
                            return Err(open_err("no such file".into()));
                        }
                        (VideoCapture::from_file(p.as_os_str(), videoio::CAP_ANY)?, p)
                    }
                    CameraSource::Virtual(_) => {
                        return Err(open_err("a virtual camera is opened by the virtual rig".into()))
                    }
                    CameraSource::Images(_) => unreachable!(),
                };
                if !cap.is_opened()? {
                    return Err(open_err("OpenCV could not open it (not a video it can decode)".into()));
                }
                let stated = cap.get(videoio::CAP_PROP_FPS)?;
                let fps = if stated.is_finite() && stated > 0.0 {
                    stated
                } else {
                    fps.unwrap_or(30.0)
                };
                (Backend::Capture(video::Video::new(cap, path)), fps)
            }
        };
        let mut src = Self {
            desc,
            backend,
            fps,
            started: Instant::now(),
            index: 0,
            skipped: 0,
            skipped_indices: Vec::new(),
            size: None,
            applied: None,
            gray_only: false,
            last_decode: None,
        };
        if let Backend::Capture(video) = &src.backend {
            let cap = video.capture();
            let w = cap.get(videoio::CAP_PROP_FRAME_WIDTH)?;
            let h = cap.get(videoio::CAP_PROP_FRAME_HEIGHT)?;
            if w > 0.0 && h > 0.0 {
                src.size = Some((w as u32, h as u32));
            }
        }
        Ok(src)
    }

    /// A live source over a [`Producer`], on the producer's clock.
    pub fn from_producer(desc: String, producer: Box<dyn Producer>) -> Self {
        Self {
            desc,
            fps: producer.fps(),
            size: Some(producer.size()),
            started: producer.epoch(),
            backend: Backend::Producer(producer),
            index: 0,
            skipped: 0,
            skipped_indices: Vec::new(),
            applied: None,
            gray_only: false,
            last_decode: None,
        }
    }

    /// Decode a video file up to `depth` frames ahead on a thread of its
    /// own, overlapping decoding with the caller's work on the frames
    /// before (same frames, same order); for footage processed as fast as
    /// it can be, not at real time. Call before the first frame, after
    /// [`FrameSource::set_gray_only`]; other sources are unchanged.
    pub fn decode_ahead(&mut self, depth: usize) -> Result<(), FrameError> {
        let placeholder = Backend::Images {
            files: Vec::new(),
            next: 0,
        };
        match std::mem::replace(&mut self.backend, placeholder) {
            Backend::Capture(video) => {
                let ahead = video::Ahead::start(video, self.gray_only, depth).map_err(|e| FrameError::Open {
                    source_desc: self.desc.clone(),
                    reason: format!("cannot start the decode thread: {e}"),
                })?;
                self.backend = Backend::Ahead(ahead);
            }
            other => self.backend = other,
        }
        Ok(())
    }

    /// How long decoding the last frame took, for a source decoded here
    /// (video files, image folders; `None` for a live camera, decoded on its
    /// capture thread). Decoded ahead, it is the decode thread's time.
    pub fn last_decode(&self) -> Option<Duration> {
        self.last_decode
    }

    /// Hand out frames in grayscale only, their `image` empty where that
    /// saves work (an MJPG video then decodes its luma plane alone): what
    /// the vision stage needs when nothing records or shows the colour image.
    pub fn set_gray_only(&mut self, on: bool) {
        self.gray_only = on;
    }

    /// When the source's clock started: live frames are stamped with the
    /// time since then, and at real time recorded frames fall due from it.
    pub fn epoch(&self) -> Instant {
        self.started
    }

    /// Start a recorded source's clock now, so that at real time its first
    /// frame is due now (not when it was opened: building what reads it
    /// takes time). A live source keeps its clock, which stamps its frames.
    pub fn start_clock(&mut self) {
        if !self.is_live() {
            self.started = Instant::now();
        }
    }

    /// Open a video file by path.
    pub fn open_video(path: &Path) -> Result<Self, FrameError> {
        Self::open(&CameraSource::Video(path.to_path_buf()), None)
    }

    /// Human description of the source.
    pub fn describe(&self) -> &str {
        &self.desc
    }

    /// Frames per second.
    pub fn fps(&self) -> f64 {
        self.fps
    }

    /// Frame size as reported by the source before reading, if known.
    pub fn size(&self) -> Option<(u32, u32)> {
        self.size
    }

    /// Number of frames skipped because they could not be decoded.
    pub fn skipped(&self) -> u64 {
        self.skipped
    }

    /// Indices of the skipped frames.
    pub fn skipped_indices(&self) -> &[u64] {
        &self.skipped_indices
    }

    /// How many frames recorded footage holds, as its container says
    /// (`None` for a live source or one that does not say).
    pub fn frame_count(&self) -> Option<u64> {
        match &self.backend {
            Backend::Capture(video) => video.frame_count(),
            Backend::Ahead(ahead) => ahead.frame_count(),
            Backend::Images { files, .. } => Some(files.len() as u64),
            Backend::Latest(_) | Backend::Producer(_) => None,
        }
    }

    /// Whether the source is live (camera, stream) rather than recorded.
    pub fn is_live(&self) -> bool {
        matches!(self.backend, Backend::Latest(_) | Backend::Producer(_))
    }
}

/// Convert a decoded image to 8-bit grayscale.
pub fn to_gray(image: &Mat) -> Result<Mat, opencv::Error> {
    match image.channels() {
        1 => image.try_clone(),
        3 => {
            let mut g = Mat::default();
            imgproc::cvt_color_def(image, &mut g, imgproc::COLOR_BGR2GRAY)?;
            Ok(g)
        }
        4 => {
            let mut g = Mat::default();
            imgproc::cvt_color_def(image, &mut g, imgproc::COLOR_BGRA2GRAY)?;
            Ok(g)
        }
        n => Err(opencv::Error::new(
            opencv::core::StsBadArg,
            format!("unsupported channel count {n}"),
        )),
    }
}
