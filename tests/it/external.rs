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

/// `swarmrig ARGS --no-view --format json` with `SCRIPT SCRIPT_ARGS` as its
/// controller, both with their sockets under `runtime`: both must succeed
/// (the script ends when the session does); the server's summary.
pub fn session(args: &[&str], script: &str, script_args: &[&str], runtime: &Path) -> serde_json::Value {
    let mut args = args.to_vec();
    args.extend(["--no-view", "--format", "json"]);
    let srv = server(&args, runtime);
    let ctl = controller(script, script_args, runtime);
    let (s, c) = finish(srv, ctl);
    assert!(s.status.success(), "{}", common::stderr(&s));
    assert!(
        c.status.success(),
        "the script ends with the session: {}",
        common::stderr(&c)
    );
    summary(&s)
}

/// By the ground truth: every one of the 12 robots reached its goal region and is in it at the end.
pub fn assert_all_home(sum: &serde_json::Value) {
    let rig = &sum["rig"];
    let home = (rig["reached_goal"].as_u64(), rig["at_goal_at_end"].as_u64());
    assert_eq!(home, (Some(12), Some(12)), "{rig}");
}

/// By the ground truth: no collision, no robot out of the arena.
pub fn assert_safe(sum: &serde_json::Value) {
    let rig = &sum["rig"];
    let found = (rig["collisions"].as_u64(), rig["boundary_violations"].as_u64());
    assert_eq!(found, (Some(0), Some(0)), "{rig}");
}

/// More than `min_asked` ticks waited for the script, at least `percent` % answered in time.
pub fn assert_answered(sum: &serde_json::Value, min_asked: u64, percent: u64) {
    let ext = &sum["external"];
    let (asked, answered) = (ext["asked"].as_u64().unwrap(), ext["answered"].as_u64().unwrap());
    assert!(asked > min_asked && answered * 100 >= asked * percent, "{ext}");
}

#[test]
fn go_to_goal_in_python_brings_both_teams_home_in_simulation() {
    let run = tempfile::tempdir().expect("tempdir");
    let lab = "configs/virtual-rig.toml";
    let args = [
        "run",
        "--config",
        lab,
        "--controller",
        "external",
        "--sim",
        "--speed",
        "max",
    ];
    let sum = session(&args, "examples/go_to_goal.py", &[lab], run.path());
    assert_eq!(sum["controller"], "external");
    assert_all_home(&sum);
    assert_safe(&sum);
    // The session waited for the script, then for each answer (a lock step).
    assert_answered(&sum, 200, 98);
    for reason in ["controller-over-speed", "controller-over-accel"] {
        assert!(
            sum["refused"].get(reason).is_none(),
            "the example keeps the limits: {sum}"
        );
    }
}

#[test]
fn segclu_in_python_segregates_interleaved_teams_in_simulation() {
    let dir = tempfile::tempdir().expect("tempdir");
    let config = rig_config(dir.path(), |doc| {
        place_robots(doc, checkerboard);
        doc["duration"] = toml_edit::value(30.0);
    });
    let truth = dir.path().join("truth.csv");
    let (lab, truth_s) = (config.to_str().expect("utf-8"), truth.to_str().expect("utf-8"));
    let args = [
        "run",
        "--config",
        lab,
        "--controller",
        "external",
        "--sim",
        "--speed",
        "max",
        "--truth",
        truth_s,
    ];
    let sum = session(&args, "examples/segclu.py", &[lab], dir.path());
    assert_safe(&sum);
    assert_answered(&sum, 200, 98);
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
}

/// The demo lab (`configs/demo.toml`, the default footage) with `extra`
/// appended, in `dir`.
fn demo_lab(dir: &Path, extra: &str) -> PathBuf {
    let demo = std::fs::read_to_string(common::path("configs/demo.toml")).expect("demo");
    let root = common::root();
    let text = demo
        .replace("../fixtures/", &format!("{}/fixtures/", root.display()))
        .replace("../calibration/", &format!("{}/calibration/", root.display()))
        + extra;
    common::write(dir, "lab.toml", &text)
}

/// A dry-run replay of the default footage on the lab `config` at `--speed
/// max`, driven by `tests/python/scripted.py ARGS`: the server's commands
/// (JSON lines), its summary, and the script's log; with `external` on
/// `--controller external`. The replay waits for
/// the script to connect, and at `--speed max` for each answer (a lock step).
fn scripted_replay(
    config: &Path,
    external: bool,
    args: &[&str],
) -> (Vec<serde_json::Value>, serde_json::Value, Vec<serde_json::Value>) {
    let run = tempfile::tempdir().expect("tempdir");
    let log = run.path().join("log.jsonl");
    let config = config.to_str().expect("utf-8");
    let mut full = vec![config, "--log", log.to_str().expect("utf-8")];
    full.extend_from_slice(args);
    let ctl = controller("tests/python/scripted.py", &full, run.path());
    let mut replay = vec![
        "replay",
        "fixtures/default",
        "--config",
        config,
        "--dry-run",
        "--speed",
        "max",
        "--no-view",
        "--format",
        "json",
    ];
    if external {
        replay.extend(["--controller", "external"]);
    }
    let srv = server(&replay, run.path());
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
    let (commands, sum, log) = scripted_replay(&common::path("configs/demo.toml"), true, &["--silent", "6", "5"]);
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
    // The replay waited for the script and, at --speed max, for each
    // answer: the silent ticks are the late ones (one more, if an answer
    // took longer than the lock step's second on a loaded machine).
    let late = sum["external"]["late"].as_u64().unwrap();
    assert!((5..=6).contains(&late), "{sum}");
    assert!(sum["safety_stops"]["controller-late"].as_u64().unwrap() >= 11, "{sum}");
}

