//! The external controller end to end: the real binary as the server and
//! the real Python package (`python/swarmrig`, on the `eclipse-zenoh`
//! wheel, in `.venv`) as the controller, over the lab's local socket or
//! mutual TLS. The worlds here are faster than real time: a simulation
//! (`run --sim --speed max`) and a dry-run replay of the default footage;
//! `external_rig.rs` runs the rendered virtual rig in real time.
//!
//! Each test gives both processes its own `XDG_RUNTIME_DIR`, so that
//! sessions of one lab in parallel tests do not meet at one socket.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};

use crate::common;

/// The Python of the project's virtual environment (`scripts/setup` makes it).
pub fn python() -> PathBuf {
    let p = common::path(".venv/bin/python");
    assert!(
        p.is_file(),
        "{} is missing: run scripts/setup (it makes .venv and installs python/ into it)",
        p.display()
    );
    p
}

/// The server, started: `swarmrig ARGS` with its sockets under `runtime`.
pub fn server(args: &[&str], runtime: &Path) -> Child {
    Command::new(env!("CARGO_BIN_EXE_swarmrig"))
        .args(args)
        .current_dir(common::root())
        .env("RUST_LOG", "warn")
        .env("SWARMRIG_VIEW_PORT", "0")
        .env("XDG_RUNTIME_DIR", runtime)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start swarmrig")
}

/// A Python controller, started: `python SCRIPT ARGS` with its sockets under `runtime`.
pub fn controller(script: &str, args: &[&str], runtime: &Path) -> Child {
    Command::new(python())
        .arg(script)
        .args(args)
        .current_dir(common::root())
        .env("XDG_RUNTIME_DIR", runtime)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start python")
}

/// Wait for both; the server's output and the controller's.
pub fn finish(server: Child, controller: Child) -> (Output, Output) {
    let s = server.wait_with_output().expect("server");
    let c = controller.wait_with_output().expect("controller");
    (s, c)
}

/// The JSON summary, the last line of stdout.
pub fn summary(o: &Output) -> serde_json::Value {
    let out = common::stdout(o);
    let last = out.lines().last().unwrap_or_default();
    serde_json::from_str(last).unwrap_or_else(|e| panic!("summary: {e}: {last}\n{}", common::stderr(o)))
}

/// The virtual rig's config with its scenario replaced by `scenario` (its
/// robots' start poses and duration edited by `edit`), in `dir`.
pub fn rig_config(dir: &Path, edit: impl FnOnce(&mut toml_edit::DocumentMut)) -> PathBuf {
    let text = std::fs::read_to_string(common::path("fixtures/scenarios/virtual-rig.toml")).expect("scenario");
    let mut doc: toml_edit::DocumentMut = text.parse().expect("scenario toml");
    edit(&mut doc);
    common::write(dir, "scenario.toml", &doc.to_string());
    let lab = std::fs::read_to_string(common::path("configs/virtual-rig.toml")).expect("config");
    let calibration = common::path("calibration/virtual-rig.toml");
    let lab = lab
        .replace(
            "virtual:../fixtures/scenarios/virtual-rig.toml",
            "virtual:scenario.toml",
        )
        .replace("../calibration/virtual-rig.toml", calibration.to_str().expect("utf-8"));
    common::write(dir, "lab.toml", &lab)
}

/// Place the scenario's twelve robots (tags 0–5 team A, 6–11 team B) at
/// `place(index)`.
pub fn place_robots(doc: &mut toml_edit::DocumentMut, place: impl Fn(usize) -> (f64, f64)) {
    let robots = doc["robots"].as_array_of_tables_mut().expect("robots");
    for (i, r) in robots.iter_mut().enumerate() {
        let (x, y) = place(i);
        r["motion"]["x"] = toml_edit::value(x);
        r["motion"]["y"] = toml_edit::value(y);
    }
}

/// A mixed start: teams interleaved on a 3 × 4 checkerboard in the middle
/// of the floor (not the layout the example's parameters were chosen on).
pub fn checkerboard(i: usize) -> (f64, f64) {
    // Robot i of team A (i < 6) or B: A on the black squares, B on the white.
    let (team, k) = (i / 6, i % 6);
    let slot = 2 * k + (k / 2 + team) % 2;
    let (col, row) = (slot % 4, slot / 4);
    (0.72 + 0.25 * col as f64, 0.33 + 0.27 * row as f64)
}

