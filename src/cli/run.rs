//! `swarmrig run --config FILE [--dry-run]`: a live lab session from the
//! configured camera, or on the virtual rig (`configs/virtual-rig.toml`).

use std::path::PathBuf;

use anyhow::Result;

use super::{session, Format};
use crate::config::{self, Overrides};
use crate::link::LinkKind;
use crate::runtime::{SessionOptions, Speed, StartupChecks};

/// Arguments.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The lab config.
    #[arg(long)]
    pub config: PathBuf,
    /// Print commands instead of transmitting them.
    #[arg(long)]
    pub dry_run: bool,
    /// Controller, overriding `controller.kind`.
    #[arg(long, value_parser = super::controller_names())]
    pub controller: Option<String>,
    /// Simulate: the virtual rig's robots (`sim` links) without its camera,
    /// their true poses as the tracks, so that controllers can be tried
    /// faster than real time (`--speed max`). Needs `camera.source = "virtual:…"`.
    #[arg(long, conflicts_with = "dry_run")]
    pub sim: bool,
    /// With --sim: `max` (as fast as the controller answers) or a multiple of real time.
    #[arg(long, default_value = "1", value_parser = super::replay::parse_speed, requires = "sim")]
    pub speed: Speed,
    /// Start at once even when the start-up checks (every robot visible,
    /// every link connected) fail; without it robots are held stopped until
    /// they pass, and the session is refused after 5 s.
    #[arg(long)]
    pub force: bool,
    /// Virtual rig only: write the simulated robots' true poses, one row per
    /// robot and frame (`t,robot,x,y,theta_deg`), to this CSV file.
    #[arg(long, value_name = "FILE")]
    pub truth: Option<PathBuf>,
    /// Recording.
    #[command(flatten)]
    pub record: session::RecordArgs,
    /// The live view.
    #[command(flatten)]
    pub view: session::ViewArgs,
    /// With several cameras (`[[cameras]]`): the session's time zero on the
    /// lab clock, milliseconds since the UNIX epoch (default: half a second
    /// from now); the same value as the nodes' `--start-at` replays recorded
    /// footage in step.
    #[arg(long, value_name = "UNIX_MS")]
    pub start_at: Option<u64>,
    /// Summary format.
    #[arg(long, value_enum, default_value_t = Format::Text)]
    pub format: Format,
}

/// Run.
pub fn run(args: Args) -> Result<()> {
    let mut overrides = Overrides {
        force_link: if args.sim {
            Some(LinkKind::Sim)
        } else {
            args.dry_run.then_some(LinkKind::DryRun)
        },
        controller: args.controller.clone(),
        ..Default::default()
    };
    args.view.apply(&mut overrides);
    let settings = config::load(&args.config, &overrides)?;
    let opts = SessionOptions {
        // Live sources pace themselves; recorded ones configured as the camera
        // play in real time; a simulation at the speed asked for.
        speed: if args.sim { args.speed } else { Speed::Realtime(1.0) },
        sim: args.sim,
        startup: Some(StartupChecks {
            window: std::time::Duration::from_secs(5),
            force: args.force,
        }),
        start_ns: args.start_at.map(|ms| ms * 1_000_000),
        ..Default::default()
    };
    let outputs = session::Outputs {
        truth: args.truth.clone(),
        record: args.record.clone(),
        progress: None,
    };
    session::run_blocking(settings, opts, args.format, &outputs)
}
