//! Localisation throughput (`cargo bench --bench localize`): the same footage
//! three ways in one run, ROI tracking (decimate 1, windows around predicted
//! markers, periodic full sweeps; as configured by default, sweeps on their
//! own thread, and with sweeps in line) against full-frame detection at
//! decimate 2 on all cores (in bands of rows, with the library's contrast
//! threshold); frames per second, their ratio, and recall (visible
//! robot-frames localised) for both: the bundled 720p fixture (12 fps, 3 s)
//! and the default scenario re-rendered at 30 fps (a lab camera's rate) for
//! 4 s at 1280×720 and 1920×1080. Five interleaved passes
//! of each; the medians are reported.
//!
//! Then the whole loop with decoding counted, on lab-session footage
//! (`fixtures/scenarios/lab-exit.toml`: a robot drives out of the view and
//! stays out, a hand hides two robots for half a second, one spins; 30 fps,
//! 8 s, at 720p and 1080p): `swarmrig`'s path (`FrameSource`, grayscale
//! only, then `Vision::step`) against OpenCV's decoding to BGR, the gray
//! conversion and the C library on the full frame at decimate 2 on all
//! cores (its worker pool, its default contrast threshold; and again with
//! ours), each timed end to end over the file, with recall and peak memory.

use std::path::Path;
use std::time::{Duration, Instant};

use swarmrig::camera::Calibration;
use swarmrig::config::{self, Overrides};
use swarmrig::fixture::read_truth;
use swarmrig::frames::FrameSource;
use swarmrig::vision::{DetectorSettings, LIBRARY_MIN_WHITE_BLACK_DIFF};
use swarmrig::vision::{TagDetector, Vision};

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

/// One end-to-end pass over a video file, decoding included: frames per
/// second, recall of the visible robot-frames, peak memory (MB).
struct Whole {
    fps: f64,
    recall: f64,
    peak_mb: f64,
}

/// The truth's visible robot-frames, as (frame, tag), and the lab config.
fn visible(dir: &Path, config: &Path) -> (Vec<(u64, u32)>, swarmrig::config::Settings) {
    let settings = config::load(config, &Overrides::default()).expect("lab config");
    let truth = read_truth(&dir.join("truth.csv")).expect("truth");
    let rows = truth
        .iter()
        .filter(|r| r.visible == 1)
        .map(|r| (r.frame, r.tag))
        .collect();
    (rows, settings)
}

/// Share of the visible robot-frames of the first `frames` frames found.
fn recall_of(rows: &[(u64, u32)], found: &std::collections::HashSet<(u64, u32)>, frames: u64) -> f64 {
    let rows: Vec<_> = rows.iter().filter(|r| r.0 < frames).collect();
    rows.iter().filter(|r| found.contains(r)).count() as f64 / rows.len().max(1) as f64
}

impl Whole {
    /// The figures of a pass over `frames` frames that started at `t0`.
    fn of(frames: u64, t0: Instant, rows: &[(u64, u32)], found: &std::collections::HashSet<(u64, u32)>) -> Self {
        Self {
            fps: frames as f64 / t0.elapsed().as_secs_f64(),
            recall: recall_of(rows, found, frames),
            peak_mb: support::peak_rss_mb(),
        }
    }
}

/// `swarmrig`'s localisation path over the file.
fn whole_swarmrig(dir: &Path, config: &Path, quick: bool) -> Whole {
    let (rows, settings) = visible(dir, config);
    support::reset_peak_rss();
    let cal_path = dir.join("camera.toml");
    let calib = Calibration::load(&cal_path).expect("calibration");
    let t0 = Instant::now();
    let mut vision = Vision::new(&settings.vision(), calib, &cal_path).expect("vision");
    let mut src = FrameSource::open_video(&dir.join("video.avi")).expect("video");
    src.set_gray_only(true);
    src.decode_ahead(2).expect("decode thread");
    let mut found = std::collections::HashSet::new();
    let mut n = 0u64;
    while let Some(f) = src.next_frame().expect("frame") {
        let out = vision.step(&f.gray, f.t).expect("step");
        for (track, robot) in out.tracks.iter().zip(&settings.robots) {
            if track.seen {
                found.insert((f.index, robot.tag));
            }
        }
        n += 1;
        if quick && n >= 4 {
            break;
        }
    }
    Whole::of(n, t0, &rows, &found)
}

