//! `swarmrig capture chessboard --config FILE --out DIR`: hold a chessboard
//! in front of the live camera in many poses; each pose is kept when the
//! board is found, sharp and still, and differs from the views kept so far
//! ([`crate::camera::views`]). It stops when there are enough views covering
//! enough of the image, and with `--calibrate FILE` goes on to calibrate.

use std::path::PathBuf;

use anyhow::{Context, Result};
use opencv::core::Size;
use opencv::prelude::*;

use crate::camera::chessboard::{find_corners, Board, Limits};
use crate::camera::views::{PickRules, Picker, Verdict};
use crate::cli::BadInput;
use crate::frames::FrameSource;

use super::view::CameraView;

/// `capture chessboard`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The lab config: its `[camera]` is opened and set as it asks.
    #[arg(long)]
    pub config: PathBuf,
    /// Folder the kept views are written to (`view-00.png`, …); created,
    /// and refused when it already holds views.
    #[arg(long)]
    pub out: PathBuf,
    /// Inner corners of the board, `COLSxROWS` (e.g. 9x6).
    #[arg(long)]
    pub board: String,
    /// Side of one square, metres.
    #[arg(long)]
    pub square: f64,
    /// Views to keep.
    #[arg(long, default_value_t = 15)]
    pub views: usize,
    /// Fraction of the image (an 8×6 grid) the kept boards' corners must reach.
    #[arg(long, default_value_t = 0.6)]
    pub coverage: f64,
    /// Then calibrate the intrinsics on the kept views into this file.
    #[arg(long, value_name = "FILE")]
    pub calibrate: Option<PathBuf>,
    /// With `--calibrate`: refuse when the RMS reprojection error exceeds this, pixels.
    #[arg(long, default_value_t = 1.0)]
    pub max_rms_px: f64,
    /// The live view showing the camera and the board found.
    #[command(flatten)]
    pub view: crate::cli::session::ViewArgs,
}

/// What to tell the person holding the board.
fn advice(verdict: &Verdict, picker: &Picker, want: usize) -> String {
    let progress = format!(
        "{}/{want} views, {:.0} % of the image covered",
        picker.views(),
        picker.coverage() * 100.0
    );
    match verdict {
        Verdict::NoBoard => format!("{progress}: no board in view"),
        Verdict::Blurred(px) => format!("{progress}: blurred ({px:.1} px edges): hold still"),
        Verdict::Moving(_) => format!("{progress}: hold still"),
        Verdict::Similar(_) => format!(
            "{progress}: kept this pose already; move the board somewhere new (the corners of the image, tilted)"
        ),
        Verdict::Kept { .. } if picker.enough() => format!("{progress}: enough views"),
        Verdict::Kept { .. } => format!("{progress}: kept; next pose"),
    }
}

/// Run.
pub fn run(args: Args) -> Result<()> {
    let board = Board::parse(&args.board, args.square).map_err(|e| BadInput(format!("--board/--square: {e}")))?;
    if !(2..=500).contains(&args.views) || !(0.0..=1.0).contains(&args.coverage) {
        return Err(BadInput("--views must be in 2..=500 and --coverage in [0, 1]".into()).into());
    }
    let mut overrides = crate::config::Overrides::default();
    args.view.apply(&mut overrides);
    let settings = crate::config::load(&args.config, &overrides)?;
    prepare(&args.out)?;
    let mut source = FrameSource::open_camera(&settings.camera)?;
    let mut view = CameraView::start(&settings, source.describe(), "capture chessboard")?;
    let rules = PickRules {
        views: args.views,
        coverage: args.coverage,
        ..Default::default()
    };
    println!(
        "hold the {}x{} board still in one pose after another: near and far, tilted, into every corner of the image",
        board.cols, board.rows
    );
    let mut picker: Option<Picker> = None;
    let size = Size::new(board.cols as i32, board.rows as i32);
    let mut ended = None;
    loop {
        let frame = match source.next_frame() {
            Ok(Some(f)) => f,
            Ok(None) => break,
            Err(e) => {
                ended = Some(e);
                break;
            }
        };
        let picker =
            picker.get_or_insert_with(|| Picker::new(rules, frame.gray.cols() as u32, frame.gray.rows() as u32));
        let corners = find_corners(&frame.gray, &board)?;
        let blur = match &corners {
            Some(c) => opencv::calib3d::estimate_chessboard_sharpness(
                &frame.gray,
                size,
                c,
                0.8,
                false,
                &mut opencv::core::no_array(),
            )?[0],
            None => f64::NAN,
        };
        let verdict = picker.step(corners.as_ref(), blur);
        tracing::debug!(frame = frame.index, verdict = ?verdict, "chessboard frame");
        let mut shown = frame.image.clone();
        if let Some(c) = &corners {
            opencv::calib3d::draw_chessboard_corners(&mut shown, size, c, true)?;
        }
        view.show(&shown, &advice(&verdict, picker, args.views))?;
        if let Verdict::Kept { views, coverage } = verdict {
            let file = args.out.join(format!("view-{:02}.png", views - 1));
            super::write_image(&file, &frame.image)?;
            println!(
                "kept view {views}/{}: {} (image covered {:.0} %)",
                args.views,
                file.display(),
                coverage * 100.0
            );
            if picker.enough() {
                break;
            }
        }
    }
    let enough = picker.as_ref().is_some_and(Picker::enough);
    view.finish(if enough { "enough views" } else { "the camera ended" });
    let Some(picker) = picker.take_if(|p| p.enough()) else {
        let kept = picker.as_ref().map_or(0, Picker::views);
        let covered = picker.as_ref().map_or(0.0, Picker::coverage);
        let message = format!(
            "{} ended after {kept} of {} views ({:.0} % of the image covered, {:.0} % asked); the views kept are in {}",
            source.describe(),
            args.views,
            covered * 100.0,
            args.coverage * 100.0,
            args.out.display()
        );
        return Err(match ended {
            Some(e) => anyhow::Error::new(e).context(message),
            None => anyhow::anyhow!(message),
        });
    };
    println!(
        "enough views: {} covering {:.0} % of the image ({} of 48 cells not reached{})",
        picker.views(),
        picker.coverage() * 100.0,
        picker.uncovered().len(),
        if picker.uncovered().is_empty() {
            ""
        } else {
            "; boards there sharpen the distortion estimate"
        }
    );
    match &args.calibrate {
        Some(out) => {
            let limits = Limits {
                min_views: args.views,
                max_rms_px: args.max_rms_px,
            };
            let report = crate::cli::calibrate::intrinsics::calibrate_folder(&args.out, &board, &limits, out)?;
            crate::cli::Format::Text.print(&report)
        }
        None => {
            println!(
                "next: swarmrig calibrate intrinsics --images {} --board {} --square {} --out FILE",
                args.out.display(),
                args.board,
                args.square
            );
            Ok(())
        }
    }
}

/// Create the output folder; refuse one that already holds views (a
/// calibration must not mix two sessions' views).
fn prepare(out: &std::path::Path) -> Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let held = std::fs::read_dir(out)
        .with_context(|| format!("reading {}", out.display()))?
        .filter_map(|e| e.ok())
        .any(|e| e.file_name().to_string_lossy().starts_with("view-"));
    if held {
        return Err(BadInput(format!(
            "--out {}: already holds views; use an empty folder (views of two sessions must not be mixed)",
            out.display()
        ))
        .into());
    }
    Ok(())
}
