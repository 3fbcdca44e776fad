//! The command line: one subcommand per file, parsed with clap.
//!
//! Subcommands return `anyhow::Result`; [`exit_code`] maps the error chain to
//! the process exit code (2 for bad input, 1 for other failures) and `main`
//! prints the chain with `{:#}`.

mod calibrate;
mod camera;
mod camera_node;
mod capture;
mod check_config;
mod completions;
mod detect;
mod fixture;
mod guardian;
mod keys;
mod localize;
mod man;
mod replay;
mod report;
mod run;
mod session;
mod simulate;
mod stop;
mod tags;

use clap::{Parser, Subcommand, ValueEnum};

/// Command-line interface.
#[derive(Debug, Parser)]
#[command(name = "swarmrig", version, about = "Overhead-camera swarm-robotics lab server")]
pub struct Cli {
    /// More log output on stderr (-v debug, -vv trace).
    #[arg(short, long, global = true, action = clap::ArgAction::Count)]
    pub verbose: u8,
    /// Only warnings and errors on stderr.
    #[arg(short, long, global = true)]
    pub quiet: bool,
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// Subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Calibrate the camera against the floor.
    #[command(subcommand)]
    Calibrate(calibrate::Command),
    /// Grab calibration input from the configured camera.
    #[command(subcommand)]
    Capture(capture::Command),
    /// The cameras of this computer: formats, sizes, rates and controls.
    #[command(subcommand)]
    Camera(camera::Command),
    /// Capture, detect and localise one of `[[cameras]]`, publishing its poses to the server.
    CameraNode(camera_node::Args),
    /// Validate a lab config and print a summary.
    CheckConfig(check_config::Args),
    /// The completion script of a shell (bash, zsh, fish, …) on stdout.
    Completions(completions::Args),
    /// Detect AprilTags in images or videos.
    Detect(detect::Args),
    /// Fixture tools: render synthetic footage with ground truth.
    #[command(subcommand)]
    Fixture(fixture::Command),
    /// The guardian process a session starts to stop its robots if the server dies.
    #[command(hide = true)]
    Guardian(guardian::Args),
    /// Make the lab's certificate authority and the camera nodes' and server's keys.
    Keys(keys::Args),
    /// Floor poses of every robot in every frame of a video.
    Localize(localize::Args),
    /// Manual pages: the main one on stdout, or every command's into a folder.
    Man(man::Args),
    /// Replay recorded footage (or a recording's poses) through the pipeline.
    Replay(replay::Args),
    /// Plots and a summary of a recorded session.
    Report(report::Args),
    /// Run a live lab session.
    Run(run::Args),
    /// Simulate the dissertation's experiments.
    #[command(subcommand)]
    Simulate(simulate::Command),
    /// Open every robot's link and send it stop (after a crash of the server).
    Stop(stop::Args),
    /// Print AprilTag markers at their exact size (PDF or SVG), with labels, cut marks and a scale bar.
    Tags(tags::Args),
}

/// Output format of reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Default)]
pub enum Format {
    /// Human-readable text.
    #[default]
    Text,
    /// JSON.
    Json,
}

impl Format {
    /// Print `report` on stdout: as text, or as one line of JSON.
    pub(crate) fn print<T: std::fmt::Display + serde::Serialize>(self, report: &T) -> anyhow::Result<()> {
        match self {
            Format::Text => print!("{report}"),
            Format::Json => println!("{}", serde_json::to_string(report)?),
        }
        Ok(())
    }
}

/// An error that is the user's input, not a failure (exit code 2).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct BadInput(pub String);

/// Whether `a` and `b` name the same existing file (device and inode).
pub(crate) fn same_file(a: &std::path::Path, b: &std::path::Path) -> bool {
    use std::os::unix::fs::MetadataExt;
    match (std::fs::metadata(a), std::fs::metadata(b)) {
        (Ok(x), Ok(y)) => x.dev() == y.dev() && x.ino() == y.ino(),
        _ => false,
    }
}

