//! Bad lab configs are rejected by `swarmrig check-config` with exit code 2,
//! naming the file, line, column and field path. One case per kind of error.

use crate::common;

use common::{stderr, swarmrig, write};

/// A valid base config; each case edits it.
fn base() -> String {
    std::fs::read_to_string(common::path("configs/lab-12-epuck.toml")).unwrap()
}

fn check(text: &str) -> (i32, String) {
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "lab.toml", text);
    let out = swarmrig(&["check-config", p.to_str().unwrap()]);
    (out.status.code().unwrap_or(-1), stderr(&out))
}

/// Line (1-based) of the first occurrence of `needle` in `text`, skipping `skip` earlier ones.
fn line_of(text: &str, needle: &str, skip: usize) -> usize {
    text.lines()
        .enumerate()
        .filter(|(_, l)| l.contains(needle))
        .nth(skip)
        .map(|(i, _)| i + 1)
        .unwrap_or_else(|| panic!("{needle} not found"))
}

#[test]
fn the_shipped_configs_are_valid() {
    for cfg in ["configs/lab-12-epuck.toml", "configs/demo.toml"] {
        let out = swarmrig(&["check-config", cfg]);
        assert!(out.status.success(), "{cfg}: {}", stderr(&out));
        let text = common::stdout(&out);
        assert!(text.contains("robots     12"), "{text}");
        assert!(text.contains("epuck-12"), "{text}");
    }
}

/// The sweeps' decimation is listed as used (never finer than the
/// windows'), and a bad one is an error at its line.
#[test]
fn the_sweep_decimation_is_listed_and_checked() {
    let out = swarmrig(&["check-config", "configs/crowd-4k.toml"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = common::stdout(&out);
    assert!(text.contains("detector   tag36h11 decimate 3 (sweeps 3) "), "{text}");
    let dir = tempfile::tempdir().unwrap();
    for (windows, sweeps, listed) in [
        ("2.0", "3.0", "decimate 2 (sweeps 3) "),
        ("3.0", "2.0", "decimate 3 (sweeps 3) "),
    ] {
        let text = base().replace(
            "quad_decimate = 1.0",
            &format!("quad_decimate = {windows}\nsweep_decimate = {sweeps}"),
        );
        let p = write(dir.path(), "lab.toml", &text);
        let out = swarmrig(&["check-config", p.to_str().unwrap()]);
        assert!(common::stdout(&out).contains(listed), "{}", common::stdout(&out));
    }
    let text = base().replace("[detector]\n", "[detector]\nsweep_decimate = 0.5\n");
    let (code, err) = check(&text);
    assert_eq!(code, 2, "{err}");
    let line = line_of(&text, "sweep_decimate", 0);
    assert!(err.contains(&format!("lab.toml:{line}:")), "{err}");
    assert!(
        err.contains("detector.sweep_decimate") && err.contains("must be 1 or more"),
        "{err}"
    );
}

#[test]
fn unknown_key_is_an_error_with_location() {
    let text = base().replace("margin = 0.05", "margin = 0.05\nmargn = 0.1");
    let (code, err) = check(&text);
    assert_eq!(code, 2, "{err}");
    let line = line_of(&text, "margn", 0);
    assert!(err.contains(&format!("lab.toml:{line}:")), "{err}");
    assert!(err.contains("unknown field `margn`"), "{err}");
}

#[test]
fn unknown_key_in_a_robot_names_the_robot_path() {
    let text = base().replacen(
        "heading_offset_deg = 0.0",
        "heading_offset_deg = 0.0\ncolour = \"red\"",
        4,
    );
    let (code, err) = check(&text);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("robots[0].colour"), "{err}");
    assert!(
        err.contains(&format!("lab.toml:{}:", line_of(&text, "colour = \"red\"", 0))),
        "{err}"
    );
}

#[test]
fn duplicate_tag_ids_are_rejected() {
    let text = base().replace("tag = 3\n", "tag = 1\n");
    let (code, err) = check(&text);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("robots[3].tag"), "{err}");
    assert!(err.contains("duplicate tag id 1"), "{err}");
    assert!(err.contains("epuck-04"), "{err}");
    assert!(
        err.contains(&format!("lab.toml:{}:1", line_of(&text, "tag = 1", 1))),
        "{err}"
    );
}

#[test]
fn duplicate_robot_names_are_rejected() {
    let text = base().replace("name = \"epuck-05\"", "name = \"epuck-02\"");
    let (code, err) = check(&text);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("robots[4].name"), "{err}");
    assert!(err.contains("duplicate robot name `epuck-02`"), "{err}");
}

