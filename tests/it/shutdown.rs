//! Every exit path stops every robot: SIGINT, SIGTERM, a second signal
//! (which skips the waiting but not the stop), end of input, and the camera
//! disappearing mid-run (which also exits non-zero). The real binary replays
//! at real-time pacing in dry-run mode; its stdout is the robots' record.

use crate::common;

use std::collections::BTreeMap;
use std::io::Read;
use std::process::Stdio;
use std::time::Duration;

/// Start a real-time dry-run replay of `source`.
fn start(source: &str, extra: &[&str]) -> std::process::Child {
    start_at(source, "1", extra)
}

/// Start a dry-run replay of `source` at `speed`.
fn start_at(source: &str, speed: &str, extra: &[&str]) -> std::process::Child {
    common::demo_replay(source, speed)
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start swarmrig")
}

/// Wait for the first dry-run line, so the session is running.
fn wait_running(child: &mut std::process::Child) -> Vec<u8> {
    let out = child.stdout.as_mut().unwrap();
    let mut seen = Vec::new();
    let mut buf = [0u8; 4096];
    while !String::from_utf8_lossy(&seen).contains("robot=") {
        let n = out.read(&mut buf).unwrap();
        assert!(n > 0, "session ended before running");
        seen.extend_from_slice(&buf[..n]);
    }
    seen
}

fn signal(child: &std::process::Child, sig: i32) {
    // SAFETY: kill(2) on our own child's pid.
    assert_eq!(unsafe { libc::kill(child.id() as i32, sig) }, 0);
}

/// Finish, returning exit code, all stdout and stderr.
fn finish(mut child: std::process::Child, mut seen: Vec<u8>) -> (Option<i32>, String, String) {
    child.stdout.take().unwrap().read_to_end(&mut seen).unwrap();
    let mut err = String::new();
    child.stderr.take().unwrap().read_to_string(&mut err).unwrap();
    let status = child.wait().unwrap();
    (status.code(), String::from_utf8(seen).unwrap(), err)
}

/// Each robot's last dry-run line must be a stop with `reason`.
fn assert_all_stopped(stdout: &str, reason: &str) {
    let mut last: BTreeMap<String, String> = BTreeMap::new();
    for line in stdout.lines().filter(|l| l.contains("robot=")) {
        let robot = line.split_whitespace().find_map(|f| f.strip_prefix("robot=")).unwrap();
        last.insert(robot.to_string(), line.to_string());
    }
    assert_eq!(last.len(), 12, "all twelve robots commanded: {last:?}");
    for (robot, line) in last {
        assert!(
            line.contains(" stop ") && line.contains(&format!("reason={reason}")),
            "{robot}: {line}"
        );
    }
}

#[test]
fn sigint_stops_every_robot_and_exits_0() {
    let mut child = start("fixtures/default", &[]);
    let seen = wait_running(&mut child);
    signal(&child, libc::SIGINT);
    let (code, out, err) = finish(child, seen);
    assert_eq!(code, Some(0), "{err}");
    assert_all_stopped(&out, "shutdown");
}

#[test]
fn sigterm_stops_every_robot_and_exits_0() {
    let mut child = start("fixtures/default", &[]);
    let seen = wait_running(&mut child);
    signal(&child, libc::SIGTERM);
    let (code, out, err) = finish(child, seen);
    assert_eq!(code, Some(0), "{err}");
    assert_all_stopped(&out, "shutdown");
}

#[test]
fn a_second_signal_skips_waiting_but_still_stops_every_robot() {
    let mut child = start("fixtures/default", &[]);
    let seen = wait_running(&mut child);
    signal(&child, libc::SIGINT);
    std::thread::sleep(Duration::from_millis(5));
    signal(&child, libc::SIGINT);
    let (code, out, err) = finish(child, seen);
    assert!(code.is_some(), "exited, not killed: {err}");
    assert_all_stopped(&out, "shutdown");
}

#[test]
fn end_of_input_stops_every_robot() {
    let child = start_at("fixtures/default", "max", &[]);
    let (code, out, err) = finish(child, Vec::new());
    assert_eq!(code, Some(0), "{err}");
    assert_all_stopped(&out, "end-of-input");
}

#[test]
fn the_camera_disappearing_stops_everyone_and_exits_non_zero() {
    // An image folder that is removed while the session reads it.
    let dir = tempfile::tempdir().unwrap();
    let frames = dir.path().join("frames");
    std::fs::create_dir(&frames).unwrap();
    let mut src = swarmrig::frames::FrameSource::open_video(&common::path("fixtures/default/video.avi")).unwrap();
    while let Some(f) = src.next_frame().unwrap() {
        let p = frames.join(format!("{:04}.png", f.index));
        opencv::imgcodecs::imwrite_def(p.to_str().unwrap(), &f.image).unwrap();
    }
    let mut child = start(
        frames.to_str().unwrap(),
        &["--calibration", "fixtures/default/camera.toml"],
    );
    let seen = wait_running(&mut child);
    std::fs::remove_dir_all(&frames).unwrap();
    let (code, out, err) = finish(child, seen);
    assert!(matches!(code, Some(c) if c != 0), "exit {code:?}: {err}");
    assert!(err.contains("disappeared"), "{err}");
    assert_all_stopped(&out, "fatal");
}

#[test]
fn an_e_stop_typed_in_the_terminal_holds_every_robot_until_released() {
    use std::io::Write;
    let mut child = common::demo_replay("fixtures/default", "1")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let seen = wait_running(&mut child);
    let mut stdin = child.stdin.take().unwrap();
    stdin.write_all(b"e\n").unwrap();
    stdin.flush().unwrap();
    std::thread::sleep(Duration::from_millis(700));
    stdin.write_all(b"r\n").unwrap();
    stdin.flush().unwrap();
    let (code, out, err) = finish(child, seen);
    assert_eq!(code, Some(0), "{err}");
    let lines: Vec<&str> = out.lines().filter(|l| l.contains("robot=")).collect();
    let first_estop = lines
        .iter()
        .position(|l| l.contains("reason=e-stop"))
        .expect("e-stop lines");
    // Every robot is stopped at once…
    let stopped: std::collections::BTreeSet<&str> = lines[first_estop..first_estop + 12]
        .iter()
        .filter(|l| l.contains("reason=e-stop"))
        .filter_map(|l| l.split_whitespace().find_map(|f| f.strip_prefix("robot=")))
        .collect();
    assert_eq!(stopped.len(), 12, "{:?}", &lines[first_estop..first_estop + 12]);
    // …held (only e-stop commands) until the release, then driven again.
    let last_estop = lines.iter().rposition(|l| l.contains("reason=e-stop")).unwrap();
    assert!(
        lines[first_estop..=last_estop]
            .iter()
            .all(|l| l.contains("reason=e-stop")),
        "held"
    );
    assert!(last_estop > first_estop + 12, "held over several ticks");
    assert!(
        lines[last_estop..].iter().any(|l| l.contains(" v=")),
        "driven after the release"
    );
    drop(stdin);
}
