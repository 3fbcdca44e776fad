//! Localisation throughput (`cargo bench --bench localize`): the same footage
//! twice in one run, ROI tracking (decimate 1, windows around predicted
//! markers, periodic full sweeps) against full-frame detection at decimate 2
//! on all cores; frames per second, their ratio, and recall (visible
//! robot-frames localised) for both, at 720p (the default fixture) and 1080p
//! (the default scenario re-rendered at 1920×1080).

use std::path::Path;
use std::time::{Duration, Instant};

use swarmrig::camera::Calibration;
use swarmrig::config::{self, DetectorSettings, Overrides};
use swarmrig::fixture::{read_truth, render_to_dir, Scenario};
use swarmrig::frames::FrameSource;
use swarmrig::vision::Vision;

fn run(dir: &Path, detector: DetectorSettings, quick: bool) -> (f64, f64) {
    let mut settings = config::load(Path::new("configs/demo.toml"), &Overrides::default()).expect("demo config");
    settings.detector = detector;
    let cal_path = dir.join("camera.toml");
    let calib = Calibration::load(&cal_path).expect("calibration");
    let truth = read_truth(&dir.join("truth.csv")).expect("truth");
    // Decode everything first: decode is not part of the figure.
    let mut src = FrameSource::open_video(&dir.join("video.avi")).expect("video");
    let mut frames = Vec::new();
    while let Some(f) = src.next_frame().expect("frame") {
        frames.push(f);
        if quick && frames.len() >= 4 {
            break;
        }
    }
    let mut vision = Vision::new(&settings, calib, &cal_path).expect("vision");
    let (mut visible, mut found) = (0usize, 0usize);
    let mut busy = Duration::ZERO;
    for f in &frames {
        let t0 = Instant::now();
        let out = vision.step(&f.gray, f.t).expect("step");
        busy += t0.elapsed();
        for row in truth.iter().filter(|r| r.frame == f.index && r.visible == 1) {
            visible += 1;
            let i = settings.robots.iter().position(|r| r.name == row.robot).expect("robot");
            found += usize::from(out.tracks[i].seen);
        }
    }
    (
        frames.len() as f64 / busy.as_secs_f64(),
        found as f64 / visible.max(1) as f64,
    )
}

fn main() {
    let quick = std::env::var_os("SWARMRIG_BENCH_QUICK").is_some() || !std::env::args().any(|a| a == "--bench");
    let roi = DetectorSettings::default();
    let full = DetectorSettings {
        quad_decimate: 2.0,
        threads: std::thread::available_parallelism().map_or(2, |n| n.get() as u8),
        roi_tracking: false,
        ..DetectorSettings::default()
    };
    let tmp = tempfile::tempdir().expect("tempdir");
    let hd = tmp.path().join("1080p");
    let mut s = Scenario::load(Path::new("fixtures/scenarios/default.toml")).expect("scenario");
    let k = 1.5;
    s.camera.width = 1920;
    s.camera.height = 1080;
    s.camera.fx *= k;
    s.camera.fy *= k;
    s.camera.cx = s.camera.cx * k + 0.25;
    s.camera.cy = s.camera.cy * k + 0.25;
    if quick {
        s.duration = 0.5;
    }
    render_to_dir(&s, &hd).expect("render 1080p");
    if quick {
        println!("smoke run (figures are not meaningful; use `cargo bench --bench localize`)");
    }
    println!(
        "{:>6} {:>12} {:>12} {:>8} {:>10} {:>10}",
        "video", "ROI fps", "full fps", "ratio", "ROI recall", "full recall"
    );
    for (name, dir) in [("720p", Path::new("fixtures/default").to_path_buf()), ("1080p", hd)] {
        let (roi_fps, roi_recall) = run(&dir, roi.clone(), quick);
        let (full_fps, full_recall) = run(&dir, full.clone(), quick);
        println!(
            "{name:>6} {roi_fps:>12.1} {full_fps:>12.1} {:>8.2} {roi_recall:>10.3} {full_recall:>10.3}",
            roi_fps / full_fps
        );
    }
}
