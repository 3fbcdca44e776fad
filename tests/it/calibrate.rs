//! `swarmrig calibrate floor` on the default fixture: it recovers a pose
//! whose localisation meets the accuracy targets, and refuses bad references.

use crate::common;

use common::{stderr, stdout, swarmrig, write};

/// `calibrate floor` with the fixture's true intrinsics.
fn floor(reference: &str, out: &std::path::Path) -> std::process::Output {
    common::calibrate_floor(reference, Some(&common::path("fixtures/default/camera.toml")), out)
}

#[test]
fn floor_calibration_reports_residuals_and_writes_a_usable_file() {
    let dir = tempfile::tempdir().unwrap();
    let out_path = dir.path().join("floor.toml");
    let out = floor("fixtures/default/reference.toml", &out_path);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stdout(&out);
    for id in [20, 21, 22, 23] {
        assert!(text.contains(&format!("marker   {id}: residual")), "{text}");
    }
    assert!(text.contains("RMS"), "{text}");
    // The same as JSON.
    let json_path = dir.path().join("floor-json.toml");
    let out = swarmrig(&[
        "calibrate",
        "floor",
        "--video",
        "fixtures/default/video.avi",
        "--reference",
        "fixtures/default/reference.toml",
        "--intrinsics",
        "fixtures/default/camera.toml",
        "--out",
        json_path.to_str().unwrap(),
        "--format",
        "json",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let r: serde_json::Value = serde_json::from_str(stdout(&out).trim()).expect("one JSON object");
    let ids: Vec<u64> = r["markers"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m["id"].as_u64().unwrap())
        .collect();
    assert_eq!(ids, [20, 21, 22, 23], "{r}");
    assert!(
        r["rms_mm"].as_f64().unwrap() < 5.0 && r["homography_only"] == false,
        "{r}"
    );
    let cal = swarmrig::camera::Calibration::load(&out_path).unwrap();
    assert!(cal.pose.is_some() && cal.homography.is_some());
    assert_eq!(cal.references.len(), 4);
    // The replay pipeline runs with it.
    let out = swarmrig(&[
        "replay",
        "fixtures/default",
        "--config",
        "configs/demo.toml",
        "--calibration",
        out_path.to_str().unwrap(),
        "--dry-run",
        "--speed",
        "max",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
}

#[test]
fn too_few_or_misplaced_references_are_refused_with_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let refs = std::fs::read_to_string(common::path("fixtures/default/reference.toml")).unwrap();
    // Only three of the markers exist in the footage.
    let three = write(dir.path(), "three.toml", &refs.replace("id = 23", "id = 99"));
    let out = floor(three.to_str().unwrap(), &dir.path().join("a.toml"));
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("only 3 of the reference markers"),
        "{}",
        stderr(&out)
    );
    // One marker surveyed 6 cm off: the fit is refused by its RMS.
    let off = write(dir.path(), "off.toml", &refs.replacen("x = 2.08", "x = 2.14", 1));
    let out = floor(off.to_str().unwrap(), &dir.path().join("b.toml"));
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("RMS residual"), "{}", stderr(&out));
    assert!(!dir.path().join("b.toml").exists(), "nothing written on refusal");
}
