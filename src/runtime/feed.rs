//! The session's feed: the thread that turns a frame source (camera,
//! footage, the virtual rig's camera) or a recording's tracks into
//! [`VisionMsg`]s for the control task, paced like the source.

use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use opencv::prelude::*;
use tokio::sync::mpsc;

use super::pipeline::Speed;
use super::RuntimeError;
use crate::camera::Calibration;
use crate::config::Settings;
use crate::frames::{FrameSource, Pace, Pacer};
use crate::vision::{Vision, VisionOutput};

/// What the feed hands to the control task.
pub(super) enum VisionMsg {
    Frame(Box<VisionOutput>, FrameTiming),
    Failed(RuntimeError),
    Done { corrupt: u64 },
}

/// What one frame cost the feed before the control task got it.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct FrameTiming {
    /// Reading and decoding it, when the feed decodes (recorded footage; a
    /// live camera decodes on its capture thread, counted in the frame age).
    pub decode: Option<Duration>,
    /// Localising and tracking it.
    pub localise: Duration,
}

impl FrameTiming {
    /// Decoding and localisation together.
    pub(super) fn total(&self) -> Duration {
        self.decode.unwrap_or_default() + self.localise
    }
}

pub(super) struct Started {
    pub source: String,
    /// Time zero of the session: the source's clock.
    pub epoch: tokio::time::Instant,
    /// The thread feeding the session, waited for at the end.
    pub thread: std::thread::JoinHandle<()>,
    /// With several cameras: their health, kept up to date by the feed.
    pub cameras: Option<crate::nodes::feed::CameraHealth>,
}

/// What the vision thread counts while it runs, read into the summary at the end.
#[derive(Debug, Default)]
pub(super) struct FeedCounts {
    /// Frames dropped (behind real time, replaced in a live source's queue,
    /// or not taken by a busy control task).
    pub dropped: AtomicU64,
    /// Of those, the frames a newer one replaced before they were read.
    pub stale: AtomicU64,
    /// Frames a live source could not decode (recorded input reports its
    /// own at its end).
    pub corrupt: AtomicU64,
    /// Each processed live frame's age when localisation began, ms.
    pub ages: std::sync::Mutex<Vec<f64>>,
}

impl FeedCounts {
    /// Into the summary.
    pub fn fill(&self, summary: &mut super::Summary) {
        summary.frames_dropped = self.dropped.load(Ordering::Relaxed);
        summary.frames_stale = self.stale.load(Ordering::Relaxed);
        summary.frames_corrupt = summary.frames_corrupt.max(self.corrupt.load(Ordering::Relaxed));
        let ages = std::mem::take(&mut *self.ages.lock().expect("ages"));
        summary.frame_age = super::summary::Latency::from_samples(ages);
    }
}

/// Real-time pacing the vision thread keeps up with: `(wall clock at time
/// zero, speed)`. A frame whose due time has passed by more than a frame
/// period is dropped before localisation, and counted.
type Pacing = Option<(tokio::time::Instant, f64)>;

/// Sleep until time `t` of a source is due when it plays at `k` × real time from `epoch`.
pub(super) fn sleep_until_due(epoch: tokio::time::Instant, t: Duration, k: f64) {
    let due = epoch.into_std() + t.div_f64(k);
    if let Some(wait) = due.checked_duration_since(Instant::now()) {
        std::thread::sleep(wait);
    }
}

/// Hand `tracks` at time `t` to the control task as a frame without
/// detections (from a feed that tracks without a camera); false once the
/// control task has gone.
pub(super) fn send_tracks(tx: &mpsc::Sender<VisionMsg>, t: Duration, tracks: Vec<crate::vision::Track>) -> bool {
    let out = VisionOutput {
        t,
        detections: Vec::new(),
        markers: Vec::new(),
        tracks,
        events: Default::default(),
    };
    tx.blocking_send(VisionMsg::Frame(Box::new(out), FrameTiming::default()))
        .is_ok()
}

