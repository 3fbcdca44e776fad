//! The `swarmrig` binary: parse the command line, set up logging on stderr,
//! dispatch, and turn errors into a printed chain and an exit code.

use std::process::ExitCode;

use clap::Parser;
use tracing_subscriber::layer::SubscriberExt;
use tracing_subscriber::util::SubscriberInitExt;
use tracing_subscriber::{EnvFilter, Layer};

fn main() -> ExitCode {
    let cli = swarmrig::cli::Cli::parse();
    // zenoh's own logs only from -vv on (its session ids and opens/closes
    // are noise to a lab session), its warnings always, but for its TLS
    // accept loop's (a refused peer, with a misleading hint): the camera feed
    // reports those itself (swarmrig::nodes::watch); nor its peer routing's
    // note that gossip is off, which swarmrig turns off on purpose.
    let default = match (cli.quiet, cli.verbose) {
        (true, _) => "warn,zenoh_link_tls=error,zenoh::net::routing::hat::peer=error",
        (false, 0) => "info,zenoh=warn,zenoh_link_tls=error,zenoh::net::routing::hat::peer=error",
        (false, 1) => "debug,zenoh=warn,zenoh_link_tls=error,zenoh::net::routing::hat::peer=error",
        _ => "trace",
    };
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new(default));
    let log = tracing_subscriber::fmt::layer()
        .with_writer(std::io::stderr)
        .with_target(false)
        .with_filter(filter);
    tracing_subscriber::registry()
        .with(log)
        .with(swarmrig::nodes::watch::layer())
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
