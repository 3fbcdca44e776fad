//! Glue shared by `run` and `replay`: start the runtime, open links, run a
//! session, print its summary.

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::Result;

use tokio::sync::watch;

use super::{BadInput, Format};
use crate::config::{Settings, ViewSettings, ViewToken};
use crate::link::dry_run;
use crate::operator::Controls;
use crate::record::{self, Recording};
use crate::rig::VirtualRig;
use crate::runtime::control_loop::ControlLoop;
use crate::runtime::{self, shutdown, RuntimeError, SessionOptions, ShutdownController, Summary};
use crate::view::{self, Scene, ServeOptions, Snapshot, ViewServer};

fn print_summary(summary: &Summary, format: Format) -> Result<()> {
    match format {
        Format::Text => eprint!("{summary}"),
        Format::Json => println!("{}", serde_json::to_string(summary)?),
    }
    Ok(())
}

/// The live view's command-line options, shared by `run` and `replay`.
#[derive(Debug, Clone, clap::Args)]
pub struct ViewArgs {
    /// Serve the live view on this port instead of `view.port` (0: any free port).
    #[arg(long, value_name = "PORT", env = "SWARMRIG_VIEW_PORT")]
    pub view_port: Option<u16>,
    /// Do not serve the live view.
    #[arg(long)]
    pub no_view: bool,
}

impl ViewArgs {
    /// Put these into the config overrides.
    pub fn apply(&self, overrides: &mut crate::config::Overrides) {
        overrides.view_port = self.view_port;
        overrides.no_view = self.no_view;
    }
}

/// The recording's command-line options, shared by `run` and `replay`.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct RecordArgs {
    /// Record the session to this MCAP file (opens in Foxglove).
    #[arg(long, value_name = "FILE.mcap")]
    pub record: Option<PathBuf>,
    /// Also record the camera's frames (JPEG) in the recording.
    #[arg(long, requires = "record")]
    pub record_frames: bool,
}

/// Files a session writes besides its summary.
#[derive(Debug, Default)]
pub struct Outputs {
    /// The virtual rig's ground truth (CSV).
    pub truth: Option<PathBuf>,
    /// The session recording (MCAP).
    pub record: RecordArgs,
    /// The frames the source holds, for a progress bar (`None`: no bar).
    pub progress: Option<u64>,
}

/// A progress bar over the frames a session takes, redrawn from the
/// session's counter on a thread of its own; finished before the summary
/// is printed, so it never draws over it.
struct FrameProgress {
    bar: indicatif::ProgressBar,
    done: Arc<std::sync::atomic::AtomicBool>,
    watcher: std::thread::JoinHandle<()>,
}

impl FrameProgress {
    /// A bar over `total` frames, fed by `opts.progress`.
    fn start(total: u64, opts: &mut SessionOptions) -> Self {
        use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
        let frames = Arc::new(AtomicU64::new(0));
        opts.progress = Some(frames.clone());
        let bar = super::progress_bar_beside_output(total, "frames".into());
        let done = Arc::new(AtomicBool::new(false));
        let watcher = {
            let (bar, done) = (bar.clone(), done.clone());
            std::thread::spawn(move || {
                while !done.load(Ordering::Relaxed) {
                    bar.set_position(frames.load(Ordering::Relaxed));
                    std::thread::sleep(std::time::Duration::from_millis(100));
                }
            })
        };
        Self { bar, done, watcher }
    }

    /// Stop redrawing and clear the bar.
    fn finish(self) {
        self.done.store(true, std::sync::atomic::Ordering::Relaxed);
        let _ = self.watcher.join();
        self.bar.finish_and_clear();
    }
}