/// Feed recorded tracks to the control task as if vision had produced them,
/// paced like footage.
pub(super) fn start_log(
    desc: &str,
    frames: super::TrackStream,
    speed: Speed,
) -> Result<(Started, mpsc::Receiver<VisionMsg>), RuntimeError> {
    let (tx, rx) = mpsc::channel(2);
    let epoch = tokio::time::Instant::now();
    let thread = std::thread::Builder::new()
        .name("log".into())
        .spawn(move || {
            for frame in frames {
                let (t, tracks) = match frame {
                    Ok(f) => f,
                    Err(e) => {
                        let _ = tx.blocking_send(VisionMsg::Failed(RuntimeError::Log(e)));
                        return;
                    }
                };
                if let Speed::Realtime(k) = speed {
                    sleep_until_due(epoch, t, k);
                }
                if !send_tracks(&tx, t, tracks) {
                    return;
                }
            }
            let _ = tx.blocking_send(VisionMsg::Done { corrupt: 0 });
        })
        .map_err(RuntimeError::Thread)?;
    Ok((
        Started {
            source: desc.to_string(),
            epoch,
            thread,
            cameras: None,
        },
        rx,
    ))
}

/// Open the camera (or the virtual rig's camera) and calibration, check
/// they agree, and start the vision thread.
pub(super) async fn start_vision(
    settings: &Settings,
    speed: Speed,
    rig: Option<&crate::rig::VirtualRig>,
    counts: Arc<FeedCounts>,
    recorder: Option<crate::record::Recorder>,
) -> Result<(Started, mpsc::Receiver<VisionMsg>), RuntimeError> {
    let calib_path: PathBuf = settings.camera.calibration.clone().ok_or(RuntimeError::NoCalibration)?;
    let calib = Calibration::load(&calib_path)?;
    let mut source = match rig {
        Some(rig) => {
            let k = match speed {
                Speed::Realtime(k) => k,
                Speed::Max => 1.0,
            };
            let camera = rig.camera(k)?;
            FrameSource::from_producer(settings.camera.source.to_string(), Box::new(camera))
        }
        None => FrameSource::open_camera(&settings.camera)?,
    };
    if let Some(size) = source.size() {
        calib.check_size(&calib_path, source.describe(), size)?;
    }
    let desc = source.describe().to_string();
    let (tx, rx) = mpsc::channel(2);
    let settings = settings.clone();
    let frames = recorder.filter(|r| r.wants_frames());
    // Only a recording of the camera's frames needs them in colour.
    source.set_gray_only(frames.is_none());
    if matches!(speed, Speed::Max) {
        // As fast as it goes: decode the next frames while this one is localised.
        source.decode_ahead(2)?;
    }
    // The vision stage is built on its thread (its detectors are not
    // `Send`) before time zero: a recorded source's clock starts once it is
    // built, so that at real time the first frames are not late for it.
    let (ready_tx, ready_rx) = tokio::sync::oneshot::channel();
    let thread = std::thread::Builder::new()
        .name("vision".into())
        .spawn(move || {
            let built =
                Vision::new(&settings.vision(), calib.clone(), &calib_path).and_then(|mut v| v.warm_up().map(|()| v));
            let mut vision = match built {
                Ok(v) => v,
                Err(e) => {
                    let _ = ready_tx.send(Err(e));
                    return;
                }
            };
            source.start_clock();
            let epoch = tokio::time::Instant::from_std(source.epoch());
            let pacing = match speed {
                Speed::Realtime(k) => Some((epoch, k)),
                Speed::Max => None,
            };
            if ready_tx.send(Ok(epoch)).is_err() {
                return;
            }
            let out = Outlet {
                tx,
                pacing,
                counts,
                frames,
            };
            vision_thread(&mut vision, calib, calib_path, source, out)
        })
        .map_err(RuntimeError::Thread)?;
    let epoch = match ready_rx.await {
        Ok(Ok(epoch)) => epoch,
        Ok(Err(e)) => {
            // The thread ends at once; its source may join capture threads.
            let _ = tokio::task::spawn_blocking(move || thread.join()).await;
            return Err(e.into());
        }
        Err(_) => {
            let panic = tokio::task::spawn_blocking(move || thread.join()).await;
            let why = match panic {
                Ok(Err(payload)) => payload
                    .downcast_ref::<&str>()
                    .map(|s| s.to_string())
                    .or_else(|| payload.downcast_ref::<String>().cloned())
                    .unwrap_or_else(|| "no message".into()),
                _ => "no message".into(),
            };
            return Err(RuntimeError::VisionGone(why));
        }
    };
    Ok((
        Started {
            source: desc,
            epoch,
            thread,
            cameras: None,
        },
        rx,
    ))
}

