//! `swarmrig guardian` (hidden): the guardian process a session starts to
//! stop its robots whatever ends the server (`link::guardian`). It serves the
//! socket on its standard input; it is not meant to be run by hand.

use anyhow::Result;

/// Arguments: none.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Run.
pub fn run(_args: Args) -> Result<()> {
    crate::link::guardian::serve_stdin();
    Ok(())
}
