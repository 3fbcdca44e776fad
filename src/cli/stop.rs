//! `swarmrig stop --config FILE [--format text|json]`: open every robot's
//! link and send it stop — for the operator after a crash or a power cut of
//! the server, when robots may still be driving on their last command (the
//! stock e-puck firmware has no command watchdog).
//!
//! Every hardware robot is tried at once, each within its link's own
//! deadline; the report says, per robot, whether its stop was acknowledged,
//! only written (a protocol without answers), or not delivered. The exit code
//! is 1 when any robot's stop was not delivered.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::Result;
use serde::Serialize;

use super::Format;
use crate::config::{self, Overrides};
use crate::link::{Command, Link, Opened, Outgoing, StopReason};

/// Arguments.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The lab config whose robots to stop.
    #[arg(long)]
    pub config: PathBuf,
    /// Report format on stdout.
    #[arg(long, value_enum, default_value_t = Format::Text)]
    pub format: Format,
}

/// What became of one robot's stop.
#[derive(Debug, Clone, Serialize, PartialEq)]
struct Outcome {
    robot: String,
    link: String,
    /// `acknowledged`, `written`, `not delivered`, `cannot open` or `not a hardware link`.
    stop: &'static str,
    #[serde(skip_serializing_if = "Option::is_none")]
    error: Option<String>,
}

/// Run.
pub fn run(args: Args) -> Result<()> {
    let settings = config::load(&args.config, &Overrides::default())?;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let outcomes = rt.block_on(stop_all(&settings));
    rt.shutdown_timeout(Duration::from_millis(200));
    match args.format {
        Format::Json => println!("{}", serde_json::to_string(&outcomes)?),
        Format::Text => {
            for o in &outcomes {
                let error = o.error.as_deref().map_or(String::new(), |e| format!(": {e}"));
                println!("{:<12} {:<40} {}{error}", o.robot, o.link, o.stop);
            }
        }
    }
    let failed: Vec<&str> = outcomes
        .iter()
        .filter(|o| matches!(o.stop, "not delivered" | "cannot open"))
        .map(|o| o.robot.as_str())
        .collect();
    if failed.is_empty() {
        Ok(())
    } else {
        anyhow::bail!(
            "stop not delivered to {}: stop them by hand (TV remote key 5, or switch them off)",
            failed.join(", ")
        )
    }
}

async fn stop_all(settings: &config::Settings) -> Vec<Outcome> {
    let timing = settings.links.timing();
    let mut outcomes = Vec::new();
    let mut links = Vec::new();
    for (i, robot) in settings.robots.iter().enumerate() {
        let spec = settings.effective_link(i);
        let desc = spec.describe();
        let outcome = |stop, error| Outcome {
            robot: robot.name.clone(),
            link: desc.clone(),
            stop,
            error,
        };
        match crate::link::open(spec, &robot.name, timing) {
            Ok(Opened::Managed(l)) => links.push((outcome("", None), l)),
            Ok(Opened::InProcess(_)) => outcomes.push(outcome("not a hardware link", None)),
            Err(e) => outcomes.push(outcome("cannot open", Some(e.to_string()))),
        }
    }
    let tried = futures_util::future::join_all(links.into_iter().map(|(mut outcome, mut link)| async move {
        let stop = Outgoing {
            t: Duration::ZERO,
            command: Command::Stop(StopReason::Shutdown),
        };
        let delivered = match link.send(stop).await {
            Ok(()) => link.flush().await,
            Err(e) => Err(e),
        };
        let status = link.status().borrow().clone();
        outcome.stop = status.delivery(delivered.is_ok());
        outcome.error = delivered
            .err()
            .map(|e| status.last_error.clone().unwrap_or_else(|| e.to_string()));
        link.close().await;
        outcome
    }))
    .await;
    outcomes.extend(tried);
    outcomes.sort_by_key(|o| settings.robots.iter().position(|r| r.name == o.robot));
    outcomes
}
