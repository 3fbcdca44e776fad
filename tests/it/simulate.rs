//! `swarmrig simulate` through the real binary: JSON shape, determinism,
//! segregation on small cases, and exit code 2 for impossible parameters.

use crate::common;

use common::{stderr, stdout, swarmrig};

fn json(args: &[&str]) -> serde_json::Value {
    let out = swarmrig(args);
    assert!(out.status.success(), "{}", stderr(&out));
    serde_json::from_str(stdout(&out).trim()).expect("one JSON object")
}

#[test]
fn clustering_segregates_and_is_deterministic() {
    let args = [
        "simulate",
        "clustering",
        "--robots",
        "30",
        "--types",
        "3",
        "--steps",
        "3000",
        "--runs",
        "2",
        "--format",
        "json",
    ];
    let a = json(&args);
    let b = json(&args);
    assert_eq!(a, b, "same seed, same result");
    let runs = a["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 2);
    for r in runs {
        for key in [
            "seed",
            "steps",
            "segregated",
            "final_m",
            "collisions",
            "min_separation",
            "completion_step",
            "all_at_goal_step",
        ] {
            assert!(r.get(key).is_some(), "missing {key}");
        }
        assert_eq!(r["segregated"], true, "{r}");
        assert_eq!(r["final_m"], 0.0);
    }
    assert_eq!(a["aggregate"]["fraction_segregated"], 1.0);
}

#[test]
fn clustering_writes_series_csv() {
    let dir = tempfile::tempdir().unwrap();
    let out = swarmrig(&[
        "simulate",
        "clustering",
        "--robots",
        "12",
        "--types",
        "2",
        "--steps",
        "200",
        "--out",
        dir.path().to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let csv = std::fs::read_to_string(dir.path().join("clustering-seed1.csv")).unwrap();
    assert!(csv.starts_with("step,m\n0,"), "{csv}");
    assert_eq!(csv.lines().count(), 1 + 21);
}

/// Eq. 4.16 at every step, per seed, on a small crossroad (2 × 20 robots,
/// 60 samples, 900 steps, seeds 1–8), with the run's invariants checked so
/// that a verdict means something: no void run, M and the margins present.
fn small_crossroad(controller: &str, params: &[&str]) -> Vec<bool> {
    crossroad("40", controller, params)
}

/// As [`small_crossroad`], with `robots` robots.
fn crossroad(robots: &str, controller: &str, params: &[&str]) -> Vec<bool> {
    let mut args = vec![
        "simulate",
        "crossroad",
        "--robots",
        robots,
        "--controller",
        controller,
        "--samples",
        "60",
        "--max-steps",
        "900",
        "--runs",
        "8",
        "--format",
        "json",
    ];
    for p in params {
        args.extend(["--param", p]);
    }
    let v = json(&args);
    v["runs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            assert!(r["invalid"].is_null(), "{r}");
            assert!(
                r["max_m"].as_f64().is_some() && r["min_kumar_margin"].as_f64().is_some(),
                "{r}"
            );
            r["segregated"].as_bool().unwrap()
        })
        .collect()
}

fn held(runs: &[bool]) -> usize {
    runs.iter().filter(|&&h| h).count()
}

/// VGVO and its variants keep the teams apart on (nearly) every seed, and the group
/// obstacles are why: the same update without them, and the baselines that
/// do not aim at segregation, break eq. 4.16 on most seeds.
///
/// Without the obstacles VGVO's flocking alone keeps 20-robot teams apart
/// on some seeds (half of seeds 1–8, two thirds of 1–24, with the stopping
/// band; a third without it), so the ablation is also run at the
/// dissertation's 2 × 100, where it fails on most (2 of 8 held, against 6
/// of 8 with the obstacles at these 60 samples).
#[test]
fn small_crossroad_segregates_with_group_obstacles_only() {
    for variant in ["vgvo", "vgvo-social", "vgvo-fast", "vgvo-steer"] {
        let runs = small_crossroad(variant, &[]);
        assert!(held(&runs) >= 7, "{variant}: {runs:?}");
    }
    let without = small_crossroad("vgvo", &["group_obstacles=false"]);
    assert!(held(&without) <= 5, "vgvo without group obstacles: {without:?}");
    let without = crossroad("200", "vgvo", &["group_obstacles=false"]);
    assert!(
        held(&without) <= 3,
        "vgvo without group obstacles, 2 × 100: {without:?}"
    );
    let rvo = small_crossroad("rvo", &[]);
    assert!(held(&rvo) <= 2, "rvo: {rvo:?}");
    let apf = small_crossroad("apf", &[]);
    assert!(held(&apf) <= 3, "apf: {apf:?}");
}

/// The text report ends with the counts and their 95 % intervals.
#[test]
fn crossroad_text_report_gives_intervals() {
    let out = swarmrig(&[
        "simulate",
        "crossroad",
        "--robots",
        "20",
        "--controller",
        "vgvo-social",
        "--samples",
        "30",
        "--max-steps",
        "60",
        "--runs",
        "2",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stdout(&out);
    for needle in [
        "segregated:",
        "M = 0 at every step:",
        "no contact event:",
        "eq. 4.16 and no contact:",
        "/2 [",
    ] {
        assert!(text.contains(needle), "missing {needle:?}: {text}");
    }
}

#[test]
fn clustering_in_3d_reports_intersecting_hull_pairs() {
    let v = json(&[
        "simulate",
        "clustering",
        "--robots",
        "24",
        "--types",
        "3",
        "--dims",
        "3",
        "--steps",
        "3000",
        "--format",
        "json",
    ]);
    let r = &v["runs"][0];
    assert_eq!(r["segregated"], true, "{r}");
    assert_eq!(r["final_m"], 0.0, "no intersecting hull pairs at the end: {r}");
    let first = &v["aggregate"]["series"]["intersecting_pairs"][0];
    assert_eq!(first[1], 6.0, "uniform start: all 3·2 ordered pairs intersect: {first}");
}

#[test]
fn impossible_parameters_are_exit_2() {
    for (args, needle) in [
        (
            vec!["simulate", "clustering", "--d-aa", "5", "--d-ab", "2"],
            "d_AB must exceed d_AA",
        ),
        (
            vec!["simulate", "clustering", "--robots", "151", "--types", "5"],
            "balanced types",
        ),
        (vec!["simulate", "clustering", "--dt", "-0.01"], "dt must be positive"),
        (
            vec!["simulate", "crossroad", "--samples", "0", "--max-steps", "1"],
            "samples must be at least 1",
        ),
        (
            vec!["simulate", "crossroad", "--robots", "101", "--max-steps", "1"],
            "equal teams",
        ),
    ] {
        let out = swarmrig(&args);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {}", stderr(&out));
        assert!(stderr(&out).contains(needle), "{args:?}: {}", stderr(&out));
    }
}
