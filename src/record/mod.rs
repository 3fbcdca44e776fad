//! Session recording: an MCAP file that opens in Foxglove, written through
//! the Foxglove SDK on a thread of its own (`writer.rs`).
//!
//! The project's own channels, JSON with schemas derived from the message
//! structs (`msgs.rs`, `schemas.rs`):
//!
//! | topic | what, when |
//! |---|---|
//! | `/config` | the lab file as read, once at the start |
//! | `/detections` | every frame's AprilTag detections |
//! | `/tracks` | every frame's tracked poses |
//! | `/commands` | every tick's command per robot |
//! | `/safety` | a robot entering a stop state (reason) or driving again |
//! | `/links` | a hardware link's status, when it changes |
//!
//! Foxglove's well-known messages beside them (`scene.rs`): `/scene`
//! (`foxglove.SceneUpdate`), `/poses` (`foxglove.PosesInFrame`), `/tf`
//! (`foxglove.FrameTransform`, floor → each calibrated camera),
//! `/camera/calibration` (`foxglove.CameraCalibration`; `/cameras/NAME/…`
//! with `[[cameras]]`), and with `--record-frames` `/camera/image`
//! (`foxglove.CompressedImage`, JPEG) with `/camera/annotations`
//! (`foxglove.ImageAnnotations`: the tags outlined).
//!
//! Log times are UNIX nanoseconds: the session's start on the wall clock
//! plus the session time (a live session's capture and tick times; a
//! replay's start plus the footage's own time). A metadata record
//! `swarmrig` (version, lab, config, calibrations, start, host, command
//! line) and attachments (the lab file, each calibration file) say what the
//! session was. The session hands entries to the writer over a bounded
//! channel (an entry that does not fit is dropped and counted, never queued
//! without bound); how a killed session's file reads back is in `writer.rs`.

mod image;
pub mod msgs;
pub mod read;
pub mod report;
pub mod scene;
mod schemas;
pub mod setup;
mod writer;

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{mpsc, Arc};
use std::time::Duration;

pub use msgs::{
    CommandKind, CommandMsg, CommandsMsg, ConfigMsg, DetectionMsg, DetectionsMsg, LinkMsg, SafetyMsg, TrackMsg,
    TracksMsg,
};
pub use setup::{CameraInfo, RobotInfo, Setup, TeamInfo};
pub use writer::topics;

use crate::link::manager::LinkStatus;
use crate::link::{Command, StopReason};
use crate::vision::{Detection, Track};
use writer::{Entry, Payload};

/// Recording errors.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The file could not be created.
    #[error("cannot create the recording {}", path.display())]
    Create {
        /// File.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The file could not be read.
    #[error("cannot read the recording {}", path.display())]
    Read {
        /// File.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The file could not be written (a full disk, say).
    #[error("cannot write the recording {}", path.display())]
    Write {
        /// File.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The MCAP writer (or reader) failed.
    #[error("recording {}: {message}", path.display())]
    Mcap {
        /// File.
        path: PathBuf,
        /// What failed.
        message: String,
    },
    /// The writer thread could not be started.
    #[error("cannot start the recording thread")]
    Thread(#[source] std::io::Error),
}

/// One channel of the recording.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Topic {
    /// `/config`.
    Config,
    /// `/detections`.
    Detections,
    /// `/tracks`.
    Tracks,
    /// `/commands`.
    Commands,
    /// `/safety`.
    Safety,
    /// `/links`.
    Links,
}

impl Topic {
    /// All topics, in channel order.
    pub const ALL: [Topic; 6] = [
        Topic::Config,
        Topic::Detections,
        Topic::Tracks,
        Topic::Commands,
        Topic::Safety,
        Topic::Links,
    ];

    /// The MCAP topic name.
    pub fn name(self) -> &'static str {
        match self {
            Topic::Config => "/config",
            Topic::Detections => "/detections",
            Topic::Tracks => "/tracks",
            Topic::Commands => "/commands",
            Topic::Safety => "/safety",
            Topic::Links => "/links",
        }
    }
}

/// A handle the session records through (cheap to clone).
#[derive(Clone)]
pub struct Recorder {
    tx: mpsc::SyncSender<Entry>,
    dropped: Arc<AtomicU64>,
    names: Arc<Vec<String>>,
    /// Frames waiting for the writer, when frames are recorded.
    frames: Option<image::InFlight>,
}

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder").finish_non_exhaustive()
    }
}

/// The writer thread; [`Recording::finish`] completes the file.
pub struct Recording {
    recorder: Recorder,
    thread: std::thread::JoinHandle<Result<u64, RecordError>>,
    path: PathBuf,
}

/// Entries the session may be ahead of the writer by.
const QUEUE: usize = 4096;

impl Recording {
    /// Create `path` and start writing the session `setup` describes;
    /// `frames` adds the camera's frames (JPEG) to the recording.
    pub fn create(path: &Path, setup: &Setup, frames: bool) -> Result<Self, RecordError> {
        let in_flight = frames.then(image::InFlight::default);
        let writer = writer::Writer::create(path, setup, in_flight.clone())?;
        let (tx, rx) = mpsc::sync_channel::<Entry>(QUEUE);
        let thread = std::thread::Builder::new()
            .name("recorder".into())
            .spawn(move || writer::run(writer, rx))
            .map_err(RecordError::Thread)?;
        Ok(Self {
            recorder: Recorder {
                tx,
                dropped: Arc::new(AtomicU64::new(0)),
                names: Arc::new(setup.names()),
                frames: in_flight,
            },
            thread,
            path: path.to_path_buf(),
        })
    }

