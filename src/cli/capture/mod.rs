//! `swarmrig capture`: calibration input grabbed from the configured live
//! camera (set as `[camera]` asks): chessboard views for `calibrate
//! intrinsics`, a floor image for `calibrate floor`.

mod chessboard;
mod floor;
mod view;

use anyhow::Result;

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
