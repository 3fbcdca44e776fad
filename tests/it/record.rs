//! Session recording: `replay --record FILE.mcap` writes an MCAP file that
//! reads back with the `mcap` crate (not the writer's): the project's JSON
//! channels, each message valid against its channel's schema, and
//! Foxglove's well-known messages, each decoding with the protobuf schema in
//! the file (Foxglove's own `.proto` definitions, as the SDK embeds them);
//! chunked with an index and summary, with metadata and attachments. A
//! session killed mid-run (SIGKILL: no chance to finish the file) still
//! leaves every chunk up to its last flush readable.

use std::process::Stdio;
use std::time::{Duration, Instant};

use crate::common;

#[test]
fn a_replay_records_every_kind_of_event() {
    let dir = tempfile::tempdir().expect("tempdir");
    let file = dir.path().join("session.mcap");
    let before = unix_ns();
    let out = record_replay(None, &file, &["--format", "json"]);
    let after = unix_ns();
    assert!(out.status.success(), "{}", common::stderr(&out));
    let stdout = common::stdout(&out);
    // JSON lines: one object per dry-run command, the summary last.
    let lines: Vec<serde_json::Value> = stdout
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("not JSON ({e}): {l}")))
        .collect();
    let (summary, commands) = lines.split_last().expect("output");
    let summary = summary.clone();
    assert!(summary["frames"].is_u64(), "{summary}");
    assert!(commands.iter().all(|c| c["robot"].is_string() && c["t"].is_f64()));
    assert!(commands.iter().any(|c| c["kind"] == "drive" && c["left"].is_i64()));
    assert!(commands
        .iter()
        .any(|c| c["kind"] == "stop" && c["reason"] == "end-of-input"));
    let bytes = std::fs::read(&file).expect("recording");
    let (topics, complete) = common::read_mcap(&bytes, false);
    assert!(complete, "a finished recording reads to its end");
    let count = |t: &str| topics.get(t).map_or(0, Vec::len);
    assert_eq!(count("/config"), 1);
    let config = std::fs::read_to_string(common::path("configs/demo.toml")).expect("config");
    assert_eq!(topics["/config"][0]["toml"], config.as_str());
    assert_eq!(count("/detections") as u64, summary["frames"].as_u64().expect("frames"));
    assert_eq!(count("/tracks") as u64, summary["frames"].as_u64().expect("frames"));
    // Every tick, plus the final stop.
    assert_eq!(count("/commands") as u64, summary["ticks"].as_u64().expect("ticks") + 1);
    let tracks = &topics["/tracks"][10]["tracks"];
    assert_eq!(tracks.as_array().expect("tracks").len(), 12);
    assert!(tracks[0]["x"].is_number() && tracks[0]["seen"].is_boolean());
    let detections = &topics["/detections"][10]["detections"];
    assert!(detections.as_array().expect("detections").len() >= 11, "{detections}");
    let last = topics["/commands"].last().expect("commands");
    for c in last["commands"].as_array().expect("commands") {
        assert_eq!(
            (c["kind"].as_str(), c["reason"].as_str()),
            (Some("stop"), Some("end-of-input"))
        );
    }
    // Safety events: every robot's end-of-input stop, and the spinner driving.
    let safety = &topics["/safety"];
    let ends = safety.iter().filter(|s| s["state"] == "end-of-input").count();
    assert_eq!(ends, 12, "{safety:?}");
    assert!(safety.iter().any(|s| s["state"] == "driving"));
    // Dry-run links have no status to record.
    assert_eq!(count("/links"), 0);
    // Log times: the replay's start plus the footage's time (3 s of footage,
    // replayed faster than real time).
    let footage_ns = 3_000_000_000;
    foxglove_view(
        &bytes,
        (before, after + footage_ns),
        summary["frames"].as_u64().expect("frames"),
    );
}

fn unix_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .expect("after 1970")
        .as_nanos() as u64
}

