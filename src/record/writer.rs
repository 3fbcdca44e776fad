//! The recording's writer thread: turns the session's entries into MCAP
//! messages through the Foxglove SDK (its own context, so two recordings in
//! one process never share a channel): the project's JSON channels, and
//! beside them Foxglove's well-known messages (`scene.rs`).
//!
//! The file is chunked (zstd) with a message index and summary, so Foxglove
//! seeks in it. A chunk is closed and written at least once a second, so a
//! session that is killed loses at most its last second: every complete
//! chunk reads back (`read.rs`), and `mcap recover` rebuilds the index.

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
    Config(ConfigMsg),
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
    handle: Option<foxglove::McapWriterHandle<BufWriter<File>>>,
    channels: Channels,
    _context: Arc<Context>,
    scene: Scene,
    setup: Setup,
    path: PathBuf,
    /// Whether tag outlines go on the image: frames are recorded, from the
    /// one camera (several cameras' frames are not recorded).
    annotate: bool,
    last_statics: Option<f64>,
    last_trails: Option<f64>,
    written: u64,
}

impl Writer {
    /// Create `path` and write the metadata, attachments and first statics;
    /// `frames`: the camera's frames are recorded.
    pub fn create(path: &Path, setup: &Setup, frames: bool) -> Result<Self, RecordError> {
        let mcap = |e: foxglove::FoxgloveError| RecordError::Mcap {
            path: path.to_path_buf(),
            message: e.to_string(),
        };
        let file = File::create(path).map_err(|source| RecordError::Create {
            path: path.to_path_buf(),
            source,
        })?;
        let context = Context::new();
        let options = McapWriteOptions::new()
            .profile("")
            .compression(Some(McapCompression::Zstd))
            .chunk_size(Some(CHUNK_SIZE));
        let handle = context
            .mcap_writer_with_options(options)
            .create(BufWriter::new(file))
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
            if let Some(file) = &c.calibration_path {
                match std::fs::read(file) {
                    Ok(bytes) => {
                        attach(file.display().to_string(), "application/toml", Cow::Owned(bytes)).map_err(mcap)?
                    }
                    Err(error) => tracing::warn!(file = %file.display(), %error, "calibration not attached"),
                }
            }
        }
        let mut w = Self {
            handle: Some(handle),
            channels,
            _context: context,
            scene: Scene::new(setup),
            setup: setup.clone(),
            path: path.to_path_buf(),
            annotate: frames && setup.cameras.len() <= 1,
            last_statics: None,
            last_trails: None,
            written: 0,
        };
        w.statics(0.0);
        w.flush()?;
        Ok(w)
    }

    fn err(&self, e: foxglove::FoxgloveError) -> RecordError {
        RecordError::Mcap {
            path: self.path.clone(),
            message: e.to_string(),
        }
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

    /// Write one entry.
    pub fn write(&mut self, e: Entry) {
        let ns = self.setup.unix_ns(e.t);
        let ts = scene::stamp(ns);
        match e.payload {
            Payload::Config(m) => self.own(Topic::Config, ns, &m),
            Payload::Detections(m) => {
                self.own(Topic::Detections, ns, &m);
                if self.annotate {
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
            Payload::Image(mat) => match image::message(ts, "camera", &mat) {
                Ok(msg) => Self::log(&self.channels.image, ns, &msg, &mut self.written),
                Err(error) => tracing::warn!(%error, "frame not recorded"),
            },
        }
    }

    /// Close the open chunk and flush the file.
    pub fn flush(&mut self) -> Result<(), RecordError> {
        let handle = self.handle.as_ref().expect("open until finished");
        handle.flush().map_err(|e| self.err(e))
    }

    /// Write the summary and footer; returns the messages written.
    pub fn finish(mut self) -> Result<u64, RecordError> {
        let handle = self.handle.take().expect("open until finished");
        let mut file = handle.close().map_err(|e| self.err(e))?;
        file.flush().map_err(|source| RecordError::Create {
            path: self.path.clone(),
            source,
        })?;
        Ok(self.written)
    }
}

/// The writer thread's loop: write entries as they come, close a chunk
/// once a second while they keep coming (and when they pause), finish the
/// file when every sender is gone.
pub(super) fn run(
    mut writer: Writer,
    rx: mpsc::Receiver<Entry>,
    in_flight: Option<image::InFlight>,
) -> Result<u64, RecordError> {
    let mut last_flush = Instant::now();
    let mut dirty = false;
    loop {
        match rx.recv_timeout(FLUSH_EVERY) {
            Ok(e) => {
                let image = matches!(e.payload, Payload::Image(_));
                writer.write(e);
                if let (true, Some(f)) = (image, &in_flight) {
                    f.give();
                }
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