#[test]
fn a_robot_without_a_team_is_rejected() {
    let text = base().replacen("team = \"A\"\n", "", 3);
    let (code, err) = check(&text);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("robots[2].team"), "{err}");
    assert!(err.contains("robot `epuck-03` has no team"), "{err}");
    // Points at the robot's table, the nearest place that exists.
    assert!(
        err.contains(&format!("lab.toml:{}:", line_of(&text, "[[robots]]", 2))),
        "{err}"
    );
}

#[test]
fn a_robot_in_an_unknown_team_is_rejected() {
    let text = base().replacen("team = \"B\"", "team = \"C\"", 1);
    let (code, err) = check(&text);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("robots[6].team"), "{err}");
    assert!(err.contains("unknown team `C`"), "{err}");
}

#[test]
fn non_positive_sizes_are_rejected() {
    let text = base()
        .replace("width = 2.2", "width = 0.0")
        .replace("height = 1.2", "height = -1.0");
    let (code, err) = check(&text);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("arena.width: must be a positive number, got 0"), "{err}");
    assert!(err.contains("arena.height: must be a positive number, got -1"), "{err}");
    assert!(
        err.contains("(2 problems)"),
        "all problems at once, and no follow-on noise: {err}"
    );
}

#[test]
fn a_team_goal_outside_the_arena_is_rejected() {
    let text = base().replace("goal = [0.6, 0.6]", "goal = [2.5, 0.6]");
    let (code, err) = check(&text);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("teams[1].goal"), "{err}");
    assert!(err.contains("outside the arena"), "{err}");
    assert!(
        err.contains(&format!("lab.toml:{}:", line_of(&text, "goal = [2.5", 0))),
        "{err}"
    );
}

#[test]
fn wrong_types_and_syntax_errors_have_locations() {
    let text = base().replace("rate_hz = 20.0", "rate_hz = \"fast\"");
    let (code, err) = check(&text);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("controller.rate_hz"), "{err}");
    assert!(
        err.contains(&format!("lab.toml:{}:", line_of(&text, "rate_hz", 0))),
        "{err}"
    );

    let text = base().replace("[arena]", "[arena");
    let (code, err) = check(&text);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains(&format!("lab.toml:{}:", line_of(&text, "[arena", 0))),
        "{err}"
    );
}

#[test]
fn malformed_mac_address_and_adapter_overload_name_the_robot() {
    let text = base().replacen(
        "[robots.link]\nkind = \"serial\"\npath = \"/dev/rfcomm0\"",
        "[robots.link]\nkind = \"rfcomm\"\naddress = \"10:00:E8:AD:77\"",
        1,
    );
    let (code, err) = check(&text);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("robots[0].link.address"), "{err}");
    assert!(err.contains("epuck-01"), "{err}");

    let text = base().replace("adapter = \"hci1\"", "adapter = \"hci0\"");
    let (code, err) = check(&text);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("adapter `hci0` has 12 classic-Bluetooth robots"), "{err}");
}

#[test]
fn a_missing_file_is_exit_2_and_named() {
    let out = swarmrig(&["check-config", "no/such/lab.toml"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("no/such/lab.toml"), "{}", stderr(&out));
}

#[test]
fn swarm_controllers_take_params_and_reject_unknown_ones() {
    let text = base().replace(
        "kind = \"vgvo-social\"",
        "kind = \"vgvo-social\"\nparams = { omega = 5.0, shape = \"convex-hull\", max_neighbours = 8 }",
    );
    let (code, err) = check(&text);
    assert_eq!(code, 0, "{err}");

    let text = base().replace(
        "kind = \"vgvo-social\"",
        "kind = \"vgvo-social\"\nparams = { omgea = 5.0 }",
    );
    let (code, err) = check(&text);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("controller.params.omgea: unknown parameter"), "{err}");

    let text = base().replace(
        "kind = \"vgvo-social\"",
        "kind = \"vgvo-social\"\nparams = { samples = 0 }",
    );
    let (code, err) = check(&text);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("samples must be at least 1"), "{err}");

    let text = base().replace("kind = \"vgvo-social\"", "kind = \"teleport\"");
    let (code, err) = check(&text);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("controller.kind: unknown controller `teleport`"), "{err}");
}

#[test]
fn a_missing_serial_device_is_exit_2_naming_the_robot() {
    // The lab file puts epuck-01 on /dev/rfcomm0, which this machine lacks.
    assert!(
        !std::path::Path::new("/dev/rfcomm0").exists(),
        "test needs a machine without /dev/rfcomm0"
    );
    let out = common::swarmrig(&[
        "replay",
        "fixtures/default",
        "--config",
        "configs/lab-12-epuck.toml",
        "--speed",
        "max",
    ]);
    assert_eq!(out.status.code(), Some(2), "{}", common::stderr(&out));
    let err = common::stderr(&out);
    assert!(err.contains("epuck-01") && err.contains("/dev/rfcomm0"), "{err}");
}

