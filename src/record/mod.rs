//! Session recording: an MCAP file (opens in Foxglove) with one JSON channel
//! per kind of event, each with its JSON schema (`schemas.rs`).
//!
//! | topic | what, when |
//! |---|---|
//! | `/config` | the lab file as read, once at the start |
//! | `/detections` | every frame's AprilTag detections |
//! | `/tracks` | every frame's tracked poses |
//! | `/commands` | every tick's command per robot |
//! | `/safety` | a robot entering a stop state (reason) or driving again |
//! | `/links` | a hardware link's status, when it changes |
//! | `/camera/image` | with `--record-frames`: every frame, JPEG (`foxglove.CompressedImage`) |
//!
//! Log times are the session's time (capture time of frames, tick times) in
//! nanoseconds. The session hands entries to a writer thread over a bounded
//! channel (an entry that does not fit is dropped and counted, never
//! queued without bound); the writer writes messages straight into the
//! data section (no chunks) and flushes whenever it has caught up, so a
//! session that is killed leaves a file whose messages up to the last flush
//! read back. A session that ends normally finishes the file with its
//! summary and footer.

mod image;
pub mod read;
pub mod report;
mod schemas;

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{mpsc, Arc};
use std::time::Duration;

use serde::{Deserialize, Serialize};

use crate::link::manager::LinkStatus;
use crate::link::{Command, StopReason};
use crate::vision::{Detection, Track};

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
    /// `/camera/image` (only when frames are recorded).
    Frames,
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
            Topic::Frames => image::TOPIC,
        }
    }
}

/// `/config`.
#[derive(Debug, Serialize, Deserialize)]
pub struct ConfigMsg {
    /// The lab file.
    pub path: String,
    /// Its text.
    pub toml: String,
}

/// `/detections`.
#[derive(Debug, Serialize)]
pub struct DetectionsMsg {
    /// Capture time, seconds.
    pub t: f64,
    /// The detections.
    pub detections: Vec<DetectionMsg>,
}

/// One detection.
#[derive(Debug, Serialize)]
pub struct DetectionMsg {
    /// Tag id.
    pub id: u32,
    /// Decision margin.
    pub decision_margin: f32,
    /// Corners, pixels (AprilTag convention).
    pub corners: [[f64; 2]; 4],
}

/// `/tracks`.
#[derive(Debug, Serialize, Deserialize)]
pub struct TracksMsg {
    /// Capture time, seconds.
    pub t: f64,
    /// One per robot.
    pub tracks: Vec<TrackMsg>,
}

/// One robot's track.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrackMsg {
    /// Robot name.
    pub robot: String,
    /// Floor position, metres (absent if never seen).
    pub x: Option<f64>,
    /// Floor position, metres.
    pub y: Option<f64>,
    /// Heading, radians.
    pub theta: Option<f64>,
    /// Seen in this frame.
    pub seen: bool,
    /// Lost (unseen for longer than the loss timeout).
    pub lost: bool,
    /// Velocity estimate, m/s.
    pub vx: f64,
    /// Velocity estimate, m/s.
    pub vy: f64,
}

/// `/commands`.
#[derive(Debug, Serialize)]
pub struct CommandsMsg {
    /// Tick time, seconds.
    pub t: f64,
    /// One per robot.
    pub commands: Vec<CommandMsg>,
}

/// One robot's command.
#[derive(Debug, Serialize)]
pub struct CommandMsg {
    /// Robot name.
    pub robot: String,
    /// `drive` or `stop`.
    pub kind: &'static str,
    /// Left wheel, steps/s.
    pub left: i32,
    /// Right wheel, steps/s.
    pub right: i32,
    /// Forward speed, m/s.
    pub v: f64,
    /// Turn rate, rad/s.
    pub w: f64,
    /// Why it is stopped (stops only).
    pub reason: Option<&'static str>,
}

/// `/safety`.
#[derive(Debug, Serialize)]
pub struct SafetyMsg {
    /// Tick time, seconds.
    pub t: f64,
    /// Robot name.
    pub robot: String,
    /// The stop reason it entered, or `driving` when it moves again.
    pub state: &'static str,
}

/// `/links`.
#[derive(Debug, Serialize)]
pub struct LinkMsg {
    /// Session time, seconds.
    pub t: f64,
    /// The status.
    #[serde(flatten)]
    pub status: LinkStatus,
}

struct Entry {
    topic: Topic,
    t: Duration,
    payload: Payload,
}