/// What Foxglove needs of a recording of the demo fixture: scene, poses,
/// transform and calibration, each decoding with its schema; log times in
/// `[before, after]` (UNIX ns); the index, metadata and attachments.
fn foxglove_view(bytes: &[u8], (before, after): (u64, u64), frames: u64) {
    use prost_reflect::{DynamicMessage, Value};
    let fox = common::read_foxglove(bytes);
    let field = |m: &DynamicMessage, name: &str| m.get_field_by_name(name).expect(name).into_owned();
    let list = |v: Value| v.as_list().expect("a list").to_vec();
    let msg = |v: Value| v.as_message().expect("a message").clone();
    let text = |v: Value| v.as_str().expect("a string").to_string();
    // Every robot drawn, each in its team's colour, with a heading arrow and its name.
    let mut robots = std::collections::BTreeSet::new();
    let mut lost_marked = false;
    for d in &fox["/scene"] {
        for e in list(field(&d.msg, "entities")) {
            let e = msg(e);
            let id = text(field(&e, "id"));
            assert_eq!(text(field(&e, "frame_id")), "floor");
            if let Some(name) = id.strip_prefix("robot/") {
                robots.insert(name.to_string());
                assert_eq!(list(field(&e, "arrows")).len(), 1, "{id}");
                assert_eq!(list(field(&e, "cylinders")).len(), 1, "{id}");
                let label = text(field(&msg(list(field(&e, "texts"))[0].clone()), "text"));
                assert!(label.starts_with(name), "{label}");
                lost_marked |= label.ends_with("(lost)");
            }
        }
    }
    let names: Vec<String> = (1..=12).map(|i| format!("epuck-{i:02}")).collect();
    assert_eq!(robots.into_iter().collect::<Vec<_>>(), names);
    assert!(lost_marked, "the fixture's hand hides epuck-07: drawn as lost");
    let entity_ids: std::collections::BTreeSet<String> = fox["/scene"]
        .iter()
        .flat_map(|d| list(field(&d.msg, "entities")))
        .map(|e| text(field(&msg(e), "id")))
        .collect();
    for id in ["arena", "goal/A", "goal/B", "trail/epuck-01"] {
        assert!(entity_ids.contains(id), "{id} in {entity_ids:?}");
    }
    assert_eq!(fox["/poses"].len() as u64, frames);
    assert_eq!(list(field(&fox["/poses"][5].msg, "poses")).len(), 12);
    // The camera above the floor, from the fixture's calibration.
    let tf = &fox["/tf"][0].msg;
    assert_eq!(
        (text(field(tf, "parent_frame_id")), text(field(tf, "child_frame_id"))),
        ("floor".into(), "camera".into())
    );
    // The fixture's camera (fixtures/scenarios/default.toml): 1.6 m above
    // (1.02, 0.62) on the floor, looking down.
    let t = msg(field(tf, "translation"));
    let xyz: Vec<f64> = ["x", "y", "z"]
        .iter()
        .map(|k| field(&t, k).as_f64().expect(k))
        .collect();
    assert!(
        (xyz[0] - 1.02).abs() < 0.05 && (xyz[1] - 0.62).abs() < 0.05,
        "camera position: {xyz:?}"
    );
    assert!((xyz[2] - 1.6).abs() < 0.05, "camera height: {xyz:?}");
    let r = msg(field(tf, "rotation"));
    let [qx, qy, qz, qw] = ["x", "y", "z", "w"].map(|k| field(&r, k).as_f64().expect(k));
    // The optical axis (camera +z) in the floor's frame: the rotation's third column.
    let axis_z = 1.0 - 2.0 * (qx * qx + qy * qy);
    let (axis_x, axis_y) = (2.0 * (qx * qz + qw * qy), 2.0 * (qy * qz - qw * qx));
    assert!(axis_z < -0.98, "looking down: ({axis_x:.3}, {axis_y:.3}, {axis_z:.3})");
    let k = &fox["/camera/calibration"][0].msg;
    assert_eq!(field(k, "width").as_u32(), Some(1280));
    assert_eq!(list(field(k, "K"))[0].as_f64(), Some(820.0));
    // Log times: the session's wall clock.
    for (topic, msgs) in &fox {
        for d in msgs {
            assert!(
                (before..=after).contains(&d.log_time),
                "{topic}: {} not in [{before}, {after}]",
                d.log_time
            );
        }
    }
    for m in mcap::MessageStream::new(bytes).expect("mcap") {
        let t = m.expect("message").log_time;
        assert!((before..=after).contains(&t), "{t} not in [{before}, {after}]");
    }
    // Chunked and indexed, so Foxglove seeks; metadata and attachments say what the session was.
    let summary = mcap::Summary::read(bytes).expect("summary").expect("a summary section");
    assert!(!summary.chunk_indexes.is_empty(), "chunked");
    assert!(summary.chunk_indexes.iter().all(|c| c.compression == "zstd"));
    assert!(summary
        .chunk_indexes
        .iter()
        .all(|c| !c.message_index_offsets.is_empty()));
    assert!(summary.stats.as_ref().is_some_and(|s| s.message_count > 0));
    let meta = summary
        .metadata_indexes
        .iter()
        .find(|m| m.name == "swarmrig")
        .expect("a swarmrig metadata record");
    let meta = mcap::read::metadata(bytes, meta).expect("metadata");
    assert_eq!(meta.metadata["swarmrig_version"], env!("CARGO_PKG_VERSION"));
    assert!(meta.metadata["calibration.camera"].ends_with("camera.toml"));
    let start: u64 = meta.metadata["start_unix_ns"].parse().expect("ns");
    assert!((before..=after).contains(&start));
    assert!(fox["/tf"][0].log_time >= start, "nothing before the start");
    assert!(meta.metadata["start_utc"].ends_with('Z') && meta.metadata.contains_key("host"));
    let attached: Vec<&str> = summary.attachment_indexes.iter().map(|a| a.name.as_str()).collect();
    assert!(attached.iter().any(|a| a.ends_with("demo.toml")), "{attached:?}");
    assert!(attached.iter().any(|a| a.ends_with("camera.toml")), "{attached:?}");
}

