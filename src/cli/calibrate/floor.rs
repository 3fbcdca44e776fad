//! `swarmrig calibrate floor`: the camera pose above the floor from
//! reference markers at known positions (or, without intrinsics, the floor
//! homography alone).

use std::path::PathBuf;

use anyhow::{Context, Result};
use opencv::imgcodecs;
use opencv::prelude::*;
use serde::Serialize;

use crate::camera::{Calibration, ReferenceMarker};
use crate::cli::{BadInput, Format};
use crate::config::Settings;
use crate::frames::FrameSource;
use crate::vision::floor_calib::{calibrate_floor, FloorCalibError};
use crate::vision::{Detection, DetectorSettings, TagDetector};

/// `calibrate floor`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// An image showing the reference markers.
    #[arg(long, conflicts_with_all = ["video", "config"], required_unless_present_any = ["video", "config"])]
    pub image: Option<PathBuf>,
    /// A video; its first frames that show the markers are used.
    #[arg(long, conflicts_with = "config")]
    pub video: Option<PathBuf>,
    /// A lab config: its camera (set as `[camera]` asks) is read directly,
    /// the mean of `--frames` frames used, and its calibration file's
    /// intrinsics used unless `--intrinsics` names others.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// With `--config`: how many frames to average.
    #[arg(long, default_value_t = 30, requires = "config")]
    pub frames: usize,
    /// Reference markers: `[[marker]] id x y size` (metres).
    #[arg(long)]
    pub reference: PathBuf,
    /// The camera's intrinsics: a swarmrig calibration, a ROS camera_info
    /// YAML or an OpenCV FileStorage file. Without it only the floor
    /// homography is estimated (distortion and parallax uncorrected).
    #[arg(long)]
    pub intrinsics: Option<PathBuf>,
    /// Output calibration file.
    #[arg(long)]
    pub out: PathBuf,
    /// Refuse when the RMS residual exceeds this, mm.
    #[arg(long, default_value_t = 5.0)]
    pub max_rms_mm: f64,
    /// Report format on stdout.
    #[arg(long, value_enum, default_value_t = Format::Text)]
    pub format: Format,
}

/// One reference marker's residual.
#[derive(Debug, Serialize)]
pub struct MarkerResidual {
    /// Tag id.
    pub id: u32,
    /// Distance between its known and its estimated floor position, mm.
    pub residual_mm: f64,
}

/// What `calibrate floor` did.
#[derive(Debug, Serialize)]
pub struct FloorReport {
    /// The image, video or camera read.
    pub source: String,
    /// Each reference marker used.
    pub markers: Vec<MarkerResidual>,
    /// RMS residual, mm.
    pub rms_mm: f64,
    /// Whether only the homography was estimated (no intrinsics).
    pub homography_only: bool,
    /// The file written.
    pub wrote: String,
}

impl std::fmt::Display for FloorReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        for m in &self.markers {
            writeln!(f, "marker {:>4}: residual {:.2} mm", m.id, m.residual_mm)?;
        }
        writeln!(f, "RMS {:.2} mm over {} markers", self.rms_mm, self.markers.len())?;
        if self.homography_only {
            writeln!(f, "homography only: distortion and parallax stay uncorrected")?;
        }
        writeln!(f, "wrote {}", self.wrote)
    }
}

/// Detections of the reference markers, and the image size.
fn detect_refs(
    args: &Args,
    refs: &[ReferenceMarker],
    settings: Option<&Settings>,
) -> Result<(Vec<Detection>, (u32, u32))> {
    if let Some(settings) = settings {
        // The configured camera, and the config's detector (floor_image's own).
        let floor = crate::cli::capture::floor_image(settings, refs, args.frames)?;
        return Ok((floor.found, (floor.mean.cols() as u32, floor.mean.rows() as u32)));
    }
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
        let size = (gray.cols() as u32, gray.rows() as u32);
        return Ok((det.detect(&gray)?.into_iter().filter(is_ref).collect(), size));
    }
    let video = args.video.as_ref().expect("clap requires one");
    let mut src = FrameSource::open_video(video).with_context(|| format!("reading {}", video.display()))?;
    let mut best: Vec<Detection> = Vec::new();
    let mut size = (0, 0);
    for _ in 0..60 {
        let Some(frame) = src.next_frame()? else { break };
        size = (frame.gray.cols() as u32, frame.gray.rows() as u32);
        let found: Vec<Detection> = det.detect(&frame.gray)?.into_iter().filter(is_ref).collect();
        if found.len() > best.len() {
            best = found;
        }
        if best.len() == refs.len() {
            break;
        }
    }
    if size == (0, 0) {
        return Err(BadInput(format!("{}: the video has no readable frame", video.display())).into());
    }
    Ok((best, size))
}

