//! `swarmrig fixture render --scenario FILE --out DIR`: synthetic footage with ground truth;
//! `swarmrig fixture chessboard`: chessboard views through the same camera.

use std::path::PathBuf;

use anyhow::Result;

use super::Format;
use crate::fixture::{self, Scenario};

/// Fixture subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum Command {
    /// Render a scenario to video, ground truth, reference markers and the true calibration.
    Render {
        /// Scenario file (TOML).
        #[arg(long)]
        scenario: PathBuf,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Also save this frame as `preview.png`.
        #[arg(long, value_name = "FRAME")]
        preview: Option<u64>,
        /// Report format on stdout.
        #[arg(long, value_enum, default_value_t = Format::Text)]
        format: Format,
    },
    /// Render chessboard views through a scenario's camera (for `calibrate intrinsics`).
    Chessboard {
        /// Scenario file (TOML); its camera and imaging effects are used.
        #[arg(long)]
        scenario: PathBuf,
        /// Output folder: `view_NN.png`, `board.toml`, `camera.toml` (the true intrinsics).
        #[arg(long)]
        out: PathBuf,
        /// Number of views.
        #[arg(long, default_value_t = 16)]
        views: usize,
        /// Inner corners, `COLSxROWS`.
        #[arg(long, default_value = "9x6")]
        board: String,
        /// Side of a square, metres.
        #[arg(long, default_value_t = 0.03)]
        square: f64,
        /// Report format on stdout.
        #[arg(long, value_enum, default_value_t = Format::Text)]
        format: Format,
    },
}

/// Run.
pub fn run(cmd: Command) -> Result<()> {
    match cmd {
        Command::Render {
            scenario,
            out,
            preview,
            format,
        } => {
            let s = Scenario::load(&scenario)?;
            let started = std::time::Instant::now();
            let views = s.views.len().max(1) as u64;
            let bar = super::progress_bar(s.frame_count() * views, format!("rendering {} (frames)", s.name));
            let report = fixture::render_to_dir_with(&s, &out, preview, &|done, _| bar.set_position(done))?;
            bar.finish_and_clear();
            tracing::info!(
                frames = report.frames,
                visible = report.visible_robot_frames,
                robot_frames = report.robot_frames,
                video_bytes = report.video_bytes,
                seconds = started.elapsed().as_secs_f64(),
                "fixture rendered"
            );
            match format {
                Format::Text => println!(
                    "rendered {} frames of `{}` to {} ({} of {} robot-frames fully visible, video {:.2} MB)",
                    report.frames,
                    s.name,
                    out.display(),
                    report.visible_robot_frames,
                    report.robot_frames,
                    report.video_bytes as f64 / 1e6
                ),
                Format::Json => println!(
                    "{}",
                    serde_json::json!({
                        "scenario": s.name,
                        "out": out.display().to_string(),
                        "frames": report.frames,
                        "robot_frames": report.robot_frames,
                        "visible_robot_frames": report.visible_robot_frames,
                        "video_bytes": report.video_bytes,
                    })
                ),
            }
            Ok(())
        }
        Command::Chessboard {
            scenario,
            out,
            views,
            board,
            square,
            format,
        } => {
            let s = Scenario::load(&scenario)?;
            let board = crate::camera::chessboard::Board::parse(&board, square)
                .map_err(|e| super::BadInput(format!("--board/--square: {e}")))?;
            let paths = fixture::chessboard::render_chessboard_views(&s, &board, views, &out)?;
            match format {
                Format::Text => println!(
                    "rendered {} chessboard views ({}x{} inner corners, {} m squares) through `{}`'s camera to {}",
                    paths.len(),
                    board.cols,
                    board.rows,
                    board.square,
                    s.name,
                    out.display()
                ),
                Format::Json => println!(
                    "{}",
                    serde_json::json!({
                        "scenario": s.name,
                        "out": out.display().to_string(),
                        "board": {"cols": board.cols, "rows": board.rows, "square_m": board.square},
                        "views": paths.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
                    })
                ),
            }
            Ok(())
        }
    }
}
