//! Python controllers on the rendered closed-loop virtual rig, in real time:
//! the same scripts as in `external.rs`'s simulations, now through the
//! virtual camera, localisation and tracking (`swarmrig run --config
//! configs/virtual-rig.toml --controller external`). Real time on two
//! cores: these run on their own (scripts/test).

use crate::external::{assert_all_home, assert_answered, assert_safe, checkerboard, place_robots, rig_config, session};

#[test]
fn go_to_goal_in_python_drives_the_virtual_rig_to_its_goals() {
    let run = tempfile::tempdir().expect("tempdir");
    let lab = "configs/virtual-rig.toml";
    let sum = session(
        &["run", "--config", lab, "--controller", "external"],
        "examples/go_to_goal.py",
        &[lab],
        run.path(),
    );
    assert_all_home(&sum);
    assert_safe(&sum);
    // Real time: a deadline of half a 15 Hz tick, on a loaded machine.
    assert_answered(&sum, 100, 90);
}

#[test]
fn segclu_in_python_runs_on_the_virtual_rig_without_collision() {
    let dir = tempfile::tempdir().expect("tempdir");
    let config = rig_config(dir.path(), |doc| {
        place_robots(doc, checkerboard);
        doc["duration"] = toml_edit::value(20.0);
    });
    let lab = config.to_str().expect("utf-8");
    let sum = session(
        &["run", "--config", lab, "--controller", "external"],
        "examples/segclu.py",
        &[lab],
        dir.path(),
    );
    assert_safe(&sum);
    assert!(sum["rig"]["frames"].as_u64().unwrap() > 200, "{sum}");
    assert_answered(&sum, 100, 90);
}
