//! `swarmrig man [--out DIR]`: manual pages generated from the command
//! line's own definition (clap_mangen), so they cannot drift from it: the
//! main page on stdout (`swarmrig man | man -l -`), or one page per command
//! (`swarmrig.1`, `swarmrig-run.1`, `swarmrig-capture-chessboard.1`, …) in `DIR`.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::CommandFactory;

/// `man`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Write every command's page into this folder (created).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

/// Run.
pub fn run(args: Args) -> Result<()> {
    let cmd = super::Cli::command();
    match args.out {
        Some(dir) => {
            std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
            clap_mangen::generate_to(cmd, &dir).with_context(|| format!("writing the pages into {}", dir.display()))?;
            println!("{}", dir.display());
        }
        None => clap_mangen::Man::new(cmd).render(&mut std::io::stdout())?,
    }
    Ok(())
}