#[test]
fn go_to_goal_in_python_brings_both_teams_home_in_simulation() {
    let run = tempfile::tempdir().expect("tempdir");
    let srv = server(
        &[
            "run",
            "--config",
            "configs/virtual-rig.toml",
            "--controller",
            "external",
            "--sim",
            "--speed",
            "max",
            "--no-view",
            "--format",
            "json",
        ],
        run.path(),
    );
    let ctl = controller("examples/go_to_goal.py", &["configs/virtual-rig.toml"], run.path());
    let (s, c) = finish(srv, ctl);
    assert!(s.status.success(), "{}", common::stderr(&s));
    assert!(
        c.status.success(),
        "the script ends when the session does: {}",
        common::stderr(&c)
    );
    let sum = summary(&s);
    assert_eq!(sum["controller"], "external");
    let rig = &sum["rig"];
    assert_eq!(rig["reached_goal"], 12, "{rig}");
    assert_eq!(rig["at_goal_at_end"], 12, "{rig}");
    assert_eq!(
        (rig["collisions"].as_u64(), rig["boundary_violations"].as_u64()),
        (Some(0), Some(0)),
        "{rig}"
    );
    // The server waited for the script (start-up), so nearly every tick was answered.
    let ext = &sum["external"];
    let (asked, answered) = (ext["asked"].as_u64().unwrap(), ext["answered"].as_u64().unwrap());
    assert!(asked > 200 && answered * 100 >= asked * 98, "{ext}");
    assert!(
        sum["refused"].get("controller-over-speed").is_none(),
        "the example keeps the limits: {sum}"
    );
}

#[test]
fn segclu_in_python_segregates_interleaved_teams_in_simulation() {
    let dir = tempfile::tempdir().expect("tempdir");
    let config = rig_config(dir.path(), |doc| {
        place_robots(doc, checkerboard);
        doc["duration"] = toml_edit::value(30.0);
    });
    let truth = dir.path().join("truth.csv");
    let config_s = config.to_str().expect("utf-8");
    let srv = server(
        &[
            "run",
            "--config",
            config_s,
            "--controller",
            "external",
            "--sim",
            "--speed",
            "max",
            "--no-view",
            "--format",
            "json",
            "--truth",
            truth.to_str().expect("utf-8"),
        ],
        dir.path(),
    );
    let ctl = controller("examples/segclu.py", &[config_s], dir.path());
    let (s, c) = finish(srv, ctl);
    assert!(s.status.success(), "{}", common::stderr(&s));
    assert!(c.status.success(), "{}", common::stderr(&c));
    let sum = summary(&s);
    let rig = &sum["rig"];
    assert_eq!(
        (rig["collisions"].as_u64(), rig["boundary_violations"].as_u64()),
        (Some(0), Some(0)),
        "{rig}"
    );
    // Eq. 4.16 from the simulator's ground truth: broken at the start
    // (interleaved), held by a clear margin at the end.
    let frames = crate::virtual_rig::read_truth(&truth);
    let (first, last) = (frames.values().next().unwrap(), frames.values().last().unwrap());
    let (aa, bb, ab) = crate::virtual_rig::d_avg(first);
    assert!(ab <= aa.max(bb) + 0.01, "the start is mixed: {aa:.3} {bb:.3} {ab:.3}");
    let (aa, bb, ab) = crate::virtual_rig::d_avg(last);
    assert!(
        ab > 1.5 * aa.max(bb),
        "segregated at the end: d_AA {aa:.3}, d_BB {bb:.3}, d_AB {ab:.3}"
    );
    let ext = &sum["external"];
    assert!(
        ext["answered"].as_u64().unwrap() * 100 >= ext["asked"].as_u64().unwrap() * 98,
        "{ext}"
    );
}

