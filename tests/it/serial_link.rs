//! The `serial` link and its manager against a simulated e-puck firmware on
//! the other end of a pseudo-terminal: exact bytes, acknowledgements,
//! battery, reconnects, no stale commands after a stall, garbled replies,
//! and stop on shutdown.

use crate::common;

use std::io::{Read, Write};
use std::os::fd::{FromRawFd, OwnedFd};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use common::{drive, stop};
use swarmrig::link::manager::{LinkStatus, ManagedLink, Timing};
use swarmrig::link::protocol::{codec, firmware::Firmware};
use swarmrig::link::serial::SerialConnector;
use swarmrig::link::{Link, Protocol, StopReason};

/// How the simulated robot behaves.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Mode {
    Normal,
    /// Reads but never answers.
    Stall,
    /// Answers with garbage.
    Garble,
}

/// A simulated e-puck on the master side of a pty whose slave is reached
/// through a symlink (so a "dropped" robot can come back at the same path).
struct SimRobot {
    mode: Arc<Mutex<Mode>>,
    received: Arc<Mutex<Vec<u8>>>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

fn openpty() -> (std::fs::File, PathBuf) {
    let (mut master, mut slave) = (0, 0);
    // SAFETY: openpty fills two fds; we own them from here on.
    let rc = unsafe {
        libc::openpty(
            &mut master,
            &mut slave,
            std::ptr::null_mut(),
            std::ptr::null(),
            std::ptr::null(),
        )
    };
    assert_eq!(rc, 0, "openpty");
    let path = std::fs::read_link(format!("/proc/self/fd/{slave}")).unwrap();
    // SAFETY: fds from openpty, owned once.
    let (master, slave) = unsafe { (std::fs::File::from_raw_fd(master), OwnedFd::from_raw_fd(slave)) };
    // Raw mode on the slave, so the line discipline passes bytes through.
    // SAFETY: termios calls on a valid fd.
    unsafe {
        use std::os::fd::AsRawFd;
        let mut t: libc::termios = std::mem::zeroed();
        libc::tcgetattr(slave.as_raw_fd(), &mut t);
        libc::cfmakeraw(&mut t);
        libc::tcsetattr(slave.as_raw_fd(), libc::TCSANOW, &t);
        let flags = libc::fcntl(master.as_raw_fd(), libc::F_GETFL);
        libc::fcntl(master.as_raw_fd(), libc::F_SETFL, flags | libc::O_NONBLOCK);
    }
    // Keep the slave open until the link opens it, so the master never sees EIO first.
    std::mem::forget(slave);
    (master, path)
}

impl SimRobot {
    fn start(link_path: &Path, protocol: Protocol) -> Self {
        let (mut master, slave) = openpty();
        let _ = std::fs::remove_file(link_path);
        std::os::unix::fs::symlink(&slave, link_path).unwrap();
        let mode = Arc::new(Mutex::new(Mode::Normal));
        let received = Arc::new(Mutex::new(Vec::new()));
        let stop = Arc::new(AtomicBool::new(false));
        let (m, r, s) = (mode.clone(), received.clone(), stop.clone());
        let thread = std::thread::spawn(move || {
            let mut fw = Firmware::new(protocol);
            let mut buf = [0u8; 256];
            while !s.load(Ordering::Relaxed) {
                match master.read(&mut buf) {
                    Ok(n) if n > 0 => {
                        r.lock().unwrap().extend_from_slice(&buf[..n]);
                        let answer = fw.feed(&buf[..n]);
                        let reply = match *m.lock().unwrap() {
                            Mode::Normal => answer,
                            Mode::Stall => Vec::new(),
                            Mode::Garble => b"#?!\x07garbled\r\n".to_vec(),
                        };
                        let _ = master.write_all(&reply);
                    }
                    _ => std::thread::sleep(Duration::from_millis(1)),
                }
            }
            // Dropping the master hangs the line up.
        });
        Self {
            mode,
            received,
            stop,
            thread: Some(thread),
        }
    }

    fn set(&self, mode: Mode) {
        *self.mode.lock().unwrap() = mode;
    }

    fn received(&self) -> Vec<u8> {
        self.received.lock().unwrap().clone()
    }

    fn take(&self) -> Vec<u8> {
        std::mem::take(&mut *self.received.lock().unwrap())
    }

