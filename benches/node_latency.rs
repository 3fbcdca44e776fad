//! Node-to-server latency on loopback (`cargo bench --bench node_latency`):
//! a camera node's zenoh session publishes a 12-robot `PosesMsg` at 30 Hz
//! for 10 s to a server session listening on `tls/127.0.0.1:<port>`
//! (mutual TLS with keys made by `swarmrig::keys`, the server's access
//! control on, multicast scouting off), both in this process; the server receives,
//! parses and times each one from the moment it was handed to zenoh.
//! Target: p99 ≤ 2 ms. Reported with the same message's JSON encode +
//! decode alone as the baseline measured in the same run.
//!
//! Without `--bench`, or with `SWARMRIG_BENCH_QUICK=1`, it is shortened to a
//! smoke run.

use std::time::{Duration, Instant};

use swarmrig::config::NetworkSettings;
use swarmrig::keys::Identity;
use swarmrig::nodes::msg::{PoseMsg, PosesMsg};
use swarmrig::nodes::{zenoh_config, Role};
use swarmrig::runtime::summary::percentile;
use zenoh::Wait;

fn message(frame: u64) -> PosesMsg {
    PosesMsg {
        camera: "left".into(),
        frame,
        capture_ns: 0,
        sent_ns: 0,
        poses: (0..12)
            .map(|i| PoseMsg {
                tag: i,
                robot: format!("epuck-{:02}", i + 1),
                x: 0.1 * i as f64,
                y: 0.6,
                theta: 0.3,
                decision_margin: 60.0,
                side: 0.03,
                edge: 0.4,
            })
            .collect(),
    }
}

fn main() {
    let quick = std::env::var_os("SWARMRIG_BENCH_QUICK").is_some() || !std::env::args().any(|a| a == "--bench");
    let n: u64 = if quick { 30 } else { 300 };
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let keys = tempfile::tempdir().unwrap();
    let who = [Identity::Server, Identity::Camera("left".into())];
    swarmrig::keys::ensure(keys.path(), &who, &["127.0.0.1".into()]).unwrap();
    let net = NetworkSettings {
        endpoint: format!("tls/127.0.0.1:{port}"),
        multicast_scouting: false,
        keys: Some(keys.path().to_path_buf()),
        clock_tolerance: Duration::from_millis(50),
    };
    let server_role = Role::Server {
        lab: "bench".into(),
        cameras: vec!["left".into()],
    };
    let server = zenoh::open(zenoh_config(&net, &server_role).unwrap()).wait().unwrap();
    let sub = server
        .declare_subscriber("swarmrig/bench/camera/*/poses")
        .wait()
        .unwrap();
    let node_role = Role::Node { camera: "left".into() };
    let node = zenoh::open(zenoh_config(&net, &node_role).unwrap()).wait().unwrap();
    let publisher = node
        .declare_publisher("swarmrig/bench/camera/left/poses")
        .wait()
        .unwrap();
    // Until the two have found each other.
    let ready = Instant::now();
    loop {
        publisher.put(serde_json::to_vec(&message(0)).unwrap()).wait().unwrap();
        if sub.recv_timeout(Duration::from_millis(50)).unwrap().is_some() {
            break;
        }
        assert!(
            ready.elapsed() < Duration::from_secs(10),
            "the sessions never connected"
        );
    }
    while sub.try_recv().unwrap().is_some() {}

    let mut over_zenoh = Vec::new();
    let period = Duration::from_secs_f64(1.0 / 30.0);
    let start = Instant::now();
    for frame in 1..=n {
        std::thread::sleep((start + period * frame as u32).saturating_duration_since(Instant::now()));
        let sent = Instant::now();
        publisher
            .put(serde_json::to_vec(&message(frame)).unwrap())
            .wait()
            .unwrap();
        let sample = sub.recv_timeout(Duration::from_secs(1)).unwrap().expect("delivered");
        let msg: PosesMsg = serde_json::from_slice(&sample.payload().to_bytes()).unwrap();
        over_zenoh.push(sent.elapsed().as_secs_f64() * 1e3);
        assert_eq!(msg.frame, frame);
    }
    let mut baseline = Vec::new();
    for frame in 0..n {
        let t0 = Instant::now();
        let bytes = serde_json::to_vec(&message(frame)).unwrap();
        let msg: PosesMsg = serde_json::from_slice(&bytes).unwrap();
        std::hint::black_box(msg);
        baseline.push(t0.elapsed().as_secs_f64() * 1e3);
    }
    let (p50, p99) = (percentile(&mut over_zenoh, 0.5), percentile(&mut over_zenoh, 0.99));
    let (b50, b99) = (percentile(&mut baseline, 0.5), percentile(&mut baseline, 0.99));
    println!(
        "node → server on loopback, {n} messages of 12 poses at 30 Hz: p50 {p50:.3} ms, p99 {p99:.3} ms (target p99 ≤ 2 ms){}; JSON encode + decode alone: p50 {b50:.3} ms, p99 {b99:.3} ms (zenoh p50 = {:.1}× that)",
        if quick { " [quick run]" } else { "" },
        p50 / b50.max(1e-9)
    );
    let _ = node.close().wait();
    let _ = server.close().wait();
}
