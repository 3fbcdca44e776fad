//! The `rfcomm` link against a real e-puck. Opening an RFCOMM socket needs a
//! Bluetooth adapter and a paired robot, so the test is ignored by default:
//!
//! ```sh
//! SWARMRIG_RFCOMM=10:00:E8:AD:77:31,1,hci0 cargo test --test it rfcomm_link:: -- --ignored
//! ```
//!
//! It shares the protocol and manager code that `tests/it/serial_link.rs`
//! checks against a simulated firmware.

use crate::common;

use std::sync::Arc;
use std::time::Duration;

use common::{drive, stop};
use swarmrig::link::manager::{ManagedLink, Timing};
use swarmrig::link::protocol::codec;
use swarmrig::link::rfcomm::RfcommConnector;
use swarmrig::link::{Link, Protocol, StopReason};

#[tokio::test]
#[ignore = "needs a Bluetooth adapter and a paired e-puck: set SWARMRIG_RFCOMM=MAC,CHANNEL,ADAPTER"]
async fn rfcomm_link_drives_and_stops_a_real_epuck() {
    let spec = std::env::var("SWARMRIG_RFCOMM").expect("SWARMRIG_RFCOMM=MAC,CHANNEL,ADAPTER");
    let parts: Vec<&str> = spec.split(',').collect();
    assert_eq!(parts.len(), 3, "SWARMRIG_RFCOMM=MAC,CHANNEL,ADAPTER");
    let connector = Arc::new(RfcommConnector {
        address: parts[0].parse().expect("MAC"),
        channel: parts[1].parse().expect("channel"),
        adapter: parts[2].to_string(),
    });
    let mut link = ManagedLink::spawn("epuck", connector, codec(Protocol::Epuck1Ascii), Timing::default());
    assert!(
        link.wait_status(Duration::from_secs(15), |s| s.connected).await,
        "{:?}",
        *link.status().borrow()
    );
    // A slow turn in place for half a second, then stop.
    link.send(drive(-100, 100)).await.unwrap();
    link.flush().await.unwrap();
    tokio::time::sleep(Duration::from_millis(500)).await;
    link.send(stop(StopReason::Shutdown)).await.unwrap();
    link.flush().await.unwrap();
    let s = link.status().borrow().clone();
    assert!(s.acked >= 2 && s.malformed == 0, "{s:?}");
    link.close().await;
}