    /// Hang up: the link sees the line drop.
    fn hang_up(mut self) {
        self.stop.store(true, Ordering::Relaxed);
        self.thread.take().unwrap().join().unwrap();
    }
}

fn timing() -> Timing {
    Timing {
        // Generous against a loaded CI machine; the stall tests wait them out.
        connect: Duration::from_secs(1),
        write: Duration::from_secs(1),
        read: Duration::from_secs(1),
        staleness: Duration::from_millis(100),
        backoff_min: Duration::from_millis(50),
        backoff_max: Duration::from_millis(200),
        battery_every: Duration::from_secs(3600),
    }
}

fn link(path: &Path, protocol: Protocol) -> ManagedLink {
    let connector = Arc::new(SerialConnector {
        path: path.to_path_buf(),
        baud: 115_200,
    });
    ManagedLink::spawn("epuck-01", connector, codec(protocol), timing())
}

async fn wait(link: &mut ManagedLink, what: &str, pred: impl Fn(&LinkStatus) -> bool) {
    let ok = link.wait_status(Duration::from_secs(5), pred).await;
    assert!(ok, "timed out waiting for {what}: {:?}", *link.status().borrow());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ascii_commands_are_written_exactly_and_acknowledged() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("rfcomm0");
    let robot = SimRobot::start(&path, Protocol::Epuck1Ascii);
    let mut l = link(&path, Protocol::Epuck1Ascii);
    wait(&mut l, "connect", |s| s.connected).await;
    l.send(drive(465, -463)).await.unwrap();
    wait(&mut l, "ack and battery", |s| s.acked == 1 && s.battery.is_some()).await;
    // The first command, then the battery query that follows it.
    assert_eq!(robot.received(), b"D,465,-463\rb\r");
    let s = l.status().borrow().clone();
    assert_eq!(s.battery, Some(3812));
    assert!(s.rtt.is_some() && s.malformed == 0 && s.timeouts == 0, "{s:?}");
    // Stop on shutdown, flushed.
    l.send(stop(StopReason::Shutdown)).await.unwrap();
    l.flush().await.unwrap();
    wait(&mut l, "stop ack", |s| s.acked == 2).await;
    assert!(robot.received().ends_with(b"S\r"));
    l.close().await;
    robot.hang_up();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn binary_protocol_bytes_and_speed_echo() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("rfcomm1");
    let robot = SimRobot::start(&path, Protocol::Epuck1Binary);
    let mut l = link(&path, Protocol::Epuck1Binary);
    wait(&mut l, "connect", |s| s.connected).await;
    l.send(drive(465, -463)).await.unwrap();
    wait(&mut l, "ack", |s| s.acked == 1).await;
    let got = robot.take();
    assert_eq!(&got[..7], [0xBC, 0xD1, 0x01, 0x31, 0xFE, 0xBB, 0x00]);
    l.close().await;
    robot.hang_up();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn after_a_stall_no_stale_command_is_sent() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("rfcomm2");
    let robot = SimRobot::start(&path, Protocol::Epuck1Ascii);
    let mut l = link(&path, Protocol::Epuck1Ascii);
    wait(&mut l, "connect", |s| s.connected).await;
    l.send(drive(1, 1)).await.unwrap();
    wait(&mut l, "first ack and battery", |s| s.acked == 1 && s.battery.is_some()).await;
    robot.take();
    robot.set(Mode::Stall);
    // Many commands while the robot is stalled: one is written (the newest
    // when the link task looked), the rest replace each other in the slot.
    for k in 2..=50 {
        l.send(drive(k, k)).await.unwrap();
        tokio::task::yield_now().await;
    }
    wait(&mut l, "read timeout", |s| s.timeouts >= 1).await;
    robot.set(Mode::Normal);
    // Reconnected, the newest command (50) is older than the staleness
    // limit, so stop goes out instead.
    wait(&mut l, "reconnect", |s| s.connects >= 2 && s.stale_replaced >= 1).await;
    wait(&mut l, "stop written", |s| s.acked >= 2).await;
    let text = String::from_utf8(robot.received()).unwrap();
    assert_eq!(text.matches("D,").count(), 1, "one command during the stall: {text:?}");
    assert!(text.ends_with("\rS\r"), "after the reconnect only stop: {text:?}");
    // A fresh command afterwards goes through at once.
    l.send(drive(7, 8)).await.unwrap();
    wait(&mut l, "fresh ack", |s| s.acked >= 3).await;
    assert!(String::from_utf8(robot.received()).unwrap().ends_with("D,7,8\r"));
    l.close().await;
    robot.hang_up();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_dropped_robot_is_reconnected_with_back_off() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("rfcomm3");
    let robot = SimRobot::start(&path, Protocol::Epuck1Ascii);
    let mut l = link(&path, Protocol::Epuck1Ascii);
    wait(&mut l, "connect", |s| s.connected).await;
    l.send(drive(10, 10)).await.unwrap();
    wait(&mut l, "ack", |s| s.acked == 1).await;
    robot.hang_up();
    // The next command finds the line down.
    l.send(drive(11, 11)).await.unwrap();
    wait(&mut l, "drop noticed", |s| {
        !s.connected && s.io_errors + s.timeouts >= 1
    })
    .await;
    // The robot comes back at the same path a while later; the link
    // reconnects by itself, and the command from before is stale by then.
    tokio::time::sleep(Duration::from_millis(300)).await;
    let robot = SimRobot::start(&path, Protocol::Epuck1Ascii);
    wait(&mut l, "reconnect", |s| {
        s.connected && s.connects >= 2 && s.stale_replaced >= 1
    })
    .await;
    wait(&mut l, "stale stop acknowledged", |s| s.acked >= 2).await;
    l.send(drive(12, 13)).await.unwrap();
    wait(&mut l, "ack after reconnect", |s| s.acked >= 3).await;
    let text = String::from_utf8(robot.received()).unwrap();
    assert_eq!(text, "S\rD,12,13\r");
    assert!(
        !text.contains("D,11,11"),
        "the command sent while down is stale: {text:?}"
    );
    l.close().await;
    robot.hang_up();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn garbled_replies_are_counted_not_fatal() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("rfcomm4");
    let robot = SimRobot::start(&path, Protocol::Epuck1Ascii);
    let mut l = link(&path, Protocol::Epuck1Ascii);
    wait(&mut l, "connect", |s| s.connected).await;
    robot.set(Mode::Garble);
    l.send(drive(5, 5)).await.unwrap();
    wait(&mut l, "malformed counted", |s| s.malformed >= 1 && s.timeouts >= 1).await;
    robot.set(Mode::Normal);
    wait(&mut l, "reconnect", |s| s.connects >= 2).await;
    l.send(drive(6, 6)).await.unwrap();
    wait(&mut l, "ack", |s| s.acked >= 1).await;
    l.close().await;
    robot.hang_up();
}

#[test]
fn a_replay_drives_a_serial_robot_and_leaves_it_stopped() {
    // The real binary: epuck-01 on a serial link to the simulated robot,
    // the other eleven on dry-run.
    let dir = tempfile::tempdir().unwrap();
    let tty = dir.path().join("rfcomm0");
    let robot = SimRobot::start(&tty, Protocol::Epuck1Ascii);
    let root = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let demo = std::fs::read_to_string(root.join("configs/demo.toml")).unwrap();
    let config = demo
        .replace("force = \"dry-run\"", "")
        .replace(
            "../fixtures/default",
            &root.join("fixtures/default").display().to_string(),
        )
        .replacen(
            "model = \"epuck1\"\n",
            &format!(
                "model = \"epuck1\"\n[robots.link]\nkind = \"serial\"\npath = \"{}\"\nprotocol = \"epuck1-ascii\"\n",
                tty.display()
            ),
            1,
        );
    let cfg = dir.path().join("lab.toml");
    std::fs::write(&cfg, config).unwrap();
    let recording = dir.path().join("session.mcap");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_swarmrig"))
        .args(["replay", "fixtures/default", "--config"])
        .arg(&cfg)
        .args(["--speed", "1", "--format", "json", "--record"])
        .arg(&recording)
        .current_dir(&root)
        .env("RUST_LOG", "warn")
        .env("SWARMRIG_VIEW_PORT", "0")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let text = String::from_utf8(robot.received()).unwrap();
    let drives = text.matches("D,").count();
    assert!(drives >= 10, "the robot was driven: {text:?}");
    assert!(text.ends_with("S\r"), "and stopped at the end of input: {text:?}");
    // The summary reports the link.
    let stdout = String::from_utf8_lossy(&out.stdout);
    let summary: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
    let link = &summary["robots"]["epuck-01"]["link"];
    assert!(link["acked"].as_u64().unwrap() >= drives as u64, "{link}");
    assert_eq!(link["malformed"], 0, "{link}");
    // The recording's /links channel follows the serial link: connected,
    // then its counts as they change; the dry-run robots have none.
    let (topics, complete) = common::read_mcap(&std::fs::read(&recording).unwrap(), false);
    assert!(complete);
    let links = &topics["/links"];
    assert!(links.iter().all(|l| l["robot"] == "epuck-01"), "{links:?}");
    assert!(links.iter().any(|l| l["connected"] == true), "{links:?}");
    let connects: Vec<u64> = links.iter().map(|l| l["connects"].as_u64().unwrap()).collect();
    assert!(connects.windows(2).all(|w| w[0] <= w[1]), "{connects:?}");
    assert_eq!(links.last().unwrap()["malformed"], 0);
    assert!(links.iter().all(|l| l["t"].is_number() && l["target"].is_string()));
    robot.hang_up();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_robot_that_never_connects_does_not_slow_the_others() {
    let dir = tempfile::tempdir().unwrap();
    let good = dir.path().join("rfcomm5");
    let robot = SimRobot::start(&good, Protocol::Epuck1Ascii);
    // The other robot's tty does not exist: every connect fails, with back-off.
    let mut dead = link(&dir.path().join("rfcomm-absent"), Protocol::Epuck1Ascii);
    let mut live = link(&good, Protocol::Epuck1Ascii);
    wait(&mut live, "connect", |s| s.connected).await;
    // Sending never blocks on the dead link, and the live one acknowledges
    // every command while the dead one keeps failing in its own task.
    for k in 0..20 {
        dead.send(drive(k, k)).await.unwrap();
        live.send(drive(k, k)).await.unwrap();
        wait(&mut live, "ack", |s| s.acked >= (k + 1) as u64).await;
    }
    let d = dead.status().borrow().clone();
    assert!(!d.connected && d.connect_failures >= 1 && d.written == 0, "{d:?}");
    assert!(d.last_error.as_deref().unwrap_or("").contains("rfcomm-absent"), "{d:?}");
    live.close().await;
    robot.hang_up();
}
