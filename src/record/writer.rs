//! The recording's writer thread: turns the session's entries into MCAP
//! messages through the Foxglove SDK (its own context, so two recordings in
//! one process never share a channel): the project's JSON channels, and
//! beside them Foxglove's well-known messages (`scene.rs`).
//!
//! The file is chunked (zstd) with a message index and summary, so Foxglove
//! seeks in it. While entries come, a chunk is closed, written and synced to
//! the disk at least once a second, so a session that is killed (or loses
//! power) loses what it had not yet handed over plus at most about a second:
//! every complete chunk reads back (`read.rs`), and `mcap recover` rebuilds
//! the index.
//!
//! Times: the session says where its time zero is on the wall clock
//! (`Payload::Start`) once its source is open; the writer holds the first
//! entries until then, so every log time is that start plus session time.

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::{mpsc, Arc};
use std::time::{Duration, Instant};

use foxglove::messages::{
    CameraCalibration, CompressedImage, FrameTransform, ImageAnnotations, PosesInFrame, SceneUpdate,
};
use foxglove::{Channel, ChannelBuilder, Context, McapAttachment, McapCompression, McapWriteOptions, RawChannel};
use serde::Serialize;

use super::msgs::{CommandsMsg, ConfigMsg, DetectionsMsg, LinkMsg, SafetyMsg, TracksMsg};
use super::scene::{self, Scene};
use super::setup::Setup;
use super::{image, schemas, RecordError, Topic};

/// What the session hands the writer.
pub(super) enum Payload {
    /// The session's time zero on the wall clock.
    Start(std::time::SystemTime),
    Detections(DetectionsMsg),
    Tracks(TracksMsg),
    Commands(CommandsMsg),
    Safety(SafetyMsg),
    Link(LinkMsg),
    Image(opencv::core::Mat),
}

/// One entry: session time and what happened.
pub(super) struct Entry {
    pub t: Duration,
    pub payload: Payload,
}

/// How often a chunk is closed (the most a killed session loses).
pub const FLUSH_EVERY: Duration = Duration::from_secs(1);
/// Entries held until the session's start is known; beyond this (a
/// session that never says), the start taken when the file was created is used.
const PENDING_MAX: usize = 4096;
/// Image times kept to match detections to (the camera may be this many
/// frames ahead of the pipeline at most: a few in the feed's channel, and
/// `image::MAX_QUEUED` waiting here).
const IMAGES_KEPT: usize = 64;
/// Target chunk size, bytes (before compression).
const CHUNK_SIZE: u64 = 1 << 20;
/// Session time between repeats of what does not change (arena, goals,
/// camera transforms and calibrations), so a reader that seeks anywhere
/// finds them within this.
const STATICS_EVERY_S: f64 = 1.0;
/// Session time between trail updates.
const TRAILS_EVERY_S: f64 = 0.5;

/// The Foxglove topics.
pub mod topics {
    /// `foxglove.SceneUpdate`: arena, goals, robots, trails.
    pub const SCENE: &str = "/scene";
    /// `foxglove.PosesInFrame`: the tracked poses.
    pub const POSES: &str = "/poses";
    /// `foxglove.FrameTransform`: floor → each camera.
    pub const TF: &str = "/tf";
    /// `foxglove.CompressedImage` (with `--record-frames`).
    pub const IMAGE: &str = "/camera/image";
    /// `foxglove.ImageAnnotations`: tag outlines on the image.
    pub const ANNOTATIONS: &str = "/camera/annotations";

    /// `foxglove.CameraCalibration` of camera `name`.
    pub fn calibration(name: &str) -> String {
        match name {
            "camera" => "/camera/calibration".into(),
            _ => format!("/cameras/{name}/calibration"),
        }
    }
}

