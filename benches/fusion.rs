//! Fusion cost (`cargo bench --bench fusion`): one `Fusion::step` for 100
//! robots seen by 4 cameras in a 2 × 2 grid whose fields of view overlap by
//! a third (robots in an overlap are seen two or four times), reported per
//! frame and as a ratio to the tracker's step on the fused markers, measured
//! in the same run.
//!
//! Without `--bench` (as `cargo test --all-targets` runs it), or with
//! `SWARMRIG_BENCH_QUICK=1`, it is shortened to a smoke run.

use std::time::{Duration, Instant};

use swarmrig::geometry::Pose2;
use swarmrig::vision::fuse::{CameraFrame, Fusion, FusionSettings, Sighting};
use swarmrig::vision::localize::MarkerPose;
use swarmrig::vision::track::Tracker;

const ROBOTS: u32 = 100;
const CAMERAS: usize = 4;
const ARENA: (f64, f64) = (6.0, 4.0);

/// Each camera's frame at time `t` (robots on slow circles).
fn frames(t: Duration) -> Vec<CameraFrame> {
    let s = t.as_secs_f64();
    let mut out: Vec<CameraFrame> = (0..CAMERAS)
        .map(|camera| CameraFrame {
            camera,
            capture: t,
            sightings: Vec::new(),
        })
        .collect();
    for tag in 0..ROBOTS {
        let (cx, cy) = (
            0.3 + (tag % 10) as f64 * 0.6 * ARENA.0 / 6.0,
            0.3 + (tag / 10) as f64 * 0.38 * ARENA.1 / 4.0,
        );
        let a = s * 0.2 + tag as f64;
        let (x, y) = (cx + 0.1 * a.cos(), cy + 0.1 * a.sin());
        // Camera (i, j) covers [i·w/2 − w/6, i·w/2 + w/2 + w/6] × likewise in y.
        for (camera, frame) in out.iter_mut().enumerate() {
            let (i, j) = ((camera % 2) as f64, (camera / 2) as f64);
            let (w, h) = (ARENA.0 / 2.0, ARENA.1 / 2.0);
            let (x0, y0) = (i * w - w / 3.0, j * h - h / 3.0);
            let (x1, y1) = (x0 + w * 5.0 / 3.0, y0 + h * 5.0 / 3.0);
            if x < x0 || x > x1 || y < y0 || y > y1 {
                continue;
            }
            let (ex, ey) = (
                (x - (x0 + x1) / 2.0) / ((x1 - x0) / 2.0),
                (y - (y0 + y1) / 2.0) / ((y1 - y0) / 2.0),
            );
            frame.sightings.push(Sighting {
                marker: MarkerPose {
                    tag,
                    pose: Pose2::new(x, y, a),
                    decision_margin: 60.0,
                    side: 0.03,
                },
                edge: (ex * ex + ey * ey).sqrt() / std::f64::consts::SQRT_2,
            });
        }
    }
    out
}

fn main() {
    let quick = std::env::var_os("SWARMRIG_BENCH_QUICK").is_some() || !std::env::args().any(|a| a == "--bench");
    let n_frames: u64 = if quick { 30 } else { 3000 };
    let inputs: Vec<Vec<CameraFrame>> = (0..n_frames)
        .map(|k| frames(Duration::from_secs_f64(k as f64 / 30.0)))
        .collect();
    let sightings: usize = inputs
        .iter()
        .map(|f| f.iter().map(|c| c.sightings.len()).sum::<usize>())
        .sum();

    let mut fusion = Fusion::new(CAMERAS, FusionSettings::default());
    let mut fused = Vec::with_capacity(inputs.len());
    let mut fuse_time = Duration::ZERO;
    for (k, frame) in inputs.into_iter().enumerate() {
        let t = Duration::from_secs_f64(k as f64 / 30.0);
        let t0 = Instant::now();
        for f in frame {
            fusion.push(f, t);
        }
        let out = fusion.step(t);
        fuse_time += t0.elapsed();
        assert_eq!(out.markers.len(), ROBOTS as usize, "every robot fused");
        fused.push((t, out.markers));
    }

    let tags: Vec<u32> = (0..ROBOTS).collect();
    let offsets = vec![0.0; tags.len()];
    let mut tracker = Tracker::new(&tags, &offsets, &[], Duration::from_millis(250));
    let t0 = Instant::now();
    for (t, markers) in &fused {
        std::hint::black_box(tracker.step(*t, markers));
    }
    let track_time = t0.elapsed();

    let per_frame = fuse_time.as_secs_f64() / n_frames as f64;
    let per_track = track_time.as_secs_f64() / n_frames as f64;
    println!(
        "fusion: {ROBOTS} robots, {CAMERAS} cameras, {:.1} sightings per frame: {:.1} µs per frame ({:.2} % of a 30 fps frame period); {:.2}× the tracker's step ({:.1} µs){}",
        sightings as f64 / n_frames as f64,
        per_frame * 1e6,
        per_frame * 30.0 * 100.0,
        per_frame / per_track,
        per_track * 1e6,
        if quick { " [quick run]" } else { "" }
    );
}