#[test]
fn nan_unknown_names_and_excess_speed_are_refused_or_clamped_and_counted() {
    let (commands, sum, log) = scripted_replay(&common::path("configs/demo.toml"), true, &["--bad", "4", "3"]);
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
    // The NaN robot was held; the 5 m/s one drove (clamped). A bad answer
    // that missed its deadline (the whole tick late) says nothing either way.
    let mut judged = 0;
    for t in &bad {
        let tick = at(&commands, *t);
        let of = |name: &str| tick.iter().find(|c| c["robot"] == name).copied();
        let first = of("epuck-01").expect("epuck-01");
        if first["reason"] == "controller-late" {
            continue;
        }
        judged += 1;
        assert_eq!(
            (&first["kind"], &first["reason"]),
            (&"stop".into(), &"controller-refused".into()),
            "{first}"
        );
        let second = of("epuck-02").expect("epuck-02");
        assert_eq!(second["kind"], "drive", "{second}");
    }
    assert!(judged >= 2, "{judged} of the bad answers in time");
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
    let log = run.path().join("log.jsonl");
    let script = controller(
        "tests/python/scripted.py",
        &["configs/demo.toml", "--log", log.to_str().expect("utf-8")],
        run.path(),
    );
    let socket = run.path().join("swarmrig/demo.sock");
    let started = std::time::Instant::now();
    while !socket.exists() && started.elapsed().as_secs() < 20 {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let mut json = args.to_vec();
    json.extend(["--format", "json"]);
    let second = server(&json, run.path()).wait_with_output().expect("second");
    let err = common::stderr(&second);
    assert_eq!(second.status.code(), Some(2), "{err}");
    assert!(err.contains("another session of lab `demo` is running"), "{err}");
    for line in common::stdout(&second).lines() {
        let c: serde_json::Value = serde_json::from_str(line).expect("a JSON command line");
        assert_eq!(c["kind"], "stop", "no robot moved: {line}");
    }
    let (first, script) = finish(first, script);
    assert!(script.status.success(), "{}", common::stderr(&script));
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
    let config = demo_lab(
        dir,
        // A script that never gets in is waited for 3 s, not 30.
        &format!("\n[network]\nkeys = \"keys\"\n\n[controller.external]\nendpoint = \"tls/127.0.0.1:{port}\"\nwait_s = 3.0\n"),
    );
    let keys = common::swarmrig(&["keys", "--config", config.to_str().expect("utf-8")]);
    assert!(keys.status.success(), "{}", common::stderr(&keys));
    assert!(
        common::stdout(&keys).contains("controller.pem"),
        "{}",
        common::stdout(&keys)
    );
    config
}

/// How a remote script fared: its log, and whether it ended by itself
/// (connected, then saw the end or its 10 s of silence) rather than still
/// trying to connect when it was stopped, with its stderr.
struct Remote {
    log: Vec<serde_json::Value>,
    ended_by_itself: bool,
    stderr: String,
}

/// A dry-run replay of the default footage on `config`, with
/// `tests/python/scripted.py` as its controller on `client_config`: the
/// server's summary and how the script fared. Without a script the replay
/// starts after its 30 s wait, so this takes a while for a script that
/// never gets in.
fn remote_replay(config: &Path, client_config: &Path, runtime: &Path) -> (serde_json::Value, Remote) {
    let log = runtime.join(format!("log-{}.jsonl", rand_suffix()));
    let ctl = controller(
        "tests/python/scripted.py",
        &[
            client_config.to_str().expect("utf-8"),
            "--log",
            log.to_str().expect("utf-8"),
        ],
        runtime,
    );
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
    let mut ctl = ctl;
    let started = std::time::Instant::now();
    let mut ended = None;
    while ended.is_none() && started.elapsed().as_secs() < 15 {
        std::thread::sleep(std::time::Duration::from_millis(50));
        ended = ctl.try_wait().expect("wait");
    }
    let _ = ctl.kill();
    let out = ctl.wait_with_output().expect("script");
    let log = std::fs::read_to_string(&log)
        .unwrap_or_default()
        .lines()
        .map(|l| serde_json::from_str(l).expect("log line"))
        .collect();
    let remote = Remote {
        log,
        ended_by_itself: ended.is_some_and(|e| e.success()),
        stderr: common::stderr(&out),
    };
    (summary(&s), remote)
}

/// A name part no other call in this process uses.
fn rand_suffix() -> u64 {
    static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
}

fn answered(r: &Remote) -> usize {
    r.log.iter().filter(|l| l["did"] == "answered").count()
}

#[test]
fn a_remote_controller_answers_over_mutual_tls_with_the_labs_controller_certificate() {
    let dir = tempfile::tempdir().expect("tempdir");
    let config = remote_lab(dir.path());
    let (sum, remote) = remote_replay(&config, &config, dir.path());
    assert!(answered(&remote) > 10, "{sum}");
    assert!(sum["external"]["answered"].as_u64().unwrap() > 10, "{sum}");
    // The end came as the server's message (a tick past the last), not as silence.
    let end = remote.log.last().expect("log");
    assert!(end["did"] == "ended" && end["tick"].is_u64(), "{end}");
    assert!(remote.ended_by_itself, "{}", remote.stderr);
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
    let text = std::fs::read_to_string(&config).expect("config");
    let client = common::write(&impostor, "lab.toml", &text);
    let (sum, remote) = remote_replay(&config, &client, dir.path());
    assert!(
        remote.ended_by_itself,
        "its TLS session opened (the same authority), then no world came: {}",
        remote.stderr
    );
    assert_eq!(remote.log.len(), 1, "nothing but its end: {:?}", remote.log);
    assert!(remote.log[0]["tick"].is_null(), "the end was silence: {:?}", remote.log);
    assert_eq!(sum["external"]["answered"], 0, "{sum}");
    assert!(sum["safety_stops"]["controller-late"].as_u64().unwrap() >= 12, "{sum}");

    // Another lab's authority: no TLS session at all; the script is still
    // trying to connect when it is stopped.
    let other = dir.path().join("other");
    std::fs::create_dir_all(&other).expect("dir");
    let other_config = common::write(&other, "lab.toml", &text);
    let made = common::swarmrig(&["keys", "--config", other_config.to_str().expect("utf-8")]);
    assert!(made.status.success(), "{}", common::stderr(&made));
    let (sum, remote) = remote_replay(&config, &other_config, dir.path());
    assert!(
        !remote.ended_by_itself && remote.log.is_empty(),
        "{:?} {}",
        remote.log,
        remote.stderr
    );
    assert!(
        !remote.stderr.contains("Error"),
        "it failed for another reason: {}",
        remote.stderr
    );
    assert_eq!(sum["external"]["answered"], 0, "{sum}");
}

#[test]
fn an_external_controller_beside_vgvo_drives_its_team_only() {
    // The outcome: VGVO brings team A across, the script team B, no collision.
    let dir = tempfile::tempdir().expect("tempdir");
    let config = rig_config(dir.path(), |_| {});
    let text = std::fs::read_to_string(&config).expect("config") + "\n[controller.external]\nteams = [\"B\"]\n";
    let config = common::write(dir.path(), "lab.toml", &text);
    let lab = config.to_str().expect("utf-8");
    let sum = session(
        &["run", "--config", lab, "--sim", "--speed", "max"],
        "examples/go_to_goal.py",
        &[lab],
        dir.path(),
    );
    assert_eq!(
        sum["controller"], "vgvo-social",
        "the built-in controller drives team A"
    );
    assert_eq!(sum["rig"]["reached_goal"], 12, "{sum}");
    assert_safe(&sum);
    assert_answered(&sum, 100, 98);

    // Who drives whom: the script is given team B's six robots only, and
    // while it is silent they stop while VGVO keeps team A driving.
    let lab = demo_lab(dir.path(), "\n[controller.external]\nteams = [\"B\"]\n");
    let (commands, sum, log) = scripted_replay(&lab, false, &["--silent", "6", "5"]);
    let team_b: Vec<String> = (7..=12).map(|i| format!("epuck-{i:02}")).collect();
    for l in log.iter().filter(|l| l["did"] != "ended") {
        let robots: Vec<String> = serde_json::from_value(l["robots"].clone()).expect("robots");
        assert_eq!(robots, team_b, "{l}");
    }
    let silent: Vec<f64> = log
        .iter()
        .filter(|l| l["did"] == "silent")
        .map(|l| l["t"].as_f64().unwrap())
        .collect();
    assert_eq!(silent.len(), 5, "{log:?}");
    for t in &silent {
        for c in at(&commands, *t) {
            let b = team_b.iter().any(|n| c["robot"] == n.as_str());
            if b {
                assert!(c["reason"] == "controller-late" || c["reason"] == "lost", "{c}");
            }
        }
        let a_driving = at(&commands, *t)
            .iter()
            .filter(|c| c["kind"] == "drive" && !team_b.iter().any(|n| c["robot"] == n.as_str()))
            .count();
        assert!(a_driving >= 4, "VGVO drives team A at t = {t}: {a_driving}");
    }
    assert!(sum["refused"].get("controller-not-its-robot").is_none(), "{sum}");
}
