//! Frame-to-command latency (`cargo bench --bench latency`): the real
//! pipeline replays footage with 12 robots at real-time pacing (dry-run links
//! into a null sink) and reports the summary's latency, measured from the
//! moment a frame is decoded to the moment its first command is handed to
//! the links (localisation, tracking, control, drive). Decoding is timed
//! separately. The bundled 720p fixture (3 s), and the default scenario
//! rendered for 10 s at 720p and 1080p, 30 fps.

use std::path::Path;
use std::time::Instant;

use swarmrig::config::{self, Overrides};
use swarmrig::frames::CameraSource;
use swarmrig::frames::FrameSource;
use swarmrig::link::{dry_run, Link};
use swarmrig::runtime::{self, SessionOptions, ShutdownController, Speed};

mod support;

fn decode_ms(video: &Path) -> (f64, f64) {
    let mut src = FrameSource::open_video(video).expect("video");
    let mut ms = Vec::new();
    loop {
        let t0 = Instant::now();
        let Some(_) = src.next_frame().expect("frame") else {
            break;
        };
        ms.push(t0.elapsed().as_secs_f64() * 1e3);
    }
    let p99 = swarmrig::runtime::summary::percentile(&mut ms, 0.99);
    (ms.iter().sum::<f64>() / ms.len() as f64, p99)
}

fn session(dir: &Path) -> swarmrig::runtime::Summary {
    let mut settings = config::load(Path::new("configs/demo.toml"), &Overrides::default()).expect("demo config");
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
    if quick {
        println!("smoke run (figures are not meaningful; use `cargo bench --bench latency`)");
    }
    println!(
        "{:<24} {:>7} {:>9} {:>9} {:>9} {:>12} {:>11}",
        "video", "frames", "p50 ms", "p99 ms", "max ms", "decode ms", "decode p99"
    );
    for (name, dir) in [
        ("720p (bundled, 12 fps)", Path::new("fixtures/default").to_path_buf()),
        ("720p 30 fps", sd),
        ("1080p 30 fps", hd),
    ] {
        let (dec, dec99) = decode_ms(&dir.join("video.avi"));
        let s = session(&dir);
        println!(
            "{name:<24} {:>7} {:>9.2} {:>9.2} {:>9.2} {dec:>12.2} {dec99:>11.2}",
            s.frames, s.latency.p50_ms, s.latency.p99_ms, s.latency.max_ms
        );
    }
}
