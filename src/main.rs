//! The `swarmrig` binary: parse the command line, set up logging on stderr,
//! dispatch, and turn errors into a printed chain and an exit code.

use std::process::ExitCode;

use clap::Parser;
use tracing_subscriber::EnvFilter;

fn main() -> ExitCode {
    let cli = swarmrig::cli::Cli::parse();
    // zenoh's own logs only from -vv on (its session ids and opens/closes
    // are noise to a lab session), its warnings always.
    let default = match (cli.quiet, cli.verbose) {
        (true, _) => "warn",
        (false, 0) => "info,zenoh=warn",
        (false, 1) => "debug,zenoh=warn",
        _ => "trace",
    };
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new(default));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .init();
    match swarmrig::cli::dispatch(cli) {
        Ok(()) => ExitCode::SUCCESS,
        // A closed pipe (`swarmrig localize … | head`) is the reader's choice, not an error.
        Err(err)
            if err.chain().any(|c| {
                c.downcast_ref::<std::io::Error>()
                    .is_some_and(|e| e.kind() == std::io::ErrorKind::BrokenPipe)
            }) =>
        {
            ExitCode::SUCCESS
        }
        Err(err) => {
            eprintln!("error: {err:#}");
            ExitCode::from(swarmrig::cli::exit_code(&err))
        }
    }
}
