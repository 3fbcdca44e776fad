//! Plots of simulated experiments in the dissertation's style, as SVG and
//! PNG (plotters): M mean ± one standard deviation over runs (Fig. 3.2),
//! d_avg within and between teams over time (Fig. 4.5), and snapshots of
//! initial and final configurations coloured by team.
//!
//! Text is drawn with DejaVu Sans, embedded in the binary
//! (`src/sim/fonts/`, under its own free licence there), so plots look the
//! same on every machine and need no system font.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::geometry::Vec2;

/// Plot errors.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// The embedded font could not be loaded.
    #[error("the plots' embedded font (DejaVu Sans) could not be loaded")]
    NoFont,
    /// Drawing failed.
    #[error("drawing {path}: {message}")]
    Draw {
        /// File.
        path: PathBuf,
        /// Why.
        message: String,
    },
}

/// DejaVu Sans (Debian's fonts-dejavu-core 2.37; licence in `fonts/LICENSE`).
const FONT: &[u8] = include_bytes!("fonts/DejaVuSans.ttf");

fn ensure_font() -> Result<(), PlotError> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| plotters::style::register_font("sans-serif", FontStyle::Normal, FONT).is_ok());
    if ok {
        Ok(())
    } else {
        Err(PlotError::NoFont)
    }
}

/// Team colours (tab20 order: the ten tab10 hues, then their light variants).
pub const PALETTE: [RGBColor; 20] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
    RGBColor(174, 199, 232),
    RGBColor(255, 152, 150),
    RGBColor(152, 223, 138),
    RGBColor(255, 187, 120),
    RGBColor(197, 176, 213),
    RGBColor(196, 156, 148),
    RGBColor(247, 182, 210),
    RGBColor(199, 199, 199),
    RGBColor(219, 219, 141),
    RGBColor(158, 218, 229),
];

/// A named curve of (x, y) points with an optional band (y − e, y + e).
pub struct Curve {
    /// Legend label.
    pub label: String,
    /// Points.
    pub points: Vec<(f64, f64, f64)>,
}

fn err(path: &Path, e: impl std::fmt::Display) -> PlotError {
    PlotError::Draw {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

fn draw_curves<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    path: &Path,
    title: &str,
    xlabel: &str,
    ylabel: &str,
    curves: &[Curve],
) -> Result<(), PlotError> {
    root.fill(&WHITE).map_err(|e| err(path, e))?;
    let xmax = curves
        .iter()
        .flat_map(|c| c.points.iter().map(|p| p.0))
        .fold(1.0, f64::max);
    let ymax = curves
        .iter()
        .flat_map(|c| c.points.iter().map(|p| p.1 + p.2))
        .fold(1e-9, f64::max)
        * 1.05;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..xmax, 0.0..ymax)
        .map_err(|e| err(path, e))?;
    chart
        .configure_mesh()
        .x_desc(xlabel)
        .y_desc(ylabel)
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| err(path, e))?;
    for (k, c) in curves.iter().enumerate() {
        let colour = PALETTE[k % PALETTE.len()];
        let has_band = c.points.iter().any(|p| p.2 > 0.0);
        chart
            .draw_series(LineSeries::new(
                c.points.iter().map(|p| (p.0, p.1)),
                colour.stroke_width(2),
            ))
            .map_err(|e| err(path, e))?
            .label(c.label.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2)));
        if has_band {
            for sign in [-1.0, 1.0] {
                let pts: Vec<(f64, f64)> = c.points.iter().map(|p| (p.0, (p.1 + sign * p.2).max(0.0))).collect();
                chart
                    .draw_series(DashedLineSeries::new(pts, 6, 4, colour.stroke_width(1)))
                    .map_err(|e| err(path, e))?;
            }
        }
    }
    chart
        .configure_series_labels()
        .border_style(BLACK)
        .background_style(WHITE.mix(0.8))
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(|e| err(path, e))?;
    root.present().map_err(|e| err(path, e))
}

/// Line plot with optional ±σ bands, written as `stem.svg` and `stem.png`.
pub fn curves(stem: &Path, title: &str, xlabel: &str, ylabel: &str, curves: &[Curve]) -> Result<(), PlotError> {
    ensure_font()?;
    let svg = stem.with_extension("svg");
    draw_curves(
        SVGBackend::new(&svg, (900, 560)).into_drawing_area(),
        &svg,
        title,
        xlabel,
        ylabel,
        curves,
    )?;
    let png = stem.with_extension("png");
    draw_curves(
        BitMapBackend::new(&png, (900, 560)).into_drawing_area(),
        &png,
        title,
        xlabel,
        ylabel,
        curves,
    )
}

fn draw_snapshot<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    path: &Path,
    title: &str,
    q: &[Vec2],
    teams: &[usize],
) -> Result<(), PlotError> {
    root.fill(&WHITE).map_err(|e| err(path, e))?;
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for p in q {
        x0 = x0.min(p.x);
        x1 = x1.max(p.x);
        y0 = y0.min(p.y);
        y1 = y1.max(p.y);
    }
    let pad = 0.05 * (x1 - x0).max(y1 - y0).max(1.0);
    let side = (x1 - x0).max(y1 - y0) + 2.0 * pad;
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(30)
        .y_label_area_size(40)
        .build_cartesian_2d(cx - side / 2.0..cx + side / 2.0, cy - side / 2.0..cy + side / 2.0)
        .map_err(|e| err(path, e))?;
    chart
        .configure_mesh()
        .label_style(("sans-serif", 12))
        .draw()
        .map_err(|e| err(path, e))?;
    chart
        .draw_series(
            q.iter()
                .zip(teams)
                .map(|(p, &t)| Circle::new((p.x, p.y), 3, PALETTE[t % PALETTE.len()].filled())),
        )
        .map_err(|e| err(path, e))?;
    root.present().map_err(|e| err(path, e))
}

/// Scatter of positions coloured by team, written as `stem.svg` and `stem.png`.
pub fn snapshot(stem: &Path, title: &str, q: &[Vec2], teams: &[usize]) -> Result<(), PlotError> {
    ensure_font()?;
    let svg = stem.with_extension("svg");
    draw_snapshot(
        SVGBackend::new(&svg, (640, 640)).into_drawing_area(),
        &svg,
        title,
        q,
        teams,
    )?;
    let png = stem.with_extension("png");
    draw_snapshot(
        BitMapBackend::new(&png, (640, 640)).into_drawing_area(),
        &png,
        title,
        q,
        teams,
    )
}
