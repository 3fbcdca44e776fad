//! `swarmrig localize` over the default fixture.

use crate::common;

use common::{stderr, stdout, swarmrig};

#[test]
fn jsonl_has_one_record_per_frame_with_named_robots() {
    let out = swarmrig(&[
        "localize",
        "fixtures/default/video.avi",
        "--calibration",
        "fixtures/default/camera.toml",
        "--config",
        "configs/demo.toml",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stdout(&out);
    let recs: Vec<serde_json::Value> = text.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(recs.len(), 36);
    let truth = swarmrig::fixture::read_truth(&common::path("fixtures/default/truth.csv")).unwrap();
    for rec in &recs {
        let robots = rec["robots"].as_array().unwrap();
        assert_eq!(robots.len(), 12);
        let frame = rec["frame"].as_u64().unwrap();
        for r in robots {
            let name = r["robot"].as_str().unwrap();
            let row = truth.iter().find(|t| t.frame == frame && t.robot == name).unwrap();
            assert_eq!(r["seen"].as_bool().unwrap(), row.visible == 1, "{name} frame {frame}");
            let err = ((r["x"].as_f64().unwrap() - row.x).powi(2) + (r["y"].as_f64().unwrap() - row.y).powi(2)).sqrt();
            if row.visible == 1 {
                assert!(err < 0.005, "{name} frame {frame}: {err} m");
                assert_eq!(r["age_ms"].as_f64().unwrap(), 0.0);
            } else {
                assert!(r["age_ms"].as_f64().unwrap() > 0.0);
            }
        }
    }
}

#[test]
fn without_a_config_every_robot_tag_becomes_a_track() {
    let out = swarmrig(&[
        "localize",
        "fixtures/default/video.avi",
        "--calibration",
        "fixtures/default/camera.toml",
        "--format",
        "csv",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stdout(&out);
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("frame,t,tag,robot,x,y,theta,seen,age_ms"));
    let first: Vec<&str> = text.lines().skip(1).take_while(|l| l.starts_with("0,")).collect();
    assert_eq!(first.len(), 12, "12 robots, reference markers excluded: {first:?}");
}

#[test]
fn mismatched_calibration_and_missing_video_are_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let cal = std::fs::read_to_string(common::path("fixtures/default/camera.toml"))
        .unwrap()
        .replace("image_width = 1280", "image_width = 640");
    let cal = common::write(dir.path(), "cal.toml", &cal);
    let out = swarmrig(&[
        "localize",
        "fixtures/default/video.avi",
        "--calibration",
        cal.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("640×720"), "{}", stderr(&out));
    let out = swarmrig(&["localize", "nope.avi", "--calibration", cal.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("nope.avi"));
}

/// A copy of the default fixture's video with frame `k`'s JPEG overwritten.
fn corrupt_copy(dir: &std::path::Path, k: usize) -> std::path::PathBuf {
    let mut data = std::fs::read(common::path("fixtures/default/video.avi")).unwrap();
    // AVI movie chunks: `00dc`, a little-endian size, then the JPEG (FF D8).
    let mut chunks = Vec::new();
    let mut i = 0;
    while let Some(off) = data[i..].windows(4).position(|w| w == b"00dc") {
        let at = i + off;
        let size = u32::from_le_bytes(data[at + 4..at + 8].try_into().unwrap()) as usize;
        if data.get(at + 8..at + 10) == Some(&[0xFF, 0xD8][..]) {
            chunks.push((at + 8, size));
        }
        i = at + 4;
    }
    assert_eq!(chunks.len(), 36, "one JPEG per frame");
    let (start, size) = chunks[k];
    for (j, b) in data[start..start + size].iter_mut().enumerate() {
        *b = (j * 37 % 251) as u8;
    }
    let out = dir.join("corrupt.avi");
    std::fs::write(&out, data).unwrap();
    out
}

#[test]
fn corrupt_frames_are_skipped_counted_and_reported() {
    let dir = tempfile::tempdir().unwrap();
    let video = corrupt_copy(dir.path(), 10);
    let out = swarmrig(&[
        "localize",
        video.to_str().unwrap(),
        "--calibration",
        "fixtures/default/camera.toml",
        "--config",
        "configs/demo.toml",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let frames: Vec<u64> = common::stdout(&out)
        .lines()
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l).unwrap()["frame"]
                .as_u64()
                .unwrap()
        })
        .collect();
    assert_eq!(frames.len(), 35);
    assert!(!frames.contains(&10) && frames.contains(&11), "{frames:?}");
    assert!(
        stderr(&out).contains("1 corrupt frame(s) skipped: [10]"),
        "{}",
        stderr(&out)
    );
    // The replay summary counts it too.
    let replay_dir = dir.path().join("fixture");
    std::fs::create_dir(&replay_dir).unwrap();
    std::fs::rename(&video, replay_dir.join("video.avi")).unwrap();
    std::fs::copy(
        common::path("fixtures/default/camera.toml"),
        replay_dir.join("camera.toml"),
    )
    .unwrap();
    let out = swarmrig(&[
        "replay",
        replay_dir.to_str().unwrap(),
        "--config",
        "configs/demo.toml",
        "--dry-run",
        "--speed",
        "max",
        "--format",
        "json",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let json = common::stdout(&out);
    let summary: serde_json::Value = serde_json::from_str(json.lines().last().unwrap()).unwrap();
    assert_eq!(summary["frames_corrupt"], 1, "{summary}");
}
