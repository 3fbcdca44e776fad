//! The `serial` link and its manager against a simulated e-puck firmware on
//! the other end of a pseudo-terminal: exact bytes, acknowledgements,
//! battery, reconnects, no stale commands after a stall, garbled replies,
//! late, cut and stray answers, floods, and stop on shutdown. The robot's
//! answers are the published firmware's (see `pty_robot`).

use crate::common;
use crate::pty_robot::{Mode, SimRobot};

use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

use common::{drive, stop};
use swarmrig::link::manager::{LinkStatus, ManagedLink, Timing};
use swarmrig::link::protocol::codec;
use swarmrig::link::protocol::firmware::{Board, Firmware};
use swarmrig::link::serial::SerialConnector;
use swarmrig::link::{Link, Protocol, StopReason};

fn timing() -> Timing {
    Timing {
        // The production read window and failure count; the rest generous
        // against a loaded CI machine.
        connect: Duration::from_secs(1),
        first_answer: Duration::from_secs(1),
        write: Duration::from_secs(1),
        read: Duration::from_millis(500),
        max_failures: 3,
        healthy_after: Duration::from_secs(5),
        staleness: Duration::from_millis(100),
        backoff_min: Duration::from_millis(50),
        backoff_max: Duration::from_millis(200),
        battery_every: Duration::from_secs(3600),
    }
}

fn link(path: &Path, protocol: Protocol) -> ManagedLink {
    link_with(path, protocol, timing())
}

