//! The external controller in a session: the bridge opened and its script
//! waited for before the first frame, and the tick that publishes the world
//! and awaits the answer between the control loop's two halves.

use std::time::Duration;

use tokio::sync::watch;

use super::control_loop::{ControlLoop, TickOutput};
use super::operator_feed::Holds;
use super::pipeline::{SessionOptions, Speed};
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
    /// The operator's e-stop and pause, watched while an answer is awaited.
    pub holds: Option<(watch::Receiver<bool>, watch::Receiver<bool>)>,
    /// The session's pacing: the deadline is wall-clock time at `Realtime(k)`
    /// (divided by k), and a lock step at `Max`.
    pub speed: Speed,
}

/// At `--speed max` there is no real time to keep: the tick waits for the
/// answer (a lock step with the script), up to this long.
pub const LOCKSTEP_WAIT: Duration = Duration::from_secs(1);

impl Control {
    /// One tick at `t`: with an external controller, its world published
    /// and its answer awaited until the deadline between the two halves.
    /// An e-stop or pause pressed meanwhile ends the wait and holds the
    /// robots in this very tick.
    pub async fn tick(&mut self, t: Duration, tracks: &[Track], last_frame: Option<Duration>) -> TickOutput {
        let Some(bridge) = &mut self.bridge else {
            return self.control.tick(t, tracks, last_frame);
        };
        let plan = self.control.plan(t, tracks, last_frame);
        let configured = self.control.deadline().unwrap_or_default();
        let deadline = match self.speed {
            // No script connected (none yet, or it died): no lock step to keep.
            Speed::Max if bridge.connected().await => LOCKSTEP_WAIT,
            Speed::Max => configured,
            Speed::Realtime(k) => configured.div_f64(k),
        };
        let answer = match self.control.world_msg(&plan) {
            Some(mut world) => {
                world.deadline = deadline.as_secs_f64();
                let exchange = bridge.exchange(world, deadline);
                match &mut self.holds {
                    // The exchange first: a world is published every tick,
                    // also while a hold is on (then it is not waited for).
                    Some((estop, paused)) => {
                        let withdrawn = tokio::select! {
                            biased;
                            a = exchange => Ok(a),
                            _ = pressed(estop, paused) => Err(()),
                        };
                        withdrawn.unwrap_or_else(|()| {
                            bridge.withdraw();
                            None
                        })
                    }
                    None => exchange.await,
                }
            }
            None => None,
        };
        // A press the pipeline has not seen yet holds this tick, by the holds' own order.
        if let Some((estop, paused)) = &self.holds {
            let now = Holds {
                estop: *estop.borrow(),
                paused: *paused.borrow(),
                startup: self.control.held() == Some(StopReason::Startup),
            };
            if let Some(reason) = now.reason() {
                self.control.hold(reason);
            }
        }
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

/// Until the e-stop or pause is on (never, once their sender is gone).
async fn pressed(estop: &mut watch::Receiver<bool>, paused: &mut watch::Receiver<bool>) {
    let on = |rx: &mut watch::Receiver<bool>| {
        let mut rx = rx.clone();
        async move {
            if rx.wait_for(|v| *v).await.is_err() {
                std::future::pending::<()>().await;
            }
        }
    };
    tokio::select! {
        _ = on(estop) => {}
        _ = on(paused) => {}
    }
}

/// Listen for the external controller and wait for its script to connect,
/// up to `controller.external.wait_s`. With start-up checks (`run`) a session
/// without it is refused (unless `--force`); a replay starts anyway, its
/// robots stopped until the script answers.
pub(super) async fn open_bridge(
    settings: &Settings,
    opts: &SessionOptions,
    shutdown: &mut Shutdown,
) -> Result<Bridge, RuntimeError> {
    let bridge = Bridge::open(settings, opts.refusals.clone()).await?;
    let wait = settings.controller.external().map(|e| e.wait).unwrap_or_default();
    eprintln!(
        "waiting up to {:.1} s for the external controller (a script calling swarmrig.connect(\"{}\"))",
        wait.as_secs_f64(),
        settings.path.display()
    );
    let connected = tokio::select! {
        c = bridge.wait_for_controller(wait) => c,
        _ = shutdown.recv() => {
            bridge.end().await;
            return Err(RuntimeError::StartupRefused {
                problems: vec!["shut down while waiting for the external controller".into()],
            })
        }
    };
    let force = opts.startup.is_none_or(|c| c.force);
    match (connected, force) {
        (true, _) => eprintln!("external controller connected"),
        (false, true) => {
            eprintln!("no external controller yet; starting anyway: its robots stay stopped until it answers")
        }
        (false, false) => {
            bridge.end().await;
            return Err(super::pipeline::refuse_startup(vec![format!(
                "no external controller connected within {:.1} s",
                wait.as_secs_f64()
            )]));
        }
    }
    Ok(bridge)
}

/// Send stop to every robot (before the session's loop: at its start, or
/// an exit before the loop); with `deliver`, then wait for every link to
/// deliver it, all at once, each within its own deadline.
pub(super) async fn stop_every_robot(links: &mut [Box<dyn Link>], reason: StopReason, deliver: bool) {
    for link in links.iter_mut() {
        let stop = Outgoing {
            t: Duration::ZERO,
            command: Command::Stop(reason),
        };
        if let Err(e) = link.send(stop).await {
            tracing::error!(robot = link.robot(), error = %e, "stop not sent");
        }
    }
    if deliver {
        futures_util::future::join_all(links.iter_mut().map(|link| async move {
            if let Err(e) = link.flush().await {
                tracing::error!(robot = link.robot(), error = %e, "stop not delivered");
            }
        }))
        .await;
    }
}
