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

use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use opencv::prelude::*;
use tokio::sync::mpsc;

use crate::camera::Calibration;
use crate::config::Settings;
use crate::frames::FrameSource;
use crate::link::{Command, Link, Outgoing, StopReason};
use crate::vision::{Track, Vision, VisionOutput};

use super::control_loop::ControlLoop;
use super::shutdown::{Shutdown, ShutdownKind};
use super::summary::{Latency, RobotSummary, Summary};
use super::RuntimeError;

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
    /// Bound on waiting for links to flush at shutdown.
    pub flush_timeout: Duration,
    /// The operator's e-stop (`true` = stop everything and hold).
    pub estop: Option<tokio::sync::watch::Receiver<bool>>,
    /// Start-up checks before any robot moves (`run`), if wanted.
    pub startup: Option<StartupChecks>,
    /// The virtual rig whose camera is the frame source, when the config's
    /// camera is `virtual:…`.
    pub rig: Option<Arc<crate::rig::VirtualRig>>,
    /// Where detections, tracks, commands, safety and link events are recorded.
    pub recorder: Option<crate::record::Recorder>,
    /// Recorded tracks to run the controller on instead of a camera (`replay --log`).
    pub log: Option<TrackLog>,
}

/// Recorded tracks: a description of the recording, and its frames (capture
/// time, one track per configured robot).
#[derive(Debug, Clone)]
pub struct TrackLog {
    /// Where they come from, for the summary.
    pub desc: String,
    /// The frames.
    pub frames: Arc<Vec<(Duration, Vec<Track>)>>,
}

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
            flush_timeout: Duration::from_secs(1),
            estop: None,
            startup: None,
            rig: None,
            recorder: None,
            log: None,
        }
    }
}

enum VisionMsg {
    Frame(Box<VisionOutput>, Duration),
    Failed(RuntimeError),
    Done { corrupt: u64 },
}

struct Started {
    source: String,
    /// Time zero of the session: the source's clock.
    epoch: tokio::time::Instant,
    /// The thread feeding the session, waited for at the end.
    thread: std::thread::JoinHandle<()>,
}

/// Real-time pacing the vision thread keeps up with: `(wall clock at time
/// zero, speed)`. A frame whose due time has passed by more than a frame
/// period is dropped before localisation, and counted.
type Pacing = Option<(tokio::time::Instant, f64)>;

/// Feed recorded tracks to the control task as if vision had produced them,
/// paced like footage.
fn start_log(
    desc: &str,
    frames: Arc<Vec<(Duration, Vec<Track>)>>,
    speed: Speed,
) -> Result<(Started, mpsc::Receiver<VisionMsg>), RuntimeError> {
    let (tx, rx) = mpsc::channel(2);
    let epoch = tokio::time::Instant::now();
    let thread = std::thread::Builder::new()
        .name("log".into())
        .spawn(move || {
            for (t, tracks) in frames.iter() {
                if let Speed::Realtime(k) = speed {
                    let due = epoch.into_std() + t.div_f64(k);
                    if let Some(wait) = due.checked_duration_since(Instant::now()) {
                        std::thread::sleep(wait);
                    }
                }
                let out = VisionOutput {
                    t: *t,
                    detections: Vec::new(),
                    markers: Vec::new(),
                    tracks: tracks.clone(),
                    events: Default::default(),
                };
                if tx
                    .blocking_send(VisionMsg::Frame(Box::new(out), Duration::ZERO))
                    .is_err()
                {
                    return;
                }
            }
            let _ = tx.blocking_send(VisionMsg::Done { corrupt: 0 });
        })
        .map_err(RuntimeError::Thread)?;
    Ok((
        Started {
            source: desc.to_string(),
            epoch,
            thread,
        },
        rx,
    ))
}

/// Open the camera (or the virtual rig's camera) and calibration, check
/// they agree, and start the vision thread.
fn start_vision(
    settings: &Settings,
    speed: Speed,
    rig: Option<&crate::rig::VirtualRig>,
    dropped: Arc<AtomicU64>,
) -> Result<(Started, mpsc::Receiver<VisionMsg>), RuntimeError> {
    let calib_path: PathBuf = settings.camera.calibration.clone().ok_or(RuntimeError::NoCalibration)?;
    let calib = Calibration::load(&calib_path)?;
    let source = match rig {
        Some(rig) => {
            let k = match speed {
                Speed::Realtime(k) => k,
                Speed::Max => 1.0,
            };
            let camera = rig.camera(k)?;
            FrameSource::from_producer(settings.camera.source.to_string(), Box::new(camera))
        }
        None => FrameSource::open(&settings.camera.source, settings.camera.fps)?,
    };
    if let Some((w, h)) = source.size() {
        if (w, h) != (calib.image_width, calib.image_height) {
            return Err(RuntimeError::ResolutionMismatch {
                calibration: calib_path,
                calib_size: (calib.image_width, calib.image_height),
                source_desc: source.describe().to_string(),
                source_size: (w, h),
            });
        }
    }
    let desc = source.describe().to_string();
    let epoch = tokio::time::Instant::from_std(source.epoch());
    let pacing = match speed {
        Speed::Realtime(k) => Some((epoch, k)),
        Speed::Max => None,
    };
    let (tx, rx) = mpsc::channel(2);
    let settings = settings.clone();
    let thread = std::thread::Builder::new()
        .name("vision".into())
        .spawn(move || vision_thread(settings, calib, calib_path, source, tx, pacing, dropped))
        .map_err(RuntimeError::Thread)?;
    Ok((
        Started {
            source: desc,
            epoch,
            thread,
        },
        rx,
    ))
}