/// Run one session to its end and print the summary. A virtual camera in
/// the config brings up the virtual rig (its ground truth written to
/// `outputs.truth` when given, and judged in the summary); the session is
/// recorded to `outputs.record` when given, and the recording finished on
/// every exit path.
pub fn run_blocking(settings: Settings, mut opts: SessionOptions, format: Format, outputs: &Outputs) -> Result<()> {
    let rig = VirtualRig::from_settings(&settings)
        .map_err(RuntimeError::from)?
        .map(Arc::new);
    refuse_overwriting_inputs(&settings, outputs)?;
    match (&rig, &outputs.truth) {
        (Some(rig), Some(path)) => rig.record_truth(path).map_err(RuntimeError::from)?,
        (None, Some(_)) => anyhow::bail!("--truth needs a virtual camera (camera.source = \"virtual:SCENARIO\")"),
        _ => {}
    }
    opts.rig = rig.clone();
    let recording = match &outputs.record.record {
        Some(path) => Some(Recording::create(
            path,
            &recording_setup(&settings),
            outputs.record.record_frames,
        )?),
        None => None,
    };
    opts.recorder = recording.as_ref().map(Recording::recorder);
    let progress = outputs.progress.map(|total| FrameProgress::start(total, &mut opts));
    let result = run_recorded(settings, opts, format, rig, progress);
    if let (Some(recording), Some(path)) = (recording, &outputs.record.record) {
        match recording.finish() {
            Ok((written, 0)) => eprintln!("recorded {written} messages to {}", path.display()),
            Ok((written, dropped)) => eprintln!(
                "recorded {written} messages to {} ({dropped} dropped: the disk did not keep up)",
                path.display()
            ),
            // The session's own error comes first; a recording that failed
            // fails a session that did not.
            Err(e) => {
                let e = anyhow::Error::new(e).context(format!("the recording {} is incomplete", path.display()));
                if result.is_ok() {
                    return Err(e);
                }
                eprintln!("error: {e:#}");
            }
        }
    }
    result
}

/// Refuse a `--record` or `--truth` file that is one of the session's
/// inputs (the config, a calibration, the footage, the view's token file)
/// or the other output: it would be overwritten while being read.
fn refuse_overwriting_inputs(settings: &Settings, outputs: &Outputs) -> Result<(), BadInput> {
    let mut inputs: Vec<&std::path::Path> = vec![&settings.path];
    let cameras = std::iter::once(&settings.camera).chain(settings.cameras.iter().map(|c| &c.camera));
    for c in cameras {
        inputs.extend(c.calibration.as_deref());
        if let crate::frames::CameraSource::Video(v) = &c.source {
            inputs.push(v);
        }
    }
    if let Some(crate::config::ViewToken::File(token)) = settings.view.as_ref().map(|v| &v.token) {
        inputs.push(token);
    }
    if let Some(truth) = &outputs.truth {
        super::refuse_overwriting("--truth", truth, &inputs)?;
    }
    if let Some(record) = &outputs.record.record {
        inputs.extend(outputs.truth.as_deref());
        super::refuse_overwriting("--record", record, &inputs)?;
    }
    Ok(())
}

/// What a recording says of the session: teams, robots, cameras and
/// their calibrations, the lab file, and its start on the wall clock (now).
fn recording_setup(settings: &Settings) -> record::Setup {
    // Each calibration file read once: parsed for the scene, kept as text
    // for the attachment.
    let camera = |name: &str, c: &crate::frames::CameraSettings| {
        let text = c.calibration.as_ref().and_then(|p| match std::fs::read_to_string(p) {
            Ok(text) => Some(text),
            Err(error) => {
                tracing::warn!(file = %p.display(), %error, "calibration not in the recording");
                None
            }
        });
        let calibration = match (&c.calibration, &text) {
            (Some(p), Some(text)) => crate::camera::Calibration::from_toml(p, text)
                .map_err(|error| tracing::warn!(file = %p.display(), error = %format!("{error:#}"), "calibration not drawn in the recording"))
                .ok(),
            _ => None,
        };
        record::CameraInfo {
            name: name.to_string(),
            calibration_path: c.calibration.clone(),
            calibration_text: text,
            calibration,
        }
    };
    let cameras = match settings.cameras.is_empty() {
        true => vec![camera("camera", &settings.camera)],
        false => settings.cameras.iter().map(|c| camera(&c.name, &c.camera)).collect(),
    };
    record::Setup {
        lab: settings.lab.clone(),
        config_path: settings.path.clone(),
        config_text: std::fs::read_to_string(&settings.path).unwrap_or_default(),
        arena: [settings.arena.width, settings.arena.height],
        teams: settings
            .teams
            .iter()
            .map(|t| record::TeamInfo {
                name: t.name.clone(),
                colour: t.colour.clone(),
                goal: t.goal,
                goal_radius: t.goal_radius,
            })
            .collect(),
        robots: settings
            .robots
            .iter()
            .map(|r| record::RobotInfo {
                name: r.name.clone(),
                tag: r.tag,
                team: r.team,
                radius: r.model.geometry().body_radius,
            })
            .collect(),
        cameras,
        controller: settings.controller.kind.as_str().to_string(),
        start: std::time::SystemTime::now(),
    }
}

