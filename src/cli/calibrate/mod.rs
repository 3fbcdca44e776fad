//! `swarmrig calibrate`: the camera's intrinsics from chessboard views, and
//! its pose above the floor from reference markers.

pub(super) mod floor;
pub(super) mod intrinsics;

use anyhow::Result;

/// Calibration subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum Command {
    /// Estimate the camera intrinsics from chessboard views (or import a ROS / OpenCV file).
    Intrinsics(intrinsics::Args),
    /// Estimate the floor pose and homography from reference markers.
    Floor(floor::Args),
}

/// Run.
pub fn run(cmd: Command) -> Result<()> {
    match cmd {
        Command::Intrinsics(a) => intrinsics::run(a),
        Command::Floor(a) => floor::run(a),
    }
}