/// What the SDK said went wrong, writing `path`.
fn mcap_error(path: &Path, e: foxglove::FoxgloveError) -> RecordError {
    RecordError::Mcap {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// The file, synced to the disk whenever the writer flushes (a chunk closed
/// is a chunk kept, power cut or not).
pub(super) struct Synced(File);

impl Write for Synced {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.write(buf)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.0.flush()?;
        self.0.sync_data()
    }
}

impl std::io::Seek for Synced {
    fn seek(&mut self, pos: std::io::SeekFrom) -> std::io::Result<u64> {
        self.0.seek(pos)
    }
}

struct Channels {
    own: BTreeMap<Topic, Arc<RawChannel>>,
    scene: Channel<SceneUpdate>,
    poses: Channel<PosesInFrame>,
    tf: Channel<FrameTransform>,
    calibrations: Vec<Channel<CameraCalibration>>,
    image: Channel<CompressedImage>,
    annotations: Channel<ImageAnnotations>,
}

/// The writer: the file, its channels and the scene's state.
pub(super) struct Writer {
    // The context outlives its channels and the file's handle.
    handle: Option<foxglove::McapWriterHandle<BufWriter<Synced>>>,
    channels: Channels,
    _context: Arc<Context>,
    scene: Scene,
    setup: Setup,
    path: PathBuf,
    /// The log times of the last camera images written: a frame's tag
    /// outlines go on its image, so only a frame whose image was written
    /// gets them. (Several: the camera's thread hands over a frame's image
    /// before its detections, and may be a few frames ahead of them.)
    images: std::collections::VecDeque<u64>,
    last_statics: Option<f64>,
    last_trails: Option<f64>,
    written: u64,
    /// Frames waiting for the writer: an image's place is given back when
    /// it is written (or fails), not while it is held before the start.
    in_flight: Option<image::InFlight>,
    /// Whether the session's start is known (metadata and statics written).
    started: bool,
    /// Entries that came before it.
    pending: Vec<Entry>,
}

impl Writer {
    /// Create `path` for the session `setup` describes (its metadata,
    /// attachments and first statics follow once its start is known);
    /// `in_flight` counts the frames handed over and not yet written.
    pub fn create(path: &Path, setup: &Setup, in_flight: Option<image::InFlight>) -> Result<Self, RecordError> {
        let mcap = |e| mcap_error(path, e);
        let file = File::create(path).map_err(|source| RecordError::Create {
            path: path.to_path_buf(),
            source,
        })?;
        let context = Context::new();
        // One compression thread (the writer's own): the default is one per
        // core, which the vision pipeline needs.
        let options = McapWriteOptions::new()
            .profile("")
            .compression(Some(McapCompression::Zstd))
            .compression_threads(0)
            .chunk_size(Some(CHUNK_SIZE));
        let handle = context
            .mcap_writer_with_options(options)
            .create(BufWriter::new(Synced(file)))
            .map_err(mcap)?;
        let mut own = BTreeMap::new();
        for topic in Topic::ALL {
            let (name, schema) = schemas::schema(topic);
            let channel = ChannelBuilder::new(topic.name())
                .context(&context)
                .message_encoding("json")
                .schema(foxglove::Schema::new(name, "jsonschema", schema))
                .build_raw()
                .map_err(mcap)?;
            own.insert(topic, channel);
        }
        let build = |topic: &str| ChannelBuilder::new(topic).context(&context);
        let channels = Channels {
            own,
            scene: build(topics::SCENE).build(),
            poses: build(topics::POSES).build(),
            tf: build(topics::TF).build(),
            calibrations: setup
                .cameras
                .iter()
                .map(|c| build(&topics::calibration(&c.name)).build())
                .collect(),
            image: build(topics::IMAGE).build(),
            annotations: build(topics::ANNOTATIONS).build(),
        };
        Ok(Self {
            handle: Some(handle),
            channels,
            _context: context,
            scene: Scene::new(setup),
            setup: setup.clone(),
            path: path.to_path_buf(),
            images: Default::default(),
            last_statics: None,
            last_trails: None,
            written: 0,
            in_flight,
            started: false,
            pending: Vec::new(),
        })
    }

    /// The session starts at `start` on the wall clock: the metadata record,
    /// the attachments, `/config`, the first statics, then the entries held
    /// until now.
    fn begin(&mut self, start: std::time::SystemTime) -> Result<(), RecordError> {
        self.setup.start = start;
        self.started = true;
        let setup = &self.setup;
        let handle = self.handle.as_ref().expect("open until finished");
        let mcap = |e| mcap_error(&self.path, e);
        let host = nix::unistd::gethostname()
            .map(|h| h.to_string_lossy().into_owned())
            .unwrap_or_default();
        handle.write_metadata("swarmrig", setup.metadata(&host)).map_err(mcap)?;
        let start = setup.unix_ns(Duration::ZERO);
        let attach = |name: String, media_type: &str, data: Cow<'_, [u8]>| {
            handle.attach(&McapAttachment {
                log_time: start,
                create_time: start,
                name,
                media_type: media_type.into(),
                data,
            })
        };
        attach(
            setup.config_path.display().to_string(),
            "application/toml",
            Cow::Borrowed(setup.config_text.as_bytes()),
        )
        .map_err(mcap)?;
        for c in &setup.cameras {
            if let (Some(file), Some(text)) = (&c.calibration_path, &c.calibration_text) {
                attach(
                    file.display().to_string(),
                    "application/toml",
                    Cow::Borrowed(text.as_bytes()),
                )
                .map_err(mcap)?;
            }
        }
        // The lab file as read at the start (the attachment's text).
        let config = ConfigMsg {
            path: self.setup.config_path.display().to_string(),
            toml: self.setup.config_text.clone(),
        };
        self.own(Topic::Config, start, &config);
        self.statics(0.0);
        for e in std::mem::take(&mut self.pending) {
            self.write(e)?;
        }
        // What the session is, on the disk before its first second is.
        self.flush()
    }

    fn own<T: Serialize>(&mut self, topic: Topic, ns: u64, msg: &T) {
        match serde_json::to_vec(msg) {
            Ok(json) => {
                self.channels.own[&topic].log_with_meta(&json, foxglove::PartialMetadata::with_log_time(ns));
                self.written += 1;
            }
            Err(error) => tracing::warn!(topic = topic.name(), %error, "message not recorded"),
        }
    }

    fn log<T: foxglove::Encode>(channel: &Channel<T>, ns: u64, msg: &T, written: &mut u64) {
        channel.log_with_time(msg, ns);
        *written += 1;
    }

    /// Arena, goals, each camera's transform and calibration, at session time `t`.
    fn statics(&mut self, t: f64) {
        let ns = self.setup.unix_ns(Duration::from_secs_f64(t));
        let ts = scene::stamp(ns);
        Self::log(&self.channels.scene, ns, &self.scene.statics(ts), &mut self.written);
        for (i, c) in self.setup.cameras.iter().enumerate() {
            if let Some(tf) = scene::transform(ts, c) {
                Self::log(&self.channels.tf, ns, &tf, &mut self.written);
            }
            if let Some(k) = scene::calibration(ts, c) {
                Self::log(&self.channels.calibrations[i], ns, &k, &mut self.written);
            }
        }
        self.last_statics = Some(t);
    }

    /// Write one entry (hold it, before the session's start is known).
    pub fn write(&mut self, e: Entry) -> Result<(), RecordError> {
        if let Payload::Start(start) = e.payload {
            if self.started {
                tracing::warn!(file = %self.path.display(), "the session's start came after the recording began on the file's creation time; its log times are off by that much");
                return Ok(());
            }
            return self.begin(start);
        }
        if !self.started {
            if self.pending.len() < PENDING_MAX {
                self.pending.push(e);
                return Ok(());
            }
            tracing::warn!(file = %self.path.display(), "no session start after {PENDING_MAX} entries: log times count from the file's creation");
            let provisional = self.setup.start;
            self.begin(provisional)?;
        }
        let ns = self.setup.unix_ns(e.t);
        let ts = scene::stamp(ns);
        match e.payload {
            Payload::Detections(m) => {
                self.own(Topic::Detections, ns, &m);
                if self.images.contains(&ns) {
                    let a = scene::annotations(ts, &self.setup, &m);
                    Self::log(&self.channels.annotations, ns, &a, &mut self.written);
                }
            }
            Payload::Tracks(m) => {
                self.own(Topic::Tracks, ns, &m);
                if self.last_statics.is_none_or(|s| m.t - s >= STATICS_EVERY_S) {
                    self.statics(m.t);
                }
                let trails = self.last_trails.is_none_or(|s| m.t - s >= TRAILS_EVERY_S);
                if trails {
                    self.last_trails = Some(m.t);
                }
                let update = self.scene.robots(ts, &m, trails);
                Self::log(&self.channels.scene, ns, &update, &mut self.written);
                Self::log(&self.channels.poses, ns, &scene::poses(ts, &m), &mut self.written);
            }
            Payload::Commands(m) => self.own(Topic::Commands, ns, &m),
            Payload::Safety(m) => self.own(Topic::Safety, ns, &m),
            Payload::Link(m) => self.own(Topic::Links, ns, &m),
            Payload::Image(mat) => {
                match image::message(ts, "camera", &mat) {
                    Ok(msg) => {
                        Self::log(&self.channels.image, ns, &msg, &mut self.written);
                        if self.images.len() == IMAGES_KEPT {
                            self.images.pop_front();
                        }
                        self.images.push_back(ns);
                    }
                    Err(error) => tracing::warn!(%error, "frame not recorded"),
                }
                if let Some(f) = &self.in_flight {
                    f.give();
                }
            }
            Payload::Start(_) => unreachable!("handled above"),
        }
        Ok(())
    }

    /// Close the open chunk and flush the file.
    pub fn flush(&mut self) -> Result<(), RecordError> {
        let handle = self.handle.as_ref().expect("open until finished");
        handle.flush().map_err(|e| mcap_error(&self.path, e))
    }

    /// Write what is held, the summary and footer; returns the messages written.
    pub fn finish(mut self) -> Result<u64, RecordError> {
        if !self.started {
            let provisional = self.setup.start;
            self.begin(provisional)?;
        }
        let handle = self.handle.take().expect("open until finished");
        let mut file = handle.close().map_err(|e| mcap_error(&self.path, e))?;
        file.flush().map_err(|source| RecordError::Write {
            path: self.path.clone(),
            source,
        })?;
        Ok(self.written)
    }
}

