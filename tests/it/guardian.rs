//! No robot left moving, whatever ends the server: the real binary replays
//! the demo with two robots on serial links to simulated e-pucks on
//! pseudo-terminals (answering as the published firmware does, `pty_robot`),
//! one speaking ASCII and one binary, and the server is then SIGKILLed, or
//! panics (the `SWARMRIG_FAULT` hook), or is interrupted while a link is
//! reconnecting. Each time both robots are sent stop within a second; the
//! first two by the guardian process (`link::guardian`), the last by the
//! session's parallel final stops.

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use crate::pty_robot::{demo_config_on, ends_stopped, stop_and_battery, SimRobot};
use swarmrig::link::Protocol;

const PROTOCOLS: [Protocol; 2] = [Protocol::Epuck1Ascii, Protocol::Epuck1Binary];

fn replay(cfg: &std::path::Path, fault: Option<&str>) -> Child {
    let root = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_swarmrig"));
    cmd.args(["replay", "fixtures/default", "--config"])
        .arg(cfg)
        .args(["--speed", "1", "--no-view", "--format", "json"])
        .current_dir(&root)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    if let Some(f) = fault {
        cmd.env("SWARMRIG_FAULT", f);
    }
    cmd.spawn().unwrap()
}

/// Wait until every robot has been driven for a while.
fn wait_driven(robots: &[SimRobot], child: &mut Child) {
    let t0 = Instant::now();
    while robots.iter().any(|r| r.arrivals().len() < 20) {
        assert!(child.try_wait().unwrap().is_none(), "the session ended early");
        assert!(t0.elapsed() < Duration::from_secs(20), "robots not driven");
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn robots(dir: &std::path::Path) -> (Vec<SimRobot>, std::path::PathBuf) {
    let ttys: Vec<_> = (0..2).map(|i| dir.join(format!("rfcomm{i}"))).collect();
    let robots: Vec<_> = ttys.iter().zip(PROTOCOLS).map(|(t, p)| SimRobot::start(t, p)).collect();
    let pairs: Vec<_> = ttys.iter().map(|t| t.as_path()).zip(PROTOCOLS).collect();
    let cfg = demo_config_on(dir, &pairs);
    (robots, cfg)
}

#[test]
fn a_sigkilled_server_leaves_no_robot_moving() {
    let dir = tempfile::tempdir().unwrap();
    let (robots, cfg) = robots(dir.path());
    let mut child = replay(&cfg, None);
    wait_driven(&robots, &mut child);
    let before: Vec<usize> = robots.iter().map(|r| r.received().len()).collect();
    let killed = Instant::now();
    child.kill().unwrap(); // SIGKILL: no handler runs, no byte is flushed by the server.
    child.wait().unwrap();
    std::thread::sleep(Duration::from_millis(1000));
    for ((r, p), n) in robots.iter().zip(PROTOCOLS).zip(before) {
        let got = r.received();
        assert!(
            ends_stopped(&got, p),
            "{p:?}: not stopped after the kill: {:02x?}",
            &got[n.saturating_sub(8)..]
        );
        let last = *r.arrivals().last().unwrap();
        assert!(
            last > killed && last - killed <= Duration::from_secs(1),
            "{p:?}: stop {:?} after the kill",
            last.checked_duration_since(killed)
        );
    }
    for r in robots {
        r.hang_up();
    }
}

#[test]
fn a_panic_stops_every_robot_before_the_process_ends() {
    let dir = tempfile::tempdir().unwrap();
    let (robots, cfg) = robots(dir.path());
    let child = replay(&cfg, Some("panic-at-tick:15"));
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    assert!(
        stderr.contains("injected fault") && stderr.contains("the guardian stops every robot"),
        "{stderr}"
    );
    assert!(
        stderr.contains("guardian: server gone; stop sent to 2 of 2 robots"),
        "{stderr}"
    );
    for (r, p) in robots.iter().zip(PROTOCOLS) {
        let got = r.received();
        let (stop, _) = stop_and_battery(p);
        let drive_before = got.len() > 2 * stop.len() && !ends_stopped(&got[..got.len() - stop.len()], p);
        assert!(got.len() > 20 && drive_before, "{p:?}: driven before the panic");
        assert!(
            ends_stopped(&got, p),
            "{p:?}: not stopped after the panic: {:02x?}",
            &got[got.len().saturating_sub(16)..]
        );
    }
    for r in robots {
        r.hang_up();
    }
}

#[test]
fn an_interrupt_while_a_link_reconnects_still_stops_that_robot() {
    let dir = tempfile::tempdir().unwrap();
    let (mut robots, cfg) = robots(dir.path());
    let mut child = replay(&cfg, None);
    wait_driven(&robots, &mut child);
    // The binary robot drops off the air: its link goes into its reconnect loop.
    let gone = robots.pop().unwrap();
    gone.hang_up();
    std::thread::sleep(Duration::from_millis(500));
    // SIGINT: the session ends; the robot comes back a moment later.
    // SAFETY: a signal to our own child process.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGINT) }, 0);
    std::thread::sleep(Duration::from_millis(50));
    let back = SimRobot::start(&dir.path().join("rfcomm1"), Protocol::Epuck1Binary);
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(ends_stopped(&robots[0].received(), Protocol::Epuck1Ascii));
    let got = back.received();
    assert!(
        ends_stopped(&got, Protocol::Epuck1Binary),
        "the reconnected robot: {got:02x?}\n{stderr}"
    );
    // The summary says whose stop was acknowledged.
    let stdout = String::from_utf8_lossy(&out.stdout);
    let summary: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
    for robot in ["epuck-01", "epuck-02"] {
        assert_eq!(
            summary["robots"][robot]["final_stop"], "acknowledged",
            "{robot}: {}",
            summary["robots"][robot]
        );
    }
    robots.pop().unwrap().hang_up();
    back.hang_up();
}

#[test]
fn swarmrig_stop_sends_stop_to_every_robot_and_names_the_unreachable_one() {
    let dir = tempfile::tempdir().unwrap();
    let (robots, cfg) = robots(dir.path());
    let root = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let stop = |cfg: &std::path::Path| {
        Command::new(env!("CARGO_BIN_EXE_swarmrig"))
            .args(["stop", "--format", "json", "--config"])
            .arg(cfg)
            .current_dir(&root)
            .env("RUST_LOG", "error")
            .output()
            .unwrap()
    };
    let out = stop(&cfg);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let rows = report.as_array().unwrap();
    assert_eq!(rows.len(), 12, "{report}");
    for (row, (r, p)) in rows.iter().zip(robots.iter().zip(PROTOCOLS)) {
        assert_eq!(row["stop"], "acknowledged", "{row}");
        assert!(ends_stopped(&r.received(), p), "{p:?}");
    }
    assert!(rows[2..].iter().all(|r| r["stop"] == "not a hardware link"), "{report}");
    // One robot switched off: the others are still stopped, the report names it, exit 1.
    let mut robots = robots;
    robots.pop().unwrap().hang_up();
    let out = stop(&cfg);
    assert_eq!(out.status.code(), Some(1), "{}", String::from_utf8_lossy(&out.stderr));
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(report[0]["stop"], "acknowledged", "{report}");
    assert_ne!(report[1]["stop"], "acknowledged", "{report}");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("epuck-02") && stderr.contains("TV remote"), "{stderr}");
    robots.pop().unwrap().hang_up();
}
