//! The session pipeline: a vision thread feeding the control task, which
//! ticks at the control rate (at most) and hands commands to the links.
//!
//! ```text
//! [vision thread: FrameSource → Vision::step] ──bounded(2)──▶ [control task: ControlLoop::tick → links]
//! ```
//!
//! Time is the frames' capture time: a tick at time T uses every frame
//! captured at or before T. Ticks follow frames: the first frame at or after
//! a tick's due time is used at once, so a command leaves one localisation
//! and one tick after its frame; without frames, ticks continue on a timer
//! so that the camera-stall check stops the robots. On recorded footage at
//! `--speed max` the commands are a pure function of the input. Every exit path — end of
//! input, shutdown signal, fatal error — sends stop to every robot first.

use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::config::Settings;
use crate::link::{Command, Link, Outgoing, StopReason};
use crate::vision::Track;

use tokio::sync::watch;

use super::books::Books;
use super::control_loop::ControlLoop;
use super::external::{open_bridge, stop_every_robot, Control};
use super::feed::{
    start_log, start_remote, start_vision, wait_for_thread, FeedCounts, FrameTiming, VisionMsg, THREAD_GRACE,
};
use super::operator_feed::{operator_change, Change, Holds, View};
use super::shutdown::{Shutdown, ShutdownKind};
use super::summary::Summary;
use super::RuntimeError;
use crate::geometry::Vec2;
use crate::operator::OperatorInputs;
use crate::view::state::Snapshot;

/// How fast recorded input is replayed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Speed {
    /// Paced at this multiple of real time.
    Realtime(f64),
    /// As fast as possible.
    Max,
}

/// Options of one session.
#[derive(Debug, Clone)]
pub struct SessionOptions {
    /// Pacing.
    pub speed: Speed,
    /// The operator's controls (terminal, live view): e-stop, pause, goals.
    pub operator: Option<OperatorInputs>,
    /// Where the live view's snapshots go.
    pub view: Option<watch::Sender<Arc<Snapshot>>>,
    /// Start-up checks before any robot moves (`run`), if wanted.
    pub startup: Option<StartupChecks>,
    /// The virtual rig whose camera is the frame source, when the config's
    /// camera is `virtual:…`.
    pub rig: Option<Arc<crate::rig::VirtualRig>>,
    /// Where detections, tracks, commands, safety and link events are recorded.
    pub recorder: Option<crate::record::Recorder>,
    /// Recorded tracks to run the controller on instead of a camera (`replay --log`).
    pub log: Option<super::TrackLog>,
    /// With camera nodes: the session's time zero on the lab clock (UNIX
    /// ns); default now.
    pub start_ns: Option<u64>,
    /// Where input refused at the edges (camera nodes, live view) is
    /// counted; the summary reports it.
    pub refusals: crate::refusals::Refusals,
    /// Frames the session has taken so far, for a progress display.
    pub progress: Option<Arc<std::sync::atomic::AtomicU64>>,
    /// Run the virtual rig's world without its camera (`run --sim`): the
    /// true poses are the tracks, every control period.
    pub sim: bool,
}

/// A multi-camera session's time zero when none is given: now, plus a lead
/// that lets every embedded camera open its detector before its recorded
/// footage is due (a frame late by a period is dropped).
fn default_start() -> u64 {
    crate::nodes::unix_ns_now() + RECORDED_LEAD.as_nanos() as u64
}

/// See [`default_start`].
const RECORDED_LEAD: Duration = Duration::from_millis(500);

/// Start-up checks: every configured robot visible and every hardware link
/// connected. Until they pass, every robot is held stopped.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StartupChecks {
    /// How long (frame time) to wait for them to pass.
    pub window: Duration,
    /// Report, then start at once even when they fail.
    pub force: bool,
}

/// The start-up report: what is missing, one line each; empty when all pass.
fn startup_problems(settings: &Settings, tracks: &[Track], links: &[Box<dyn Link>]) -> Vec<String> {
    let mut problems = Vec::new();
    let unseen: Vec<&str> = tracks
        .iter()
        .zip(&settings.robots)
        .filter(|(t, _)| !t.seen)
        .map(|(_, r)| r.name.as_str())
        .collect();
    if !unseen.is_empty() {
        problems.push(format!(
            "robots not visible: {} of {} ({})",
            unseen.len(),
            settings.robots.len(),
            unseen.join(", ")
        ));
    }
    for l in links {
        if let Some(s) = l.status() {
            if !s.connected {
                problems.push(format!(
                    "link of {} not connected: {} ({})",
                    s.robot,
                    s.target,
                    s.last_error.as_deref().unwrap_or("no answer yet")
                ));
            }
        }
    }
    problems
}

