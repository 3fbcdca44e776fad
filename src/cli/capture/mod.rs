//! `swarmrig capture`: calibration input grabbed from the configured live
//! camera (set as `[camera]` asks): chessboard views for `calibrate
//! intrinsics`, a floor image for `calibrate floor`.

mod chessboard;
mod floor;
mod view;

use std::path::Path;

use anyhow::{Context, Result};
use opencv::core::Mat;
use opencv::imgcodecs;

use crate::camera::ReferenceMarker;
use crate::config::Settings;
use crate::frames::FrameSource;
use crate::vision::{Detection, TagDetector};

/// Capture subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum Command {
    /// Keep chessboard views that are sharp, still and new until there are
    /// enough covering the image; optionally calibrate on them.
    Chessboard(chessboard::Args),
    /// A floor image (the mean of several frames) with the reference markers found listed.
    Floor(floor::Args),
}

/// Run.
pub fn run(cmd: Command) -> Result<()> {
    match cmd {
        Command::Chessboard(a) => chessboard::run(a),
        Command::Floor(a) => floor::run(a),
    }
}

/// Write `image` to `path` (the format its extension names), or say why not.
pub(crate) fn write_image(path: &Path, image: &Mat) -> Result<()> {
    let name = path
        .to_str()
        .ok_or_else(|| anyhow::anyhow!("{}: OpenCV writes only UTF-8 paths", path.display()))?;
    let written = imgcodecs::imwrite_def(name, image).with_context(|| format!("writing {}", path.display()))?;
    if !written {
        return Err(anyhow::anyhow!(
            "{}: OpenCV could not write an image there",
            path.display()
        ));
    }
    Ok(())
}

/// A floor image from the configured camera.
pub(crate) struct FloorImage {
    /// The mean of the frames, as decoded.
    pub mean: Mat,
    /// How many frames it averages.
    pub frames: usize,
    /// The camera.
    pub source: String,
    /// The reference markers found in it.
    pub found: Vec<Detection>,
}

/// Open the configured camera (set as `[camera]` asks), average `frames`
/// frames, and find the reference markers in the mean with the config's
/// detector.
pub(crate) fn floor_image(settings: &Settings, refs: &[ReferenceMarker], frames: usize) -> Result<FloorImage> {
    let mut source = FrameSource::open_camera(&settings.camera)?;
    let (mean, n) = source.average(frames)?;
    tracing::info!(frames = n, source = %source.describe(), "floor image averaged");
    let gray = crate::frames::to_gray(&mean)?;
    let mut det = TagDetector::new(&settings.detector)?;
    let found = det
        .detect(&gray)?
        .into_iter()
        .filter(|d| refs.iter().any(|m| m.id == d.id))
        .collect();
    Ok(FloorImage {
        mean,
        frames: n,
        source: source.describe().to_string(),
        found,
    })
}