/// Bind and serve the live view; its snapshots come from the session.
async fn start_view(
    settings: &Settings,
    v: ViewSettings,
    controls: &Controls,
    opts: &mut SessionOptions,
) -> Result<ViewServer> {
    let (tx, rx) = watch::channel(Arc::new(Snapshot::default()));
    let controller = ControlLoop::new(settings).controller_name();
    let source = match settings.cameras.is_empty() {
        true => settings.camera.source.to_string(),
        false => crate::nodes::describe(settings),
    };
    let scene = Scene::new(settings, controller, &source, v.rate_hz);
    let serve = serve_options(settings, &v, opts.refusals.clone())?;
    let server = view::serve(serve, scene, rx, controls.clone())
        .await
        .map_err(|e| bind_refused(e, settings))?;
    eprintln!("live view at {}", server.url());
    opts.view = Some(tx);
    Ok(server)
}

/// A live-view port that cannot be had, as the lab's input to change.
pub(crate) fn bind_refused(e: view::server::BindError, settings: &Settings) -> BadInput {
    BadInput(format!(
        "{e} (view.port in {}): pick another port (0 for any free one), or pass --view-port or --no-view",
        settings.path.display()
    ))
}

/// How the live view of `settings` is served: its address, rate, host
/// names, connection limit and token (made, or read from `view.token_file`).
pub(crate) fn serve_options(
    settings: &Settings,
    v: &ViewSettings,
    refusals: crate::refusals::Refusals,
) -> Result<ServeOptions> {
    let token = match &v.token {
        ViewToken::None => None,
        ViewToken::PerSession => Some(view::guard::new_token()),
        ViewToken::File(path) => Some(
            crate::checks::read_private(path)
                .map_err(|e| BadInput(format!("view.token_file in {}: {e}", settings.path.display())))?
                .trim()
                .to_string(),
        ),
    };
    Ok(ServeOptions {
        addr: v.addr,
        rate_hz: v.rate_hz,
        token,
        allowed_hosts: v.allowed_hosts.clone(),
        max_connections: v.max_connections,
        refusals,
        preview: None,
    })
}

/// Whatever ends this process, stop the robots: the guardian process holds
/// every serial and RFCOMM link (`link::guardian`), and a panic anywhere aborts
/// the process at once (a panicking task must not leave the session running on
/// without it), which has the guardian stop them all.
fn guard_robots(settings: &Settings) -> Result<()> {
    use crate::link::guardian::Guardian;
    use crate::link::LinkKind;
    let hardware = (0..settings.robots.len())
        .any(|i| matches!(settings.effective_link(i).kind(), LinkKind::Serial | LinkKind::Rfcomm));
    if hardware {
        Guardian::start().map_err(|e| anyhow::anyhow!("cannot start the guardian process: {e}"))?;
    }
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        default(info);
        // Abort at once: no thread of this process may write another command.
        // The kernel then closes the guardian's socket and it stops every robot.
        if Guardian::current().is_some() {
            eprintln!("panic: aborting; the guardian stops every robot");
        }
        std::process::abort();
    }));
    Ok(())
}

fn run_recorded(
    settings: Settings,
    mut opts: SessionOptions,
    format: Format,
    rig: Option<Arc<VirtualRig>>,
    progress: Option<FrameProgress>,
) -> Result<()> {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let result = rt.block_on(async move {
        let controls = Controls::new(&settings);
        // The live view listens before any link opens: a port in use is
        // refused before a robot is touched.
        let view = match settings.view.clone() {
            Some(v) => Some(start_view(&settings, v, &controls, &mut opts).await?),
            None => None,
        };
        guard_robots(&settings)?;
        let sink = dry_run::stdout_sink(match format {
            Format::Text => dry_run::LineFormat::Text,
            Format::Json => dry_run::LineFormat::Json,
        });
        let mut links = runtime::open_links(&settings, &sink, rig.as_ref().map(|r| r.world())).await?;
        if std::io::IsTerminal::is_terminal(&std::io::stdin()) {
            eprintln!("type `e` + Enter to e-stop every robot, `r` to release, `p` to pause, `c` to continue");
        }
        crate::operator::spawn_stdin(controls.clone());
        opts.operator = Some(controls.inputs());
        let ctl = ShutdownController::new();
        shutdown::spawn_signal_listener(ctl.trigger());
        let (sd, done) = ctl.subscribe();
        let mut result = runtime::run_session(&settings, &mut links, &opts, sd).await;
        if let Some(p) = progress {
            p.finish();
        }
        drop(done);
        ctl.wait().await;
        drop(opts);
        if let Some(view) = view {
            view.stop().await;
        }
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