    /// A handle to record through.
    pub fn recorder(&self) -> Recorder {
        self.recorder.clone()
    }

    /// Write what is queued, then the summary and footer. Returns the
    /// messages written and the entries dropped because the writer fell behind.
    pub fn finish(self) -> Result<(u64, u64), RecordError> {
        let dropped = self.recorder.dropped.clone();
        drop(self.recorder);
        // Every handle is gone once the thread ends: no entry is dropped after.
        let joined = self.thread.join();
        let dropped = dropped.load(Ordering::Relaxed);
        match joined {
            Ok(r) => r.map(|n| (n, dropped)),
            Err(_) => Err(RecordError::Mcap {
                path: self.path,
                message: "the recording thread panicked".into(),
            }),
        }
    }
}

fn secs(t: Duration) -> f64 {
    t.as_secs_f64()
}

impl Recorder {
    fn send(&self, t: Duration, payload: Payload) {
        if self.tx.try_send(Entry { t, payload }).is_err() {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Whether frames are recorded.
    pub fn wants_frames(&self) -> bool {
        self.frames.is_some()
    }

    /// The camera's frame at `t` (copied; compressed on the writer thread).
    /// Dropped and counted when the writer has too many frames waiting.
    pub fn frame_image(&self, t: Duration, image: &opencv::core::Mat) {
        let Some(in_flight) = &self.frames else { return };
        if !image::recordable(image) {
            return;
        }
        if !in_flight.take() {
            self.dropped.fetch_add(1, Ordering::Relaxed);
            return;
        }
        let copy = match opencv::prelude::MatTraitConst::try_clone(image) {
            Ok(m) => m,
            Err(_) => {
                in_flight.give();
                return;
            }
        };
        let entry = Entry {
            t,
            payload: Payload::Image(copy),
        };
        if self.tx.try_send(entry).is_err() {
            in_flight.give();
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    fn name(&self, i: usize) -> String {
        self.names.get(i).cloned().unwrap_or_else(|| format!("#{i}"))
    }

    /// The session's time zero is `start` on the wall clock (its source is
    /// open): every log time is this plus session time. Waits for room in
    /// the queue rather than drop it.
    pub fn start(&self, start: std::time::SystemTime) {
        let _ = self.tx.send(Entry {
            t: Duration::ZERO,
            payload: Payload::Start(start),
        });
    }

    /// One frame's detections and tracks.
    pub fn frame(&self, t: Duration, detections: &[Detection], tracks: &[Track]) {
        let d = DetectionsMsg {
            t: secs(t),
            detections: detections
                .iter()
                .map(|d| DetectionMsg {
                    id: d.id,
                    decision_margin: d.decision_margin,
                    corners: d.corners,
                })
                .collect(),
        };
        self.send(t, Payload::Detections(d));
        let tr = TracksMsg {
            t: secs(t),
            tracks: tracks
                .iter()
                .map(|tr| TrackMsg {
                    robot: self.name(tr.robot),
                    x: tr.pose.map(|p| p.x),
                    y: tr.pose.map(|p| p.y),
                    theta: tr.pose.map(|p| p.theta),
                    seen: tr.seen,
                    lost: tr.lost,
                    vx: tr.velocity.x,
                    vy: tr.velocity.y,
                })
                .collect(),
        };
        self.send(t, Payload::Tracks(tr));
    }

    /// One tick's commands.
    pub fn commands(&self, t: Duration, commands: &[Command]) {
        let msg = CommandsMsg {
            t: secs(t),
            commands: commands
                .iter()
                .enumerate()
                .map(|(i, c)| match c {
                    Command::Drive(w) => CommandMsg {
                        robot: self.name(i),
                        kind: CommandKind::Drive,
                        left: w.left,
                        right: w.right,
                        v: w.v,
                        w: w.w,
                        reason: None,
                    },
                    Command::Stop(r) => CommandMsg {
                        robot: self.name(i),
                        kind: CommandKind::Stop,
                        left: 0,
                        right: 0,
                        v: 0.0,
                        w: 0.0,
                        reason: Some(r.as_str()),
                    },
                })
                .collect(),
        };
        self.send(t, Payload::Commands(msg));
    }

    /// Robot `i` entered a stop state (`Some`) or drives again (`None`).
    pub fn safety(&self, t: Duration, i: usize, state: Option<StopReason>) {
        let msg = SafetyMsg {
            t: secs(t),
            robot: self.name(i),
            state: state.map_or("driving", StopReason::as_str),
        };
        self.send(t, Payload::Safety(msg));
    }

    /// A link's status changed.
    pub fn link(&self, t: Duration, status: &LinkStatus) {
        let msg = LinkMsg {
            t: secs(t),
            status: status.clone(),
        };
        self.send(t, Payload::Link(msg));
    }
}
