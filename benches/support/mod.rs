//! Footage shared by the benchmarks: the default scenario re-rendered at
//! another resolution and frame rate.

#![allow(dead_code)] // each bench uses part of it

use std::path::{Path, PathBuf};

use swarmrig::fixture::{render_to_dir, Scenario};

/// Render the default scenario at `width` pixels wide (height and focal
/// length scaled alike), `fps`, for `seconds`, into a folder under `dir`.
pub fn render_default(dir: &Path, width: u32, fps: f64, seconds: f64) -> PathBuf {
    render_scaled(Path::new("fixtures/scenarios/default.toml"), dir, width, fps, seconds)
}

/// Render `scenario` at `width` pixels wide (height and focal length scaled
/// alike), `fps`, for `seconds`, into a folder under `dir`.
pub fn render_scaled(scenario: &Path, dir: &Path, width: u32, fps: f64, seconds: f64) -> PathBuf {
    let mut s = Scenario::load(scenario).expect("scenario");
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
    let out = dir.join(format!("{}-{}p{fps}", s.name, s.camera.height));
    render_to_dir(&s, &out).expect("render");
    out
}

/// Whether this is a smoke run (`cargo test --benches`, or SWARMRIG_BENCH_QUICK).
pub fn quick() -> bool {
    std::env::var_os("SWARMRIG_BENCH_QUICK").is_some() || !std::env::args().any(|a| a == "--bench")
}

/// Reset this process's peak resident memory (Linux: `clear_refs` 5), so
/// that [`peak_rss_mb`] measures what runs from here on.
pub fn reset_peak_rss() {
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}

/// Peak resident memory of this process since start or the last
/// [`reset_peak_rss`], MB (`VmHWM`); 0 where /proc does not say.
pub fn peak_rss_mb() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix("VmHWM:"))
                .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok())
        })
        .map_or(0.0, |kb| kb / 1024.0)
}