#[test]
fn cameras_and_the_network_are_checked_and_listed() {
    let cameras = "\n[[cameras]]\nname = \"left\"\nsource = \"/dev/video0\"\ncalibration = \"left.toml\"\n\
                   \n[[cameras]]\nname = \"right\"\nsource = \"/dev/video1\"\ncalibration = \"right.toml\"\nremote = true\n\
                   \n[network]\nendpoint = \"tls/127.0.0.1:7447\"\nkeys = \"keys\"\n";
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "lab.toml", &(base() + cameras));
    let out = swarmrig(&["check-config", p.to_str().unwrap()]);
    let text = common::stdout(&out);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(
        text.contains("camera left (embedded): V4L2 device /dev/video0"),
        "{text}"
    );
    assert!(text.contains("camera right (node): V4L2 device /dev/video1"), "{text}");
    assert!(
        text.contains("network    zenoh tls/127.0.0.1:7447, multicast scouting off, clock tolerance 50 ms"),
        "{text}"
    );
    assert!(
        text.contains("server ") && text.contains("is missing: `swarmrig keys` makes it"),
        "{text}"
    );
    // `swarmrig keys` makes them, and check-config sees them.
    let out = swarmrig(&["keys", "--config", p.to_str().unwrap()]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(
        common::stdout(&out).contains("camera-right.key"),
        "{}",
        common::stdout(&out)
    );
    let text = common::stdout(&swarmrig(&["check-config", p.to_str().unwrap()]));
    assert!(
        text.contains(": server ok") && text.contains("camera-right: ok"),
        "{text}"
    );

    // Remote cameras over plain TCP, or without keys: refused, naming the field.
    let (code, err) = check(&(base() + cameras).replace("tls/", "tcp/"));
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("network.endpoint") && err.contains("must authenticate"),
        "{err}"
    );
    let (code, err) = check(&(base() + cameras).replace("keys = \"keys\"\n", ""));
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("network.keys") && err.contains("swarmrig keys"), "{err}");

    // A name that cannot be a key-expression chunk, a name used twice, an
    // endpoint that is not tls/HOST:PORT: each named by its field.
    let bad = (base() + cameras)
        .replace("name = \"left\"", "name = \"left/top\"")
        .replace("name = \"right\"", "name = \"left/top\"")
        .replace("tls/127.0.0.1:7447", "udp/127.0.0.1");
    let (code, err) = check(&bad);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("cameras[0].name") && err.contains("left/top"), "{err}");
    assert!(
        err.contains("cameras[1].name") && err.contains("defined twice"),
        "{err}"
    );
    assert!(
        err.contains("network.endpoint") && err.contains("tls/HOST:PORT"),
        "{err}"
    );
}

#[test]
fn a_camera_node_for_an_embedded_or_unknown_camera_and_a_fast_multi_camera_replay_are_refused() {
    let cameras = "\n[[cameras]]\nname = \"left\"\nsource = \"/dev/video0\"\ncalibration = \"left.toml\"\n";
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "lab.toml", &(base() + cameras));
    for (camera, expect) in [("left", "embedded"), ("middle", "no camera `middle`")] {
        let out = swarmrig(&["camera-node", "--config", p.to_str().unwrap(), "--camera", camera]);
        assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
        assert!(stderr(&out).contains(expect), "{}", stderr(&out));
    }
    // Several cameras are fused by capture time: they replay in real time only.
    let out = swarmrig(&["replay", "--config", p.to_str().unwrap(), "--dry-run", "--speed", "max"]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("real time only"), "{}", stderr(&out));
    assert!(common::stdout(&out).is_empty(), "no robot line");
}

#[test]
fn check_config_as_json_is_the_same_report() {
    let out = swarmrig(&["check-config", "configs/lab-12-epuck.toml", "--format", "json"]);
    assert!(out.status.success(), "{}", common::stderr(&out));
    let r: serde_json::Value = serde_json::from_str(&common::stdout(&out)).unwrap();
    assert_eq!(r["lab"], "reference-rig");
    assert_eq!(r["robots"].as_array().unwrap().len(), 12);
    assert_eq!(r["robots"][0]["link"], "serial /dev/rfcomm0 @115200", "{r}");
    assert!(
        r["camera"]["asked"]
            .as_str()
            .unwrap()
            .starts_with("1280×720 @ 30 fps MJPG; controls exposure = 8 ms"),
        "{r}"
    );
    assert_eq!(r["teams"][1]["robots"].as_array().unwrap().len(), 6);
    let text = common::stdout(&swarmrig(&["check-config", "configs/lab-12-epuck.toml"]));
    assert!(
        text.contains("camera     camera device 0, 1280×720 @ 30 fps MJPG; controls exposure = 8 ms"),
        "{text}"
    );
}
