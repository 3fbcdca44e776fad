//! Localisation throughput (`cargo bench --bench localize`): the same footage
//! three ways in one run, ROI tracking (decimate 1, windows around predicted
//! markers, periodic full sweeps; as configured by default, sweeps on their
//! own thread, and with sweeps in line) against full-frame detection at
//! decimate 2 on all cores; frames per second, their ratio, and recall (visible
//! robot-frames localised) for both: the bundled 720p fixture (12 fps, 3 s)
//! and the default scenario re-rendered at 30 fps (a lab camera's rate) for
//! 4 s at 1280×720 and 1920×1080. Five interleaved passes
//! of each; the medians are reported.

use std::path::Path;
use std::time::{Duration, Instant};

use swarmrig::camera::Calibration;
use swarmrig::config::{self, Overrides};
use swarmrig::fixture::read_truth;
use swarmrig::frames::FrameSource;
use swarmrig::vision::DetectorSettings;
use swarmrig::vision::Vision;

mod support;
use support::render_default as render;

/// Decoded footage: decode is not part of the figure.
struct Footage {
    dir: std::path::PathBuf,
    /// `(index, capture time, grayscale)`; the colour image is dropped.
    frames: Vec<(u64, Duration, opencv::core::Mat)>,
}

fn decode(dir: &Path, quick: bool) -> Footage {
    let mut src = FrameSource::open_video(&dir.join("video.avi")).expect("video");
    let mut frames = Vec::new();
    while let Some(f) = src.next_frame().expect("frame") {
        frames.push((f.index, f.t, f.gray));
        if quick && frames.len() >= 4 {
            break;
        }
    }
    Footage {
        dir: dir.to_path_buf(),
        frames,
    }
}

/// One pass: frames per second of `Vision::step`, and recall.
fn run(footage: &Footage, detector: DetectorSettings) -> (f64, f64) {
    let mut settings = config::load(Path::new("configs/demo.toml"), &Overrides::default()).expect("demo config");
    settings.detector = detector;
    let cal_path = footage.dir.join("camera.toml");
    let calib = Calibration::load(&cal_path).expect("calibration");
    let truth = read_truth(&footage.dir.join("truth.csv")).expect("truth");
    let mut vision = Vision::new(&settings.vision(), calib, &cal_path).expect("vision");
    let (mut visible, mut found) = (0usize, 0usize);
    let mut busy = Duration::ZERO;
    for (index, t, gray) in &footage.frames {
        let t0 = Instant::now();
        let out = vision.step(gray, *t).expect("step");
        busy += t0.elapsed();
        for row in truth.iter().filter(|r| r.frame == *index && r.visible == 1) {
            visible += 1;
            let i = settings.robots.iter().position(|r| r.name == row.robot).expect("robot");
            found += usize::from(out.tracks[i].seen);
        }
    }
    (
        footage.frames.len() as f64 / busy.as_secs_f64(),
        found as f64 / visible.max(1) as f64,
    )
}

fn main() {
    let quick = support::quick();
    let roi = DetectorSettings::default();
    let inline = DetectorSettings {
        sweep_in_background: false,
        ..DetectorSettings::default()
    };
    let full = DetectorSettings {
        quad_decimate: 2.0,
        threads: std::thread::available_parallelism().map_or(2, |n| n.get() as u8),
        roi_tracking: false,
        ..DetectorSettings::default()
    };
    let tmp = tempfile::tempdir().expect("tempdir");
    let seconds = if quick { 0.3 } else { 4.0 };
    let videos = [
        (
            "720p 12 fps (bundled fixture)",
            Path::new("fixtures/default").to_path_buf(),
        ),
        ("720p 30 fps", render(tmp.path(), 1280, 30.0, seconds)),
        ("1080p 30 fps", render(tmp.path(), 1920, 30.0, seconds)),
    ];
    if quick {
        println!("smoke run (figures are not meaningful; use `cargo bench --bench localize`)");
    }
    println!(
        "{:<30} {:>6} {:>8} {:>10} {:>8} {:>6} {:>10} {:>10} {:>11}",
        "video", "frames", "ROI fps", "in-line fps", "full fps", "ratio", "in-line ×", "ROI recall", "full recall"
    );
    // Interleaved passes, median fps of each: the machine is noisy.
    let passes = if quick { 1 } else { 5 };
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    for (name, dir) in videos {
        let footage = decode(&dir, quick);
        let (mut roi_runs, mut inline_runs, mut full_runs) = (Vec::new(), Vec::new(), Vec::new());
        let (mut roi_recall, mut full_recall) = (0.0, 0.0);
        for _ in 0..passes {
            let (fps, recall) = run(&footage, roi.clone());
            roi_runs.push(fps);
            roi_recall = recall;
            inline_runs.push(run(&footage, inline.clone()).0);
            let (fps, recall) = run(&footage, full.clone());
            full_runs.push(fps);
            full_recall = recall;
        }
        let (roi_fps, inline_fps, full_fps) = (median(roi_runs), median(inline_runs), median(full_runs));
        println!(
            "{name:<30} {:>6} {roi_fps:>8.1} {inline_fps:>10.1} {full_fps:>8.1} {:>6.2} {:>10.2} {roi_recall:>10.3} {full_recall:>11.3}",
            footage.frames.len(),
            roi_fps / full_fps,
            inline_fps / full_fps
        );
    }
}
