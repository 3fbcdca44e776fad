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

/// The project's own (JSON) messages per topic, each parsed and validated
/// against the JSON schema its channel carries; `complete` says whether
/// the file read to its end without error. Foxglove's protobuf channels
/// are left to [`read_foxglove`].
pub fn read_mcap(bytes: &[u8], ignore_end: bool) -> (std::collections::BTreeMap<String, Vec<serde_json::Value>>, bool) {
    let stream = if ignore_end {
        mcap::MessageStream::new_with_options(bytes, mcap::read::Options::IgnoreEndMagic.into())
    } else {
        mcap::MessageStream::new(bytes)
    }
    .expect("an MCAP file");
    let mut topics: std::collections::BTreeMap<String, Vec<serde_json::Value>> = std::collections::BTreeMap::new();
    let mut validators: std::collections::HashMap<u16, jsonschema::Validator> = Default::default();
    let mut complete = true;
    for m in stream {
        match m {
            Ok(m) => {
                let schema = m.channel.schema.as_ref().expect("every channel has a schema");
                if m.channel.message_encoding == "protobuf" {
                    assert_eq!(schema.encoding, "protobuf", "{}", m.channel.topic);
                    continue;
                }
                assert_eq!(m.channel.message_encoding, "json", "{}", m.channel.topic);
                assert_eq!(schema.encoding, "jsonschema");
                let v: serde_json::Value = serde_json::from_slice(&m.data).expect("JSON message");
                let validator = validators.entry(m.channel.id).or_insert_with(|| {
                    let s: serde_json::Value = serde_json::from_slice(&schema.data).expect("a JSON schema");
                    jsonschema::draft7::new(&s).expect("a valid draft-07 schema")
                });
                if let Err(e) = validator.validate(&v) {
                    panic!(
                        "a message on {} breaks its schema {}: {e}\n{v}",
                        m.channel.topic, schema.name
                    );
                }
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

/// One Foxglove message as read back: its log time and the message,
/// decoded with the protobuf schema (a `FileDescriptorSet`) its channel
/// carries in the file, independently of the writer's types.
pub struct Decoded {
    /// Log time, UNIX ns.
    pub log_time: u64,
    /// The message.
    pub msg: prost_reflect::DynamicMessage,
}

/// Every protobuf message of a finished recording per topic, each decoded
/// with its channel's schema (a message that does not decode fails the test).
pub fn read_foxglove(bytes: &[u8]) -> std::collections::BTreeMap<String, Vec<Decoded>> {
    use prost_reflect::{DescriptorPool, DynamicMessage};
    let mut out: std::collections::BTreeMap<String, Vec<Decoded>> = Default::default();
    let mut descriptors: std::collections::HashMap<u16, prost_reflect::MessageDescriptor> = Default::default();
    for m in mcap::MessageStream::new(bytes).expect("an MCAP file") {
        let m = m.expect("a finished recording reads to its end");
        if m.channel.message_encoding != "protobuf" {
            continue;
        }
        let schema = m.channel.schema.as_ref().expect("every channel has a schema");
        let desc = descriptors.entry(m.channel.id).or_insert_with(|| {
            let pool = DescriptorPool::decode(schema.data.as_ref()).expect("a FileDescriptorSet");
            pool.get_message_by_name(&schema.name)
                .unwrap_or_else(|| panic!("the schema of {} defines {}", m.channel.topic, schema.name))
        });
        let msg = DynamicMessage::decode(desc.clone(), m.data.as_ref()).unwrap_or_else(|e| {
            panic!(
                "a message on {} does not decode as {}: {e}",
                m.channel.topic, schema.name
            )
        });
        out.entry(m.channel.topic.clone()).or_default().push(Decoded {
            log_time: m.log_time,
            msg,
        });
    }
    out
}

/// The dry-run commands of a `--format json` session's stdout: every line
/// but the last (the summary), each one JSON object per command.
pub fn json_commands(stdout: &str) -> Vec<serde_json::Value> {
    let lines: Vec<&str> = stdout.lines().collect();
    let (_, commands) = lines.split_last().expect("at least the summary");
    commands
        .iter()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap_or_else(|e| panic!("not a JSON line ({e}): {l}"));
            assert!(v["robot"].is_string() && v["t"].is_number(), "not a command: {l}");
            v
        })
        .collect()
}

/// A `--format json` dry-run command line in the text form of
/// `--format text` (`t=… robot=… v=… w=… left=… right=…`, `t=… robot=…
/// stop reason=…`), for tests that read either; other lines unchanged.
pub fn as_text(line: &str) -> String {
    let Ok(v) = serde_json::from_str::<serde_json::Value>(line) else {
        return line.to_string();
    };
    let (Some(t), Some(robot), Some(kind)) = (v["t"].as_f64(), v["robot"].as_str(), v["kind"].as_str()) else {
        return line.to_string();
    };
    match kind {
        "stop" => format!(
            "t={t:.3} robot={robot} stop reason={}",
            v["reason"].as_str().unwrap_or("")
        ),
        _ => format!(
            "t={t:.3} robot={robot} v={:.3} w={:.3} left={} right={}",
            v["v"].as_f64().unwrap_or(f64::NAN),
            v["w"].as_f64().unwrap_or(f64::NAN),
            v["left"],
            v["right"]
        ),
    }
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