/// What an entry carries: a message ready to write, or a frame to compress first.
enum Payload {
    Json(Vec<u8>),
    Image(opencv::core::Mat),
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
    /// Create `path` and start writing; `robots` names the robots in order,
    /// and `frames` adds the camera's frames (JPEG) to the recording.
    pub fn create(path: &Path, robots: &[String], frames: bool) -> Result<Self, RecordError> {
        let file = File::create(path).map_err(|source| RecordError::Create {
            path: path.to_path_buf(),
            source,
        })?;
        let mcap_err = |e: mcap::McapError| RecordError::Mcap {
            path: path.to_path_buf(),
            message: e.to_string(),
        };
        let mut writer = mcap::WriteOptions::new()
            .use_chunks(false)
            .profile("")
            .create(BufWriter::new(file))
            .map_err(mcap_err)?;
        let mut ids = BTreeMap::new();
        let extra = frames.then_some(Topic::Frames);
        for topic in Topic::ALL.into_iter().chain(extra) {
            let (name, schema) = schemas::schema(topic);
            let schema_id = writer
                .add_schema(name, "jsonschema", schema.as_bytes())
                .map_err(mcap_err)?;
            let id = writer
                .add_channel(schema_id, topic.name(), "json", &BTreeMap::new())
                .map_err(mcap_err)?;
            ids.insert(topic, id);
        }
        writer.flush().map_err(mcap_err)?;
        let (tx, rx) = mpsc::sync_channel::<Entry>(QUEUE);
        let file_path = path.to_path_buf();
        let in_flight = frames.then(image::InFlight::default);
        let writer_in_flight = in_flight.clone();
        let thread = std::thread::Builder::new()
            .name("recorder".into())
            .spawn(move || {
                let err = |e: mcap::McapError| RecordError::Mcap {
                    path: file_path.clone(),
                    message: e.to_string(),
                };
                let mut sequence = 0u32;
                let mut written = 0u64;
                while let Ok(first) = rx.recv() {
                    let mut next = Some(first);
                    // Write everything queued, then flush: the file is
                    // readable up to here if the process dies.
                    while let Some(e) = next {
                        next = rx.try_recv().ok();
                        let json = match e.payload {
                            Payload::Json(json) => json,
                            Payload::Image(mat) => {
                                if let Some(f) = &writer_in_flight {
                                    f.give();
                                }
                                match image::message(e.t, &mat) {
                                    Ok(json) => json,
                                    Err(error) => {
                                        tracing::warn!(%error, "frame not recorded");
                                        continue;
                                    }
                                }
                            }
                        };
                        sequence = sequence.wrapping_add(1);
                        let ns = e.t.as_nanos() as u64;
                        let header = mcap::records::MessageHeader {
                            channel_id: ids[&e.topic],
                            sequence,
                            log_time: ns,
                            publish_time: ns,
                        };
                        writer.write_to_known_channel(&header, &json).map_err(err)?;
                        written += 1;
                    }
                    writer.flush().map_err(err)?;
                }
                writer.finish().map_err(err)?;
                Ok(written)
            })
            .map_err(RecordError::Thread)?;
        Ok(Self {
            recorder: Recorder {
                tx,
                dropped: Arc::new(AtomicU64::new(0)),
                names: Arc::new(robots.to_vec()),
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
        let dropped = self.recorder.dropped.load(Ordering::Relaxed);
        drop(self.recorder);
        match self.thread.join() {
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
    fn send<T: Serialize>(&self, topic: Topic, t: Duration, msg: &T) {
        let Ok(json) = serde_json::to_vec(msg) else { return };
        let payload = Payload::Json(json);
        if self.tx.try_send(Entry { topic, t, payload }).is_err() {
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
            topic: Topic::Frames,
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

    /// The lab file.
    pub fn config(&self, path: &Path) {
        let toml = std::fs::read_to_string(path).unwrap_or_default();
        let msg = ConfigMsg {
            path: path.display().to_string(),
            toml,
        };
        self.send(Topic::Config, Duration::ZERO, &msg);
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
        self.send(Topic::Detections, t, &d);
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
        self.send(Topic::Tracks, t, &tr);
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
                        kind: "drive",
                        left: w.left,
                        right: w.right,
                        v: w.v,
                        w: w.w,
                        reason: None,
                    },
                    Command::Stop(r) => CommandMsg {
                        robot: self.name(i),
                        kind: "stop",
                        left: 0,
                        right: 0,
                        v: 0.0,
                        w: 0.0,
                        reason: Some(r.as_str()),
                    },
                })
                .collect(),
        };
        self.send(Topic::Commands, t, &msg);
    }

    /// Robot `i` entered a stop state (`Some`) or drives again (`None`).
    pub fn safety(&self, t: Duration, i: usize, state: Option<StopReason>) {
        let msg = SafetyMsg {
            t: secs(t),
            robot: self.name(i),
            state: state.map_or("driving", StopReason::as_str),
        };
        self.send(Topic::Safety, t, &msg);
    }

    /// A link's status changed.
    pub fn link(&self, t: Duration, status: &LinkStatus) {
        let msg = LinkMsg {
            t: secs(t),
            status: status.clone(),
        };
        self.send(Topic::Links, t, &msg);
    }
}
