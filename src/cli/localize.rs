//! `swarmrig localize VIDEO --calibration FILE [--config FILE] [--marker-height M] [--format jsonl|csv]`:
//! floor poses of every robot in every frame.
//!
//! JSON lines: `{"frame": N, "t": SECONDS, "robots": [{"tag", "robot", "x", "y",
//! "theta", "seen", "age_ms"}]}`; `x`, `y`, `theta` and `age_ms` are null for a
//! robot not seen yet. CSV: one row per robot and frame with the same fields.

use std::io::Write;
use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::ValueEnum;
use opencv::prelude::*;
use serde::Serialize;

use super::BadInput;
use crate::camera::Calibration;
use crate::config::{self, Overrides};
use crate::frames::FrameSource;
use crate::vision::DetectorSettings;
use crate::vision::Vision;

/// Output format.
#[derive(Debug, Clone, Copy, ValueEnum, PartialEq, Eq)]
pub enum LocalizeFormat {
    /// One JSON object per frame.
    Jsonl,
    /// One CSV row per robot and frame.
    Csv,
}

/// Arguments.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Video file.
    pub video: PathBuf,
    /// Calibration file with a floor pose.
    #[arg(long)]
    pub calibration: PathBuf,
    /// Lab config: robot names, marker heights and heading offsets.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Marker height for every robot, metres (default: per robot from the config, else 0.05).
    #[arg(long)]
    pub marker_height: Option<f64>,
    /// Output format.
    #[arg(long, value_enum, default_value_t = LocalizeFormat::Jsonl)]
    pub format: LocalizeFormat,
}

#[derive(Serialize)]
struct RobotRecord<'a> {
    tag: u32,
    robot: Option<&'a str>,
    x: Option<f64>,
    y: Option<f64>,
    theta: Option<f64>,
    seen: bool,
    age_ms: Option<f64>,
}

#[derive(Serialize)]
struct FrameRecord<'a> {
    frame: u64,
    t: f64,
    robots: Vec<RobotRecord<'a>>,
}

/// Run.
pub fn run(args: Args) -> Result<()> {
    if !args.video.is_file() {
        return Err(BadInput(format!("{}: no such file", args.video.display())).into());
    }
    if let Some(h) = args.marker_height {
        if !(h.is_finite() && (0.0..=1.0).contains(&h)) {
            return Err(BadInput(format!("--marker-height must be between 0 and 1 m, got {h}")).into());
        }
    }
    let calib = Calibration::load(&args.calibration)?;
    let mut src = FrameSource::open_video(&args.video).with_context(|| format!("reading {}", args.video.display()))?;
    src.set_gray_only(true);
    // Decode the next frames while this one is localised.
    src.decode_ahead(2)?;
    if let Some((w, h)) = src.size() {
        if (w, h) != (calib.image_width, calib.image_height) {
            return Err(BadInput(format!(
                "calibration {} is for {}×{} but {} is {w}×{h}",
                args.calibration.display(),
                calib.image_width,
                calib.image_height,
                args.video.display()
            ))
            .into());
        }
    }
    let (mut vision, names): (Vision, Vec<Option<String>>) = match &args.config {
        Some(cfg) => {
            let mut settings = config::load(
                cfg,
                &Overrides {
                    calibration: Some(args.calibration.clone()),
                    ..Default::default()
                },
            )?;
            if let Some(h) = args.marker_height {
                for r in &mut settings.robots {
                    r.marker_height = h;
                }
            }
            let names = settings.robots.iter().map(|r| Some(r.name.clone())).collect();
            (Vision::new(&settings.vision(), calib, &args.calibration)?, names)
        }
        None => (
            Vision::discovering(
                &DetectorSettings::default(),
                calib,
                &args.calibration,
                args.marker_height.unwrap_or(0.05),
                std::time::Duration::from_millis(250),
            )?,
            Vec::new(),
        ),
    };
    let mut out = std::io::stdout().lock();
    let mut csv = (args.format == LocalizeFormat::Csv).then(|| csv::Writer::from_writer(std::io::stdout()));
    if let Some(w) = csv.as_mut() {
        w.write_record(["frame", "t", "tag", "robot", "x", "y", "theta", "seen", "age_ms"])?;
    }
    let mut frames = 0u64;
    let bar = super::progress_bar_beside_output(src.frame_count().unwrap_or(0), format!("localize {}", src.describe()));
    while let Some(frame) = src.next_frame()? {
        bar.inc(1);
        let gray = &frame.gray;
        debug_assert_eq!(gray.typ(), opencv::core::CV_8UC1);
        let o = vision.step(gray, frame.t)?;
        let tags = vision.track_tags();
        let robots: Vec<RobotRecord<'_>> = o
            .tracks
            .iter()
            .map(|tr| RobotRecord {
                tag: tags[tr.robot],
                robot: names.get(tr.robot).and_then(|n| n.as_deref()),
                x: tr.pose.map(|p| p.x),
                y: tr.pose.map(|p| p.y),
                theta: tr.pose.map(|p| p.theta),
                seen: tr.seen,
                age_ms: tr.age.map(|a| a.as_secs_f64() * 1e3),
            })
            .collect();
        let rec = FrameRecord {
            frame: frame.index,
            t: frame.t.as_secs_f64(),
            robots,
        };
        match csv.as_mut() {
            None => writeln!(out, "{}", serde_json::to_string(&rec)?)?,
            Some(w) => {
                let opt = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v:.6}"));
                for r in &rec.robots {
                    w.write_record([
                        rec.frame.to_string(),
                        format!("{:.6}", rec.t),
                        r.tag.to_string(),
                        r.robot.unwrap_or("").to_string(),
                        opt(r.x),
                        opt(r.y),
                        opt(r.theta),
                        r.seen.to_string(),
                        opt(r.age_ms),
                    ])?;
                }
            }
        }
        frames += 1;
    }
    bar.finish_and_clear();
    if let Some(mut w) = csv {
        w.flush()?;
    }
    out.flush()?;
    let corrupt = src.skipped();
    eprintln!(
        "localized {frames} frames{}",
        if corrupt > 0 {
            format!("; {corrupt} corrupt frame(s) skipped: {:?}", src.skipped_indices())
        } else {
            String::new()
        }
    );
    Ok(())
}
