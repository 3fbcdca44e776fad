//! The closed-loop virtual rig end to end: `swarmrig run --config
//! configs/virtual-rig.toml`, the real binary. Twelve simulated e-pucks
//! behind `sim` links are filmed by the virtual camera (rendered live from
//! their true poses), localised, tracked and driven by VGVO through the
//! same path as a lab session; the two teams of six swap sides. The
//! verdict is taken from the simulator's ground truth (written with
//! `--truth`) and checked here independently of the rig's own judge.

use std::collections::BTreeMap;

use swarmrig::camera::Calibration;
use swarmrig::fixture::Scenario;

use crate::common;

/// Ground truth: per frame time, every robot's (name, x, y).
pub(crate) fn read_truth(path: &std::path::Path) -> BTreeMap<u64, Vec<(String, f64, f64)>> {
    let mut frames: BTreeMap<u64, Vec<(String, f64, f64)>> = BTreeMap::new();
    let mut r = csv::Reader::from_path(path).expect("truth csv");
    for row in r.records() {
        let row = row.expect("row");
        let t: f64 = row[0].parse().expect("t");
        let x: f64 = row[2].parse().expect("x");
        let y: f64 = row[3].parse().expect("y");
        frames
            .entry((t * 1e4).round() as u64)
            .or_default()
            .push((row[1].to_string(), x, y));
    }
    frames
}

/// d_avg within team A, within B, and between them (eq. 4.16's terms).
pub(crate) fn d_avg(robots: &[(String, f64, f64)]) -> (f64, f64, f64) {
    let team = |name: &str| name["epuck-".len()..].parse::<u32>().expect("number") <= 6;
    let (mut s, mut n) = ([0.0; 3], [0u32; 3]);
    for (i, a) in robots.iter().enumerate() {
        for b in &robots[i + 1..] {
            let d = ((a.1 - b.1).powi(2) + (a.2 - b.2).powi(2)).sqrt();
            let k = match (team(&a.0), team(&b.0)) {
                (true, true) => 0,
                (false, false) => 1,
                _ => 2,
            };
            s[k] += d;
            n[k] += 1;
        }
    }
    (s[0] / n[0] as f64, s[1] / n[1] as f64, s[2] / n[2] as f64)
}