impl Default for SessionOptions {
    fn default() -> Self {
        Self {
            speed: Speed::Max,
            operator: None,
            view: None,
            startup: None,
            rig: None,
            recorder: None,
            log: None,
            start_ns: None,
            refusals: Default::default(),
            progress: None,
            sim: false,
        }
    }
}

fn report_startup(problems: &[String], forced: bool) {
    if problems.is_empty() {
        eprintln!("start-up checks passed: every robot visible, every link connected");
        return;
    }
    eprintln!("start-up checks failed:");
    for p in problems {
        eprintln!("  - {p}");
    }
    if forced {
        eprintln!("starting anyway (--force); robots that are not seen stay stopped as lost");
    } else {
        eprintln!("no robot was moved; fix the above or pass --force");
    }
}

/// One control tick at `t` on `tracks`, its commands handed to the links.
async fn tick_and_send(
    control: &mut Control,
    links: &mut [Box<dyn Link>],
    books: &mut Books,
    t: Duration,
    tracks: &[Track],
    last_frame: Option<Duration>,
) {
    let tick = control.tick(t, tracks, last_frame).await;
    send_all(links, books, tick.t, &tick.commands).await;
    books.record_links(tick.t, links);
    books.summary.ticks += 1;
    if fault::panic_due(books.summary.ticks) {
        panic!("injected fault (SWARMRIG_FAULT) at tick {}", books.summary.ticks);
    }
}

/// Fault injection for the safety tests: `SWARMRIG_FAULT=panic-at-tick:N`
/// panics the control task at tick N, to show that a panic stops every robot.
mod fault {
    use std::sync::OnceLock;

    fn panic_tick() -> Option<u64> {
        static TICK: OnceLock<Option<u64>> = OnceLock::new();
        *TICK.get_or_init(|| {
            std::env::var("SWARMRIG_FAULT")
                .ok()?
                .strip_prefix("panic-at-tick:")?
                .parse()
                .ok()
        })
    }

    /// Whether the injected panic is due at `tick`.
    pub(super) fn panic_due(tick: u64) -> bool {
        panic_tick() == Some(tick)
    }
}

/// Report failed start-up checks and the error that ends the session.
pub(super) fn refuse_startup(problems: Vec<String>) -> RuntimeError {
    report_startup(&problems, false);
    RuntimeError::StartupRefused { problems }
}

/// Send one command to every robot's link; a failing link is logged, never fatal.
async fn send_all(links: &mut [Box<dyn Link>], books: &mut Books, t: Duration, commands: &[Command]) {
    if let Some(rec) = &books.recorder {
        rec.commands(t, commands);
    }
    for (i, (link, command)) in links.iter_mut().zip(commands).enumerate() {
        books.record(i, t, command);
        if let Err(e) = link.send(Outgoing { t, command: *command }).await {
            tracing::error!(robot = link.robot(), error = %e, "link send failed");
        }
    }
}

/// How far before a tick's due time a frame still counts as that tick's.
/// Capture times (index / fps) and tick times (a sum of periods) are
/// rounded separately, so at equal rates a frame can be due a few
/// nanoseconds "early"; without slack its tick would wait a whole period
/// for the timer and run on a frame-old world.
const TICK_SLACK: Duration = Duration::from_micros(500);