/// The baseline: OpenCV decodes each frame to BGR, converts it to gray, and
/// the C library detects on the whole frame at decimate 2 on all cores
/// (its own worker pool).
/// `contrast` is the detector's `min_white_black_diff`: the library's own
/// (the baseline as shipped), or ours (what the threshold alone buys).
fn whole_baseline(dir: &Path, config: &Path, quick: bool, contrast: u8) -> Whole {
    use opencv::prelude::*;
    let (rows, _) = visible(dir, config);
    support::reset_peak_rss();
    let t0 = Instant::now();
    let mut detector = TagDetector::with_library_pool(&DetectorSettings {
        quad_decimate: 2.0,
        threads: std::thread::available_parallelism().map_or(2, |n| n.get() as u8),
        roi_tracking: false,
        min_white_black_diff: contrast,
        ..DetectorSettings::default()
    })
    .expect("detector");
    let path = dir.join("video.avi");
    let mut cap = opencv::videoio::VideoCapture::from_file(path.to_str().expect("path"), opencv::videoio::CAP_ANY)
        .expect("video");
    let (mut bgr, mut gray) = (opencv::core::Mat::default(), opencv::core::Mat::default());
    let mut found = std::collections::HashSet::new();
    let mut n = 0u64;
    while cap.read(&mut bgr).expect("read") && !bgr.empty() {
        opencv::imgproc::cvt_color_def(&bgr, &mut gray, opencv::imgproc::COLOR_BGR2GRAY).expect("gray");
        for d in detector.detect(&gray).expect("detect") {
            found.insert((n, d.id));
        }
        n += 1;
        if quick && n >= 4 {
            break;
        }
    }
    Whole::of(n, t0, &rows, &found)
}

/// The decode-included comparison on lab-session footage.
fn decoding_included(tmp: &Path, quick: bool) {
    let seconds: f64 = if quick { 0.3 } else { 8.0 };
    let (lab, demo) = (
        Path::new("fixtures/scenarios/lab-exit.toml"),
        Path::new("configs/demo.toml"),
    );
    let (crowd, crowd_config) = (
        Path::new("fixtures/scenarios/crowd-4k.toml"),
        Path::new("configs/crowd-4k.toml"),
    );
    println!();
    println!("decoding included (lab-exit: a robot out of view, two hidden, one spinning; crowd-4k: 100 robots)");
    println!("(base: the library's contrast threshold, 5; base 20: ours, so that ratio 20 is what ROI tracking buys)");
    println!(
        "{:<14} {:>6} {:>9} {:>9} {:>6} {:>9} {:>8} {:>9} {:>9} {:>8} {:>8}",
        "video",
        "frames",
        "ours fps",
        "base fps",
        "ratio",
        "base20 fps",
        "ratio 20",
        "ours rec",
        "base rec",
        "ours MB",
        "base MB"
    );
    let passes = if quick { 1 } else { 3 };
    for (name, scenario, config, width) in [
        ("720p 30 fps", lab, demo, 1280),
        ("1080p 30 fps", lab, demo, 1920),
        ("4K 100 robots", crowd, crowd_config, 3840),
    ] {
        let seconds = if scenario == crowd { seconds.min(4.0) } else { seconds };
        let dir = support::render_scaled(scenario, tmp, width, 30.0, seconds);
        let frames = read_truth(&dir.join("truth.csv"))
            .expect("truth")
            .iter()
            .map(|r| r.frame)
            .max()
            .unwrap_or(0)
            + 1;
        let (mut ours, mut base, mut base20) = (Vec::new(), Vec::new(), Vec::new());
        let ours_contrast = DetectorSettings::default().min_white_black_diff;
        for _ in 0..passes {
            ours.push(whole_swarmrig(&dir, config, quick));
            base.push(whole_baseline(&dir, config, quick, LIBRARY_MIN_WHITE_BLACK_DIFF));
            base20.push(whole_baseline(&dir, config, quick, ours_contrast));
        }
        let med = |v: &mut Vec<Whole>| {
            v.sort_by(|a, b| a.fps.total_cmp(&b.fps));
            v.swap_remove(v.len() / 2)
        };
        let (o, b, b20) = (med(&mut ours), med(&mut base), med(&mut base20));
        println!(
            "{name:<14} {frames:>6} {:>9.1} {:>9.1} {:>6.2} {:>9.1} {:>8.2} {:>9.3} {:>9.3} {:>8.0} {:>8.0}",
            o.fps,
            b.fps,
            o.fps / b.fps,
            b20.fps,
            o.fps / b20.fps,
            o.recall,
            b.recall,
            o.peak_mb,
            b.peak_mb
        );
    }
}

fn main() {
    let quick = support::quick();
    let roi = DetectorSettings::default();
    let inline = DetectorSettings {
        sweep_in_background: false,
        ..DetectorSettings::default()
    };
    // Full-frame detection in bands of rows on all cores (sessions never use
    // the library's worker pool), with the library's contrast threshold.
    let full = DetectorSettings {
        quad_decimate: 2.0,
        threads: std::thread::available_parallelism().map_or(2, |n| n.get() as u8),
        roi_tracking: false,
        min_white_black_diff: LIBRARY_MIN_WHITE_BLACK_DIFF,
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
    decoding_included(tmp.path(), quick);
}
