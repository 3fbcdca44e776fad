//! Frame-to-command latency (`cargo bench --bench latency`): the real
//! pipeline replays footage with 12 robots at real-time pacing (dry-run links
//! into a null sink) and reports the summary's latency, measured from the
//! moment the feed starts reading a frame (decoding it) to the moment its
//! first command is handed to the links (decoding, localisation, tracking,
//! control, drive); decoding and localisation per frame are reported apart,
//! with the frames dropped as late and the session's peak memory. The
//! bundled 720p fixture (3 s), the default scenario rendered for 10 s at
//! 720p and 1080p, and the lab-session footage (`lab-exit`: a robot out of
//! view for good, two hidden by a hand, one spinning; 8 s) at 720p and
//! 1080p, and the 4K crowd of 100 robots (10 s), all at 30 fps.

use std::path::Path;

use swarmrig::config::{self, Overrides};
use swarmrig::frames::CameraSource;
use swarmrig::link::{dry_run, Link};
use swarmrig::runtime::{self, SessionOptions, ShutdownController, Speed};

mod support;

fn session(dir: &Path, config: &Path) -> swarmrig::runtime::Summary {
    let mut settings = config::load(config, &Overrides::default()).expect("lab config");
    settings.camera.source = CameraSource::Video(dir.join("video.avi"));
    settings.camera.calibration = Some(dir.join("camera.toml"));
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("runtime");
    rt.block_on(async {
        let sink = dry_run::Sink::new(Box::new(std::io::sink()), dry_run::LineFormat::Text);
        let mut links: Vec<Box<dyn Link>> = runtime::open_links(&settings, &sink, None).await.expect("links");
        let ctl = ShutdownController::new();
        let (sd, done) = ctl.subscribe();
        let opts = SessionOptions {
            speed: Speed::Realtime(1.0),
            ..Default::default()
        };
        let summary = runtime::run_session(&settings, &mut links, &opts, sd)
            .await
            .expect("session");
        drop(done);
        ctl.wait().await;
        summary
    })
}

fn main() {
    let quick = support::quick();
    let tmp = tempfile::tempdir().expect("tempdir");
    // Ten seconds of each, so that the p99 is not the first frame (which
    // sweeps in line: nothing is tracked yet) but the steady state.
    let seconds = if quick { 0.3 } else { 10.0 };
    let hd = support::render_default(tmp.path(), 1920, 30.0, seconds);
    let sd = support::render_default(tmp.path(), 1280, 30.0, seconds);
    let lab = Path::new("fixtures/scenarios/lab-exit.toml");
    let lab_seconds: f64 = if quick { 0.3 } else { 8.0 };
    let lab_sd = support::render_scaled(lab, tmp.path(), 1280, 30.0, lab_seconds);
    let lab_hd = support::render_scaled(lab, tmp.path(), 1920, 30.0, lab_seconds);
    // The crowd for ten seconds too (its scenario's length; about 110 MB).
    let crowd = support::render_scaled(
        Path::new("fixtures/scenarios/crowd-4k.toml"),
        tmp.path(),
        3840,
        30.0,
        seconds,
    );
    let demo = Path::new("configs/demo.toml");
    if quick {
        println!("smoke run (figures are not meaningful; use `cargo bench --bench latency`)");
    }
    println!("latency frame→command, decoding included; per frame decode and localisation; peak memory");
    println!(
        "{:<24} {:>6} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} {:>6}",
        "video", "frames", "dropped", "p50 ms", "p99 ms", "max ms", "dec p50", "dec p99", "loc p50", "loc p99", "MB"
    );
    for (name, dir, config) in [
        (
            "720p (bundled, 12 fps)",
            Path::new("fixtures/default").to_path_buf(),
            demo,
        ),
        ("720p 30 fps", sd, demo),
        ("1080p 30 fps", hd, demo),
        ("lab-exit 720p 30 fps", lab_sd, demo),
        ("lab-exit 1080p 30 fps", lab_hd, demo),
        ("4K 100 robots 30 fps", crowd, Path::new("configs/crowd-4k.toml")),
    ] {
        support::reset_peak_rss();
        let s = session(&dir, config);
        println!(
            "{name:<24} {:>6} {:>7} {:>7.2} {:>7.2} {:>7.2} {:>7.2} {:>7.2} {:>7.2} {:>7.2} {:>6.0}",
            s.frames,
            s.frames_dropped,
            s.latency.p50_ms,
            s.latency.p99_ms,
            s.latency.max_ms,
            s.decode.p50_ms,
            s.decode.p99_ms,
            s.localisation.p50_ms,
            s.localisation.p99_ms,
            support::peak_rss_mb()
        );
    }
}
