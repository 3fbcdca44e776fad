//! The external controller in a session: the bridge opened (and, for
//! `run`, its controller waited for) before the first frame, and the tick
//! that publishes the world and awaits the answer between the control
//! loop's two halves.

use std::time::Duration;

use super::control_loop::{ControlLoop, TickOutput};
use super::pipeline::SessionOptions;
use super::shutdown::Shutdown;
use super::RuntimeError;
use crate::bridge::Bridge;
use crate::config::Settings;
use crate::link::{Command, Link, Outgoing, StopReason};
use crate::vision::Track;

/// The control loop and, with an external controller, its bridge.
pub(super) struct Control {
    pub control: ControlLoop,
    pub bridge: Option<Bridge>,
    pub refusals: crate::refusals::Refusals,
}

impl Control {
    /// One tick at `t`: with an external controller, its world published
    /// and its answer awaited until the deadline between the two halves.
    pub async fn tick(&mut self, t: Duration, tracks: &[Track], last_frame: Option<Duration>) -> TickOutput {
        let Some(bridge) = &mut self.bridge else {
            return self.control.tick(t, tracks, last_frame);
        };
        let plan = self.control.plan(t, tracks, last_frame);
        let deadline = self.control.deadline().unwrap_or_default();
        let answer = match self.control.world_msg(&plan) {
            Some(world) => bridge.exchange(world, deadline).await,
            None => None,
        };
        let (tick, refused) = self.control.finish(plan, answer.as_ref());
        // Logged once per reason (the first robot named), every one counted.
        for r in refused {
            let robot: String = r.robot.chars().take(64).collect();
            self.refusals
                .refuse(r.reason, "controller", &format_args!("robot {robot:?}: {}", r.detail));
        }
        tick
    }
}

/// How long `run` waits for its external controller to connect before the first frame.
pub const CONTROLLER_WAIT: Duration = Duration::from_secs(30);

/// Listen for the external controller; with start-up checks (`run`), wait
/// for it to connect first, up to [`CONTROLLER_WAIT`] (refused without
/// `--force`).
pub(super) async fn open_bridge(
    settings: &Settings,
    opts: &SessionOptions,
    shutdown: &mut Shutdown,
) -> Result<Bridge, RuntimeError> {
    let bridge = Bridge::open(settings, opts.refusals.clone()).await?;
    let Some(checks) = opts.startup else {
        return Ok(bridge);
    };
    eprintln!(
        "waiting up to {} s for the external controller (a script calling swarmrig.connect(\"{}\"))",
        CONTROLLER_WAIT.as_secs(),
        settings.path.display()
    );
    let connected = tokio::select! {
        c = bridge.wait_for_controller(CONTROLLER_WAIT) => c,
        _ = shutdown.recv() => {
            return Err(RuntimeError::StartupRefused {
                problems: vec!["shut down while waiting for the external controller".into()],
            })
        }
    };
    match (connected, checks.force) {
        (true, _) => eprintln!("external controller connected"),
        (false, true) => {
            eprintln!("no external controller yet; starting anyway (--force): its robots stay stopped until it answers")
        }
        (false, false) => {
            return Err(super::pipeline::refuse_startup(vec![format!(
                "no external controller connected within {} s",
                CONTROLLER_WAIT.as_secs()
            )]))
        }
    }
    Ok(bridge)
}

/// Send stop to every robot and wait for delivery (for exits before the session's loop).
pub(super) async fn stop_every_robot(links: &mut [Box<dyn Link>], reason: StopReason) {
    for link in links.iter_mut() {
        if let Err(e) = link
            .send(Outgoing {
                t: Duration::ZERO,
                command: Command::Stop(reason),
            })
            .await
        {
            tracing::error!(robot = link.robot(), error = %e, "stop not sent");
        }
    }
    for link in links.iter_mut() {
        if let Err(e) = link.flush().await {
            tracing::error!(robot = link.robot(), error = %e, "stop not delivered");
        }
    }
}