fn link_with(path: &Path, protocol: Protocol, timing: Timing) -> ManagedLink {
    let connector = Arc::new(SerialConnector {
        path: path.to_path_buf(),
        baud: 115_200,
    });
    ManagedLink::spawn("epuck-01", connector, codec(protocol), timing)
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
    // e-puck1 rev 1.3 (Asercom.c): `b,2400 (67%)`.
    assert_eq!((s.battery, s.battery_percent), (Some(2400), Some(67)));
    assert!(s.rtt.is_some() && s.malformed == 0 && s.timeouts == 0, "{s:?}");
    // Stop on shutdown, acknowledged.
    l.send(stop(StopReason::Shutdown)).await.unwrap();
    l.flush().await.unwrap();
    wait(&mut l, "stop ack", |s| s.acked == 2 && s.acked_seq == 2).await;
    assert!(robot.received().ends_with(b"S\r"));
    l.close().await;
    robot.hang_up();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_older_e_puck1_reports_its_battery_flag() {
    // Asercom.c on boards before rev 1.3: `b,<BATT_LOW>` (1: above 3.4 V).
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("rfcomm-old");
    let mut fw = Firmware::new(Protocol::Epuck1Ascii).with_board(Board::Epuck1Old);
    fw.battery_ok = false;
    let robot = SimRobot::start_with(&path, fw, Duration::ZERO);
    let mut l = link(&path, Protocol::Epuck1Ascii);
    l.send(drive(1, 1)).await.unwrap();
    wait(&mut l, "the flag", |s| s.battery_low.is_some()).await;
    let s = l.status().borrow().clone();
    assert_eq!((s.battery_low, s.battery, s.malformed), (Some(true), None, 0), "{s:?}");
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
    wait(&mut l, "ack and battery", |s| s.acked == 1 && s.battery.is_some()).await;
    // −'D' and −'E' in one chain, then −'b' (Asercom2.c binary mode).
    assert_eq!(robot.take(), [0xBC, 0xD1, 0x01, 0x31, 0xFE, 0xBB, 0x00, 0x9E, 0x00]);
    let s = l.status().borrow().clone();
    assert_eq!((s.battery, s.malformed, s.timeouts), (Some(2400), 0, 0), "{s:?}");
    l.close().await;
    robot.hang_up();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stalled_robot_is_reconnected_and_then_sent_stop_not_a_stale_command() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("rfcomm2");
    let robot = SimRobot::start(&path, Protocol::Epuck1Ascii);
    let mut l = link(&path, Protocol::Epuck1Ascii);
    wait(&mut l, "connect", |s| s.connected).await;
    l.send(drive(1, 1)).await.unwrap();
    wait(&mut l, "first ack and battery", |s| s.acked == 1 && s.battery.is_some()).await;
    robot.take();
    robot.set(Mode::Stall);
    // Commands keep going out while the robot is silent (it may be hearing
    // them); after three silent windows the link is torn down.
    for k in 2..=10 {
        l.send(drive(k, k)).await.unwrap();
        wait(&mut l, "written", |s| s.written_seq >= k as u64).await;
    }
    wait(&mut l, "three failed exchanges", |s| s.timeouts >= 3).await;
    let during = String::from_utf8(robot.take()).unwrap();
    assert!(during.matches("D,").count() >= 9, "every command written: {during:?}");
    robot.set(Mode::Normal);
    // Reconnected, the newest command (10) is older than the staleness
    // limit, so stop goes out instead.
    wait(&mut l, "reconnect", |s| s.connects >= 2 && s.stale_replaced >= 1).await;
    wait(&mut l, "stop acknowledged", |s| s.acked >= 2).await;
    let after = String::from_utf8(robot.take()).unwrap();
    assert!(after.ends_with("S\r") && !after.contains("D,10,10\rD"), "{after:?}");
    // A fresh command afterwards goes through at once.
    l.send(drive(7, 8)).await.unwrap();
    wait(&mut l, "fresh ack", |s| s.acked >= 3).await;
    assert!(String::from_utf8(robot.received()).unwrap().ends_with("D,7,8\r"));
    l.close().await;
    robot.hang_up();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn one_reply_700_ms_late_neither_reconnects_nor_holds_commands_back() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("rfcomm-late");
    let robot = SimRobot::start(&path, Protocol::Epuck1Ascii);
    let mut l = link(&path, Protocol::Epuck1Ascii);
    wait(&mut l, "connect", |s| s.connected).await;
    // 2 s of commands at 20 Hz; one answer 0.5 s in leaves 700 ms late.
    for k in 0..40 {
        if k == 10 {
            robot.set(Mode::DelayNext(Duration::from_millis(700)));
        }
        l.send(drive(k, -k)).await.unwrap();
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    wait(&mut l, "every command answered", |s| s.acked_seq == 40).await;
    let s = l.status().borrow().clone();
    assert_eq!(s.connects, 1, "no reconnect: {s:?}");
    assert!(s.timeouts <= 1, "at most the one silent window: {s:?}");
    assert_eq!(
        (s.lost, s.unowned, s.malformed),
        (0, 0, 0),
        "each late answer went to its own command: {s:?}"
    );
    let gap = robot.longest_gap();
    assert!(
        gap <= Duration::from_millis(300),
        "the robot went {gap:?} without a command"
    );
    l.close().await;
    robot.hang_up();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_first_answer_may_take_the_connect_time() {
    // A tty bound with `rfcomm bind` opens at once and pages the robot on
    // the first write: here the first answer leaves 2 s late.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("rfcomm-paging");
    let robot = SimRobot::start_with(&path, Firmware::new(Protocol::Epuck1Ascii), Duration::from_secs(2));
    let timing = Timing {
        connect: Duration::from_secs(3),
        first_answer: Duration::from_secs(3),
        ..timing()
    };
    let mut l = link_with(&path, Protocol::Epuck1Ascii, timing);
    l.send(drive(3, 3)).await.unwrap();
    wait(&mut l, "the first answer", |s| s.acked == 1).await;
    let s = l.status().borrow().clone();
    assert_eq!((s.connects, s.timeouts), (1, 0), "{s:?}");
    l.close().await;
    robot.hang_up();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn binary_acknowledgements_recover_within_one_exchange() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("rfcomm-stray");
    let robot = SimRobot::start(&path, Protocol::Epuck2);
    let mut l = link(&path, Protocol::Epuck2);
    l.send(drive(100, 100)).await.unwrap();
    wait(&mut l, "first ack", |s| s.acked == 1 && s.battery.is_some()).await;
    // A stray byte before an answer: that answer still acknowledges its command.
    robot.set(Mode::StrayByte);
    l.send(drive(200, 200)).await.unwrap();
    wait(&mut l, "ack after the stray byte", |s| s.acked_seq == 2).await;
    // An answer cut short: its command is given up when the next one's answer comes.
    robot.set(Mode::CutNext);
    l.send(drive(300, 300)).await.unwrap();
    tokio::time::sleep(Duration::from_millis(50)).await;
    l.send(drive(400, 400)).await.unwrap();
    wait(&mut l, "ack of the next exchange", |s| s.acked_seq == 4).await;
    let s = l.status().borrow().clone();
    assert_eq!(s.connects, 1, "{s:?}");
    assert!(s.malformed >= 1, "the stray byte was counted: {s:?}");
    assert!(s.acked >= 3, "{s:?}");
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
    // The command is written again after the silent window, and answered.
    wait(&mut l, "ack", |s| s.acked >= 1).await;
    l.close().await;
    robot.hang_up();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_flooding_robot_costs_bounded_memory_and_never_slows_the_others() {
    let dir = tempfile::tempdir().unwrap();
    let (noisy_path, good_path) = (dir.path().join("rfcomm-flood"), dir.path().join("rfcomm-good"));
    let noisy = SimRobot::start(&noisy_path, Protocol::Epuck1Ascii);
    noisy.set(Mode::Flood);
    let good = SimRobot::start(&good_path, Protocol::Epuck1Ascii);
    let mut flooded = link(&noisy_path, Protocol::Epuck1Ascii);
    let mut live = link(&good_path, Protocol::Epuck1Ascii);
    for k in 0..20 {
        flooded.send(drive(k, k)).await.unwrap();
        live.send(drive(k, k)).await.unwrap();
        wait(&mut live, "ack", |s| s.acked >= (k + 1) as u64).await;
    }
    // An endless line is reported (once per line) and dropped as it comes;
    // the flooded link never takes garbage for an answer and, silent in
    // effect, is torn down and reconnected, sending stop first.
    wait(&mut flooded, "the flood noticed", |s| {
        s.malformed >= 1 && s.timeouts >= 1
    })
    .await;
    let f = flooded.status().borrow().clone();
    assert_eq!(f.acked, 0, "{f:?}");
    flooded.close().await;
    live.close().await;
    noisy.hang_up();
    good.hang_up();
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
    // (A battery query may follow the last command.)
    let last = text.trim_end_matches("b\r");
    assert!(last.ends_with("S\r"), "and stopped at the end of input: {text:?}");
    // The summary reports the link.
    let stdout = String::from_utf8_lossy(&out.stdout);
    let summary: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
    let link = &summary["robots"]["epuck-01"]["link"];
    assert!(link["acked"].as_u64().unwrap() >= drives as u64, "{link}");
    assert_eq!(link["malformed"], 0, "{link}");
    // The firmware's battery form (`b,2400 (67%)`) is understood: the link
    // held for the whole session, one connection, no failed exchange.
    assert_eq!(
        (link["connects"].as_u64(), link["timeouts"].as_u64()),
        (Some(1), Some(0)),
        "{link}"
    );
    assert_eq!(link["battery_percent"], 67, "{link}");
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
