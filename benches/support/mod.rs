//! Footage shared by the benchmarks: the default scenario re-rendered at
//! another resolution and frame rate.

#![allow(dead_code)] // each bench uses part of it

use std::path::{Path, PathBuf};

use swarmrig::fixture::{render_to_dir, Scenario};

/// Render the default scenario at `width` pixels wide (height and focal
/// length scaled alike), `fps`, for `seconds`, into a folder under `dir`.
pub fn render_default(dir: &Path, width: u32, fps: f64, seconds: f64) -> PathBuf {
    let mut s = Scenario::load(Path::new("fixtures/scenarios/default.toml")).expect("scenario");
    let k = f64::from(width) / f64::from(s.camera.width);
    s.camera.width = width;
    s.camera.height = (f64::from(s.camera.height) * k).round() as u32;
    s.camera.fx *= k;
    s.camera.fy *= k;
    // Pixel centres scale about the image corner at (-0.5, -0.5).
    s.camera.cx = (s.camera.cx + 0.5) * k - 0.5;
    s.camera.cy = (s.camera.cy + 0.5) * k - 0.5;
    s.fps = fps;
    s.duration = seconds;
    let out = dir.join(format!("{}p{fps}", s.camera.height));
    render_to_dir(&s, &out).expect("render");
    out
}

/// Whether this is a smoke run (`cargo test --benches`, or SWARMRIG_BENCH_QUICK).
pub fn quick() -> bool {
    std::env::var_os("SWARMRIG_BENCH_QUICK").is_some() || !std::env::args().any(|a| a == "--bench")
}
