//! Helpers shared by the integration tests: run the real binary, find files.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The crate root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Run the `swarmrig` binary with `args` from the crate root.
pub fn swarmrig(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_swarmrig"))
        .args(args)
        .current_dir(root())
        .env("RUST_LOG", "warn")
        // Tests run side by side: each live view on a port of its own.
        .env("SWARMRIG_VIEW_PORT", "0")
        .output()
        .expect("run swarmrig")
}

/// A dry-run replay of `source` with the demo config at `speed` (`max`,
/// `1`, …), from the crate root, not yet started.
pub fn demo_replay(source: &str, speed: &str) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_swarmrig"));
    c.args([
        "replay",
        source,
        "--config",
        "configs/demo.toml",
        "--dry-run",
        "--speed",
        speed,
    ])
    .current_dir(root())
    .env("RUST_LOG", "warn")
    .env("SWARMRIG_VIEW_PORT", "0");
    c
}

/// Stdout as text.
pub fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// Stderr as text.
pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Path under the crate root.
pub fn path(rel: &str) -> PathBuf {
    root().join(rel)
}

/// Write `text` to `dir/name` and return the path.
pub fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).expect("write file");
    p
}

/// A drive command at time zero with these wheel speeds (steps/s).
pub fn drive(left: i32, right: i32) -> swarmrig::link::Outgoing {
    swarmrig::link::Outgoing {
        t: std::time::Duration::ZERO,
        command: swarmrig::link::Command::Drive(swarmrig::drive::WheelCommand {
            v: 0.0,
            w: 0.0,
            left,
            right,
        }),
    }
}

/// A stop command at time zero.
pub fn stop(reason: swarmrig::link::StopReason) -> swarmrig::link::Outgoing {
    swarmrig::link::Outgoing {
        t: std::time::Duration::ZERO,
        command: swarmrig::link::Command::Stop(reason),
    }
}

/// `swarmrig calibrate floor` on the default fixture's video with these
/// references and intrinsics (none: homography only), writing `out`.
pub fn calibrate_floor(reference: &str, intrinsics: Option<&Path>, out: &Path) -> Output {
    let mut args = vec![
        "calibrate".to_string(),
        "floor".into(),
        "--video".into(),
        "fixtures/default/video.avi".into(),
        "--reference".into(),
        reference.into(),
    ];
    if let Some(i) = intrinsics {
        args.extend(["--intrinsics".into(), i.display().to_string()]);
    }
    args.extend(["--out".into(), out.display().to_string()]);
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    swarmrig(&refs)
}

/// Messages per topic, each parsed as JSON; `complete` says whether the
/// file read to its end without error.
pub fn read_mcap(bytes: &[u8], ignore_end: bool) -> (std::collections::BTreeMap<String, Vec<serde_json::Value>>, bool) {
    let stream = if ignore_end {
        mcap::MessageStream::new_with_options(bytes, mcap::read::Options::IgnoreEndMagic.into())
    } else {
        mcap::MessageStream::new(bytes)
    }
    .expect("an MCAP file");
    let mut topics: std::collections::BTreeMap<String, Vec<serde_json::Value>> = std::collections::BTreeMap::new();
    let mut complete = true;
    for m in stream {
        match m {
            Ok(m) => {
                assert_eq!(m.channel.message_encoding, "json");
                let schema = m.channel.schema.as_ref().expect("every channel has a schema");
                assert_eq!(schema.encoding, "jsonschema");
                let v: serde_json::Value = serde_json::from_slice(&m.data).expect("JSON message");
                topics.entry(m.channel.topic.clone()).or_default().push(v);
            }
            Err(_) => {
                complete = false;
                break;
            }
        }
    }
    (topics, complete)
}

/// Standard base64 (with padding) to bytes.
#[allow(dead_code)]
pub fn base64_decode(s: &str) -> Vec<u8> {
    use base64::Engine;
    base64::engine::general_purpose::STANDARD.decode(s).expect("base64")
}

/// The nearest-rank percentile the summaries use.
#[allow(unused_imports)]
pub use swarmrig::runtime::summary::percentile;