/// Where the vision thread's frames go, and how it keeps time.
struct Outlet {
    tx: mpsc::Sender<VisionMsg>,
    pacing: Pacing,
    /// What it counts.
    counts: Arc<FeedCounts>,
    /// The recording, when it takes the camera's frames.
    frames: Option<crate::record::Recorder>,
}

fn vision_thread(vision: &mut Vision, calib: Calibration, calib_path: PathBuf, mut source: FrameSource, out: Outlet) {
    let Outlet {
        tx,
        pacing,
        counts,
        frames,
    } = out;
    let dropped = &counts.dropped;
    let (epoch, speed) = match pacing {
        Some((epoch, k)) => (Some(epoch), Some(k)),
        None => (None, None),
    };
    let mut pacer = Pacer::new(source.is_live(), source.fps(), speed);
    if pacing.is_some() || source.is_live() {
        vision.in_real_time();
    }
    loop {
        // Detection reads only its windows' rows, and a source that can
        // (recorded MJPG read in line, gray only: nothing records the
        // frames) decodes only those. Others are planned at the frame, after
        // the wait for it, so that a sweep handed over before the wait is
        // collected at this frame when it is done by then.
        let rows = match source.size() {
            Some((w, h)) if source.decodes_rows() => match vision.plan_rows(w as i32, h as i32) {
                Ok(rows) => rows,
                Err(e) => {
                    let _ = tx.blocking_send(VisionMsg::Failed(e.into()));
                    return;
                }
            },
            _ => None,
        };
        let read = match &rows {
            Some(spans) => source.next_frame_rows(spans),
            None => source.next_frame(),
        };
        let frame = match read {
            Ok(Some(f)) => f,
            Ok(None) => break,
            Err(e) => {
                let _ = tx.blocking_send(VisionMsg::Failed(e.into()));
                return;
            }
        };
        // A live source's decoding was on its capture thread (None).
        let decode = source.last_decode();
        let before = pacer.dropped();
        let elapsed = epoch.map(|e| e.elapsed()).unwrap_or_default();
        let pace = pacer.admit(frame.index, frame.t, elapsed);
        dropped.fetch_add(pacer.dropped() - before, Ordering::Relaxed);
        if pace == Pace::Late {
            tracing::debug!(frame = frame.index, "behind real time; frame dropped");
            continue;
        }
        if let Some(rec) = &frames {
            rec.frame_image(frame.t, &frame.image);
        }
        let read_at = Instant::now();
        if source.is_live() {
            counts.stale.store(source.stale(), Ordering::Relaxed);
            counts.corrupt.store(source.skipped(), Ordering::Relaxed);
            let age = read_at.saturating_duration_since(source.epoch() + frame.t);
            counts.ages.lock().expect("ages").push(age.as_secs_f64() * 1e3);
        }
        let size = frame
            .gray
            .size()
            .map(|s| (s.width as u32, s.height as u32))
            .unwrap_or((0, 0));
        if let Err(e) = calib.check_size(&calib_path, source.describe(), size) {
            let _ = tx.blocking_send(VisionMsg::Failed(e.into()));
            return;
        }
        let stepped = match &frame.jpeg {
            Some(jpeg) => vision.step_rows(&frame.gray, jpeg, frame.t),
            None => vision.step(&frame.gray, frame.t),
        };
        let msg = match stepped {
            Ok(out) => {
                let timing = FrameTiming {
                    decode,
                    localise: read_at.elapsed(),
                };
                tracing::trace!(
                    frame = frame.index,
                    decode_us = timing.decode.map(|d| d.as_micros() as u64),
                    localise_us = timing.localise.as_micros() as u64,
                    "frame localised"
                );
                VisionMsg::Frame(Box::new(out), timing)
            }
            Err(e) => VisionMsg::Failed(e.into()),
        };
        let failed = matches!(msg, VisionMsg::Failed(_));
        if source.is_live() && !failed {
            // A live camera does not wait: when control has not taken the
            // previous frames, this one is dropped.
            match tx.try_send(msg) {
                Ok(()) => {}
                Err(mpsc::error::TrySendError::Full(_)) => {
                    dropped.fetch_add(1, Ordering::Relaxed);
                }
                Err(mpsc::error::TrySendError::Closed(_)) => return,
            }
        } else if failed {
            let _ = tx.blocking_send(msg);
            return;
        } else {
            // At real time the channel stays full until control takes a
            // frame at its due time, and this thread then starts on the next
            // frame at once: a sweep handed over when the send returns ran
            // beside that frame's decoding and localisation (at 720p
            // decoding took 6 ms instead of 2 on the frames it overlapped).
            // Handed over before waiting, it runs while this thread waits.
            match tx.try_send(msg) {
                Ok(()) => {}
                Err(mpsc::error::TrySendError::Full(msg)) => {
                    vision.after_frame();
                    if tx.blocking_send(msg).is_err() {
                        return;
                    }
                }
                Err(mpsc::error::TrySendError::Closed(_)) => return,
            }
        }
        vision.after_frame();
    }
    let _ = tx.blocking_send(VisionMsg::Done {
        corrupt: source.skipped(),
    });
}