#[test]
fn a_killed_session_leaves_a_readable_recording() {
    let dir = tempfile::tempdir().expect("tempdir");
    let file = dir.path().join("killed.mcap");
    let started = unix_ns();
    let mut child = common::demo_replay("fixtures/default", "1")
        .arg("--record")
        .arg(&file)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("start replay");
    // The 3 s fixture at real time: kill it once its file holds at least
    // 5 frames (read as it grows; a chunk is closed once a second).
    let deadline = Instant::now() + Duration::from_secs(20);
    let readable = || swarmrig::record::read::read(&file).map_or(0, |r| r.frames.len());
    while readable() < 5 && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(20));
    }
    // SIGKILL: the process gets no chance to finish the file.
    child.kill().expect("kill");
    let killed = unix_ns();
    child.wait().expect("reap");
    let bytes = std::fs::read(&file).expect("recording");
    let (topics, complete) = common::read_mcap(&bytes, true);
    let frames = topics.get("/tracks").map_or(0, Vec::len);
    assert!(!complete || frames < 36, "the session was killed before its end");
    assert_eq!(topics.get("/config").map_or(0, Vec::len), 1);
    assert!(frames >= 5, "only {frames} frames readable");
    assert!(topics.get("/commands").map_or(0, Vec::len) >= 5);
    // At real time, log times are when it happened: from the start to the kill.
    let stream =
        mcap::MessageStream::new_with_options(&bytes, mcap::read::Options::IgnoreEndMagic.into()).expect("mcap");
    for m in stream.map_while(Result::ok) {
        assert!(
            (started..=killed).contains(&m.log_time),
            "{} not in [{started}, {killed}]",
            m.log_time
        );
    }
    // The project's own reader recovers as much, and says the file is cut.
    let recorded = swarmrig::record::read::read(&file).expect("readable");
    assert_eq!(recorded.frames.len(), frames);
    assert!(!recorded.complete);
}

