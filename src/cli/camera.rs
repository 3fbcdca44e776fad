//! `swarmrig camera list`: the video devices of this computer, each with the
//! formats, sizes and rates it offers and its controls (their names as
//! `[camera.controls]` takes them, ranges, menus and current values).

use std::path::PathBuf;

use anyhow::Result;
use serde::Serialize;

use crate::cli::{BadInput, Format};
use crate::frames::device::{ControlInfo, ControlKind};
use crate::frames::v4l2::{device_nodes, Identity, Offer, V4l2Device};

/// Camera subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum Command {
    /// The video devices, their formats, sizes, rates and controls.
    List(ListArgs),
}

/// `camera list`.
#[derive(Debug, clap::Args)]
pub struct ListArgs {
    /// Only this device (default: every /dev/video*).
    #[arg(long)]
    pub device: Option<PathBuf>,
    /// Output format.
    #[arg(long, value_enum, default_value_t)]
    pub format: Format,
}

/// Run.
pub fn run(cmd: Command) -> Result<()> {
    match cmd {
        Command::List(a) => list(a),
    }
}

/// A control as listed.
#[derive(Debug, Serialize)]
struct Control {
    name: String,
    kind: &'static str,
    min: i64,
    max: i64,
    step: u64,
    default: i64,
    value: Option<i64>,
    read_only: bool,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    menu: Vec<(i64, String)>,
}

/// A device as listed: what it is, or why it could not be read.
#[derive(Debug, Serialize)]
struct Listed {
    path: PathBuf,
    #[serde(flatten)]
    identity: Option<Identity>,
    #[serde(skip_serializing_if = "Option::is_none")]
    error: Option<String>,
    modes: Vec<Offer>,
    controls: Vec<Control>,
}

fn control(dev: &V4l2Device, c: ControlInfo) -> Control {
    let (kind, menu) = match c.kind {
        ControlKind::Integer => ("int", Vec::new()),
        ControlKind::Boolean => ("bool", Vec::new()),
        ControlKind::Menu(items) => ("menu", items),
        ControlKind::Other => ("other", Vec::new()),
    };
    Control {
        value: dev.get(c.id).ok(),
        name: c.name,
        kind,
        min: c.min,
        max: c.max,
        step: c.step,
        default: c.default,
        read_only: c.read_only,
        menu,
    }
}

fn describe(path: PathBuf) -> Listed {
    let failed = |path, e: String| Listed {
        path,
        identity: None,
        error: Some(e),
        modes: Vec::new(),
        controls: Vec::new(),
    };
    let dev = match V4l2Device::open(&path) {
        Ok(d) => d,
        Err(e) => return failed(path, e.to_string()),
    };
    let identity = match dev.identity() {
        Ok(i) => i,
        Err(e) => return failed(path, format!("not a V4L2 device: {e}")),
    };
    let (modes, controls) = if identity.captures {
        let modes = dev.offers().unwrap_or_default();
        let controls = dev
            .controls()
            .unwrap_or_default()
            .into_iter()
            .map(|c| control(&dev, c))
            .collect();
        (modes, controls)
    } else {
        (Vec::new(), Vec::new())
    };
    Listed {
        path,
        identity: Some(identity),
        error: None,
        modes,
        controls,
    }
}

fn list(args: ListArgs) -> Result<()> {
    let asked = args.device.is_some();
    let nodes = match args.device {
        Some(d) => vec![d],
        None => device_nodes(),
    };
    let listed: Vec<Listed> = nodes.into_iter().map(describe).collect();
    if let (
        true,
        Some(Listed {
            path, error: Some(e), ..
        }),
    ) = (asked, listed.first())
    {
        return Err(BadInput(format!("{}: {e}", path.display())).into());
    }
    if args.format == Format::Json {
        println!("{}", serde_json::to_string_pretty(&listed)?);
        return Ok(());
    }
    if listed.is_empty() {
        println!("no video devices (/dev/video*): is the camera plugged in, and is this user in the `video` group?");
        return Ok(());
    }
    for d in &listed {
        print_device(d);
    }
    Ok(())
}

fn print_device(d: &Listed) {
    let Some(id) = &d.identity else {
        println!("{}: {}", d.path.display(), d.error.as_deref().unwrap_or("unreadable"));
        return;
    };
    println!("{}: {} ({}, {})", d.path.display(), id.card, id.driver, id.bus);
    if !id.captures {
        println!("  not a video capture node (metadata or output); use another /dev/video*");
        return;
    }
    println!("  modes (camera.format, width x height @ fps):");
    for m in &d.modes {
        let rates: Vec<String> = m
            .fps
            .iter()
            .map(|f| {
                format!("{f:.4}")
                    .trim_end_matches('0')
                    .trim_end_matches('.')
                    .to_string()
            })
            .collect();
        println!(
            "    {} {}x{} @ {}  ({})",
            m.format,
            m.width,
            m.height,
            rates.join(", "),
            m.description
        );
    }
    println!("  controls ([camera.controls] name: kind range, default, now):");
    for c in &d.controls {
        let range = match c.kind {
            "menu" => c
                .menu
                .iter()
                .map(|(i, n)| format!("{i}={n}"))
                .collect::<Vec<_>>()
                .join(" "),
            "bool" => "0/1".into(),
            _ => format!("{}..{} step {}", c.min, c.max, c.step),
        };
        let now = c.value.map(|v| v.to_string()).unwrap_or_else(|| "?".into());
        let ro = if c.read_only { ", read-only" } else { "" };
        println!(
            "    {}: {} {range}, default {}, now {now}{ro}",
            c.name, c.kind, c.default
        );
    }
}