/// The config's calibration file, when it holds intrinsics.
fn config_intrinsics(settings: &Settings) -> Result<PathBuf> {
    let Some(file) = settings.camera.calibration.clone() else {
        return Err(BadInput(format!(
            "--config {}: names no camera.calibration to take the intrinsics from; pass --intrinsics FILE",
            settings.path.display()
        ))
        .into());
    };
    match Calibration::load(&file) {
        Ok(c) if c.intrinsics.is_some() => Ok(file),
        Ok(_) => Err(BadInput(format!(
            "{}: has no intrinsics (a homography-only calibration); pass --intrinsics FILE (from `calibrate intrinsics` or `capture chessboard --calibrate`)",
            file.display()
        ))
        .into()),
        Err(e) => Err(BadInput(format!("{e}; pass --intrinsics FILE (from `calibrate intrinsics` or `capture chessboard --calibrate`)")).into()),
    }
}

/// Run.
pub fn run(args: Args) -> Result<()> {
    let refs = ReferenceMarker::load_all(&args.reference)?;
    let settings = match &args.config {
        Some(path) => Some(crate::config::load(path, &Default::default())?),
        None => None,
    };
    // With a config and no --intrinsics: the intrinsics of its calibration
    // file, which must have them (the floor calibration's output is often
    // that very file, written here for the first time).
    let intrinsics = match (&args.intrinsics, &settings) {
        (Some(i), _) => Some(i.clone()),
        (None, Some(s)) => Some(config_intrinsics(s)?),
        (None, None) => None,
    };
    let camera = match &intrinsics {
        Some(path) => {
            let (c, format) = crate::camera::import::load_intrinsics(path).map_err(|e| BadInput(format!("{e:#}")))?;
            tracing::info!(file = %path.display(), %format, "intrinsics read");
            Some(c)
        }
        None => None,
    };
    let (detections, (w, h)) = detect_refs(&args, &refs, settings.as_ref())?;
    let source = match (&args.image, &args.video, &settings) {
        (Some(p), _, _) | (None, Some(p), _) => p.display().to_string(),
        (None, None, Some(s)) => s.camera.source.to_string(),
        _ => unreachable!("clap requires an input"),
    };
    let camera = match camera {
        Some(c) if (c.image_width, c.image_height) != (w, h) => {
            return Err(BadInput(format!(
                "{}: the intrinsics are for {}×{} images but {source} is {w}×{h}",
                intrinsics.as_ref().expect("present").display(),
                c.image_width,
                c.image_height,
            ))
            .into())
        }
        Some(c) => c,
        None => {
            tracing::warn!(
                "no --intrinsics: estimating the floor homography only; lens distortion and the parallax of \
                 markers above the floor stay uncorrected (run `swarmrig calibrate intrinsics` first for accurate poses)"
            );
            Calibration {
                image_width: w,
                image_height: h,
                rms_px: None,
                intrinsics: None,
                pose: None,
                homography: None,
                references: Vec::new(),
            }
        }
    };
    let result = match calibrate_floor(&camera, &refs, &detections, args.max_rms_mm) {
        Ok(r) => r,
        Err(
            e @ (FloorCalibError::TooFew { .. } | FloorCalibError::Degenerate { .. } | FloorCalibError::Rms { .. }),
        ) => return Err(BadInput(format!("floor calibration refused: {e}")).into()),
        Err(e) => return Err(e.into()),
    };
    result
        .calibration
        .save(&args.out)
        .with_context(|| format!("writing {}", args.out.display()))?;
    let report = FloorReport {
        source,
        markers: result
            .residuals
            .iter()
            .map(|r| MarkerResidual {
                id: r.id,
                residual_mm: r.mm,
            })
            .collect(),
        rms_mm: result.rms_mm,
        homography_only: result.calibration.intrinsics.is_none(),
        wrote: args.out.display().to_string(),
    };
    args.format.print(&report)
}
