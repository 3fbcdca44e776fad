//! `swarmrig fixture render --scenario FILE --out DIR`: synthetic footage with ground truth.

use std::path::PathBuf;

use anyhow::Result;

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
    },
}

/// Run.
pub fn run(cmd: Command) -> Result<()> {
    match cmd {
        Command::Render { scenario, out, preview } => {
            let s = Scenario::load(&scenario)?;
            let started = std::time::Instant::now();
            let bar = super::progress_bar(s.frame_count(), format!("rendering {} (frames)", s.name));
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
            println!(
                "rendered {} frames of `{}` to {} ({} of {} robot-frames fully visible, video {:.2} MB)",
                report.frames,
                s.name,
                out.display(),
                report.visible_robot_frames,
                report.robot_frames,
                report.video_bytes as f64 / 1e6
            );
            Ok(())
        }
    }
}
