//! `swarmrig calibrate intrinsics`: focal lengths, principal point and lens
//! distortion from chessboard views, or imported from a ROS `camera_info`
//! or OpenCV FileStorage file.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use opencv::imgcodecs;
use opencv::prelude::*;
use serde::Serialize;

use crate::camera::chessboard::{calibrate_intrinsics_with, Board, IntrinsicsError, Limits};
use crate::camera::import::load_intrinsics;
use crate::camera::Calibration;
use crate::cli::{BadInput, Format};
use crate::frames::is_image_path;

/// `calibrate intrinsics`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Folder of chessboard views (any image format OpenCV reads).
    #[arg(long, required_unless_present = "from", conflicts_with = "from")]
    pub images: Option<PathBuf>,
    /// Inner corners of the board, `COLSxROWS` (e.g. 9x6).
    #[arg(long, required_unless_present = "from")]
    pub board: Option<String>,
    /// Side of one square, metres.
    #[arg(long, required_unless_present = "from")]
    pub square: Option<f64>,
    /// Import intrinsics from a ROS camera_info YAML or an OpenCV FileStorage file instead.
    #[arg(long, value_name = "FILE")]
    pub from: Option<PathBuf>,
    /// Output calibration file (TOML).
    #[arg(long)]
    pub out: PathBuf,
    /// Refuse with fewer usable views than this.
    #[arg(long, default_value_t = 8)]
    pub min_views: usize,
    /// Refuse when the RMS reprojection error exceeds this, pixels.
    #[arg(long, default_value_t = 1.0)]
    pub max_rms_px: f64,
    /// Report format on stdout.
    #[arg(long, value_enum, default_value_t = Format::Text)]
    pub format: Format,
}

/// One view's part in the calibration.
#[derive(Debug, Serialize)]
pub struct ViewReport {
    /// The image file.
    pub file: String,
    /// Whether the board was found in it.
    pub found: bool,
    /// Its RMS reprojection error, pixels (views that were used).
    pub rms_px: Option<f64>,
}

/// What `calibrate intrinsics` did.
#[derive(Debug, Serialize)]
pub struct IntrinsicsReport {
    /// Where the intrinsics came from: the folder, or the imported file.
    pub source: String,
    /// The imported file's format (`--from`).
    pub imported_as: Option<String>,
    /// Each view (chessboard calibrations).
    pub views: Vec<ViewReport>,
    /// Overall RMS reprojection error, pixels (chessboard calibrations).
    pub rms_px: Option<f64>,
    /// Image size, pixels.
    pub image_width: u32,
    /// Image size, pixels.
    pub image_height: u32,
    /// The intrinsics.
    pub intrinsics: Option<crate::camera::Intrinsics>,
    /// The file written.
    pub wrote: String,
}

impl std::fmt::Display for IntrinsicsReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if let Some(format) = &self.imported_as {
            writeln!(f, "read {} as {format}", self.source)?;
        }
        for v in &self.views {
            match v.rms_px {
                Some(e) => writeln!(f, "{:<32} {e:.3} px", v.file)?,
                None => writeln!(f, "{:<32} board not found (skipped)", v.file)?,
            }
        }
        if let Some(rms) = self.rms_px {
            let used = self.views.iter().filter(|v| v.found).count();
            writeln!(f, "RMS {rms:.3} px over {used} of {} views", self.views.len())?;
        }
        if let Some(i) = &self.intrinsics {
            writeln!(
                f,
                "{}×{}: fx {:.2} fy {:.2} cx {:.2} cy {:.2} dist [{}]",
                self.image_width,
                self.image_height,
                i.fx,
                i.fy,
                i.cx,
                i.cy,
                i.dist.map(|d| format!("{d:.5}")).join(", ")
            )?;
        }
        writeln!(f, "wrote {}", self.wrote)
    }
}

fn save(c: &Calibration, out: &std::path::Path) -> Result<()> {
    c.save(out).with_context(|| format!("writing {}", out.display()))
}

/// Run.
pub fn run(args: Args) -> Result<()> {
    if let Some(from) = &args.from {
        let (c, imported_as) = load_intrinsics(from).map_err(|e| BadInput(format!("{e:#}")))?;
        let c = Calibration {
            pose: None,
            homography: None,
            references: Vec::new(),
            ..c
        };
        save(&c, &args.out)?;
        let report = IntrinsicsReport {
            source: from.display().to_string(),
            imported_as: Some(imported_as.to_string()),
            views: Vec::new(),
            rms_px: None,
            image_width: c.image_width,
            image_height: c.image_height,
            intrinsics: c.intrinsics,
            wrote: args.out.display().to_string(),
        };
        return args.format.print(&report);
    }
    let dir = args.images.as_ref().expect("clap requires --images");
    let board = Board::parse(
        args.board.as_deref().expect("clap requires --board"),
        args.square.unwrap_or(0.0),
    )
    .map_err(|e| BadInput(format!("--board/--square: {e}")))?;
    let limits = Limits {
        min_views: args.min_views,
        max_rms_px: args.max_rms_px,
    };
    args.format.print(&calibrate_folder(dir, &board, &limits, &args.out)?)
}

/// Calibrate from every image in `dir` and write the calibration to `out`;
/// the report says each view's error and the result.
pub(crate) fn calibrate_folder(dir: &Path, board: &Board, limits: &Limits, out: &Path) -> Result<IntrinsicsReport> {
    let entries = std::fs::read_dir(dir).map_err(|e| BadInput(format!("{}: {e}", dir.display())))?;
    let mut paths: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file() && is_image_path(p))
        .collect();
    paths.sort();
    if paths.is_empty() {
        return Err(BadInput(format!("{}: no images", dir.display())).into());
    }
    let bar = crate::cli::progress_bar(2 * paths.len() as u64, "chessboard views".into());
    let mut views = Vec::with_capacity(paths.len());
    for p in paths {
        bar.inc(1);
        let gray = imgcodecs::imread(p.as_os_str(), imgcodecs::IMREAD_GRAYSCALE)?;
        if gray.empty() {
            return Err(BadInput(format!("{}: not an image OpenCV can read", p.display())).into());
        }
        views.push((p, gray));
    }
    let read = views.len() as u64;
    let result = calibrate_intrinsics_with(&views, board, limits, &|n| bar.set_position(read + n as u64));
    bar.finish_and_clear();
    let result = match result {
        Ok(r) => r,
        Err(
            e @ (IntrinsicsError::TooFewViews { .. }
            | IntrinsicsError::SizeMismatch { .. }
            | IntrinsicsError::Rms { .. }),
        ) => return Err(BadInput(format!("intrinsic calibration refused: {e}")).into()),
        Err(e) => return Err(e.into()),
    };
    save(&result.calibration, out)?;
    Ok(IntrinsicsReport {
        source: dir.display().to_string(),
        imported_as: None,
        views: result
            .views
            .iter()
            .map(|v| ViewReport {
                file: v
                    .path
                    .file_name()
                    .map_or_else(|| v.path.display().to_string(), |n| n.to_string_lossy().into()),
                found: v.found,
                rms_px: v.rms_px,
            })
            .collect(),
        rms_px: Some(result.rms_px),
        image_width: result.calibration.image_width,
        image_height: result.calibration.image_height,
        intrinsics: result.calibration.intrinsics,
        wrote: out.display().to_string(),
    })
}