#[test]
fn two_teams_of_six_swap_sides_under_vgvo_on_the_rendered_closed_loop() {
    let dir = tempfile::tempdir().expect("tempdir");
    let truth_path = dir.path().join("truth.csv");
    let out = common::swarmrig(&[
        "run",
        "--config",
        "configs/virtual-rig.toml",
        "--format",
        "json",
        "--truth",
        truth_path.to_str().expect("utf-8"),
    ]);
    let err = common::stderr(&out);
    assert!(out.status.success(), "{err}");
    let summary: serde_json::Value = serde_json::from_str(&common::stdout(&out)).expect("json summary");
    assert_eq!(summary["controller"], "vgvo-social");
    assert_eq!(summary["ended_by"], "end-of-input", "{summary}");
    // The whole path ran: frames were localised for every robot, commands sent.
    let frames = summary["frames"].as_u64().expect("frames");
    let dropped = summary["frames_dropped"].as_u64().expect("dropped");
    assert!(frames > 300, "{summary}");
    assert!(dropped * 5 < frames, "the renderer kept up in real time: {summary}");
    // Frames drive ticks (the latency samples are the frame-driven ticks).
    // How many of them keep up with the camera is a speed figure for the
    // latency bench, not an assertion here: on a slower 2-core machine it fell
    // from 414 of 483 to 62 of 402 with the same code.
    let samples = summary["latency"]["count"].as_u64().expect("latency samples");
    assert!(samples > 0, "no frame drove a tick: {summary}");
    for (name, r) in summary["robots"].as_object().expect("robots") {
        let seen = r["frames_seen"].as_u64().expect("seen");
        assert!(
            seen * 100 >= frames * 98,
            "{name} localised in {seen} of {frames} frames"
        );
        assert!(r["commands"].as_u64().expect("commands") > 100, "{name}: {r}");
    }
    let rig = &summary["rig"];
    let context = format!(
        "{rig}; frames {frames}, dropped {dropped}, safety stops {}, latency {}",
        summary["safety_stops"], summary["latency"]
    );
    assert_eq!(rig["reached_goal"], 12, "{context}");
    assert_eq!(rig["eq_4_16_held"], true, "{context}");
    assert_eq!(rig["collisions"], 0, "{context}");
    assert_eq!(rig["boundary_violations"], 0, "{context}");

    // The same verdict, from the ground-truth file.
    let truth = read_truth(&truth_path);
    assert_eq!(truth.len() as u64, rig["frames"].as_u64().expect("frames"));
    let settings =
        swarmrig::config::load(&common::path("configs/virtual-rig.toml"), &Default::default()).expect("config");
    let goal = |name: &str| {
        let i = settings.robots.iter().position(|r| r.name == name).expect("robot");
        let t = settings.team_of(i);
        (t.goal, t.goal_radius)
    };
    let (w, h) = (settings.arena.width, settings.arena.height);
    let body = 0.035;
    let mut reached: BTreeMap<String, bool> = BTreeMap::new();
    let mut min_sep = f64::INFINITY;
    for robots in truth.values() {
        assert_eq!(robots.len(), 12);
        let (aa, bb, ab) = d_avg(robots);
        assert!(
            ab > aa.max(bb),
            "eq. 4.16 broken: d_AA {aa:.3}, d_BB {bb:.3}, d_AB {ab:.3}"
        );
        for (i, a) in robots.iter().enumerate() {
            assert!(
                a.1 >= body && a.2 >= body && a.1 <= w - body && a.2 <= h - body,
                "{} left the arena at ({:.3}, {:.3})",
                a.0,
                a.1,
                a.2
            );
            let (g, r) = goal(&a.0);
            let inside = ((a.1 - g[0]).powi(2) + (a.2 - g[1]).powi(2)).sqrt() <= r;
            *reached.entry(a.0.clone()).or_default() |= inside;
            for b in &robots[i + 1..] {
                min_sep = min_sep.min(((a.1 - b.1).powi(2) + (a.2 - b.2).powi(2)).sqrt());
            }
        }
    }
    assert!(min_sep > 2.0 * body, "bodies touched: {min_sep:.4} m");
    let missing: Vec<_> = reached.iter().filter(|(_, &r)| !r).map(|(n, _)| n.clone()).collect();
    assert!(missing.is_empty(), "never reached the goal region: {missing:?}");
    eprintln!("{context}");
}

#[test]
fn the_bundled_calibration_is_the_virtual_cameras_own() {
    let scenario = Scenario::load(&common::path("fixtures/scenarios/virtual-rig.toml")).expect("scenario");
    let truth = scenario.camera.calibration(&scenario.references);
    let bundled = Calibration::load(&common::path("calibration/virtual-rig.toml")).expect("calibration");
    assert_eq!(
        (bundled.image_width, bundled.image_height),
        (truth.image_width, truth.image_height)
    );
    assert_eq!(bundled.intrinsics, truth.intrinsics);
    let (b, t) = (bundled.pose.expect("pose"), truth.pose.expect("pose"));
    for k in 0..3 {
        assert!((b.rvec[k] - t.rvec[k]).abs() < 1e-9 && (b.tvec[k] - t.tvec[k]).abs() < 1e-9);
    }
}

#[test]
fn a_virtual_camera_with_hardware_links_is_refused_naming_the_robot() {
    let dir = tempfile::tempdir().expect("tempdir");
    let text = std::fs::read_to_string(common::path("configs/virtual-rig.toml"))
        .expect("config")
        .replace("force = \"sim\"", "")
        .replacen(
            "model = \"epuck1\"",
            "model = \"epuck1\"\n[robots.link]\nkind = \"serial\"\npath = \"/dev/null\"",
            1,
        )
        .replace("../", &format!("{}/", common::root().display()));
    let cfg = common::write(dir.path(), "rig.toml", &text);
    let out = common::swarmrig(&["run", "--config", cfg.to_str().expect("utf-8")]);
    let err = common::stderr(&out);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("epuck-01") && err.contains("links.force = \"sim\""),
        "{err}"
    );
}