/// Refuse to write `output` (named by `flag`) over one of the command's `inputs`.
pub(crate) fn refuse_overwriting(
    flag: &str,
    output: &std::path::Path,
    inputs: &[&std::path::Path],
) -> Result<(), BadInput> {
    match inputs.iter().find(|i| same_file(output, i)) {
        Some(i) => Err(BadInput(format!(
            "{flag} {} is {}, an input of this session: it would be overwritten; record to another file",
            output.display(),
            i.display()
        ))),
        None => Ok(()),
    }
}

/// A progress bar on stderr, hidden unless stderr is a terminal; of
/// unknown length (`len` 0), a spinner with the count.
pub(crate) fn progress_bar(len: u64, msg: String) -> indicatif::ProgressBar {
    use std::io::IsTerminal;
    let bar = if std::io::stderr().is_terminal() {
        indicatif::ProgressBar::new(len)
    } else {
        indicatif::ProgressBar::hidden()
    };
    let style = match len {
        0 => indicatif::ProgressStyle::with_template("{spinner} {msg} {pos}").expect("valid template"),
        _ => indicatif::ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} ({eta})")
            .expect("valid template")
            .progress_chars("=> "),
    };
    bar.set_style(style);
    bar.set_message(msg);
    bar
}

/// [`progress_bar`] for a command that prints results on stdout as it
/// goes: hidden too when stdout is the same terminal (the bar would be
/// redrawn through the results); shown when they go to a file or a pipe.
pub(crate) fn progress_bar_beside_output(len: u64, msg: String) -> indicatif::ProgressBar {
    use std::io::IsTerminal;
    match std::io::stdout().is_terminal() {
        true => indicatif::ProgressBar::hidden(),
        false => progress_bar(len, msg),
    }
}

/// Run the parsed command.
pub fn dispatch(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Calibrate(c) => calibrate::run(c),
        Command::Camera(c) => camera::run(c),
        Command::Capture(c) => capture::run(c),
        Command::CameraNode(a) => camera_node::run(a),
        Command::CheckConfig(a) => check_config::run(a),
        Command::Completions(a) => completions::run(a),
        Command::Detect(a) => detect::run(a),
        Command::Fixture(c) => fixture::run(c),
        Command::Guardian(a) => guardian::run(a),
        Command::Keys(a) => keys::run(a),
        Command::Localize(a) => localize::run(a),
        Command::Man(a) => man::run(a),
        Command::Replay(a) => replay::run(a),
        Command::Report(a) => report::run(a),
        Command::Run(a) => run::run(a),
        Command::Simulate(c) => simulate::run(c),
        Command::Stop(a) => stop::run(a),
        Command::Tags(a) => tags::run(a),
    }
}

/// Exit code for an error: 2 when the chain holds a bad-input error.
pub fn exit_code(err: &anyhow::Error) -> u8 {
    for cause in err.chain() {
        let bad = cause.is::<BadInput>()
            || cause.is::<crate::camera::ReferenceError>()
            || cause.is::<crate::config::ConfigError>()
            || cause.is::<crate::fixture::ScenarioError>()
            || matches!(
                cause.downcast_ref::<crate::keys::KeyError>(),
                Some(crate::keys::KeyError::Unsafe(_))
            )
            || cause
                .downcast_ref::<crate::nodes::NodeError>()
                .is_some_and(|e| e.is_bad_input())
            || matches!(
                cause.downcast_ref::<crate::record::RecordError>(),
                Some(crate::record::RecordError::Create { .. } | crate::record::RecordError::Read { .. })
            )
            || matches!(
                cause.downcast_ref::<crate::camera::CameraError>(),
                Some(
                    crate::camera::CameraError::Read { .. }
                        | crate::camera::CameraError::Parse { .. }
                        | crate::camera::CameraError::Invalid { .. }
                        | crate::camera::CameraError::NoPose(_)
                )
            )
            || cause
                .downcast_ref::<crate::frames::FrameError>()
                .is_some_and(|e| e.is_bad_input())
            || cause
                .downcast_ref::<crate::runtime::RuntimeError>()
                .is_some_and(|e| e.is_bad_input());
        if bad {
            return 2;
        }
    }
    1
}

/// The controllers `--controller` takes (their names in `control::ControllerKind`).
fn controller_names() -> clap::builder::PossibleValuesParser {
    clap::builder::PossibleValuesParser::new(crate::control::ControllerKind::NAMES.iter().map(|(n, _)| *n))
}
