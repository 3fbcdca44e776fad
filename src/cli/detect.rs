//! `swarmrig detect PATH...`: print the AprilTags found in images and videos.
//!
//! JSON output is one object per image or frame:
//! `{"source", "frame", "detections": [{"family", "id", "hamming",
//! "decision_margin", "center", "corners"}]}`, in the AprilTag library's
//! pixel convention and corner order.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use opencv::imgcodecs;
use opencv::prelude::*;
use serde::Serialize;

use super::{BadInput, Format};
use crate::frames::{is_image_path, to_gray, FrameSource};
use crate::vision::{Detection, DetectorSettings, FullFrame, LIBRARY_MIN_WHITE_BLACK_DIFF};

/// Arguments.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Images (any format OpenCV reads) or videos (every frame is an entry).
    #[arg(required = true)]
    pub paths: Vec<PathBuf>,
    /// Tag family.
    #[arg(long, default_value = "tag36h11")]
    pub family: String,
    /// AprilTag quad_decimate.
    #[arg(long, default_value_t = 1.0)]
    pub quad_decimate: f32,
    /// AprilTag quad_sigma.
    #[arg(long, default_value_t = 0.0)]
    pub quad_sigma: f32,
    /// Refine quad edges (off by default, like the library's regression test).
    #[arg(long, overrides_with = "no_refine_edges")]
    pub refine_edges: bool,
    /// Do not refine quad edges.
    #[arg(long)]
    pub no_refine_edges: bool,
    /// Detector threads: with more than one, each image is cut into as many
    /// bands of rows (overlapping by an eighth of its height), detected at once.
    #[arg(long, default_value_t = 1)]
    pub threads: u8,
    /// AprilTag min_white_black_diff, grey levels (the library's default,
    /// like its regression test; sessions default to 20).
    #[arg(long, default_value_t = LIBRARY_MIN_WHITE_BLACK_DIFF)]
    pub min_white_black_diff: u8,
    /// Output format.
    #[arg(long, value_enum, default_value_t = Format::Text)]
    pub format: Format,
}

#[derive(Serialize)]
struct Entry<'a> {
    source: String,
    frame: u64,
    detections: &'a [Detection],
}

fn emit(out: &mut impl Write, format: Format, source: &Path, frame: u64, dets: &[Detection]) -> Result<()> {
    match format {
        Format::Json => {
            let e = Entry {
                source: source.display().to_string(),
                frame,
                detections: dets,
            };
            writeln!(out, "{}", serde_json::to_string(&e)?)?;
        }
        Format::Text => {
            writeln!(out, "{} frame {}: {} tag(s)", source.display(), frame, dets.len())?;
            for d in dets {
                writeln!(
                    out,
                    "  {} id {:>3} centre ({:.2}, {:.2}) hamming {} margin {:.1}",
                    d.family, d.id, d.center[0], d.center[1], d.hamming, d.decision_margin
                )?;
            }
        }
    }
    Ok(())
}

/// Run.
pub fn run(args: Args) -> Result<()> {
    let settings = DetectorSettings {
        family: args.family.clone(),
        quad_decimate: args.quad_decimate,
        quad_sigma: args.quad_sigma,
        refine_edges: args.refine_edges && !args.no_refine_edges,
        threads: args.threads.max(1),
        max_hamming: 2,
        min_decision_margin: 0.0,
        min_white_black_diff: args.min_white_black_diff,
        roi_tracking: false,
        ..DetectorSettings::default()
    };
    if !args.quad_decimate.is_finite() || args.quad_decimate < 1.0 {
        return Err(BadInput(format!("--quad-decimate must be 1 or more, got {}", args.quad_decimate)).into());
    }
    let mut detector = FullFrame::new(&settings).map_err(|e| BadInput(e.to_string()))?;
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    let mut corrupt = 0u64;
    for path in &args.paths {
        if !path.exists() {
            return Err(BadInput(format!("{}: no such file", path.display())).into());
        }
        if is_image_path(path) {
            let img = imgcodecs::imread(path.as_os_str(), imgcodecs::IMREAD_GRAYSCALE)?;
            if img.empty() {
                return Err(BadInput(format!("{}: not an image OpenCV can read", path.display())).into());
            }
            let dets = detector.detect(&img)?;
            emit(&mut out, args.format, path, 0, &dets)?;
        } else {
            let mut src = FrameSource::open_video(path).with_context(|| format!("reading {}", path.display()))?;
            src.set_gray_only(true);
            let bar =
                super::progress_bar_beside_output(src.frame_count().unwrap_or(0), format!("detect {}", path.display()));
            while let Some(frame) = src.next_frame()? {
                let gray = to_gray(&frame.gray)?;
                let dets = detector.detect(&gray)?;
                emit(&mut out, args.format, path, frame.index, &dets)?;
                bar.inc(1);
            }
            bar.finish_and_clear();
            corrupt += src.skipped();
        }
    }
    if corrupt > 0 {
        tracing::warn!(corrupt, "frames could not be decoded and were skipped");
    }
    Ok(())
}
