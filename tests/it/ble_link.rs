//! The `ble` link's real btleplug code path against a mocked BlueZ on a
//! private D-Bus daemon (Debian's `dbus-daemon` and `python3-dbusmock`,
//! installed by `scripts/setup`): the robot is found by name, connected,
//! written without response on the Nordic UART RX characteristic, and after
//! a disconnect it is reconnected and written again. The bytes are read back
//! from the mock's record of `WriteValue` calls.
//!
//! `DBUS_SYSTEM_BUS_ADDRESS` must be set for the whole process before any
//! D-Bus connection exists, and the integration tests share one process, so
//! the test runs itself again as a child process of the test binary that runs
//! only its ignored half, with the variable set from the start.

use crate::common;

use std::path::Path;
use std::process::{Child, Command as Proc, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};

use common::{drive, stop};
use swarmrig::link::ble::BleConnector;
use swarmrig::link::manager::{ManagedLink, Timing};
use swarmrig::link::protocol::codec;
use swarmrig::link::{Link, Protocol, StopReason};

const DEVICE: &str = "/org/bluez/hci0/dev_AA_BB_CC_DD_EE_01";
const CHAR: &str = "/org/bluez/hci0/dev_AA_BB_CC_DD_EE_01/service0010/char0011";

struct Kill(Child);
impl Drop for Kill {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn bus_call(address: &str, path: &str, iface_method: &str, args: &[&str]) -> String {
    let out = Proc::new("dbus-send")
        .arg(format!("--bus={address}"))
        .args(["--print-reply", "--dest=org.bluez", path, iface_method])
        .args(args)
        .output()
        .expect("dbus-send (package dbus)");
    String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr)
}

/// The payloads of every WriteValue call so far, as text.
fn writes(address: &str) -> Vec<String> {
    let reply = bus_call(
        address,
        CHAR,
        "org.freedesktop.DBus.Mock.GetMethodCalls",
        &["string:WriteValue"],
    );
    // Each call: `array of bytes [ 44 2c ... ]` (hex) or as a string "…".
    let mut out = Vec::new();
    for block in reply.split("array of bytes").skip(1) {
        if let Some(s) = block.trim_start().strip_prefix('"') {
            out.push(s.split('"').next().unwrap_or_default().to_string());
        } else {
            let body = block
                .split(']')
                .next()
                .unwrap_or_default()
                .trim_start()
                .trim_start_matches('[');
            let bytes: Vec<u8> = body
                .split_whitespace()
                .filter_map(|h| u8::from_str_radix(h, 16).ok())
                .collect();
            out.push(String::from_utf8_lossy(&bytes).into_owned());
        }
    }
    out
}

