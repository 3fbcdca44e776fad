//! `swarmrig completions SHELL`: the shell's completion script for every
//! subcommand and option, generated from the command line's own definition
//! (clap_complete), on stdout.
//!
//! ```sh
//! swarmrig completions bash > ~/.local/share/bash-completion/completions/swarmrig
//! swarmrig completions zsh > ~/.zfunc/_swarmrig
//! swarmrig completions fish > ~/.config/fish/completions/swarmrig.fish
//! ```

use anyhow::Result;
use clap::CommandFactory;

/// `completions`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The shell.
    #[arg(value_enum)]
    pub shell: clap_complete::Shell,
}

/// Run.
pub fn run(args: Args) -> Result<()> {
    let mut cmd = super::Cli::command();
    clap_complete::generate(args.shell, &mut cmd, "swarmrig", &mut std::io::stdout());
    Ok(())
}
