//! `swarmrig camera-node --config FILE --camera NAME [--start-at UNIX_MS]`:
//! one camera of `[[cameras]]` captured, detected and localised here, its
//! floor poses published over zenoh to the server (`swarmrig run`).

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use anyhow::Result;

use super::BadInput;
use crate::config::{self, Overrides};
use crate::nodes::node::{self, NodeOptions};
use crate::runtime::{shutdown, ShutdownController};

/// Arguments.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The lab config (the same file the server reads).
    #[arg(long)]
    pub config: PathBuf,
    /// Which of its `[[cameras]]`.
    #[arg(long)]
    pub camera: String,
    /// Recorded footage: its time zero on the lab clock, milliseconds since
    /// the UNIX epoch (default now). Give several nodes, and `run`, the same
    /// value to replay their footage in step.
    #[arg(long, value_name = "UNIX_MS")]
    pub start_at: Option<u64>,
}

/// Run.
pub fn run(args: Args) -> Result<()> {
    let settings = config::load(&args.config, &Overrides::default())?;
    let stop = Arc::new(AtomicBool::new(false));
    // SIGINT/SIGTERM through the shutdown module, as in `run`: the node stops
    // after its current frame. One worker thread listens; the node itself is
    // synchronous.
    let signals = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .thread_name("signals")
        .enable_all()
        .build()?;
    let ctl = ShutdownController::new();
    let (mut shutdown, _done) = ctl.subscribe();
    {
        let _in_runtime = signals.enter();
        shutdown::spawn_signal_listener(ctl.trigger());
        let stop = stop.clone();
        signals.spawn(async move {
            shutdown.recv().await;
            stop.store(true, Ordering::Relaxed);
        });
    }
    let opts = NodeOptions {
        start_ns: args
            .start_at
            .map(|ms| ms * 1_000_000)
            .unwrap_or_else(crate::nodes::unix_ns_now),
        stop,
    };
    match node::run(&settings, &args.camera, &opts) {
        Ok(report) => {
            eprintln!(
                "camera {}: {} frames published, {} dropped",
                args.camera, report.frames, report.dropped
            );
            Ok(())
        }
        Err(e) if e.is_bad_input() => Err(BadInput(format!("{:#}", anyhow::Error::from(e))).into()),
        Err(e) => Err(e.into()),
    }
}
