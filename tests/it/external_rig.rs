//! Python controllers on the rendered closed-loop virtual rig, in real time:
//! the same scripts as in `external.rs`'s simulations, now through the
//! virtual camera, localisation and tracking (`swarmrig run --config
//! configs/virtual-rig.toml --controller external`). Real time on two
//! cores: these run on their own (scripts/test).

use crate::common;
use crate::external::{checkerboard, controller, finish, place_robots, rig_config, server, summary};

#[test]
fn go_to_goal_in_python_drives_the_virtual_rig_to_its_goals() {
    let run = tempfile::tempdir().expect("tempdir");
    let srv = server(
        &[
            "run",
            "--config",
            "configs/virtual-rig.toml",
            "--controller",
            "external",
            "--no-view",
            "--format",
            "json",
        ],
        run.path(),
    );
    let ctl = controller("examples/go_to_goal.py", &["configs/virtual-rig.toml"], run.path());
    let (s, c) = finish(srv, ctl);
    assert!(s.status.success(), "{}", common::stderr(&s));
    assert!(c.status.success(), "{}", common::stderr(&c));
    let sum = summary(&s);
    let rig = &sum["rig"];
    assert_eq!(rig["reached_goal"], 12, "{rig}");
    assert_eq!(rig["at_goal_at_end"], 12, "{rig}");
    assert_eq!(
        (rig["collisions"].as_u64(), rig["boundary_violations"].as_u64()),
        (Some(0), Some(0)),
        "{rig}"
    );
    let ext = &sum["external"];
    let (asked, answered) = (ext["asked"].as_u64().unwrap(), ext["answered"].as_u64().unwrap());
    assert!(asked > 100 && answered * 100 >= asked * 90, "{ext}");
}

#[test]
fn segclu_in_python_runs_on_the_virtual_rig_without_collision() {
    let dir = tempfile::tempdir().expect("tempdir");
    let config = rig_config(dir.path(), |doc| {
        place_robots(doc, checkerboard);
        doc["duration"] = toml_edit::value(20.0);
    });
    let config = config.to_str().expect("utf-8");
    let srv = server(
        &[
            "run",
            "--config",
            config,
            "--controller",
            "external",
            "--no-view",
            "--format",
            "json",
        ],
        dir.path(),
    );
    let ctl = controller("examples/segclu.py", &[config], dir.path());
    let (s, c) = finish(srv, ctl);
    assert!(s.status.success(), "{}", common::stderr(&s));
    assert!(c.status.success(), "{}", common::stderr(&c));
    let sum = summary(&s);
    let rig = &sum["rig"];
    assert_eq!(
        (rig["collisions"].as_u64(), rig["boundary_violations"].as_u64()),
        (Some(0), Some(0)),
        "{rig}"
    );
    assert!(rig["frames"].as_u64().unwrap() > 200, "{rig}");
    let ext = &sum["external"];
    let (asked, answered) = (ext["asked"].as_u64().unwrap(), ext["answered"].as_u64().unwrap());
    assert!(asked > 100 && answered * 100 >= asked * 90, "{ext}");
}