/// Run a session over the configured source until its end, a shutdown, or a fatal error.
pub async fn run_session(
    settings: &Settings,
    links: &mut [Box<dyn Link>],
    opts: &SessionOptions,
    mut shutdown: Shutdown,
) -> Result<Summary, RuntimeError> {
    let counts = Arc::new(FeedCounts::default());
    // The external controller's listener is up before the first frame.
    if opts.sim && opts.rig.is_none() {
        return Err(RuntimeError::Rig(crate::rig::RigError::NoScenario));
    }
    // The external controller's listener is up, and its script connected,
    // before the first frame; the robots are stopped meanwhile.
    let mut bridge = match settings.controller.external() {
        Some(_) => {
            // Sent, not awaited: hardware links deliver it as they connect.
            stop_every_robot(links, StopReason::Startup, false).await;
            match open_bridge(settings, opts, &mut shutdown).await {
                Ok(b) => Some(b),
                Err(e) => return Err(e),
            }
        }
        None => None,
    };
    // With camera nodes, time zero is agreed on the lab clock (UNIX ns).
    let remote_start =
        (opts.log.is_none() && !settings.cameras.is_empty()).then(|| opts.start_ns.unwrap_or_else(default_start));
    let source = match (&opts.log, remote_start) {
        (Some(log), _) => log
            .take()
            .ok_or(RuntimeError::LogTaken)
            .and_then(|frames| start_log(&log.desc, frames, opts.speed)),
        (None, Some(start_ns)) => start_remote(settings, start_ns, opts.refusals.clone()),
        (None, None) => match &opts.rig {
            Some(rig) if opts.sim => super::sim_feed::start_sim(rig.clone(), settings.controller.period(), opts.speed),
            _ => {
                start_vision(
                    settings,
                    opts.speed,
                    opts.rig.as_deref(),
                    counts.clone(),
                    opts.recorder.clone(),
                )
                .await
            }
        },
    };
    let (started, mut rx) = match source {
        Ok(s) => s,
        Err(e) => {
            // A source that does not open ends the session before it began:
            // no robot was commanded, unless the external controller's
            // start-up stopped them (then they are told the session is over).
            if let Some(b) = bridge.take() {
                stop_every_robot(links, StopReason::Fatal, true).await;
                b.end().await;
            }
            return Err(e);
        }
    };
    if let Some(rec) = &opts.recorder {
        // The recording's times: time zero on the wall clock.
        rec.start(match remote_start {
            Some(ns) => std::time::UNIX_EPOCH + Duration::from_nanos(ns),
            None => std::time::SystemTime::now() - started.epoch.elapsed(),
        });
    }
    let wall_start = started.epoch;
    let mut control = Control {
        control: ControlLoop::new(settings),
        bridge,
        refusals: opts.refusals.clone(),
        holds: opts.operator.as_ref().map(|i| (i.estop.clone(), i.paused.clone())),
        speed: opts.speed,
    };
    let mut books = Books::new(
        settings,
        started.source.clone(),
        control.control.controller_name(),
        opts.recorder.clone(),
    );
    let period = settings.controller.period();
    let mut next_tick = Duration::ZERO;
    let mut tracks: Vec<Track> = (0..settings.robots.len())
        .map(|robot| Track {
            robot,
            pose: None,
            seen: false,
            age: None,
            lost: true,
            velocity: Default::default(),
        })
        .collect();
    let mut last_frame: Option<Duration> = None;
    let mut fatal: Option<RuntimeError> = None;
    let mut ended_by = StopReason::EndOfInput;

    // Ticks follow frames: a frame that arrives when a tick is due is
    // used at once (so the latency is localisation plus one tick), and at
    // most one tick runs per frame. When no frame comes for a whole period,
    // ticks run anyway on the last tracks, so the camera-stall check fires.
    let mut inputs = opts.operator.clone();
    // Start-up: held until the checks pass (or the window ends).
    let mut startup = opts.startup;
    let mut startup_from: Option<Duration> = None;
    let mut holds = Holds {
        estop: inputs.as_ref().is_some_and(|i| *i.estop.borrow()),
        paused: inputs.as_ref().is_some_and(|i| *i.paused.borrow()),
        startup: startup.is_some(),
    };
    holds.apply(&mut control.control);
    let view = View {
        tx: opts.view.as_ref(),
        teams: settings.robots.iter().map(|r| r.team).collect(),
        team_count: settings.teams.len(),
        cameras: started.cameras.clone(),
    };
    view.publish(&control.control, &books, Duration::ZERO, &tracks, links, holds);
    // In real time a frame waits here until its capture time has come (the
    // control clock never runs ahead of the footage), while ticks, the
    // operator and shutdown go on. Footage is read ahead (the channel holds
    // a few frames); camera nodes' frames arrive after their capture. A
    // node's clock may be ahead by the tolerance and its capture time by
    // as much again (the feed refuses anything further), so one of theirs
    // due later than that and a period is refused: the second wall.
    let future_limit = started
        .cameras
        .is_some()
        .then_some(2 * settings.network.clock_tolerance + period + TICK_SLACK);
    let mut waiting: Option<(Box<crate::vision::VisionOutput>, FrameTiming, tokio::time::Instant)> = None;
    loop {
        let overdue = match opts.speed {
            Speed::Realtime(k) => wall_start + (next_tick + period).div_f64(k),
            Speed::Max => tokio::time::Instant::now() + Duration::from_secs(3600),
        };
        let frame_due = waiting.as_ref().map(|w| w.2);
        let msg = tokio::select! {
            m = rx.recv(), if waiting.is_none() => match (m, opts.speed) {
                (Some(VisionMsg::Frame(out, timing)), Speed::Realtime(k)) => {
                    let due = wall_start + out.t.div_f64(k);
                    if future_limit.is_some_and(|limit| due > tokio::time::Instant::now() + limit) {
                        books.summary.frames_future += 1;
                        if books.summary.frames_future == 1 {
                            tracing::warn!(
                                capture_s = out.t.as_secs_f64(),
                                ahead_s = (due - tokio::time::Instant::now()).as_secs_f64(),
                                "frame from the future refused (its capture time has not come yet); more are counted"
                            );
                        }
                    } else {
                        waiting = Some((out, timing, due));
                    }
                    continue;
                }
                (m, _) => m,
            },
            _ = tokio::time::sleep_until(frame_due.unwrap_or(overdue)), if frame_due.is_some() => {
                waiting.take().map(|(out, timing, _)| VisionMsg::Frame(out, timing))
            }
            _ = tokio::time::sleep_until(overdue) => {
                tick_and_send(&mut control, links, &mut books, next_tick, &tracks, last_frame).await;
                view.publish(&control.control, &books, next_tick, &tracks, links, holds);
                next_tick += period;
                continue;
            }
            Some(change) = operator_change(inputs.as_mut()) => {
                let before = holds.reason();
                match change {
                    Change::Holds { estop, paused } => {
                        holds.estop = estop;
                        holds.paused = paused;
                        holds.apply(&mut control.control);
                    }
                    Change::Goals(goals) => {
                        for (team, (want, now)) in goals.iter().zip(control.control.goals()).enumerate() {
                            if Vec2::new(want[0], want[1]) != now {
                                control.control.set_goal(team, Vec2::new(want[0], want[1]));
                            }
                        }
                    }
                }
                // A new hold acts at once, not at the next tick.
                if let Some(reason) = holds.reason().filter(|r| before != Some(*r)) {
                    let stops = vec![Command::Stop(reason); links.len()];
                    send_all(links, &mut books, last_frame.unwrap_or_default(), &stops).await;
                }
                view.publish(&control.control, &books, last_frame.unwrap_or_default(), &tracks, links, holds);
                continue;
            }
            _ = shutdown.recv() => { ended_by = StopReason::Shutdown; break; }
        };
        match msg {
            Some(VisionMsg::Frame(out, timing)) => {
                books.frame_timing(&timing);
                // A gap in the footage: the ticks it skipped, on the old
                // tracks. Past the camera-stall time every one is a stop, so a
                // longer gap (a recording with hours between two frames) runs
                // that far, then jumps to the frame.
                let stall_ticks = (settings.safety.camera_stall.as_secs_f64() / period.as_secs_f64()).ceil() as u64 + 2;
                let (mut ran, mut jumped) = (0, false);
                while next_tick + period + TICK_SLACK <= out.t {
                    if ran >= stall_ticks && !jumped {
                        let behind = out.t.saturating_sub(next_tick).as_secs_f64() / period.as_secs_f64();
                        next_tick += period.mul_f64((behind - 1.0).floor().max(0.0));
                        jumped = true;
                        continue;
                    }
                    tick_and_send(&mut control, links, &mut books, next_tick, &tracks, last_frame).await;
                    next_tick += period;
                    ran += 1;
                }
                books.observe(&out);
                if let Some(rec) = &books.recorder {
                    rec.frame(out.t, &out.detections, &out.tracks);
                }
                books.summary.frames += 1;
                if let Some(p) = &opts.progress {
                    p.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                }
                tracks = out.tracks;
                last_frame = Some(out.t);
                if let Some(checks) = startup {
                    let from = *startup_from.get_or_insert(out.t);
                    let problems = startup_problems(settings, &tracks, links);
                    let timed_out = out.t.saturating_sub(from) >= checks.window;
                    if problems.is_empty() || checks.force {
                        report_startup(&problems, checks.force);
                        startup = None;
                        holds.startup = false;
                        holds.apply(&mut control.control);
                    } else if timed_out {
                        ended_by = StopReason::Startup;
                        fatal = Some(refuse_startup(problems));
                        break;
                    }
                }
                if out.t + TICK_SLACK >= next_tick {
                    let started = Instant::now();
                    tick_and_send(&mut control, links, &mut books, out.t, &tracks, last_frame).await;
                    // From reading the frame (decoding it, for recorded
                    // footage) to the hand-off of its commands.
                    books
                        .latencies
                        .push((timing.total() + started.elapsed()).as_secs_f64() * 1e3);
                    // This tick serves every due time up to its frame's: the
                    // next is due after it (a frame later than its due time
                    // would otherwise leave one due at or before `out.t`,
                    // and the next frame would run a second tick at the same time).
                    next_tick += period;
                    while next_tick <= out.t + TICK_SLACK {
                        next_tick += period;
                    }
                }
                view.publish(&control.control, &books, out.t, &tracks, links, holds);
            }
            Some(VisionMsg::Done { corrupt }) => {
                books.summary.frames_corrupt = corrupt;
                if startup.is_some() {
                    // The input ended before the checks passed.
                    ended_by = StopReason::Startup;
                    fatal = Some(refuse_startup(startup_problems(settings, &tracks, links)));
                }
                break;
            }
            Some(VisionMsg::Failed(e)) => {
                ended_by = StopReason::Fatal;
                fatal = Some(e);
                break;
            }
            None => break,
        }
    }
    // Every exit path: stop every robot first.
    let stops = vec![Command::Stop(ended_by); links.len()];
    send_all(links, &mut books, next_tick, &stops).await;
    // Then wait for each stop to be delivered, all links at once, each within
    // its own deadline (a link that is reconnecting delivers it on connecting).
    let mut final_stops = vec![None; links.len()];
    if shutdown.poll() != Some(ShutdownKind::Immediate) {
        let delivered = futures_util::future::join_all(links.iter_mut().map(|link| async move {
            let outcome = link.flush().await;
            if let Err(e) = &outcome {
                tracing::error!(robot = link.robot(), error = %e, "final stop not delivered");
            }
            link.status().map(|s| s.delivery(outcome.is_ok()))
        }));
        tokio::select! {
            outcomes = delivered => final_stops = outcomes,
            _ = shutdown.recv() => { tracing::warn!("waiting for the final stops skipped by second signal"); }
        }
    }
    if let Some(bridge) = control.bridge.take() {
        books.summary.external = Some(super::summary::ExternalSummary::of(&bridge.stats));
        bridge.end().await;
    }
    // The feeding thread sees the closed channel at its next frame and ends;
    // the process must not exit while it is inside the decoder.
    drop(rx);
    wait_for_thread(started.thread, THREAD_GRACE).await;
    view.publish(&control.control, &books, next_tick, &tracks, links, holds);
    view.end(ended_by);
    let mut summary = books.finish(next_tick, ended_by.as_str());
    counts.fill(&mut summary);
    if let Some(cameras) = &started.cameras {
        summary.cameras = cameras.snapshot();
    }
    summary.refused = opts.refusals.counts();
    for (i, link) in links.iter().enumerate() {
        if let (Some(status), Some(robot)) = (link.status(), settings.robots.get(i)) {
            if let Some(r) = summary.robots.get_mut(&robot.name) {
                r.link = Some(status);
                r.final_stop = final_stops[i].map(String::from);
            }
        }
    }
    match fatal {
        Some(e) => Err(RuntimeError::Aborted {
            summary: Box::new(summary),
            source: Box::new(e),
        }),
        None => Ok(summary),
    }
}
