//! `swarmrig calibrate floor`: the camera pose above the floor from
//! reference markers at known positions.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use opencv::imgcodecs;
use opencv::prelude::*;
use serde::Deserialize;

use super::BadInput;
use crate::camera::{Calibration, ReferenceMarker};
use crate::config::DetectorSettings;
use crate::frames::FrameSource;
use crate::vision::floor_calib::{calibrate_floor, FloorCalibError};
use crate::vision::{Detection, TagDetector};

/// Calibration subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum Command {
    /// Estimate the floor pose and homography from reference markers.
    Floor(FloorArgs),
}

/// `calibrate floor`.
#[derive(Debug, clap::Args)]
pub struct FloorArgs {
    /// An image showing the reference markers.
    #[arg(long, conflicts_with = "video", required_unless_present = "video")]
    pub image: Option<PathBuf>,
    /// A video; its first frames that show the markers are used.
    #[arg(long)]
    pub video: Option<PathBuf>,
    /// Reference markers: `[[marker]] id x y size` (metres).
    #[arg(long)]
    pub reference: PathBuf,
    /// Calibration file providing the intrinsics.
    #[arg(long)]
    pub intrinsics: Option<PathBuf>,
    /// Output calibration file.
    #[arg(long)]
    pub out: PathBuf,
    /// Refuse when the RMS residual exceeds this, mm.
    #[arg(long, default_value_t = 5.0)]
    pub max_rms_mm: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct References {
    marker: Vec<ReferenceMarker>,
}

fn load_references(path: &Path) -> Result<Vec<ReferenceMarker>> {
    let text = std::fs::read_to_string(path).map_err(|e| BadInput(format!("{}: {e}", path.display())))?;
    let r: References = toml::from_str(&text).map_err(|e| BadInput(format!("{}: {e}", path.display())))?;
    Ok(r.marker)
}

fn detect_refs(args: &FloorArgs, refs: &[ReferenceMarker]) -> Result<Vec<Detection>> {
    let mut det = TagDetector::new(&DetectorSettings::default())?;
    let is_ref = |d: &Detection| refs.iter().any(|m| m.id == d.id);
    if let Some(img) = &args.image {
        if !img.is_file() {
            return Err(BadInput(format!("{}: no such file", img.display())).into());
        }
        let gray = imgcodecs::imread(img.as_os_str(), imgcodecs::IMREAD_GRAYSCALE)?;
        if gray.empty() {
            return Err(BadInput(format!("{}: not an image OpenCV can read", img.display())).into());
        }
        return Ok(det.detect(&gray)?.into_iter().filter(is_ref).collect());
    }
    let video = args.video.as_ref().expect("clap requires one");
    let mut src = FrameSource::open_video(video).with_context(|| format!("reading {}", video.display()))?;
    let mut best: Vec<Detection> = Vec::new();
    for _ in 0..60 {
        let Some(frame) = src.next_frame()? else { break };
        let found: Vec<Detection> = det.detect(&frame.gray)?.into_iter().filter(is_ref).collect();
        if found.len() > best.len() {
            best = found;
        }
        if best.len() == refs.len() {
            break;
        }
    }
    Ok(best)
}

/// Run.
pub fn run(cmd: Command) -> Result<()> {
    match cmd {
        Command::Floor(args) => {
            let refs = load_references(&args.reference)?;
            let Some(intr) = &args.intrinsics else {
                return Err(BadInput(
                    "--intrinsics is required: give a calibration file with the camera's intrinsics \
                     (homography-only floor calibration is not implemented yet)"
                        .into(),
                )
                .into());
            };
            let intrinsics = Calibration::load(intr)?;
            let detections = detect_refs(&args, &refs)?;
            let result = match calibrate_floor(&intrinsics, &refs, &detections, args.max_rms_mm) {
                Ok(r) => r,
                Err(
                    e @ (FloorCalibError::TooFew { .. }
                    | FloorCalibError::Degenerate { .. }
                    | FloorCalibError::Rms { .. }),
                ) => return Err(BadInput(format!("floor calibration refused: {e}")).into()),
                Err(e) => return Err(e.into()),
            };
            for r in &result.residuals {
                println!("marker {:>4}: residual {:.2} mm", r.id, r.mm);
            }
            println!("RMS {:.2} mm over {} markers", result.rms_mm, result.residuals.len());
            result
                .calibration
                .save(&args.out)
                .with_context(|| format!("writing {}", args.out.display()))?;
            println!("wrote {}", args.out.display());
            Ok(())
        }
    }
}