fn vision_thread(
    settings: Settings,
    calib: Calibration,
    calib_path: PathBuf,
    mut source: FrameSource,
    tx: mpsc::Sender<VisionMsg>,
    pacing: Pacing,
    dropped: Arc<AtomicU64>,
) {
    let frame_period = Duration::from_secs_f64(1.0 / source.fps().max(1e-3));
    let (cw, ch) = (calib.image_width, calib.image_height);
    let mut vision = match Vision::new(&settings, calib, &calib_path) {
        Ok(v) => v,
        Err(e) => {
            let _ = tx.blocking_send(VisionMsg::Failed(e.into()));
            return;
        }
    };
    let mut next_index = 0;
    loop {
        let frame = match source.next_frame() {
            Ok(Some(f)) => f,
            Ok(None) => break,
            Err(e) => {
                let _ = tx.blocking_send(VisionMsg::Failed(e.into()));
                return;
            }
        };
        // A live source skips the frames it exposed while we were busy.
        if source.is_live() && frame.index > next_index {
            dropped.fetch_add(frame.index - next_index, Ordering::Relaxed);
        }
        next_index = frame.index + 1;
        // Behind real time by more than a frame: drop it rather than fall further behind.
        if let Some((start, k)) = pacing {
            let due = start + frame.t.div_f64(k);
            if tokio::time::Instant::now() > due + frame_period.div_f64(k) {
                dropped.fetch_add(1, Ordering::Relaxed);
                tracing::debug!(frame = frame.index, "behind real time; frame dropped");
                continue;
            }
        }
        let read_at = Instant::now();
        let size = frame
            .gray
            .size()
            .map(|s| (s.width as u32, s.height as u32))
            .unwrap_or((0, 0));
        if size != (cw, ch) {
            let _ = tx.blocking_send(VisionMsg::Failed(RuntimeError::ResolutionMismatch {
                calibration: calib_path.clone(),
                calib_size: (cw, ch),
                source_desc: source.describe().to_string(),
                source_size: size,
            }));
            return;
        }
        let msg = match vision.step(&frame.gray, frame.t) {
            Ok(out) => VisionMsg::Frame(Box::new(out), read_at.elapsed()),
            Err(e) => VisionMsg::Failed(e.into()),
        };
        let failed = matches!(msg, VisionMsg::Failed(_));
        if source.is_live() && !failed {
            // A live camera does not wait: when control has not taken the
            // previous frames, this one is dropped.
            match tx.try_send(msg) {
                Ok(()) => {}
                Err(mpsc::error::TrySendError::Full(_)) => {
                    dropped.fetch_add(1, Ordering::Relaxed);
                }
                Err(mpsc::error::TrySendError::Closed(_)) => return,
            }
        } else if tx.blocking_send(msg).is_err() || failed {
            return;
        }
    }
    let _ = tx.blocking_send(VisionMsg::Done {
        corrupt: source.skipped(),
    });
}

/// Bookkeeping of the control task.
struct Books {
    names: Vec<String>,
    summary: Summary,
    stopped: Vec<Option<StopReason>>,
    lost_since: Vec<Option<Duration>>,
    latencies: Vec<f64>,
    recorder: Option<crate::record::Recorder>,
    /// Each link's status as last recorded.
    link_seen: Vec<Option<crate::link::manager::LinkStatus>>,
}

impl Books {
    fn new(settings: &Settings, source: String, controller: &str, recorder: Option<crate::record::Recorder>) -> Self {
        let names: Vec<String> = settings.robots.iter().map(|r| r.name.clone()).collect();
        let summary = Summary {
            source,
            controller: controller.to_string(),
            robots: names.iter().map(|n| (n.clone(), RobotSummary::default())).collect(),
            ..Default::default()
        };
        let n = names.len();
        Self {
            names,
            summary,
            stopped: vec![None; n],
            lost_since: vec![None; n],
            latencies: Vec::new(),
            recorder,
            link_seen: vec![None; n],
        }
    }

