//! The external controller's cost (`cargo bench --bench external`), with the
//! real Python package (`.venv`, `scripts/setup`) on the lab's local socket.
//!
//! 1. Round trip server → Python → server with 12 robots (the virtual rig's
//!    lab): each tick's world published, `examples/go_to_goal.py` answering,
//!    the answer parsed and gated (`Bridge::exchange`). Target: p99 ≤ 5 ms.
//!    Baseline in the same run: the whole in-process tick of the built-in
//!    controller (VGVO) on the same world.
//! 2. Simulation with 100 robots (two teams of 50 crossing a 6 m × 4 m
//!    floor, `sim` robots integrated by the control loop's commands):
//!    ticks per second with `examples/go_to_goal.py` answering, against the
//!    same controller written in Rust ([`go_to_goal`], a line-by-line port)
//!    answering the same world message in process.
//!
//! Without `--bench`, or with `SWARMRIG_BENCH_QUICK=1`, it is shortened to a
//! smoke run.

mod support;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use swarmrig::bridge::Bridge;
use swarmrig::config::{self, Overrides, Settings};
use swarmrig::control::external::{VelocitiesMsg, WorldMsg};
use swarmrig::geometry::{Pose2, Vec2};
use swarmrig::link::sim::{SimParams, SimWorld};
use swarmrig::link::Command as LinkCommand;
use swarmrig::runtime::control_loop::ControlLoop;
use swarmrig::runtime::summary::percentile;
use swarmrig::vision::Track;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The virtual rig's lab file as `lab`, with `robots` robots per team on a
/// `width` × `height` floor when given.
fn lab_file(dir: &Path, lab: &str, per_team: Option<usize>) -> PathBuf {
    let text = std::fs::read_to_string(root().join("configs/virtual-rig.toml")).expect("config");
    let rig = root().join("fixtures/scenarios/virtual-rig.toml");
    let calibration = root().join("calibration/virtual-rig.toml");
    let mut text = text
        .replace("name = \"virtual-rig\"", &format!("name = \"{lab}\""))
        .replace("../fixtures/scenarios/virtual-rig.toml", rig.to_str().expect("utf-8"))
        .replace("../calibration/virtual-rig.toml", calibration.to_str().expect("utf-8"));
    if let Some(n) = per_team {
        let cut = text.find("[[robots]]").expect("robots");
        let rest = &text[text.find("[controller]").expect("controller")..];
        let mut robots = String::new();
        for i in 0..2 * n {
            let team = if i < n { "A" } else { "B" };
            robots.push_str(&format!(
                "[[robots]]\nname = \"r{i:03}\"\ntag = {i}\nteam = \"{team}\"\nmodel = \"epuck1\"\n\n"
            ));
        }
        text = format!("{}{robots}{rest}", &text[..cut])
            .replace("width = 2.2\nheight = 1.2", "width = 6.0\nheight = 4.0")
            .replace("goal = [1.83, 0.6]", "goal = [5.0, 2.0]")
            .replace("goal = [0.37, 0.6]", "goal = [1.0, 2.0]")
            .replace("goal_radius = 0.3", "goal_radius = 0.8");
    }
    let path = dir.join(format!("{lab}.toml"));
    std::fs::write(&path, text).expect("write lab");
    path
}

fn settings(path: &Path, controller: &str) -> Settings {
    let text = std::fs::read_to_string(path).expect("lab");
    let overrides = Overrides {
        controller: Some(controller.into()),
        ..Default::default()
    };
    config::parse(&text, path, &overrides).unwrap_or_else(|e| panic!("{e}"))
}

/// `examples/go_to_goal.py` on `lab`, its sockets under `runtime`.
fn python(lab: &Path, runtime: &Path) -> Child {
    let python = root().join(".venv/bin/python");
    assert!(python.is_file(), "{}: run scripts/setup first", python.display());
    Command::new(python)
        .arg(root().join("examples/go_to_goal.py"))
        .arg(lab)
        .env("XDG_RUNTIME_DIR", runtime)
        .stdout(Stdio::null())
        .spawn()
        .expect("python")
}

/// Tracks of robots standing at `poses`, seen.
fn tracks(poses: &[(Pose2, Vec2)]) -> Vec<Track> {
    poses
        .iter()
        .enumerate()
        .map(|(robot, (pose, velocity))| Track {
            robot,
            pose: Some(*pose),
            seen: true,
            age: Some(Duration::ZERO),
            lost: false,
            velocity: *velocity,
        })
        .collect()
}

/// Twelve robots in two facing columns, as the virtual rig starts them.
fn rig_start(n: usize) -> Vec<(Pose2, Vec2)> {
    (0..n)
        .map(|i| {
            let (x, th) = if i < n / 2 {
                (0.3, 0.0)
            } else {
                (1.9, std::f64::consts::PI)
            };
            (Pose2::new(x, 0.3 + 0.12 * (i % (n / 2)) as f64, th), Vec2::zeros())
        })
        .collect()
}

fn ms(v: &mut [f64]) -> String {
    format!("p50 {:.3} ms, p99 {:.3} ms", percentile(v, 0.5), percentile(v, 0.99))
}