/// A dry-run replay of the default footage driven by `tests/python/scripted.py ARGS`:
/// the server's commands (JSON lines), its summary, and the script's log.
fn scripted_replay(args: &[&str]) -> (Vec<serde_json::Value>, serde_json::Value, Vec<serde_json::Value>) {
    let run = tempfile::tempdir().expect("tempdir");
    let log = run.path().join("log.jsonl");
    let mut full = vec!["configs/demo.toml", "--log", log.to_str().expect("utf-8")];
    full.extend_from_slice(args);
    // The script first: it waits for the server's socket, so no world is missed for want of it.
    let ctl = controller("tests/python/scripted.py", &full, run.path());
    std::thread::sleep(std::time::Duration::from_millis(300));
    let srv = server(
        &[
            "replay",
            "fixtures/default",
            "--config",
            "configs/demo.toml",
            "--dry-run",
            "--controller",
            "external",
            "--speed",
            "max",
            "--no-view",
            "--format",
            "json",
        ],
        run.path(),
    );
    let (s, c) = finish(srv, ctl);
    assert!(s.status.success(), "{}", common::stderr(&s));
    assert!(c.status.success(), "{}", common::stderr(&c));
    let commands = common::json_commands(&common::stdout(&s));
    let log: Vec<serde_json::Value> = std::fs::read_to_string(&log)
        .expect("log")
        .lines()
        .map(|l| serde_json::from_str(l).expect("log line"))
        .collect();
    (commands, summary(&s), log)
}

/// The commands of the tick at time `t` (seconds), by robot.
fn at(commands: &[serde_json::Value], t: f64) -> Vec<&serde_json::Value> {
    commands
        .iter()
        .filter(|c| (c["t"].as_f64().unwrap() - t).abs() < 1e-6)
        .collect()
}

#[test]
fn a_silent_controller_holds_every_robot_at_once_and_answering_again_resumes() {
    let (commands, sum, log) = scripted_replay(&["--silent", "6", "5"]);
    let did = |what: &str| -> Vec<f64> {
        log.iter()
            .filter(|l| l["did"] == what)
            .map(|l| l["t"].as_f64().unwrap())
            .collect()
    };
    let silent = did("silent");
    assert_eq!(silent.len(), 5, "{log:?}");
    // Every tick the script left unanswered stopped every robot (the ones
    // the footage has lost are stopped as lost): held within that very
    // tick, after the deadline, not one tick later.
    for t in &silent {
        let tick = at(&commands, *t);
        assert!(tick.len() >= 12, "t = {t}: {tick:?}");
        for c in &tick {
            assert_eq!(c["kind"], "stop", "t = {t}: {c}");
            assert!(c["reason"] == "controller-late" || c["reason"] == "lost", "{c}");
        }
    }
    // Answering again: the ticks after the silence drive (nearly all: an
    // answer may miss its deadline on a loaded machine, and is then a stop).
    let resumed: Vec<f64> = did("answered").into_iter().filter(|t| *t > silent[4]).collect();
    let driving = resumed
        .iter()
        .filter(|t| at(&commands, **t).iter().any(|c| c["kind"] == "drive"))
        .count();
    assert!(
        resumed.len() > 10 && driving * 10 >= resumed.len() * 9,
        "{driving} of {}",
        resumed.len()
    );
    let ext = &sum["external"];
    assert!(ext["late"].as_u64().unwrap() >= 5, "{ext}");
    assert!(sum["safety_stops"]["controller-late"].as_u64().unwrap() >= 11, "{sum}");
}

#[test]
fn nan_unknown_names_and_excess_speed_are_refused_or_clamped_and_counted() {
    let (commands, sum, log) = scripted_replay(&["--bad", "4", "3"]);
    let bad: Vec<f64> = log
        .iter()
        .filter(|l| l["did"] == "bad")
        .map(|l| l["t"].as_f64().unwrap())
        .collect();
    assert_eq!(bad.len(), 3, "{log:?}");
    let refused = &sum["refused"];
    for reason in [
        "controller-non-finite",
        "controller-unknown-robot",
        "controller-over-speed",
    ] {
        assert!(refused[reason].as_u64().unwrap_or(0) >= 1, "{reason}: {sum}");
    }
    // Demo limits (configs/demo.toml): max_speed 0.1 m/s whatever was asked
    // (5 m/s). The drive's feedback linearisation realises the clamped
    // planar velocity with a forward speed a few per cent off it in
    // transients; 10 % bounds that, fifty times below what was asked.
    for c in commands.iter().filter(|c| c["kind"] == "drive") {
        assert!(c["v"].as_f64().unwrap().abs() <= 0.11, "{c}");
    }
    // The NaN robot was held; the 5 m/s one drove (clamped).
    for t in &bad {
        let tick = at(&commands, *t);
        let of = |name: &str| tick.iter().find(|c| c["robot"] == name).copied();
        let first = of("epuck-01").expect("epuck-01");
        assert_eq!(
            (&first["kind"], &first["reason"]),
            (&"stop".into(), &"controller-refused".into()),
            "{first}"
        );
        let second = of("epuck-02").expect("epuck-02");
        assert!(
            second["kind"] == "drive" || second["reason"] == "controller-late",
            "{second}"
        );
    }
}