    fn record(&mut self, i: usize, t: Duration, command: &Command) {
        let r = self.summary.robots.get_mut(&self.names[i]).expect("robot");
        let state = match command {
            Command::Drive(_) => {
                r.commands += 1;
                None
            }
            Command::Stop(reason) => {
                r.stops += 1;
                if self.stopped[i] != Some(*reason) {
                    *self
                        .summary
                        .safety_stops
                        .entry(reason.as_str().to_string())
                        .or_default() += 1;
                }
                Some(*reason)
            }
        };
        if state != self.stopped[i] {
            if let Some(rec) = &self.recorder {
                rec.safety(t, i, state);
            }
        }
        self.stopped[i] = state;
    }

    /// Record the links whose status changed since last time.
    fn record_links(&mut self, t: Duration, links: &[Box<dyn Link>]) {
        let Some(rec) = &self.recorder else { return };
        for (i, link) in links.iter().enumerate() {
            let Some(now) = link.status() else { continue };
            let changed = self.link_seen[i].as_ref().is_none_or(|s| {
                (
                    s.connected,
                    s.connects,
                    s.connect_failures,
                    s.timeouts,
                    s.io_errors,
                    s.malformed,
                ) != (
                    now.connected,
                    now.connects,
                    now.connect_failures,
                    now.timeouts,
                    now.io_errors,
                    now.malformed,
                ) || (s.stale_replaced, s.battery) != (now.stale_replaced, now.battery)
            });
            if changed {
                rec.link(t, &now);
                self.link_seen[i] = Some(now);
            }
        }
    }

    fn observe(&mut self, out: &VisionOutput) {
        for tr in &out.tracks {
            let name = &self.names[tr.robot];
            let r = self.summary.robots.get_mut(name).expect("robot");
            if tr.seen {
                r.frames_seen += 1;
            }
            match (tr.lost, self.lost_since[tr.robot]) {
                (true, None) => {
                    r.lost_events += 1;
                    self.lost_since[tr.robot] = Some(out.t);
                }
                (false, Some(since)) => {
                    r.lost_seconds += (out.t - since).as_secs_f64();
                    self.lost_since[tr.robot] = None;
                }
                _ => {}
            }
        }
    }