/// The go-to-goal of `examples/go_to_goal.py`, line for line, in Rust.
mod go_to_goal {
    use swarmrig::control::external::{RobotMsg, WorldMsg};

    const GAIN: f64 = 1.0;
    const CLEARANCE: f64 = 0.14;
    const PUSH: f64 = 0.5;
    const AHEAD: f64 = 0.35;
    const SWERVE: f64 = 0.8;

    fn wanted(r: &RobotMsg, near: &[&RobotMsg], w: &WorldMsg) -> (f64, f64) {
        let (dx, dy) = (r.target[0] - r.x, r.target[1] - r.y);
        let dist = dx.hypot(dy);
        if dist < 1e-9 {
            return (0.0, 0.0);
        }
        let speed = w.max_speed.min(GAIN * dist);
        let (ux, uy) = (dx / dist, dy / dist);
        let (mut vx, mut vy) = (speed * ux, speed * uy);
        for n in near {
            let (ox, oy) = (n.x - r.x, n.y - r.y);
            let d = ox.hypot(oy);
            if 1e-9 < d && d < AHEAD.min(dist + 0.1) && ox * ux + oy * uy > 0.5 * d {
                let k = SWERVE * speed * (AHEAD - d) / AHEAD;
                vx += k * uy;
                vy -= k * ux;
            }
        }
        for n in near {
            let (ox, oy) = (n.x - r.x, n.y - r.y);
            let d = ox.hypot(oy);
            if 1e-9 < d && d < CLEARANCE {
                let (ex, ey) = (ox / d, oy / d);
                let towards = vx * ex + vy * ey;
                if towards > 0.0 {
                    vx -= towards * ex;
                    vy -= towards * ey;
                }
                let k = PUSH * (CLEARANCE - d);
                vx -= k * ex;
                vy -= k * ey;
            }
        }
        let s = vx.hypot(vy);
        if s > w.max_speed {
            (vx * w.max_speed / s, vy * w.max_speed / s)
        } else {
            (vx, vy)
        }
    }

    fn ramp(v: (f64, f64), last: [f64; 2], w: &WorldMsg) -> (f64, f64) {
        let (mut ax, mut ay) = (v.0 - last[0], v.1 - last[1]);
        let room = w.max_accel * w.dt;
        let a = ax.hypot(ay);
        if a > room {
            ax *= room / a;
            ay *= room / a;
        }
        (last[0] + ax, last[1] + ay)
    }

    /// Every driven robot's velocity.
    pub fn answer(w: &WorldMsg) -> Vec<(String, (f64, f64))> {
        w.robots
            .iter()
            .filter(|r| r.driven)
            .map(|r| {
                let near: Vec<&RobotMsg> = r.neighbours.iter().map(|&j| &w.robots[j]).collect();
                (r.name.clone(), ramp(wanted(r, &near, w), r.commanded, w))
            })
            .collect()
    }
}

fn velocities(world: &WorldMsg) -> VelocitiesMsg {
    VelocitiesMsg {
        session: world.session,
        tick: world.tick,
        velocities: go_to_goal::answer(world)
            .into_iter()
            .map(|(n, (x, y))| (n, [Some(x), Some(y)]))
            .collect::<BTreeMap<_, _>>(),
    }
}

/// One simulated world: robots integrated by the commands of each tick.
struct Sim {
    world: SimWorld,
    control: ControlLoop,
    t: Duration,
    period: Duration,
}

impl Sim {
    fn new(s: &Settings) -> Self {
        let n = s.robots.len();
        let half = n / 2;
        let poses: Vec<Pose2> = (0..n)
            .map(|i| {
                let (x, th) = if i < half {
                    (1.0, 0.0)
                } else {
                    (5.0, std::f64::consts::PI)
                };
                let k = i % half;
                Pose2::new(x + 0.2 * (k / 10) as f64, 1.0 + 0.2 * (k % 10) as f64, th)
            })
            .collect();
        let models: Vec<_> = s.robots.iter().map(|r| r.model.geometry()).collect();
        Self {
            world: SimWorld::new(&models, &poses, SimParams::default()),
            control: ControlLoop::new(s),
            t: Duration::ZERO,
            period: s.controller.period(),
        }
    }

    fn truth(&self) -> Vec<Track> {
        let truth: Vec<(Pose2, Vec2)> = self.world.robots().iter().map(|r| (r.pose, r.velocity())).collect();
        tracks(&truth)
    }

    /// Apply one tick's commands and move the world on by a period.
    fn apply(&mut self, commands: &[LinkCommand]) {
        for (i, c) in commands.iter().enumerate() {
            let (l, r) = match c {
                LinkCommand::Drive(w) => (w.left, w.right),
                LinkCommand::Stop(_) => (0, 0),
            };
            self.world.command(i, self.t, l, r);
        }
        self.t += self.period;
        self.world.advance_to(self.t);
    }
}