/// Run the embedded cameras, receive the remote ones' poses from their
/// nodes, and fuse them all: the feed of a multi-camera session (`[[cameras]]`). Time zero is `start_ns` on the lab clock.
pub(super) fn start_remote(
    settings: &Settings,
    start_ns: u64,
    refusals: crate::refusals::Refusals,
) -> Result<(Started, mpsc::Receiver<VisionMsg>), RuntimeError> {
    use crate::nodes::feed::{Fused, FusedCameras};
    let mut cameras = FusedCameras::open(settings, start_ns, refusals)?;
    let health = cameras.health();
    let epoch = tokio::time::Instant::from_std(crate::nodes::instant_at(start_ns));
    let desc = crate::nodes::describe(settings);
    let (tx, rx) = mpsc::channel(2);
    let thread = std::thread::Builder::new()
        .name("camera-nodes".into())
        .spawn(move || loop {
            match cameras.next(Duration::from_millis(50)) {
                Ok(Fused::Frame(out, latency)) => {
                    let timing = FrameTiming {
                        decode: None,
                        localise: latency,
                    };
                    if tx.blocking_send(VisionMsg::Frame(out, timing)).is_err() {
                        return;
                    }
                }
                Ok(Fused::Idle) if tx.is_closed() => return,
                Ok(Fused::Idle) => {}
                Ok(Fused::Ended) => {
                    let _ = tx.blocking_send(VisionMsg::Done { corrupt: 0 });
                    return;
                }
                Err(e) => {
                    let _ = tx.blocking_send(VisionMsg::Failed(e.into()));
                    return;
                }
            }
        })
        .map_err(RuntimeError::Thread)?;
    Ok((
        Started {
            source: desc,
            epoch,
            thread,
            cameras: Some(health),
        },
        rx,
    ))
}

/// How long the end of a session waits for the vision thread to finish its frame.
pub(super) const THREAD_GRACE: Duration = Duration::from_secs(3);

/// Wait (on the wall clock, without blocking the runtime) for `thread` to end,
/// at most `grace`.
pub(super) async fn wait_for_thread(thread: std::thread::JoinHandle<()>, grace: Duration) {
    let deadline = Instant::now() + grace;
    while !thread.is_finished() {
        if Instant::now() >= deadline {
            tracing::warn!(grace_s = grace.as_secs_f64(), "vision thread still busy at exit");
            return;
        }
        // A real sleep: under paused tokio time a tokio sleep would not wait.
        tokio::task::yield_now().await;
        std::thread::sleep(Duration::from_millis(2));
    }
    let _ = thread.join();
}