    fn finish(mut self, end: Duration, ended_by: &str) -> Summary {
        for (i, since) in self.lost_since.iter().enumerate() {
            if let Some(since) = since {
                let r = self.summary.robots.get_mut(&self.names[i]).expect("robot");
                r.lost_seconds += end.saturating_sub(*since).as_secs_f64();
            }
        }
        self.summary.latency = Latency::from_samples(self.latencies);
        self.summary.duration_s = end.as_secs_f64();
        self.summary.ended_by = ended_by.to_string();
        self.summary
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
    control: &mut ControlLoop,
    links: &mut [Box<dyn Link>],
    books: &mut Books,
    t: Duration,
    tracks: &[Track],
    last_frame: Option<Duration>,
) {
    let tick = control.tick(t, tracks, last_frame);
    send_all(links, books, tick.t, &tick.commands).await;
    books.record_links(tick.t, links);
    books.summary.ticks += 1;
}

/// Report failed start-up checks and the error that ends the session.
fn refuse_startup(problems: Vec<String>) -> RuntimeError {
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

/// How long the end of a session waits for the vision thread to finish its frame.
const THREAD_GRACE: Duration = Duration::from_secs(3);

/// Wait (on the wall clock, without blocking the runtime) for `thread` to end,
/// at most `grace`.
async fn wait_for_thread(thread: std::thread::JoinHandle<()>, grace: Duration) {
    let deadline = Instant::now() + grace;
    while !thread.is_finished() {
        if Instant::now() >= deadline {
            tracing::warn!(grace_s = grace.as_secs_f64(), "vision thread still busy at exit");
            return;
        }
        // A real sleep: under paused tokio time a tokio sleep would not wait.
        tokio::task::yield_now().await;
        std::thread::sleep(Duration::from_millis(2));
    }
    let _ = thread.join();
}

/// Run a session over the configured source until its end, a shutdown, or a fatal error.
pub async fn run_session(
    settings: &Settings,
    links: &mut [Box<dyn Link>],
    opts: &SessionOptions,
    mut shutdown: Shutdown,
) -> Result<Summary, RuntimeError> {
    let dropped = Arc::new(AtomicU64::new(0));
    let (started, mut rx) = match &opts.log {
        Some(log) => start_log(&log.desc, log.frames.clone(), opts.speed)?,
        None => start_vision(settings, opts.speed, opts.rig.as_deref(), dropped.clone())?,
    };
    let wall_start = started.epoch;
    let mut control = ControlLoop::new(settings);
    let mut books = Books::new(
        settings,
        started.source.clone(),
        control.controller_name(),
        opts.recorder.clone(),
    );
    if let Some(rec) = &opts.recorder {
        rec.config(&settings.path);
    }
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
    let mut estop = opts.estop.clone();
    // Start-up: held until the checks pass (or the window ends).
    let mut startup = opts.startup;
    let mut startup_from: Option<Duration> = None;
    if startup.is_some() {
        control.hold(StopReason::Startup);
    }
    loop {
        let overdue = match opts.speed {
            Speed::Realtime(k) => wall_start + (next_tick + period).div_f64(k),
            Speed::Max => tokio::time::Instant::now() + Duration::from_secs(3600),
        };
        let msg = tokio::select! {
            m = rx.recv() => m,
            _ = tokio::time::sleep_until(overdue) => {
                tick_and_send(&mut control, links, &mut books, next_tick, &tracks, last_frame).await;
                next_tick += period;
                continue;
            }
            // The e-stop acts at once, not at the next tick.
            Some(held) = async {
                match estop.as_mut() {
                    Some(rx) => rx.changed().await.ok().map(|_| *rx.borrow_and_update()),
                    None => std::future::pending().await,
                }
            } => {
                if held {
                    control.hold(StopReason::EStop);
                    let stops = vec![Command::Stop(StopReason::EStop); links.len()];
                    send_all(links, &mut books, last_frame.unwrap_or_default(), &stops).await;
                } else if startup.is_none() {
                    control.release();
                } else {
                    control.hold(StopReason::Startup);
                }
                continue;
            }
            _ = shutdown.recv() => { ended_by = StopReason::Shutdown; break; }
        };
        match msg {
            Some(VisionMsg::Frame(out, vision_time)) => {
                if let Speed::Realtime(k) = opts.speed {
                    let due = wall_start + out.t.div_f64(k);
                    tokio::select! {
                        _ = tokio::time::sleep_until(due) => {}
                        _ = shutdown.recv() => { ended_by = StopReason::Shutdown; break; }
                    }
                }
                // A gap in the footage: the ticks it skipped, on the old tracks.
                while next_tick + period <= out.t {
                    tick_and_send(&mut control, links, &mut books, next_tick, &tracks, last_frame).await;
                    next_tick += period;
                }
                books.observe(&out);
                if let Some(rec) = &books.recorder {
                    rec.frame(out.t, &out.detections, &out.tracks);
                }
                books.summary.frames += 1;
                tracks = out.tracks;
                last_frame = Some(out.t);
                if let Some(checks) = startup {
                    let from = *startup_from.get_or_insert(out.t);
                    let problems = startup_problems(settings, &tracks, links);
                    let timed_out = out.t.saturating_sub(from) >= checks.window;
                    if problems.is_empty() || checks.force {
                        report_startup(&problems, checks.force);
                        startup = None;
                        let held = estop.as_ref().is_some_and(|e| *e.borrow());
                        if !held {
                            control.release();
                        }
                    } else if timed_out {
                        ended_by = StopReason::Startup;
                        fatal = Some(refuse_startup(problems));
                        break;
                    }
                }
                if out.t >= next_tick {
                    let started = Instant::now();
                    tick_and_send(&mut control, links, &mut books, out.t, &tracks, last_frame).await;
                    // From the decoded frame to the hand-off of its commands.
                    books
                        .latencies
                        .push((vision_time + started.elapsed()).as_secs_f64() * 1e3);
                    next_tick += period;
                }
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
    if shutdown.poll() != Some(ShutdownKind::Immediate) {
        let flush = async {
            for link in links.iter_mut() {
                if let Err(e) = link.flush().await {
                    tracing::error!(robot = link.robot(), error = %e, "flush failed");
                }
            }
        };
        tokio::select! {
            _ = tokio::time::timeout(opts.flush_timeout, flush) => {}
            _ = shutdown.recv() => { tracing::warn!("flush skipped by second signal"); }
        }
    }
    // The feeding thread sees the closed channel at its next frame and ends;
    // the process must not exit while it is inside the decoder.
    drop(rx);
    wait_for_thread(started.thread, THREAD_GRACE).await;
    let mut summary = books.finish(next_tick, ended_by.as_str());
    summary.frames_dropped = dropped.load(Ordering::Relaxed);
    for (i, link) in links.iter().enumerate() {
        if let (Some(status), Some(robot)) = (link.status(), settings.robots.get(i)) {
            if let Some(r) = summary.robots.get_mut(&robot.name) {
                r.link = Some(status);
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
