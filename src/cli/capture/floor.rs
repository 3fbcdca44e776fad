//! `swarmrig capture floor --config FILE --reference R --out FILE`: the mean
//! of several frames from the live camera, for `calibrate floor --image`,
//! with the reference markers found drawn (in `FILE.markers.png`) and listed.

use std::path::{Path, PathBuf};

use anyhow::Result;
use opencv::core::{Point, Scalar, Vector};
use opencv::imgproc;
use opencv::prelude::*;

use super::{floor_image, write_image, FloorImage};
use crate::camera::ReferenceMarker;
use crate::cli::BadInput;

/// `capture floor`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The lab config: its `[camera]` is opened and set as it asks, and its
    /// detector settings find the markers.
    #[arg(long)]
    pub config: PathBuf,
    /// Reference markers: `[[marker]] id x y size` (metres).
    #[arg(long)]
    pub reference: PathBuf,
    /// The floor image to write (PNG).
    #[arg(long)]
    pub out: PathBuf,
    /// Frames to average.
    #[arg(long, default_value_t = 30)]
    pub frames: usize,
}

/// Where the annotated copy of `out` goes.
fn annotated_path(out: &Path) -> PathBuf {
    let stem = out
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "floor".into());
    out.with_file_name(format!("{stem}.markers.png"))
}

/// Run.
pub fn run(args: Args) -> Result<()> {
    if !(1..=1000).contains(&args.frames) {
        return Err(BadInput(format!("--frames {}: average 1 to 1000 frames", args.frames)).into());
    }
    let settings = crate::config::load(&args.config, &Default::default())?;
    let refs = ReferenceMarker::load_all(&args.reference)?;
    let FloorImage {
        mean,
        frames: n,
        source,
        found,
    } = floor_image(&settings, &refs, args.frames)?;
    write_image(&args.out, &mean)?;
    let mut marked = mean.try_clone()?;
    for d in &found {
        let pts: Vector<Point> = d
            .corners
            .iter()
            .map(|c| Point::new(c[0].round() as i32, c[1].round() as i32))
            .collect();
        let poly: Vector<Vector<Point>> = Vector::from_iter([pts]);
        imgproc::polylines(
            &mut marked,
            &poly,
            true,
            Scalar::new(0.0, 200.0, 0.0, 0.0),
            2,
            imgproc::LINE_AA,
            0,
        )?;
        let at = Point::new(d.center[0] as i32 + 8, d.center[1] as i32 - 8);
        imgproc::put_text_def(
            &mut marked,
            &format!("ref {}", d.id),
            at,
            imgproc::FONT_HERSHEY_SIMPLEX,
            0.8,
            Scalar::new(0.0, 0.0, 255.0, 0.0),
        )?;
    }
    let annotated = annotated_path(&args.out);
    write_image(&annotated, &marked)?;
    println!("{}: the mean of {n} frames from {source}", args.out.display());
    for m in &refs {
        match found.iter().find(|d| d.id == m.id) {
            Some(d) => println!(
                "  ref {:>4} at ({:.3}, {:.3}) m: found at pixel ({:.1}, {:.1}), margin {:.0}",
                m.id, m.x, m.y, d.center[0], d.center[1], d.decision_margin
            ),
            None => println!("  ref {:>4} at ({:.3}, {:.3}) m: NOT FOUND", m.id, m.x, m.y),
        }
    }
    println!("  drawn in {}", annotated.display());
    if found.len() < 4 {
        return Err(BadInput(format!(
            "only {} of the {} reference markers were found; calibrate floor needs at least 4 (see {})",
            found.len(),
            refs.len(),
            annotated.display()
        ))
        .into());
    }
    println!(
        "next: swarmrig calibrate floor --image {} --reference {} --intrinsics CALIBRATION --out CALIBRATION",
        args.out.display(),
        args.reference.display()
    );
    Ok(())
}
