//! `swarmrig replay VIDEO --config FILE [--calibration FILE] [--speed 1|max] [--dry-run]
//! [--record FILE.mcap]`: recorded footage through the same pipeline as a live session.

use std::io::IsTerminal;
use std::path::PathBuf;

use anyhow::Result;

use super::{session, BadInput, Format};
use crate::config::{self, Overrides};
use crate::link::LinkKind;
use crate::runtime::{SessionOptions, Speed};

/// Arguments.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// A video file, an image folder, or a fixture folder (holding `video.avi`
    /// and `camera.toml`). Defaults to the config's camera source.
    #[arg(conflicts_with = "log")]
    pub video: Option<PathBuf>,
    /// Re-run the controller on the tracked poses of a recording (`--record`)
    /// instead of footage: the config's controller, drive and safety decide anew.
    #[arg(long, value_name = "FILE.mcap")]
    pub log: Option<PathBuf>,
    /// The lab config.
    #[arg(long)]
    pub config: PathBuf,
    /// Calibration file; overrides the config (and a fixture folder's `camera.toml`).
    #[arg(long)]
    pub calibration: Option<PathBuf>,
    /// Pacing: a multiple of real time (`1`, `0.5`, `4`) or `max`.
    #[arg(long, default_value = "1", value_parser = parse_speed)]
    pub speed: Speed,
    /// Print commands instead of transmitting them.
    #[arg(long, conflicts_with = "sim")]
    pub dry_run: bool,
    /// Drive simulated robots.
    #[arg(long)]
    pub sim: bool,
    /// Controller, overriding `controller.kind`.
    #[arg(long, value_parser = super::controller_names())]
    pub controller: Option<String>,
    /// Recording.
    #[command(flatten)]
    pub record: session::RecordArgs,
    /// The live view.
    #[command(flatten)]
    pub view: session::ViewArgs,
    /// Summary format (text on stderr, or JSON as the last stdout line).
    #[arg(long, value_enum, default_value_t = Format::Text)]
    pub format: Format,
}

/// Parse `--speed`.
pub fn parse_speed(s: &str) -> Result<Speed, String> {
    if s == "max" {
        return Ok(Speed::Max);
    }
    match s.parse::<f64>() {
        Ok(k) if (0.001..=1000.0).contains(&k) => Ok(Speed::Realtime(k)),
        _ => Err(format!(
            "expected a multiple of real time in [0.001, 1000] or `max`, got `{s}`"
        )),
    }
}

/// Run.
pub fn run(args: Args) -> Result<()> {
    let mut overrides = Overrides {
        calibration: args.calibration.clone(),
        controller: args.controller.clone(),
        ..Default::default()
    };
    if let Some(v) = &args.video {
        if !v.exists() {
            return Err(BadInput(format!("{}: no such file or folder", v.display())).into());
        }
        let fixture_video = v.join("video.avi");
        if v.is_dir() && fixture_video.is_file() {
            overrides.source = Some(fixture_video.to_string_lossy().into_owned());
            let cam = v.join("camera.toml");
            if overrides.calibration.is_none() && cam.is_file() {
                tracing::info!(calibration = %cam.display(), "using the fixture's own calibration");
                overrides.calibration = Some(cam);
            }
        } else {
            overrides.source = Some(v.to_string_lossy().into_owned());
        }
    }
    if args.dry_run {
        overrides.force_link = Some(LinkKind::DryRun);
    } else if args.sim {
        overrides.force_link = Some(LinkKind::Sim);
    }
    args.view.apply(&mut overrides);
    let mut settings = config::load(&args.config, &overrides)?;
    if !settings.cameras.is_empty() {
        if args.video.is_some() || args.log.is_some() {
            // One video (or a recording) replaces the lab's cameras.
            tracing::info!(
                cameras = settings.cameras.len(),
                "[[cameras]] left out: replaying one source"
            );
            settings.cameras.clear();
        } else if args.speed != Speed::Realtime(1.0) {
            return Err(BadInput(format!(
                "--speed: the [[cameras]] of {} replay in real time only (fused by capture time); drop --speed, or replay one camera's video",
                args.config.display()
            ))
            .into());
        }
    }
    let mut opts = SessionOptions {
        speed: args.speed,
        ..Default::default()
    };
    if let Some(path) = &args.log {
        if let Some(record) = &args.record.record {
            super::refuse_overwriting("--record", record, &[path])?;
        }
        opts.log = Some(track_log(path, &settings)?);
    }
    // As fast as possible over footage: a progress bar over its frames (on
    // a terminal that is not also showing the commands).
    let footage = match &settings.camera.source {
        _ if args.speed != Speed::Max || opts.log.is_some() => None,
        _ if !std::io::stderr().is_terminal() || std::io::stdout().is_terminal() => None,
        crate::frames::CameraSource::Video(_) | crate::frames::CameraSource::Images(_) => {
            crate::frames::FrameSource::open(&settings.camera.source, None)
                .ok()
                .and_then(|s| s.frame_count())
        }
        _ => None,
    };
    let outputs = session::Outputs {
        truth: None,
        record: args.record.clone(),
        progress: footage,
    };
    session::run_blocking(settings, opts, args.format, &outputs)
}

/// The recorded tracks of `path` as the session reads them. The recording
/// is read through once first, as a stream (never whole): a recording
/// without tracks, with times out of order, or without a configured robot
/// is refused before any robot moves. The session then streams it again.
fn track_log(path: &std::path::Path, settings: &crate::config::Settings) -> Result<crate::runtime::TrackLog> {
    let names: Vec<String> = settings.robots.iter().map(|r| r.name.clone()).collect();
    let mut frames = 0u64;
    for frame in recorded_frames(path, names.clone())? {
        frame.map_err(BadInput)?;
        frames += 1;
    }
    if frames == 0 {
        return Err(BadInput(format!("{}: the recording holds no tracks", path.display())).into());
    }
    // No more than were checked, should the file have grown since.
    Ok(crate::runtime::TrackLog::new(
        format!("recording {}", path.display()),
        Box::new(recorded_frames(path, names)?.take(frames as usize)),
    ))
}

/// The frames of recording `path` as the tracks of `names`, streamed.
fn recorded_frames(path: &std::path::Path, names: Vec<String>) -> Result<crate::runtime::TrackStream> {
    use crate::record::read::{self, Item};
    let shown = path.display().to_string();
    let reader = read::open(path).map_err(|e| BadInput(format!("{shown}: {:#}", anyhow::Error::new(e))))?;
    let frames = reader.filter_map(move |item| match item {
        Ok(Item::Tracks(t, tracks)) => Some(
            read::tracks_for(&tracks, &names)
                .map(|tracks| (t, tracks))
                .map_err(|e| format!("{shown}: at {:.3} s: {e}", t.as_secs_f64())),
        ),
        Ok(_) => None,
        Err(e) => Some(Err(format!("{:#}", anyhow::Error::new(e)))),
    });
    Ok(Box::new(frames))
}