/// The writer thread's loop: write entries as they come, close a chunk
/// once a second while they keep coming (and when they pause), finish the
/// file when every sender is gone.
pub(super) fn run(writer: Writer, rx: mpsc::Receiver<Entry>) -> Result<u64, RecordError> {
    let path = writer.path.clone();
    let result = write_all(writer, rx);
    if let Err(e) = &result {
        // Said at once: the session goes on, unrecorded, and fails at its end.
        tracing::error!(file = %path.display(), error = %crate::errors::chain(e), "recording failed; the session is no longer recorded");
    }
    result
}

fn write_all(mut writer: Writer, rx: mpsc::Receiver<Entry>) -> Result<u64, RecordError> {
    let mut last_flush = Instant::now();
    let mut dirty = false;
    loop {
        match rx.recv_timeout(FLUSH_EVERY) {
            Ok(e) => {
                writer.write(e)?;
                dirty = true;
            }
            Err(mpsc::RecvTimeoutError::Timeout) => {}
            Err(mpsc::RecvTimeoutError::Disconnected) => break,
        }
        if dirty && last_flush.elapsed() >= FLUSH_EVERY {
            writer.flush()?;
            last_flush = Instant::now();
            dirty = false;
        }
    }
    writer.finish()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::record::msgs::TrackMsg;
    use std::time::{SystemTime, UNIX_EPOCH};

    fn setup(start: SystemTime) -> Setup {
        Setup {
            lab: "test".into(),
            config_path: "lab.toml".into(),
            config_text: "[lab]\n".into(),
            arena: [1.0, 1.0],
            teams: Vec::new(),
            robots: Vec::new(),
            cameras: Vec::new(),
            controller: "go-to-goal".into(),
            start,
        }
    }

    /// Entries that come before the session's start wait for it: their log
    /// times, and the metadata's start, are the start the session gave.
    #[test]
    fn log_times_count_from_the_start_the_session_gives() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.mcap");
        let created = UNIX_EPOCH + Duration::from_secs(1_000);
        let start = UNIX_EPOCH + Duration::from_secs(2_000);
        let mut w = Writer::create(&path, &setup(created), None).unwrap();
        let tracks = |t: f64| Entry {
            t: Duration::from_secs_f64(t),
            payload: Payload::Tracks(TracksMsg {
                t,
                tracks: vec![TrackMsg {
                    robot: "a".into(),
                    x: Some(0.5),
                    y: Some(0.5),
                    theta: Some(0.0),
                    seen: true,
                    lost: false,
                    vx: 0.0,
                    vy: 0.0,
                }],
            }),
        };
        w.write(tracks(0.5)).unwrap();
        w.write(Entry {
            t: Duration::ZERO,
            payload: Payload::Start(start),
        })
        .unwrap();
        w.write(tracks(1.5)).unwrap();
        w.finish().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let times: Vec<u64> = mcap::MessageStream::new(&bytes)
            .unwrap()
            .map(Result::unwrap)
            .filter(|m| m.channel.topic == "/tracks")
            .map(|m| m.log_time)
            .collect();
        assert_eq!(times, [2_000_500_000_000, 2_001_500_000_000]);
        let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
        let meta = mcap::read::metadata(&bytes, &summary.metadata_indexes[0]).unwrap();
        assert_eq!(meta.metadata["start_unix_ns"], "2000000000000");
        assert!(summary.chunk_indexes.iter().all(|c| c.compression == "zstd"));
    }

    /// The camera's thread runs ahead: images of frames 1 and 2 come before
    /// frame 1's detections. Both frames still get their tag outlines.
    #[test]
    fn tag_outlines_find_their_image_when_the_camera_runs_ahead() {
        use crate::record::msgs::{DetectionMsg, DetectionsMsg};
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.mcap");
        let mut w = Writer::create(&path, &setup(UNIX_EPOCH + Duration::from_secs(5)), None).unwrap();
        let image = || opencv::core::Mat::new_rows_cols_with_default(8, 8, opencv::core::CV_8UC3, 0.into()).unwrap();
        let detections = |t: f64| {
            Payload::Detections(DetectionsMsg {
                t,
                detections: vec![DetectionMsg {
                    id: 1,
                    decision_margin: 50.0,
                    corners: [[1.0, 1.0], [5.0, 1.0], [5.0, 5.0], [1.0, 5.0]],
                }],
            })
        };
        let at = |t: f64, payload| Entry {
            t: Duration::from_secs_f64(t),
            payload,
        };
        for e in [
            at(0.0, Payload::Start(UNIX_EPOCH + Duration::from_secs(5))),
            at(0.1, Payload::Image(image())),
            at(0.2, Payload::Image(image())),
            at(0.1, detections(0.1)),
            at(0.2, detections(0.2)),
            at(0.3, detections(0.3)),
        ] {
            w.write(e).unwrap();
        }
        w.finish().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let count = |topic: &str| {
            mcap::MessageStream::new(&bytes)
                .unwrap()
                .filter(|m| m.as_ref().unwrap().channel.topic == topic)
                .count()
        };
        assert_eq!(
            (count(topics::IMAGE), count(topics::ANNOTATIONS)),
            (2, 2),
            "none for frame 3: no image"
        );
    }

    /// A session that never says when it started: the file still finishes,
    /// on the start taken when it was created.
    #[test]
    fn without_a_start_the_creation_time_is_used() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.mcap");
        let created = UNIX_EPOCH + Duration::from_secs(1_000);
        let w = Writer::create(&path, &setup(created), None).unwrap();
        w.finish().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
        let meta = mcap::read::metadata(&bytes, &summary.metadata_indexes[0]).unwrap();
        assert_eq!(meta.metadata["start_unix_ns"], "1000000000000");
    }
}
