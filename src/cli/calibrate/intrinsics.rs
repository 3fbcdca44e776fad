//! `swarmrig calibrate intrinsics`: focal lengths, principal point and lens
//! distortion from chessboard views, or imported from a ROS `camera_info`
//! or OpenCV FileStorage file.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use opencv::imgcodecs;
use opencv::prelude::*;

use crate::camera::chessboard::{calibrate_intrinsics, Board, IntrinsicsError, Limits};
use crate::camera::import::load_intrinsics;
use crate::camera::Calibration;
use crate::cli::BadInput;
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
}

fn save(c: &Calibration, out: &std::path::Path) -> Result<()> {
    c.save(out).with_context(|| format!("writing {}", out.display()))?;
    println!("wrote {}", out.display());
    Ok(())
}

fn print_intrinsics(c: &Calibration) {
    if let Some(i) = &c.intrinsics {
        println!(
            "{}×{}: fx {:.2} fy {:.2} cx {:.2} cy {:.2} dist [{}]",
            c.image_width,
            c.image_height,
            i.fx,
            i.fy,
            i.cx,
            i.cy,
            i.dist.map(|d| format!("{d:.5}")).join(", ")
        );
    }
}

/// Run.
pub fn run(args: Args) -> Result<()> {
    if let Some(from) = &args.from {
        let (c, format) = load_intrinsics(from).map_err(|e| BadInput(format!("{e:#}")))?;
        println!("read {} as {format}", from.display());
        print_intrinsics(&c);
        let c = Calibration {
            pose: None,
            homography: None,
            references: Vec::new(),
            ..c
        };
        return save(&c, &args.out);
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
    calibrate_folder(dir, &board, &limits, &args.out)
}

/// Calibrate from every image in `dir`, print each view's error and the
/// result, and write the calibration to `out`.
pub(crate) fn calibrate_folder(dir: &Path, board: &Board, limits: &Limits, out: &Path) -> Result<()> {
    let entries = std::fs::read_dir(dir).map_err(|e| BadInput(format!("{}: {e}", dir.display())))?;
    let mut paths: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file() && is_image_path(p))
        .collect();
    paths.sort();
    if paths.is_empty() {
        return Err(BadInput(format!("{}: no images", dir.display())).into());
    }
    let mut views = Vec::with_capacity(paths.len());
    for p in paths {
        let gray = imgcodecs::imread(p.as_os_str(), imgcodecs::IMREAD_GRAYSCALE)?;
        if gray.empty() {
            return Err(BadInput(format!("{}: not an image OpenCV can read", p.display())).into());
        }
        views.push((p, gray));
    }
    let result = match calibrate_intrinsics(&views, board, limits) {
        Ok(r) => r,
        Err(
            e @ (IntrinsicsError::TooFewViews { .. }
            | IntrinsicsError::SizeMismatch { .. }
            | IntrinsicsError::Rms { .. }),
        ) => return Err(BadInput(format!("intrinsic calibration refused: {e}")).into()),
        Err(e) => return Err(e.into()),
    };
    for v in &result.views {
        let name = v
            .path
            .file_name()
            .map_or_else(|| v.path.display().to_string(), |n| n.to_string_lossy().into());
        match v.rms_px {
            Some(e) => println!("{name:<32} {e:.3} px"),
            None => println!("{name:<32} board not found (skipped)"),
        }
    }
    let used = result.views.iter().filter(|v| v.found).count();
    println!(
        "RMS {:.3} px over {used} of {} views",
        result.rms_px,
        result.views.len()
    );
    print_intrinsics(&result.calibration);
    save(&result.calibration, out)
}
