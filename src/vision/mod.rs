//! Vision: frames → detections → floor poses → tracks.
//!
//! [`Vision::step`] is the pure, synchronous core of the stage: one decoded
//! frame in, the robots' tracks out. It owns an AprilTag detector, which is
//! not `Send`, so the runtime runs it on a dedicated thread.

pub mod detect;
pub mod floor_calib;
pub mod fuse;
pub mod localize;
pub mod mosaic;
pub mod roi;
pub mod settings;
pub mod split;
pub mod sweep;
pub mod track;
pub mod warm;

use std::collections::HashMap;
use std::ops::Range;
use std::time::Duration;

use opencv::core::Mat;

use crate::camera::{Calibration, CameraError};

pub use detect::{Detection, TagDetector};
pub use localize::{Localizer, MarkerPose};
pub use settings::{DetectorSection, DetectorSettings, RobotMarker, VisionSettings, LIBRARY_MIN_WHITE_BLACK_DIFF};
pub use track::{Track, TrackEvents, Tracker};

/// Vision errors.
#[derive(Debug, thiserror::Error)]
pub enum VisionError {
    /// Detection failed.
    #[error(transparent)]
    Detect(#[from] detect::DetectError),
    /// The camera model failed.
    #[error(transparent)]
    Camera(#[from] CameraError),
    /// The sweep thread could not be started.
    #[error("cannot start the sweep thread")]
    Thread(#[source] std::io::Error),
}

/// What vision produced for one frame.
#[derive(Debug, Clone)]
pub struct VisionOutput {
    /// Capture time of the frame.
    pub t: Duration,
    /// Raw detections (AprilTag convention).
    pub detections: Vec<Detection>,
    /// Robot markers located on the floor.
    pub markers: Vec<MarkerPose>,
    /// One track per configured robot.
    pub tracks: Vec<Track>,
    /// Anomalies of this frame.
    pub events: TrackEvents,
}

/// The vision stage for one camera.
pub struct Vision {
    /// Whole-frame detection: every frame without ROI tracking, the sweeps
    /// in line with it.
    detector: FullFrame,
    localizer: Localizer,
    tracker: Tracker,
    heights: HashMap<u32, f64>,
    /// Height of markers that belong to no configured robot (discovery mode).
    default_height: Option<f64>,
    references: Vec<u32>,
    /// Window planner (ROI tracking), if enabled.
    planner: Option<roi::RoiPlanner>,
    /// Some robot was not seen in the previous frame.
    missing: bool,
    /// With ROI tracking: the detector for windows (configured decimation,
    /// one thread), while `detector` does the coarse sweeps. Two detectors,
    /// so that neither changes its settings between calls.
    window_detector: Option<TagDetector>,
    /// With ROI tracking and two threads or more: window detection split
    /// between the configured threads, for frames whose windows cover more than
    /// [`WIDE_WINDOW_PX`] (a crowd in a 4K view).
    wide_window_detector: Option<split::SplitDetector>,
    /// With ROI tracking and background sweeps: the sweep thread.
    sweeper: Option<sweep::Sweeper>,
    /// Whether a frame waits for a background sweep that is not done.
    collect: sweep::Collect,
    /// The next frame's detection, planned before it was read.
    planned: Option<Planned>,
    /// Lost robots are searched for on the sweep thread.
    lost_apart: bool,
    /// The tag family, for the warm-up frame.
    family: String,
    /// A frame swept in line is measured by its sweep: with ROI tracking,
    /// when sweeps detect at the windows' decimation (so with their
    /// settings), a window pass would only detect the same tags again.
    sweep_measures: bool,
}

/// The settings full-frame detection runs with: as configured, or at the
/// sweep decimation when it only sweeps for ROI tracking.
fn sweep_settings(d: &DetectorSettings) -> DetectorSettings {
    let mut s = d.clone();
    if d.roi_tracking {
        s.quad_decimate = d.sweep_decimation();
    }
    s
}

/// Whether a sweep detects with the windows' settings ([`Vision::detect`]).
fn sweep_measures(d: &DetectorSettings) -> bool {
    d.roi_tracking && sweep_settings(d).quad_decimate == d.quad_decimate
}

/// The full-frame detector ([`sweep_settings`]).
fn sweep_detector(d: &DetectorSettings) -> Result<TagDetector, detect::DetectError> {
    TagDetector::new(&sweep_settings(d))
}

fn window_detector(d: &DetectorSettings) -> Result<Option<TagDetector>, detect::DetectError> {
    if !d.roi_tracking {
        return Ok(None);
    }
    // Windows are small and detected on one thread (as every `TagDetector`
    // runs the library); a crowd's windows are split between the threads
    // (`wide_window_detector`).
    TagDetector::new(d).map(Some)
}

/// Window pixels above which a frame's windows are split between the
/// configured threads ([`split`]) rather than detected on one. Starting
/// or waking a thread costs up to 4 ms on this project's 2-core VM (where the other
/// core was idle), which made the p99 of 12 windows at 720p (29 000 px,
/// 2.8 ms on one thread) worse on two threads (6.7 against 5 ms); from about
/// 90 000 px (8 ms on one thread, at 90 ns/px) the halved time outweighs it.
/// 150 000 px keeps a margin: every frame of 12 robots at 1080p (60 000 px)
/// stays on one thread, 100 robots at 4K go wide.
pub const WIDE_WINDOW_PX: i64 = 150_000;

fn wide_window_detector(d: &DetectorSettings) -> Result<Option<split::SplitDetector>, detect::DetectError> {
    if !d.roi_tracking {
        return Ok(None);
    }
    split::SplitDetector::new(d)
}

/// Whole-frame detection: one detector, or with two threads or more, bands
/// of rows between the configured threads ([`split::SplitDetector::detect_frame`]).
/// The library's own worker pool is never used (it can crash the process:
/// [`TagDetector::with_library_pool`]), and one single-threaded detector per
/// band of rows beats it anyway: the first frame of the 4K crowd at decimate
/// 3, on two cores, ten calls after two: median 22.8 ms (22.4–23.2) against
/// 29.2 ms (23.3–33.1) for the pool and 31.9 ms for one thread (with the
/// library's contrast threshold, before ours: [`DetectorSettings::min_white_black_diff`]).
/// With background sweeps a frame is swept in line only when nothing is
/// tracked (the first frame, or every robot lost), and nothing else runs.
/// A tag wider than the bands' overlap and cut by a band's edge is missed
/// in that frame (with ROI tracking the next background sweep finds it).
pub enum FullFrame {
    /// One detector, with one thread configured.
    Whole(TagDetector),
    /// One band of rows per configured thread, at the sweep decimation.
    Bands(split::SplitDetector),
}

impl FullFrame {
    /// The whole-frame detector for `d`: at `quad_decimate`, or with ROI
    /// tracking at the sweep decimation.
    pub fn new(d: &DetectorSettings) -> Result<Self, detect::DetectError> {
        match split::SplitDetector::new(&sweep_settings(d))? {
            Some(bands) => Ok(Self::Bands(bands)),
            None => sweep_detector(d).map(Self::Whole),
        }
    }

    /// Detect tags in the whole of `gray`.
    pub fn detect(&mut self, gray: &Mat) -> Result<Vec<Detection>, detect::DetectError> {
        match self {
            Self::Whole(d) => d.detect(gray),
            Self::Bands(b) => b.detect_frame(gray),
        }
    }
}

/// The localiser, warning once when it has only a homography.
fn located(calib: Calibration, path: &std::path::Path) -> Result<Localizer, VisionError> {
    let l = Localizer::new(calib, path)?;
    if l.homography_only() {
        tracing::warn!(
            calibration = %path.display(),
            "the calibration has no intrinsics: positions come from the floor homography, with lens distortion \
             and the markers' parallax uncorrected"
        );
    }
    Ok(l)
}

/// The background sweep thread, with the sweep detector's settings.
fn sweeper(d: &DetectorSettings) -> Result<Option<sweep::Sweeper>, VisionError> {
    if !(d.roi_tracking && d.sweep_in_background) {
        return Ok(None);
    }
    // One thread (each `TagDetector` runs the library on one): the other
    // cores stay with the frames' critical path. Searches for lost robots
    // measure as the windows do.
    sweep::Sweeper::start(&sweep_settings(d), d)
        .map(Some)
        .map_err(VisionError::Thread)
}

fn planner(d: &DetectorSettings) -> Option<roi::RoiPlanner> {
    d.roi_tracking.then(|| roi::RoiPlanner::new(d.full_sweep_every as u64))
}

/// A frame's detection, planned before the frame is read ([`Vision::plan_rows`]).
#[derive(Debug)]
struct Planned {
    /// Windows around the predicted tags and a finished sweep's finds.
    windows: Vec<opencv::core::Rect>,
    /// At real time: windows where lost robots were, for the sweep thread
    /// to search (when no sweep is due).
    search: Vec<opencv::core::Rect>,
    /// Nothing to track (first frame, or every robot gone): sweep in line.
    in_line: bool,
    /// A background sweep is due: it gets this frame.
    sweep_due: bool,
    /// How long collecting a finished sweep waited.
    waited: Duration,
    /// How long planning took.
    took: Duration,
}

impl Planned {
    /// The rows detection reads, or `None` for all of them. (A background
    /// sweep reads all of them too, but from the frame's JPEG image when
    /// there is one: [`Vision::step_rows`].)
    fn rows(&self) -> Option<Vec<Range<i32>>> {
        (!self.in_line).then(|| roi::row_spans(&self.windows))
    }
}

impl Vision {
    /// Plan the next frame of a `width × height` source, `None` without ROI tracking.
    fn plan(&mut self, width: i32, height: i32) -> Result<Option<Planned>, VisionError> {
        let Some(planner) = self.planner.as_mut() else {
            return Ok(None);
        };
        let started = std::time::Instant::now();
        let mut waited = Duration::ZERO;
        let (windows, search, in_line, sweep_due) = match self.sweeper.as_mut() {
            Some(sweeper) => {
                // A finished sweep (or search) joins this frame's windows;
                // while one is under way no other is due.
                let collect = std::time::Instant::now();
                let swept = sweeper.collect(self.collect)?;
                waited = collect.elapsed();
                let busy = sweeper.pending();
                let planned = planner.plan_background(width, height, self.missing, self.lost_apart, !busy);
                let (mut windows, mut search) = (planned.tracked, planned.lost);
                if windows.is_empty() || busy {
                    // Every robot lost, or the sweep thread busy (it would not
                    // take the search): look where they were in line.
                    windows.append(&mut search);
                    windows = roi::merge(windows);
                }
                if let Some(mut swept) = swept {
                    // Reference markers lie still on the floor: no windows for
                    // them; tags seen in the last frame have theirs already
                    // (another around an older sighting would only merge
                    // with it, and in a crowd chain neighbours' windows into
                    // one: 2 megapixels at 4K).
                    swept
                        .detections
                        .retain(|d| !self.references.contains(&d.id) && !planner.tracking(d.id));
                    windows.extend(roi::windows_around(&swept.detections, width, height, swept.frames_old));
                    windows = roi::merge(windows);
                }
                let in_line = windows.is_empty();
                let sweep_due = planned.sweep_due && !in_line;
                if sweep_due {
                    // The sweep covers the whole frame.
                    search.clear();
                }
                (windows, search, in_line, sweep_due)
            }
            // A sweep finds the tags coarsely (the sweep detector: `sweep_decimate`,
            // all threads) and measures them in windows like tracked frames.
            None => match planner.plan(width, height, self.missing) {
                roi::Plan::Full => (Vec::new(), Vec::new(), true, false),
                roi::Plan::Windows(w) => (w, Vec::new(), false, false),
            },
        };
        Ok(Some(Planned {
            windows,
            search,
            in_line,
            sweep_due,
            waited,
            took: started.elapsed(),
        }))
    }

    /// Plan the next frame's detection before the frame is read, so that a
    /// source that can decode part of a frame decodes only what detection
    /// reads: the rows of the frame's windows (ascending, disjoint,
    /// half-open), or `None` when detection reads the whole frame (nothing
    /// is tracked yet, or there is no ROI tracking). A frame decoded only
    /// in these rows goes to [`Vision::step_rows`] with its JPEG image (a
    /// background sweep due at this frame decodes that whole); a frame
    /// decoded whole goes to [`Vision::step`]. Either detects as planned. A
    /// plan not used yet (its frame was dropped) stands for the frame after.
    pub fn plan_rows(&mut self, width: i32, height: i32) -> Result<Option<Vec<Range<i32>>>, VisionError> {
        if self.planned.is_none() {
            self.planned = self.plan(width, height)?;
        }
        Ok(self.planned.as_ref().and_then(Planned::rows))
    }

    /// Detect in the whole frame or in the planned windows; `jpeg`, the
    /// frame's JPEG image when `gray` was decoded only in the planned rows.
    fn detect(&mut self, gray: &Mat, jpeg: Option<&[u8]>) -> Result<Vec<Detection>, VisionError> {
        use opencv::prelude::MatTraitConst;
        let size = gray.size().map_err(detect::DetectError::from)?;
        let planned = match self.planned.take() {
            Some(p) => Some(p),
            None => self.plan(size.width, size.height)?,
        };
        let (Some(planned), Some(planner), Some(windowed)) =
            (planned, self.planner.as_mut(), self.window_detector.as_mut())
        else {
            return Ok(self.detector.detect(gray)?);
        };
        let started = std::time::Instant::now();
        let searched = planned.search.len();
        // A frame swept in line with the windows' settings is measured.
        let mut measured = None;
        let windows = if planned.in_line {
            let swept = self.detector.detect(gray)?;
            let windows = roi::windows_around(&swept, size.width, size.height, 0);
            measured = self.sweep_measures.then_some(swept);
            windows
        } else {
            let task = match (planned.sweep_due, planned.search.is_empty()) {
                (true, _) => Some(sweep::Task::Sweep),
                (false, false) => Some(sweep::Task::Search(planned.search)),
                (false, true) => None,
            };
            if let (Some(task), Some(sweeper)) = (task, self.sweeper.as_mut()) {
                let handed = match jpeg {
                    Some(data) => sweep::Handed::Jpeg(data),
                    None => sweep::Handed::Gray(gray),
                };
                sweeper.submit(handed, task)?;
                if self.collect == sweep::Collect::Wait {
                    sweeper.hand_over();
                }
            }
            planned.windows
        };
        let planned_us = (planned.took + started.elapsed()).as_micros() as u64;
        let started = std::time::Instant::now();
        let window_px: i64 = windows.iter().map(|r| i64::from(r.width) * i64::from(r.height)).sum();
        // Windows are disjoint after merging, so a tag is found at most once;
        // the same id twice is two physical markers (flagged by the tracker).
        let measured_by_sweep = measured.is_some();
        let found = match (measured, self.wide_window_detector.as_mut()) {
            (Some(swept), _) => swept,
            (None, Some(wide)) if window_px > WIDE_WINDOW_PX => wide.detect_windows(gray, &windows)?,
            (None, _) => windowed.detect_windows(gray, &windows)?,
        };
        tracing::trace!(
            windows = windows.len(),
            window_px,
            sweep_wait_us = planned.waited.as_micros() as u64,
            in_line_sweep = planned.in_line,
            measured_by_sweep,
            sweep_due = planned.sweep_due,
            searched,
            plan_us = planned_us,
            windows_us = started.elapsed().as_micros() as u64,
            found = found.len(),
            "frame detected"
        );
        // Reference markers lie still on the floor: no windows for them.
        let robots: Vec<Detection> = found
            .iter()
            .filter(|d| !self.references.contains(&d.id))
            .cloned()
            .collect();
        planner.observe(&robots);
        Ok(found)
    }

    /// Build the stage from validated settings and a calibration with a floor pose.
    pub fn new(
        settings: &VisionSettings,
        calib: Calibration,
        calib_path: &std::path::Path,
    ) -> Result<Self, VisionError> {
        let refs: Vec<u32> = calib.references.iter().map(|m| m.id).collect();
        let localizer = located(calib, calib_path)?;
        let tags: Vec<u32> = settings.markers.iter().map(|m| m.tag).collect();
        let offsets: Vec<f64> = settings.markers.iter().map(|m| m.heading_offset).collect();
        Ok(Self {
            detector: FullFrame::new(&settings.detector)?,
            tracker: Tracker::new(&tags, &offsets, &refs, settings.loss_timeout),
            heights: settings.markers.iter().map(|m| (m.tag, m.height)).collect(),
            default_height: None,
            references: refs,
            localizer,
            planner: planner(&settings.detector),
            missing: true,
            window_detector: window_detector(&settings.detector)?,
            wide_window_detector: wide_window_detector(&settings.detector)?,
            sweeper: sweeper(&settings.detector)?,
            collect: sweep::Collect::Wait,
            planned: None,
            lost_apart: false,
            family: settings.detector.family.clone(),
            sweep_measures: sweep_measures(&settings.detector),
        })
    }

    /// A stage without a lab config: every tag that is not a reference marker
    /// becomes a track, localised at `marker_height`.
    pub fn discovering(
        detector: &DetectorSettings,
        calib: Calibration,
        calib_path: &std::path::Path,
        marker_height: f64,
        loss_timeout: Duration,
    ) -> Result<Self, VisionError> {
        let refs: Vec<u32> = calib.references.iter().map(|m| m.id).collect();
        let localizer = located(calib, calib_path)?;
        Ok(Self {
            detector: FullFrame::new(detector)?,
            tracker: Tracker::discovering(&refs, loss_timeout),
            heights: HashMap::new(),
            default_height: Some(marker_height),
            references: refs,
            localizer,
            planner: planner(detector),
            missing: true,
            window_detector: window_detector(detector)?,
            wide_window_detector: wide_window_detector(detector)?,
            sweeper: sweeper(detector)?,
            collect: sweep::Collect::Wait,
            planned: None,
            lost_apart: false,
            family: detector.family.clone(),
            sweep_measures: sweep_measures(detector),
        })
    }

    /// For real time: a frame goes on without a background sweep that is
    /// not done (the sweep joins a later frame), so sweeps never delay a
    /// frame. By default a frame waits for it, so that a replay as fast as
    /// it goes is deterministic (see [`sweep`]). Lost robots are searched
    /// for on the sweep thread too ([`Vision::search_lost_apart`]).
    pub fn in_real_time(&mut self) {
        self.collect = sweep::Collect::IfDone;
        self.search_lost_apart();
        if let Some(sweeper) = &self.sweeper {
            sweeper.in_real_time();
        }
    }

    /// Search for lost robots (where they were last seen, the window
    /// growing while they stay lost) on the sweep thread, when it is free,
    /// rather than in the frame's own windows: off the frame's critical
    /// path but for the hand-over (the frame's JPEG image, or a copy of its
    /// gray image). While the thread is busy (a sweep under way) they are
    /// searched in line, as without this. A robot found there joins the
    /// windows of a later frame: with [`sweep::Collect::Wait`] the next one,
    /// one frame later than in line; at real time the first one after the
    /// search is done.
    /// [`Vision::in_real_time`] does this; without background sweeps it
    /// changes nothing. (At 1080p a robot that had left the view added 29 %
    /// to the other eleven's window pixels, 61 000 against 47 000 px a frame
    /// in lab-exit's last 130 frames.)
    pub fn search_lost_apart(&mut self) {
        self.lost_apart = true;
    }

    /// Start the background sweep this frame submitted, if any: in real
    /// time call it once the frame's output is done and before waiting for
    /// the next frame or for room in the channel, since waking the sweep
    /// thread can cost milliseconds ([`sweep::Sweeper::hand_over`]) and the
    /// sweep should run while this thread waits; otherwise the next frame
    /// starts it.
    pub fn after_frame(&mut self) {
        if let Some(sweeper) = self.sweeper.as_mut() {
            sweeper.hand_over();
        }
    }

    /// Tag id of each track.
    pub fn track_tags(&self) -> &[u32] {
        self.tracker.tags()
    }

    /// Process one grayscale frame captured at `t`.
    pub fn step(&mut self, gray: &Mat, t: Duration) -> Result<VisionOutput, VisionError> {
        self.step_with(gray, None, t)
    }

    /// Process one frame captured at `t` that was decoded only in the rows
    /// [`Vision::plan_rows`] gave, with `jpeg`, the JPEG image it came from
    /// (its bytes in one row or column).
    pub fn step_rows(&mut self, gray: &Mat, jpeg: &Mat, t: Duration) -> Result<VisionOutput, VisionError> {
        use opencv::prelude::MatTraitConstManual;
        let data = jpeg.data_bytes().map_err(detect::DetectError::from)?;
        self.step_with(gray, Some(data), t)
    }

    fn step_with(&mut self, gray: &Mat, jpeg: Option<&[u8]>, t: Duration) -> Result<VisionOutput, VisionError> {
        let detections = self.detect(gray, jpeg)?;
        let mut markers = Vec::with_capacity(detections.len());
        for d in &detections {
            let height = self
                .heights
                .get(&d.id)
                .copied()
                .or(self.default_height.filter(|_| !self.references.contains(&d.id)));
            let Some(h) = height else {
                // Not a robot: let the tracker log it (or ignore a reference marker).
                markers.push(MarkerPose {
                    tag: d.id,
                    pose: Default::default(),
                    decision_margin: d.decision_margin,
                    side: 0.0,
                });
                continue;
            };
            if let Some(m) = self.localizer.locate(d, h)? {
                markers.push(m);
            }
        }
        let (tracks, events) = self.tracker.step(t, &markers);
        self.missing = tracks.iter().any(|t| !t.seen);
        let known = self.tracker.tags();
        markers.retain(|m| known.contains(&m.tag));
        Ok(VisionOutput {
            t,
            detections,
            markers,
            tracks,
            events,
        })
    }
}
