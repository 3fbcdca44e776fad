//! `swarmrig run` checks before moving any robot that every configured robot
//! is visible and every link connected; it holds them stopped until the
//! checks pass, refuses with exit 2 and a report when they do not, and
//! starts anyway with `--force`. The camera is the bundled fixture's video.

use crate::common;

use common::{stderr, stdout};

/// The demo lab plus a thirteenth robot whose tag is nowhere in the footage.
fn lab_with_a_missing_robot(dir: &std::path::Path) -> std::path::PathBuf {
    let root = common::root();
    let demo = std::fs::read_to_string(root.join("configs/demo.toml")).unwrap();
    let text = demo.replace(
        "../fixtures/default",
        &root.join("fixtures/default").display().to_string(),
    )
        + "\n[[robots]]\nname = \"epuck-13\"\ntag = 30\nteam = \"A\"\nmarker_height = 0.05\nmodel = \"epuck1\"\n";
    common::write(dir, "lab.toml", &text)
}

#[test]
fn checks_pass_when_every_robot_is_visible() {
    let out = common::swarmrig(&["run", "--config", "configs/demo.toml", "--dry-run"]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(stderr(&out).contains("start-up checks passed"), "{}", stderr(&out));
    assert!(stdout(&out).lines().any(|l| l.contains(" v=")), "robots driven");
}

#[test]
fn a_missing_robot_holds_everyone_and_is_refused_with_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let lab = lab_with_a_missing_robot(dir.path());
    let out = common::swarmrig(&["run", "--config", lab.to_str().unwrap(), "--dry-run"]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    let err = stderr(&out);
    assert!(
        err.contains("start-up checks failed") && err.contains("epuck-13"),
        "{err}"
    );
    let text = stdout(&out);
    assert!(!text.lines().any(|l| l.contains(" v=")), "no robot moved: {text}");
    assert!(
        text.lines()
            .filter(|l| l.contains("robot="))
            .all(|l| l.contains("reason=start-up")),
        "{text}"
    );
}

#[test]
fn force_starts_anyway_and_keeps_the_missing_robot_stopped() {
    let dir = tempfile::tempdir().unwrap();
    let lab = lab_with_a_missing_robot(dir.path());
    let out = common::swarmrig(&["run", "--config", lab.to_str().unwrap(), "--dry-run", "--force"]);
    let err = stderr(&out);
    assert!(err.contains("epuck-13"), "{err}");
    let text = stdout(&out);
    assert!(
        !text.lines().any(|l| l.contains("robot=epuck-13") && l.contains(" v=")),
        "{text}"
    );
    assert!(out.status.success(), "{err}");
    assert!(text.lines().any(|l| l.contains(" v=")), "the others drive: {err}");
}