#[test]
fn a_second_session_of_the_lab_is_refused_before_any_robot_moves() {
    let run = tempfile::tempdir().expect("tempdir");
    let args = [
        "replay",
        "fixtures/default",
        "--config",
        "configs/demo.toml",
        "--dry-run",
        "--controller",
        "external",
        "--speed",
        "1",
        "--no-view",
    ];
    let first = server(&args, run.path());
    let socket = run.path().join("swarmrig/demo.sock");
    let started = std::time::Instant::now();
    while !socket.exists() && started.elapsed().as_secs() < 20 {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let second = server(&args, run.path()).wait_with_output().expect("second");
    let err = common::stderr(&second);
    assert_eq!(second.status.code(), Some(2), "{err}");
    assert!(err.contains("another session of lab `demo` is running"), "{err}");
    assert!(
        !common::stdout(&second).lines().any(|l| l.contains("drive")),
        "no robot moved"
    );
    let first = first.wait_with_output().expect("first");
    assert!(first.status.success(), "{}", common::stderr(&first));
    assert!(!socket.exists(), "the socket is removed at the end");
}

/// The demo lab with its controller on another computer: `tls/127.0.0.1:PORT`
/// and the lab's keys (made by `swarmrig keys`) in `dir/keys`.
fn remote_lab(dir: &Path) -> PathBuf {
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free port")
        .port();
    let demo = std::fs::read_to_string(common::path("configs/demo.toml")).expect("demo");
    let root = common::root();
    let text = demo
        .replace("../fixtures/", &format!("{}/fixtures/", root.display()))
        .replace("../calibration/", &format!("{}/calibration/", root.display()))
        + &format!("\n[network]\nkeys = \"keys\"\n\n[controller.external]\nendpoint = \"tls/127.0.0.1:{port}\"\n");
    let config = common::write(dir, "lab.toml", &text);
    let keys = common::swarmrig(&["keys", "--config", config.to_str().expect("utf-8")]);
    assert!(keys.status.success(), "{}", common::stderr(&keys));
    assert!(
        common::stdout(&keys).contains("controller.pem"),
        "{}",
        common::stdout(&keys)
    );
    config
}

/// A dry-run replay of the default footage on `config`, with `tests/python/scripted.py`
/// as its controller on `client_config`: the server's summary, how many
/// worlds the script answered, and whether the script ended by itself
/// (connected, then heard the end or nothing for its 10 s of silence) rather
/// than still trying to connect.
fn remote_replay(config: &Path, client_config: &Path, runtime: &Path) -> (serde_json::Value, usize, bool) {
    let log = runtime.join("log.jsonl");
    let ctl = controller(
        "tests/python/scripted.py",
        &[
            client_config.to_str().expect("utf-8"),
            "--log",
            log.to_str().expect("utf-8"),
        ],
        runtime,
    );
    std::thread::sleep(std::time::Duration::from_millis(300));
    let srv = server(
        &[
            "replay",
            "fixtures/default",
            "--config",
            config.to_str().expect("utf-8"),
            "--dry-run",
            "--controller",
            "external",
            "--speed",
            "2",
            "--no-view",
            "--format",
            "json",
        ],
        runtime,
    );
    let s = srv.wait_with_output().expect("server");
    assert!(s.status.success(), "{}", common::stderr(&s));
    // A script the server never let in waits for worlds until its silence runs out.
    let mut ctl = ctl;
    let started = std::time::Instant::now();
    let mut ended = None;
    while ended.is_none() && started.elapsed().as_secs() < 15 {
        std::thread::sleep(std::time::Duration::from_millis(50));
        ended = ctl.try_wait().expect("wait");
    }
    let _ = ctl.kill();
    let _ = ctl.wait();
    let answered = std::fs::read_to_string(&log)
        .unwrap_or_default()
        .lines()
        .filter(|l| l.contains("answered"))
        .count();
    (summary(&s), answered, ended.is_some_and(|e| e.success()))
}

#[test]
fn a_remote_controller_answers_over_mutual_tls_with_the_labs_controller_certificate() {
    let dir = tempfile::tempdir().expect("tempdir");
    let config = remote_lab(dir.path());
    let (sum, answered, ended) = remote_replay(&config, &config, dir.path());
    assert!(ended, "the script saw the session's end");
    let ext = &sum["external"];
    assert!(answered > 10, "{answered}: {sum}");
    assert!(ext["answered"].as_u64().unwrap() > 10, "{ext}");
}

#[test]
fn a_client_with_another_identity_or_another_labs_keys_gets_no_world_and_moves_nothing() {
    let dir = tempfile::tempdir().expect("tempdir");
    let config = remote_lab(dir.path());
    // The lab's CA signed it, but it is a camera node's identity: the
    // access control lets only `controller` read worlds and answer.
    let keys = dir.path().join("keys");
    swarmrig::keys::ensure(&keys, &[swarmrig::keys::Identity::Camera("left".into())], &[]).expect("camera keys");
    let impostor = dir.path().join("impostor");
    std::fs::create_dir_all(impostor.join("keys")).expect("dir");
    for (from, to) in [
        ("ca.pem", "ca.pem"),
        ("camera-left.pem", "controller.pem"),
        ("camera-left.key", "controller.key"),
    ] {
        std::fs::copy(keys.join(from), impostor.join("keys").join(to)).expect("copy");
    }
    let client = common::write(
        &impostor,
        "lab.toml",
        &std::fs::read_to_string(&config).expect("config"),
    );
    let (sum, answered, connected) = remote_replay(&config, &client, dir.path());
    assert!(connected, "its TLS handshake succeeded (the same authority)");
    assert_eq!(answered, 0, "{sum}");
    assert_eq!(sum["external"]["answered"], 0, "{sum}");
    // Every command the controller would have given is a stop.
    assert!(sum["safety_stops"]["controller-late"].as_u64().unwrap() >= 12, "{sum}");

    // Another lab's authority: the TLS handshake fails.
    let other = dir.path().join("other");
    std::fs::create_dir_all(&other).expect("dir");
    let other_config = common::write(&other, "lab.toml", &std::fs::read_to_string(&config).expect("config"));
    let made = common::swarmrig(&["keys", "--config", other_config.to_str().expect("utf-8")]);
    assert!(made.status.success(), "{}", common::stderr(&made));
    let (sum, answered, connected) = remote_replay(&config, &other_config, dir.path());
    assert!(!connected, "no session with another lab's authority");
    assert_eq!(answered, 0, "{sum}");
    assert_eq!(sum["external"]["answered"], 0, "{sum}");
}

#[test]
fn an_external_controller_beside_vgvo_drives_its_team_only() {
    let dir = tempfile::tempdir().expect("tempdir");
    let config = rig_config(dir.path(), |_| {});
    let text = std::fs::read_to_string(&config).expect("config") + "\n[controller.external]\nteams = [\"B\"]\n";
    let config = common::write(dir.path(), "lab.toml", &text);
    let config = config.to_str().expect("utf-8");
    let srv = server(
        &[
            "run",
            "--config",
            config,
            "--sim",
            "--speed",
            "max",
            "--no-view",
            "--format",
            "json",
        ],
        dir.path(),
    );
    let ctl = controller("examples/go_to_goal.py", &[config], dir.path());
    let (s, c) = finish(srv, ctl);
    assert!(s.status.success(), "{}", common::stderr(&s));
    assert!(c.status.success(), "{}", common::stderr(&c));
    let sum = summary(&s);
    assert_eq!(sum["controller"], "vgvo", "the built-in controller drives team A");
    let rig = &sum["rig"];
    assert_eq!(rig["reached_goal"], 12, "{rig}");
    assert_eq!(
        (rig["collisions"].as_u64(), rig["boundary_violations"].as_u64()),
        (Some(0), Some(0)),
        "{rig}"
    );
    // The script was shown only team B as its robots, and answered for them alone.
    assert!(sum["refused"].get("controller-not-its-robot").is_none(), "{sum}");
    let ext = &sum["external"];
    assert!(
        ext["answered"].as_u64().unwrap() * 100 >= ext["asked"].as_u64().unwrap() * 98,
        "{ext}"
    );
}