fn wait_until(what: &str, limit: Duration, mut f: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !f() {
        assert!(t0.elapsed() < limit, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn ble_link_writes_nus_lines_and_survives_a_disconnect() {
    let out = Proc::new(std::env::current_exe().unwrap())
        .args([
            "ble_link::in_its_own_process",
            "--exact",
            "--ignored",
            "--nocapture",
            "--test-threads=1",
        ])
        .env("SWARMRIG_BLE_CHILD", "1")
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success() && text.contains("1 passed"), "{text}");
}

#[test]
#[ignore = "run by ble_link_writes_nus_lines_and_survives_a_disconnect, in a process of its own"]
fn in_its_own_process() {
    if std::env::var_os("SWARMRIG_BLE_CHILD").is_none() {
        eprintln!("skipped: runs only as the child of ble_link_writes_nus_lines_and_survives_a_disconnect");
        return;
    }
    assert!(
        Path::new("/usr/bin/dbus-daemon").exists()
            && Proc::new("/usr/bin/python3")
                .args(["-c", "import dbusmock"])
                .status()
                .is_ok_and(|s| s.success()),
        "needs dbus-daemon and python3-dbusmock: run scripts/setup"
    );
    let dir = tempfile::tempdir().unwrap();
    let address = format!("unix:path={}", dir.path().join("bus").display());
    let _daemon = Kill(
        Proc::new("dbus-daemon")
            .args(["--session", "--nofork", "--nopidfile", &format!("--address={address}")])
            .stdout(Stdio::null())
            .spawn()
            .unwrap(),
    );
    wait_until("the private bus", Duration::from_secs(10), || {
        dir.path().join("bus").exists()
    });
    // SAFETY (edition 2021: safe): the only test of this child process, before any D-Bus use.
    std::env::set_var("DBUS_SYSTEM_BUS_ADDRESS", &address);
    let template = swarmrig_root().join("tests/ble/bluez_nus.py");
    let log = dir.path().join("mock.log");
    let _mock = Kill(
        Proc::new("/usr/bin/python3")
            .args(["-m", "dbusmock", "--system", "-t"])
            .arg(&template)
            .arg("-l")
            .arg(&log)
            .env("DBUS_SYSTEM_BUS_ADDRESS", &address)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    wait_until("the mocked BlueZ", Duration::from_secs(20), || {
        bus_call(
            &address,
            DEVICE,
            "org.freedesktop.DBus.Properties.Get",
            &["string:org.bluez.Device1", "string:Alias"],
        )
        .contains("nus-robot-01")
    });

    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        let connector = Arc::new(BleConnector {
            name: Some("nus-robot-01".into()),
            address: None,
            characteristic: swarmrig::link::NUS_RX_CHARACTERISTIC.parse().unwrap(),
            scan: Duration::from_secs(4),
            adapter: None,
        });
        let timing = Timing {
            connect: Duration::from_secs(5),
            write: Duration::from_secs(2),
            read: Duration::from_secs(2),
            staleness: Duration::from_millis(100),
            backoff_min: Duration::from_millis(50),
            backoff_max: Duration::from_millis(200),
            ..Timing::default()
        };
        let mut link = ManagedLink::spawn("nus-01", connector, codec(Protocol::NusLine), timing);
        assert!(
            link.wait_status(Duration::from_secs(10), |s| s.connected).await,
            "{:?}",
            *link.status().borrow()
        );
        link.send(drive(465, -463)).await.unwrap();
        link.flush().await.unwrap();
        // The command timeout the robot must apply, then the command.
        assert_eq!(writes(&address), ["W,500\n", "D,465,-463\n"]);

        // The robot drops the connection; the next command finds it gone,
        // the link reconnects and writes the newest command.
        bus_call(&address, DEVICE, "org.bluez.Device1.Disconnect", &[]);
        tokio::time::sleep(Duration::from_millis(200)).await;
        link.send(drive(1, 2)).await.unwrap();
        assert!(
            link.wait_status(Duration::from_secs(10), |s| s.connects >= 2).await,
            "{:?}",
            *link.status().borrow()
        );
        link.send(drive(3, 4)).await.unwrap();
        link.flush().await.unwrap();
        link.send(stop(StopReason::Shutdown)).await.unwrap();
        link.flush().await.unwrap();
        let w = writes(&address);
        assert_eq!(w[..2], ["W,500\n", "D,465,-463\n"]);
        assert_eq!(&w[w.len() - 2..], ["D,3,4\n", "S\n"], "{w:?}");
        // In between: the timeout again on reconnecting, then `D,1,2` if it was
        // still fresh at the reconnect, or stop if stale.
        assert_eq!(w[2], "W,500\n", "{w:?}");
        assert!(matches!(w.len(), 5 | 6), "{w:?}");
        let s = link.status().borrow().clone();
        assert!(s.io_errors >= 1 && s.connects >= 2, "{s:?}");
        link.close().await;

        // A robot that is not there: the error lists what the scan found.
        let missing = BleConnector {
            name: Some("nus-robot-99".into()),
            address: None,
            characteristic: swarmrig::link::NUS_RX_CHARACTERISTIC.parse().unwrap(),
            scan: Duration::from_millis(500),
            adapter: Some("hci0".into()),
        };
        let e = swarmrig::link::manager::Connector::connect(&missing)
            .await
            .err()
            .expect("not found");
        let msg = e.to_string();
        assert!(
            msg.contains("nus-robot-99") && msg.contains("nus-robot-01 (AA:BB:CC:DD:EE:01)"),
            "{msg}"
        );
    });
}

fn swarmrig_root() -> std::path::PathBuf {
    std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}
