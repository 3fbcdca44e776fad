//! `swarmrig tags`: AprilTag markers to print at their exact size, as PDF or
//! SVG: the robots' markers (ids and family from a lab config, or given) or a
//! reference-marker file's floor markers.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

use crate::camera::ReferenceMarker;
use crate::cli::BadInput;
use crate::tags::{layout, parse_ids, pdf, svg, Card, Paper};

/// `tags`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// A lab config: the tag family, and each marker labelled with its robot
    /// (every robot's marker unless `--ids` picks some).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Which ids, e.g. `0-11` or `0-5,8`.
    #[arg(long)]
    pub ids: Option<String>,
    /// Side of the black square, metres (robot markers).
    #[arg(long, conflicts_with = "references")]
    pub size: Option<f64>,
    /// A reference-marker file (`[[marker]] id x y size`): print the floor
    /// markers, each at its own size and labelled with its position.
    #[arg(long, conflicts_with = "ids")]
    pub references: Option<PathBuf>,
    /// Tag family, when no config gives it.
    #[arg(long, conflicts_with = "config")]
    pub family: Option<String>,
    /// Paper size.
    #[arg(long, value_enum, default_value_t = PaperArg::A4)]
    pub paper: PaperArg,
    /// Output: `NAME.pdf` (all pages) or `NAME.svg` (one file per page:
    /// `NAME.svg`, or `NAME-1.svg`, `NAME-2.svg`… when there are several).
    #[arg(long)]
    pub out: PathBuf,
}

/// Paper sizes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum PaperArg {
    /// ISO A4, 210 × 297 mm.
    A4,
    /// US Letter, 8.5 × 11 in.
    Letter,
}

/// Run.
pub fn run(args: Args) -> Result<()> {
    let settings = match &args.config {
        Some(path) => Some(crate::config::load(path, &Default::default())?),
        None => None,
    };
    let family = match (&settings, &args.family) {
        (Some(s), _) => s.detector.family.clone(),
        (None, Some(f)) => f.clone(),
        (None, None) => "tag36h11".to_string(),
    };
    let (cards, title) = match &args.references {
        Some(path) => (
            reference_cards(path)?,
            format!(
                "{family} reference markers of {}",
                path.file_name().unwrap_or(path.as_os_str()).to_string_lossy()
            ),
        ),
        None => (
            robot_cards(&args, settings.as_ref())?,
            robot_title(&family, settings.as_ref()),
        ),
    };
    let paper = match args.paper {
        PaperArg::A4 => Paper::A4,
        PaperArg::Letter => Paper::LETTER,
    };
    let pages = layout(&family, &cards, paper, &title).map_err(|e| BadInput(e.to_string()))?;
    let written = write_pages(&args.out, &pages, paper)?;
    for file in &written {
        println!("{}", file.display());
    }
    tracing::info!(markers = cards.len(), pages = pages.len(), family = %family, "marker sheet written");
    Ok(())
}

fn robot_title(family: &str, settings: Option<&crate::config::Settings>) -> String {
    match settings {
        Some(s) => format!("{family} robot markers of lab {}", s.lab),
        None => format!("{family} markers"),
    }
}

/// The robots' markers: `--ids` (or every robot's tag), labelled with the robot.
fn robot_cards(args: &Args, settings: Option<&crate::config::Settings>) -> Result<Vec<Card>> {
    let size = args
        .size
        .ok_or_else(|| BadInput("--size: give the side of the markers' black square in metres (e.g. 0.05)".into()))?;
    let ids: Vec<u32> = match (&args.ids, settings) {
        (Some(spec), _) => parse_ids(spec).map_err(|e| BadInput(format!("--ids: {e}")))?,
        (None, Some(s)) => s.robots.iter().map(|r| r.tag).collect(),
        (None, None) => {
            return Err(BadInput("--ids: say which markers, e.g. --ids 0-11 (or give --config)".into()).into())
        }
    };
    Ok(ids
        .into_iter()
        .map(|id| {
            let robot = settings.and_then(|s| s.robots.iter().find(|r| r.tag == id));
            let label = match (robot, settings) {
                (Some(r), Some(s)) => match s.teams.get(r.team) {
                    Some(team) => format!("tag {id}  {}  team {}", r.name, team.name),
                    None => format!("tag {id}  {}", r.name),
                },
                (None, Some(_)) => format!("tag {id}  (no robot of this lab)"),
                _ => format!("tag {id}"),
            };
            Card { id, size, label }
        })
        .collect())
}

/// The floor markers of a reference file, labelled with their surveyed position.
fn reference_cards(path: &Path) -> Result<Vec<Card>> {
    let refs = ReferenceMarker::load_all(path)?;
    Ok(refs
        .iter()
        .map(|m| Card {
            id: m.id,
            size: m.size,
            label: format!("ref {}  at x {:.3} m, y {:.3} m", m.id, m.x, m.y),
        })
        .collect())
}

/// Write the pages in the format the extension names; the files written.
fn write_pages(out: &Path, pages: &[crate::tags::Page], paper: Paper) -> Result<Vec<PathBuf>> {
    let ext = out.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
    let write =
        |path: &Path, bytes: &[u8]| std::fs::write(path, bytes).with_context(|| format!("writing {}", path.display()));
    match ext.as_deref() {
        Some("pdf") => {
            write(out, &pdf::write(pages, paper))?;
            Ok(vec![out.to_path_buf()])
        }
        Some("svg") if pages.len() == 1 => {
            write(out, svg::write(&pages[0], paper).as_bytes())?;
            Ok(vec![out.to_path_buf()])
        }
        Some("svg") => {
            let stem = out.file_stem().and_then(|s| s.to_str()).unwrap_or("tags");
            let mut files = Vec::new();
            for (i, page) in pages.iter().enumerate() {
                let file = out.with_file_name(format!("{stem}-{}.svg", i + 1));
                write(&file, svg::write(page, paper).as_bytes())?;
                files.push(file);
            }
            Ok(files)
        }
        _ => Err(BadInput(format!("--out {}: name a .pdf or .svg file", out.display())).into()),
    }
}