/// Replay the default fixture (or, with `log`, a recording) at full speed, recording to `out`.
fn record_replay(log: Option<&std::path::Path>, out: &std::path::Path, extra: &[&str]) -> std::process::Output {
    let mut args: Vec<String> = vec!["replay".into()];
    match log {
        Some(l) => args.extend(["--log".into(), l.display().to_string()]),
        None => args.push("fixtures/default".into()),
    }
    args.extend(
        [
            "--config",
            "configs/demo.toml",
            "--dry-run",
            "--speed",
            "max",
            "--record",
        ]
        .map(String::from),
    );
    args.push(out.display().to_string());
    args.extend(extra.iter().map(|s| s.to_string()));
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    common::swarmrig(&refs)
}

#[test]
fn replay_log_reruns_the_controller_on_the_recorded_poses() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (a, b, c) = (
        dir.path().join("a.mcap"),
        dir.path().join("b.mcap"),
        dir.path().join("c.mcap"),
    );
    let out = record_replay(None, &a, &[]);
    assert!(out.status.success(), "{}", common::stderr(&out));
    // The same controller on the recorded poses decides the same commands.
    let out = record_replay(Some(&a), &b, &[]);
    assert!(out.status.success(), "{}", common::stderr(&out));
    let commands =
        |f: &std::path::Path| common::read_mcap(&std::fs::read(f).expect("file"), false).0["/commands"].clone();
    let (ca, cb) = (commands(&a), commands(&b));
    assert_eq!(ca.len(), cb.len());
    assert_eq!(ca, cb, "same poses, same controller: same commands");
    // Recording over the recording replayed is refused before anything is written.
    let before = std::fs::read(&a).expect("a");
    let out = record_replay(Some(&a), &a, &[]);
    assert_eq!(out.status.code(), Some(2), "{}", common::stderr(&out));
    assert!(
        common::stderr(&out).contains("would be overwritten"),
        "{}",
        common::stderr(&out)
    );
    assert_eq!(std::fs::read(&a).expect("a"), before, "the recording is untouched");
    // Another controller decides anew.
    let out = record_replay(Some(&a), &c, &["--controller", "go-to-goal"]);
    assert!(out.status.success(), "{}", common::stderr(&out));
    assert_ne!(commands(&c), ca);
    // A recording of other robots is refused, naming the robot.
    let text = std::fs::read_to_string(common::path("configs/demo.toml"))
        .expect("config")
        .replace("epuck-12", "epuck-99")
        .replace("../", &format!("{}/", common::root().display()));
    let cfg = common::write(dir.path(), "other.toml", &text);
    let out = common::swarmrig(&[
        "replay",
        "--log",
        a.to_str().expect("utf-8"),
        "--config",
        cfg.to_str().expect("utf-8"),
        "--dry-run",
    ]);
    assert_eq!(out.status.code(), Some(2), "{}", common::stderr(&out));
    assert!(common::stderr(&out).contains("robot epuck-99 is not in the recording"));
}

