//! Glue shared by `run` and `replay`: start the runtime, open links, run a
//! session, print its summary.

use std::path::Path;
use std::sync::Arc;

use anyhow::Result;

use super::Format;
use crate::config::Settings;
use crate::link::dry_run;
use crate::rig::VirtualRig;
use crate::runtime::{self, shutdown, RuntimeError, SessionOptions, ShutdownController, Summary};

fn print_summary(summary: &Summary, format: Format) -> Result<()> {
    match format {
        Format::Text => eprint!("{summary}"),
        Format::Json => println!("{}", serde_json::to_string(summary)?),
    }
    Ok(())
}

/// Run one session to its end and print the summary. A virtual camera in
/// the config brings up the virtual rig (its ground truth written to
/// `truth` when given, and judged in the summary).
pub fn run_blocking(settings: Settings, mut opts: SessionOptions, format: Format, truth: Option<&Path>) -> Result<()> {
    let rig = VirtualRig::from_settings(&settings)
        .map_err(RuntimeError::from)?
        .map(Arc::new);
    if let (Some(rig), Some(path)) = (&rig, truth) {
        rig.record_truth(path).map_err(RuntimeError::from)?;
    } else if truth.is_some() {
        anyhow::bail!("--truth needs a virtual camera (camera.source = \"virtual:SCENARIO\")");
    }
    opts.rig = rig.clone();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let result = rt.block_on(async move {
        let sink = dry_run::stdout_sink();
        let mut links = runtime::open_links(&settings, &sink, rig.as_ref().map(|r| r.world())).await?;
        if std::io::IsTerminal::is_terminal(&std::io::stdin()) {
            eprintln!("type `e` + Enter to e-stop every robot, `r` + Enter to release");
        }
        opts.estop = Some(runtime::operator::spawn_stdin());
        let ctl = ShutdownController::new();
        shutdown::spawn_signal_listener(ctl.trigger());
        let (sd, done) = ctl.subscribe();
        let mut result = runtime::run_session(&settings, &mut links, &opts, sd).await;
        drop(done);
        ctl.wait().await;
        if let Some(rig) = &rig {
            match &mut result {
                Ok(summary) => summary.rig = Some(rig.report()),
                Err(RuntimeError::Aborted { summary, .. }) => summary.rig = Some(rig.report()),
                Err(_) => {}
            }
        }
        match result {
            Ok(summary) => print_summary(&summary, format),
            Err(RuntimeError::Aborted { summary, source }) => {
                print_summary(&summary, format)?;
                Err(anyhow::Error::new(*source).context("session aborted; every robot was sent stop"))
            }
            Err(e) => Err(e.into()),
        }
    });
    // The stdin reader blocks a thread on a read that may never return:
    // do not wait for it.
    rt.shutdown_background();
    result
}