fn main() {
    let quick = support::quick();
    let runtime = tempfile::tempdir().expect("tempdir");
    // Set before any thread starts: this process and its Python share the socket directory.
    std::env::set_var("XDG_RUNTIME_DIR", runtime.path());
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("runtime");

    // 1. Round trip, 12 robots.
    let lab12 = lab_file(runtime.path(), "bench-12", None);
    let ticks = if quick { 50 } else { 3000 };
    let start = tracks(&rig_start(12));
    let mut builtin = ControlLoop::new(&settings(&lab12, "vgvo"));
    let mut base = Vec::with_capacity(ticks);
    for k in 0..ticks {
        let t = Duration::from_millis(66 * k as u64);
        let began = Instant::now();
        std::hint::black_box(builtin.tick(t, &start, Some(t)));
        base.push(began.elapsed().as_secs_f64() * 1e3);
    }
    let s12 = settings(&lab12, "external");
    let refusals = swarmrig::refusals::Refusals::new();
    let (trips, whole) = rt.block_on(async {
        let mut bridge = Bridge::open(&s12, refusals.clone()).await.expect("bridge");
        let mut child = python(&lab12, runtime.path());
        assert!(
            bridge.wait_for_controller(Duration::from_secs(30)).await,
            "python connected"
        );
        let mut control = ControlLoop::new(&s12);
        let mut whole = Vec::with_capacity(ticks);
        let deadline = control.deadline().expect("external");
        for k in 0..ticks + 20 {
            let t = Duration::from_millis(66 * k as u64);
            let began = Instant::now();
            let plan = control.plan(t, &start, Some(t));
            let world = control.world_msg(&plan).expect("world");
            let answer = bridge.exchange(world, deadline).await;
            std::hint::black_box(control.finish(plan, answer.as_ref()));
            // The first ticks only let the subscription settle.
            if k >= 20 {
                whole.push(began.elapsed().as_secs_f64() * 1e3);
            }
        }
        let mut trips = bridge.stats.round_trips.clone();
        let skip = trips.len().saturating_sub(ticks);
        trips.drain(..skip);
        bridge.end().await;
        let _ = child.wait();
        (trips, whole)
    });
    let (mut trips, mut whole) = (trips, whole);
    println!("external controller, 12 robots, local socket ({ticks} ticks):");
    println!("  built-in VGVO tick (baseline):      {}", ms(&mut base));
    println!(
        "  round trip server→python→server:    {}  ({} of {ticks} answered in time)",
        ms(&mut trips),
        trips.len()
    );
    println!("  whole external tick:                {}", ms(&mut whole));
    println!(
        "  p99 round trip / p99 built-in tick: {:.1}×  (target: round trip p99 ≤ 5 ms)",
        percentile(&mut trips, 0.99) / percentile(&mut base, 0.99).max(1e-6)
    );

    // 2. Simulation, 100 robots.
    let lab100 = lab_file(runtime.path(), "bench-100", Some(50));
    let steps = if quick { 30 } else { 1500 };
    let s100 = settings(&lab100, "external");
    let mut sim = Sim::new(&s100);
    let began = Instant::now();
    for _ in 0..steps {
        let plan = sim.control.plan(sim.t, &sim.truth(), Some(sim.t));
        let mut world = sim.control.world_msg(&plan).expect("world");
        world.session = 1;
        world.tick = 1;
        let answer = velocities(&world);
        let (out, _) = sim.control.finish(plan, Some(&answer));
        sim.apply(&out.commands);
    }
    let rust_rate = steps as f64 / began.elapsed().as_secs_f64();
    let python_rate = rt.block_on(async {
        let mut bridge = Bridge::open(&s100, refusals.clone()).await.expect("bridge");
        let mut child = python(&lab100, runtime.path());
        assert!(
            bridge.wait_for_controller(Duration::from_secs(30)).await,
            "python connected"
        );
        let mut sim = Sim::new(&s100);
        // At --speed max a tick waits for its answer up to 1 s (runtime::external::LOCKSTEP_WAIT), as `run --sim --speed max` does.
        let deadline = Duration::from_secs(1);
        let mut answered = 0;
        let began = Instant::now();
        for _ in 0..steps {
            let plan = sim.control.plan(sim.t, &sim.truth(), Some(sim.t));
            let world = sim.control.world_msg(&plan).expect("world");
            let answer = bridge.exchange(world, deadline).await;
            answered += usize::from(answer.is_some());
            let (out, _) = sim.control.finish(plan, answer.as_ref());
            sim.apply(&out.commands);
        }
        let rate = steps as f64 / began.elapsed().as_secs_f64();
        bridge.end().await;
        let _ = child.wait();
        println!("simulation, 100 robots ({steps} ticks; {answered} answered by python):");
        rate
    });
    println!("  go-to-goal in Rust, in process:     {rust_rate:.0} ticks/s");
    println!("  go-to-goal in Python, over zenoh:   {python_rate:.0} ticks/s");
    println!(
        "  python / rust:                      {:.2}×  ({:.1}× real time at {:.0} Hz)",
        python_rate / rust_rate,
        python_rate * s100.controller.period().as_secs_f64(),
        s100.controller.rate_hz
    );
    let refused = refusals.counts();
    if !refused.is_empty() {
        println!("  refused: {refused:?}");
    }
}