#[test]
fn report_renders_the_plots_and_a_summary_of_a_recording() {
    let dir = tempfile::tempdir().expect("tempdir");
    let file = dir.path().join("s.mcap");
    let out = record_replay(None, &file, &[]);
    assert!(out.status.success(), "{}", common::stderr(&out));
    let report_dir = dir.path().join("report");
    let out = common::swarmrig(&[
        "report",
        file.to_str().expect("utf-8"),
        "--out",
        report_dir.to_str().expect("utf-8"),
        "--format",
        "json",
    ]);
    assert!(out.status.success(), "{}", common::stderr(&out));
    for f in [
        "d_avg.svg",
        "d_avg.png",
        "M.svg",
        "M.png",
        "start.png",
        "end.png",
        "summary.json",
    ] {
        let len = std::fs::metadata(report_dir.join(f)).map(|m| m.len()).unwrap_or(0);
        assert!(len > 500, "{f}: {len} bytes");
    }
    let r: serde_json::Value = serde_json::from_str(common::stdout(&out).trim()).expect("json");
    assert_eq!(r["frames"], 36);
    assert_eq!(r["complete"], true);
    assert_eq!(r["teams"], serde_json::json!(["A", "B"]));
    // The fixture's teams drive towards each other but stay apart.
    assert_eq!(r["eq_4_16_held_frames"], r["eq_4_16_frames"]);
    // The hand hides epuck-07: lost frames, and stops for it.
    assert!(r["robots"]["epuck-07"]["frames_lost"].as_u64().expect("lost") > 0);
    assert!(r["robots"]["epuck-07"]["stops"]["lost"].as_u64().expect("stops") > 0);
    assert_eq!(r["robots"]["epuck-01"]["frames_lost"], 0);
    // A file that is not a recording: exit 2, named.
    let junk = common::write(dir.path(), "junk.mcap", "not an mcap file");
    let out = common::swarmrig(&["report", junk.to_str().expect("utf-8"), "--out", "/tmp/x"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(common::stderr(&out).contains("junk.mcap"), "{}", common::stderr(&out));
}

#[test]
fn a_recording_that_cannot_be_created_is_refused_before_any_robot_moves() {
    let out = record_replay(None, std::path::Path::new("/no/such/folder/s.mcap"), &[]);
    let err = common::stderr(&out);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("/no/such/folder/s.mcap"), "{err}");
    assert!(common::stdout(&out).is_empty(), "no command was printed");
}

#[test]
fn frames_are_recorded_as_foxglove_compressed_images() {
    use opencv::prelude::*;
    let dir = tempfile::tempdir().expect("tempdir");
    let file = dir.path().join("frames.mcap");
    let out = record_replay(None, &file, &["--record-frames", "--format", "json"]);
    assert!(out.status.success(), "{}", common::stderr(&out));
    let summary: serde_json::Value =
        serde_json::from_str(common::stdout(&out).lines().last().expect("summary")).expect("json");
    let frames = summary["frames"].as_u64().expect("frames");
    let bytes = std::fs::read(&file).expect("recording");
    let (_, complete) = common::read_mcap(&bytes, false);
    assert!(complete);
    let fox = common::read_foxglove(&bytes);
    let images = &fox["/camera/image"];
    // The writer keeps at most a few frames waiting; at full speed some may
    // be dropped, and the end of the session says how many.
    let err = common::stderr(&out);
    let dropped: u64 = err
        .split(" dropped")
        .next()
        .and_then(|s| s.rsplit('(').next())
        .and_then(|n| n.trim().parse().ok())
        .unwrap_or(0);
    assert_eq!(images.len() as u64 + dropped, frames, "{err}");
    assert!(images.len() as u64 >= frames / 2, "{} of {frames}", images.len());
    let field = |m: &prost_reflect::DynamicMessage, name: &str| m.get_field_by_name(name).expect(name).into_owned();
    let first = &images[0].msg;
    assert_eq!(field(first, "format").as_str(), Some("jpeg"));
    assert_eq!(field(first, "frame_id").as_str(), Some("camera"));
    let jpeg = field(first, "data").as_bytes().expect("bytes").to_vec();
    let img = opencv::imgcodecs::imdecode(
        &opencv::core::Vector::<u8>::from_slice(&jpeg),
        opencv::imgcodecs::IMREAD_UNCHANGED,
    )
    .expect("a JPEG");
    let calib = std::fs::read_to_string(common::path("fixtures/default/camera.toml")).expect("calibration");
    let width: i32 = calib
        .lines()
        .find_map(|l| l.strip_prefix("image_width = "))
        .and_then(|v| v.trim().parse().ok())
        .expect("image_width");
    assert_eq!(img.cols(), width);
    // Each frame's tags outlined on it: an annotation with the image's timestamp.
    let stamp = |m: &prost_reflect::DynamicMessage| {
        let ts = field(m, "timestamp");
        let ts = ts.as_message().expect("timestamp");
        (field(ts, "seconds").as_i64(), field(ts, "nanos").as_i32())
    };
    let annotations = &fox["/camera/annotations"];
    assert_eq!(annotations.len(), images.len(), "one per recorded image");
    let of_first = annotations
        .iter()
        .find(|a| stamp(&a.msg) == stamp(first))
        .expect("the first image's annotations");
    let outlines = field(&of_first.msg, "points");
    assert!(outlines.as_list().expect("points").len() >= 11, "tags outlined");
    // Foxglove knows the channel by its schema name.
    let stream = mcap::MessageStream::new(&bytes).expect("MCAP");
    let schema = stream
        .filter_map(Result::ok)
        .find(|m| m.channel.topic == "/camera/image")
        .and_then(|m| m.channel.schema.clone())
        .expect("schema");
    assert_eq!(schema.name, "foxglove.CompressedImage");
    // Without the flag, no frames.
    let plain = dir.path().join("plain.mcap");
    let out = record_replay(None, &plain, &[]);
    assert!(out.status.success());
    let fox = common::read_foxglove(&std::fs::read(&plain).expect("recording"));
    assert!(!fox.contains_key("/camera/image") && !fox.contains_key("/camera/annotations"));
}

/// A copy of recording `from` with message `n` of `/tracks` stamped at `t`.
fn restamp(from: &std::path::Path, to: &std::path::Path, n: usize, t: f64) {
    let bytes = std::fs::read(from).expect("recording");
    let mut out = std::io::BufWriter::new(std::fs::File::create(to).expect("create"));
    let mut w = mcap::WriteOptions::new()
        .use_chunks(false)
        .create(&mut out)
        .expect("writer");
    let mut seen = 0;
    for m in mcap::MessageStream::new(&bytes).expect("mcap") {
        let mut m = m.expect("message");
        if m.channel.topic == "/tracks" {
            if seen == n {
                let mut v: serde_json::Value = serde_json::from_slice(&m.data).expect("json");
                v["t"] = serde_json::json!(t);
                m.data = std::borrow::Cow::Owned(serde_json::to_vec(&v).expect("json"));
            }
            seen += 1;
        }
        w.write(&m).expect("write");
    }
    w.finish().expect("finish");
}

#[test]
fn recordings_with_times_out_of_order_are_refused_and_cut_ones_read_never_a_panic() {
    let dir = tempfile::tempdir().expect("tempdir");
    let good = dir.path().join("good.mcap");
    let out = record_replay(None, &good, &[]);
    assert!(out.status.success(), "{}", common::stderr(&out));
    let back = dir.path().join("back.mcap");
    restamp(&good, &back, 10, 0.01);
    let huge = dir.path().join("huge.mcap");
    restamp(&good, &huge, 10, 1e300);
    let replay_log = |file: &std::path::Path| {
        common::swarmrig(&[
            "replay",
            "--log",
            file.to_str().unwrap(),
            "--config",
            "configs/demo.toml",
            "--dry-run",
        ])
    };
    let report = |file: &std::path::Path| {
        let plots = dir.path().join("plots");
        common::swarmrig(&["report", file.to_str().unwrap(), "--out", plots.to_str().unwrap()])
    };
    for (file, says) in [(&back, "before the previous message"), (&huge, "is not in [0")] {
        for out in [replay_log(file), report(file)] {
            assert_eq!(out.status.code(), Some(2), "{}", common::stderr(&out));
            let err = common::stderr(&out);
            assert!(
                err.contains(says) && err.contains("/tracks") && err.contains(file.to_str().unwrap()),
                "{err}"
            );
            assert!(!common::stdout(&out).contains(" v="), "no robot was driven");
        }
    }
    // Cut anywhere (a killed session): read up to the last whole message.
    let bytes = std::fs::read(&good).expect("recording");
    for cut in [bytes.len() / 3, bytes.len() / 2, bytes.len() - 7] {
        let cut_file = dir.path().join(format!("cut-{cut}.mcap"));
        std::fs::write(&cut_file, &bytes[..cut]).expect("write");
        for out in [replay_log(&cut_file), report(&cut_file)] {
            assert!(
                out.status.code().is_some(),
                "killed by a signal: {}",
                common::stderr(&out)
            );
            assert!(!common::stderr(&out).contains("panicked"), "{}", common::stderr(&out));
        }
    }
}
