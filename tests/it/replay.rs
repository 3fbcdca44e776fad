//! The walking skeleton end to end: the real binary replays the default
//! fixture in dry-run mode.

use crate::common;

use std::collections::BTreeMap;

use common::{stderr, stdout, swarmrig};

/// The demo replay at `--speed max`, with `extra` arguments.
fn demo(extra: &[&str]) -> std::process::Output {
    demo_at("max", extra)
}

/// The demo replay (dry-run) at `speed`.
fn demo_at(speed: &str, extra: &[&str]) -> std::process::Output {
    common::demo_replay("fixtures/default", speed)
        .args(extra)
        .output()
        .expect("run swarmrig")
}

/// Parse `key=value` fields of a dry-run line.
fn fields(line: &str) -> BTreeMap<&str, &str> {
    line.split_whitespace().filter_map(|f| f.split_once('=')).collect()
}

#[test]
fn dry_run_prints_commands_for_all_twelve_robots_and_stops_them_at_the_end() {
    let out = demo(&[]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stdout(&out);
    let lines: Vec<&str> = text.lines().collect();
    let mut per_robot: BTreeMap<String, Vec<&str>> = BTreeMap::new();
    for l in &lines {
        let f = fields(l);
        assert!(f.contains_key("t") && f.contains_key("robot"), "bad line {l}");
        let t: f64 = f["t"].parse().unwrap();
        assert!(t >= 0.0);
        if l.contains(" stop ") {
            assert!(f.contains_key("reason"), "{l}");
        } else {
            for k in ["v", "w", "left", "right"] {
                assert!(f.contains_key(k), "{l} lacks {k}");
            }
            let left: i32 = f["left"].parse().unwrap();
            let right: i32 = f["right"].parse().unwrap();
            assert!(left.abs() <= 1000 && right.abs() <= 1000, "{l}");
        }
        per_robot.entry(f["robot"].to_string()).or_default().push(l);
    }
    assert_eq!(per_robot.len(), 12, "{:?}", per_robot.keys());
    let ticks = per_robot["epuck-01"].len();
    for (robot, ls) in &per_robot {
        assert_eq!(ls.len(), ticks, "{robot}: one line per tick");
        assert!(
            ls.iter().filter(|l| !l.contains(" stop ")).count() > ticks / 2,
            "{robot} mostly drives"
        );
        assert!(
            ls.last().unwrap().ends_with("stop reason=end-of-input"),
            "{robot}: {}",
            ls.last().unwrap()
        );
    }
    // 3 s of 12 fps footage at a 20 Hz control rate: each of the 36 frames
    // drives a tick, the timer adds one where a due time passes a period
    // before the next frame (every 0.25 s: 12), plus the final stop. No two
    // ticks share a time.
    assert!((47..=51).contains(&ticks), "{ticks} ticks");
    for ls in per_robot.values() {
        let times: Vec<&str> = ls.iter().map(|l| l.split_whitespace().next().unwrap()).collect();
        let mut distinct = times.clone();
        distinct.dedup();
        assert_eq!(distinct.len(), times.len(), "one tick per time: {times:?}");
    }
    // The hand hides epuck-07 for 0.8 s: it is stopped as lost, then driven again.
    let e7 = &per_robot["epuck-07"];
    let first_lost = e7
        .iter()
        .position(|l| l.ends_with("reason=lost"))
        .expect("epuck-07 lost");
    assert!(
        e7[first_lost..].iter().any(|l| !l.contains(" stop ")),
        "epuck-07 resumes"
    );
    let summary = stderr(&out);
    assert!(summary.contains("36 processed"), "{summary}");
}

#[test]
fn replay_is_deterministic() {
    let a = demo(&[]);
    let b = demo(&[]);
    assert!(a.status.success() && b.status.success());
    assert_eq!(stdout(&a), stdout(&b));
}

#[test]
fn json_summary_is_the_last_stdout_line() {
    let out = demo(&["--format", "json"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stdout(&out);
    let last = text.lines().last().unwrap();
    let v: serde_json::Value = serde_json::from_str(last).unwrap();
    assert_eq!(v["frames"], 36);
    assert_eq!(v["ended_by"], "end-of-input");
    assert_eq!(v["robots"].as_object().unwrap().len(), 12);
    assert!(v["robots"]["epuck-07"]["lost_events"].as_u64().unwrap() >= 1);
    assert!(v["latency"]["count"].as_u64().unwrap() > 0);
}

#[test]
fn a_missing_video_is_exit_2_and_named() {
    let out = swarmrig(&["replay", "no/such.avi", "--config", "configs/demo.toml", "--dry-run"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("no/such.avi"), "{}", stderr(&out));
}

#[test]
fn a_calibration_for_another_resolution_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(common::path("fixtures/default/camera.toml"))
        .unwrap()
        .replace("image_width = 1280", "image_width = 1920")
        .replace("image_height = 720", "image_height = 1080");
    let cal = common::write(dir.path(), "cal.toml", &text);
    let out = swarmrig(&[
        "replay",
        "fixtures/default",
        "--config",
        "configs/demo.toml",
        "--calibration",
        cal.to_str().unwrap(),
        "--dry-run",
        "--speed",
        "max",
    ]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    let err = stderr(&out);
    assert!(err.contains("1920×1080") && err.contains("1280×720"), "{err}");
    assert!(stdout(&out).is_empty(), "no command sent before the check");
}

#[test]
fn a_corrupt_video_is_an_error_not_a_hang() {
    let dir = tempfile::tempdir().unwrap();
    let bad = common::write(dir.path(), "bad.avi", "this is not a video");
    let out = swarmrig(&[
        "replay",
        bad.to_str().unwrap(),
        "--config",
        "configs/demo.toml",
        "--dry-run",
        "--speed",
        "max",
    ]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("bad.avi"), "{}", stderr(&out));
}

#[test]
fn every_swarm_controller_drives_the_rig_in_replay() {
    for c in ["vgvo", "rvo", "apf", "hierarchical"] {
        let out = demo(&["--controller", c, "--format", "json"]);
        assert!(out.status.success(), "{c}: {}", stderr(&out));
        let text = stdout(&out);
        let v: serde_json::Value = serde_json::from_str(text.lines().last().unwrap()).unwrap();
        assert_eq!(v["controller"], c);
        for (name, r) in v["robots"].as_object().unwrap() {
            assert!(r["commands"].as_u64().unwrap() > 20, "{c}: {name} barely driven: {r}");
        }
        // Commands stay within the e-puck's wheel limit.
        let drives: Vec<_> = common::json_commands(&text)
            .into_iter()
            .filter(|c| c["kind"] == "drive")
            .collect();
        assert!(!drives.is_empty(), "{c}: no drive command");
        for d in drives {
            let (left, right) = (d["left"].as_i64().unwrap(), d["right"].as_i64().unwrap());
            assert!(left.abs() <= 1000 && right.abs() <= 1000, "{d}");
        }
    }
}

#[test]
fn frames_that_fall_behind_real_time_are_dropped_and_counted() {
    // 200× real time: the 12 fps fixture is due every 0.4 ms, faster than it is localised.
    let out = demo_at("200", &["--format", "json"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stdout(&out);
    let summary: serde_json::Value = serde_json::from_str(text.lines().last().unwrap()).unwrap();
    let (frames, dropped) = (
        summary["frames"].as_u64().unwrap(),
        summary["frames_dropped"].as_u64().unwrap(),
    );
    assert!(dropped > 0, "{summary}");
    assert_eq!(
        frames + dropped,
        36,
        "every frame processed or counted as dropped: {summary}"
    );
    // And every robot still ends stopped.
    let commands = common::json_commands(&text);
    for r in 1..=12 {
        let name = format!("epuck-{r:02}");
        let last = commands.iter().rfind(|c| c["robot"] == name.as_str()).unwrap();
        assert_eq!(
            (&last["kind"], &last["reason"]),
            (&"stop".into(), &"end-of-input".into()),
            "{last}"
        );
    }
}
