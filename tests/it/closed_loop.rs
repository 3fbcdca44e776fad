//! The virtual rig's loop with ideal sensing: the controller, drive and
//! safety path of a session (`ControlLoop`) driving the `sim` link's robots,
//! with tracks taken straight from the simulator's true poses on virtual
//! time. The rendered, localised version is `tests/it/virtual_rig.rs`; this one
//! isolates control from vision (a failure here is not the camera's) and is
//! fast enough to cover several actuation-noise seeds.

use std::time::Duration;

use rand::SeedableRng;
use rand_distr::Distribution;
use swarmrig::config::{self, Overrides, Settings};
use swarmrig::fixture::Scenario;
use swarmrig::frames::CameraSource;
use swarmrig::geometry::{Pose2, Vec2};
use swarmrig::link::sim::SimLink;
use swarmrig::link::{Link, Outgoing};
use swarmrig::rig::{Judge, RigReport, VirtualRig};
use swarmrig::runtime::control_loop::ControlLoop;
use swarmrig::vision::Track;

use crate::common;

/// Run `settings`' virtual rig for `seconds` of virtual time, sensing the
/// true poses at the scenario's frame rate with `noise` metres of seeded
/// Gaussian position noise (and noise / 0.05 radians of heading noise).
fn run_ideal(settings: &Settings, seconds: f64, noise: f64) -> RigReport {
    let CameraSource::Virtual(scenario) = &settings.camera.source else {
        panic!("not a virtual rig");
    };
    let scenario_file = Scenario::load(scenario).expect("scenario");
    let frame = Duration::from_secs_f64(1.0 / scenario_file.fps);
    let rig = VirtualRig::new(settings, scenario_file, scenario).expect("rig");
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(settings.sim.seed + 100);
    let gauss = rand_distr::Normal::new(0.0, noise.max(1e-12)).expect("sigma");
    let world = rig.world();
    let mut links: Vec<SimLink> = (settings.robots.iter().enumerate())
        .map(|(i, r)| SimLink::new(&r.name, i, world.clone()))
        .collect();
    let mut control = ControlLoop::new(settings);
    let period = frame;
    let rt = tokio::runtime::Builder::new_current_thread().build().expect("runtime");
    let mut judge = Judge::new(settings);
    let mut prev: Option<Vec<Vec2>> = None;
    let mut t = Duration::ZERO;
    while t.as_secs_f64() < seconds {
        let truth: Vec<_> = {
            let mut w = world.lock().expect("world");
            w.advance_to(t);
            w.robots().iter().map(|r| r.pose).collect()
        };
        judge.observe(t, &truth);
        let poses: Vec<Pose2> = truth
            .iter()
            .map(|p| {
                let mut n = || if noise > 0.0 { gauss.sample(&mut rng) } else { 0.0 };
                Pose2::new(p.x + n(), p.y + n(), p.theta + n() / 0.05)
            })
            .collect();
        let tracks: Vec<Track> = (poses.iter().enumerate())
            .map(|(i, p)| Track {
                robot: i,
                pose: Some(*p),
                seen: true,
                age: Some(Duration::ZERO),
                lost: false,
                velocity: prev
                    .as_ref()
                    .map_or(Vec2::zeros(), |q| (p.position() - q[i]) / period.as_secs_f64()),
            })
            .collect();
        prev = Some(poses.iter().map(|p| p.position()).collect());
        let tick = control.tick(t, &tracks, Some(t));
        rt.block_on(async {
            for (l, c) in links.iter_mut().zip(&tick.commands) {
                l.send(Outgoing { t, command: *c }).await.expect("sim send");
            }
        });
        t += period;
    }
    judge.report()
}

/// The lab's design: VGVO (the social variant, `vgvo-social`) with virtual
/// neighbour sensing, converted to wheel speeds by dynamic feedback
/// linearisation (the virtual rig's config), and
/// the same with the static offset-point map.
#[test]
fn two_teams_swap_sides_under_vgvo_with_ideal_sensing_for_several_noise_seeds() {
    let base = config::load(&common::path("configs/virtual-rig.toml"), &Overrides::default()).expect("config");
    assert_eq!(
        base.drive.mapping,
        swarmrig::drive::Mapping::Dfl,
        "the virtual rig runs DFL"
    );
    use swarmrig::drive::Mapping;
    // Seeds 1–4 chose DFL's turn share (drive::TURN_SHARE); 5–16 were run once
    // to check it (all passed: docs/controllers.md).
    let runs = (1..=4).map(|s| (Mapping::Dfl, s)).chain([(Mapping::OffsetPoint, 1)]);
    for (mapping, seed) in runs {
        let mut settings = base.clone();
        settings.sim.seed = seed;
        settings.drive.mapping = mapping;
        let r = run_ideal(&settings, 60.0, 0.001);
        eprintln!("{mapping:?} seed {seed}: {r}");
        assert_eq!(r.reached_goal, 12, "{mapping:?} seed {seed}: {r}");
        assert_eq!(r.at_goal_at_end, 12, "{mapping:?} seed {seed}: {r}");
        assert_eq!(r.eq_4_16_held, Some(true), "{mapping:?} seed {seed}: {r}");
        assert_eq!(r.collisions, 0, "{mapping:?} seed {seed}: {r}");
        assert_eq!(r.boundary_violations, 0, "{mapping:?} seed {seed}: {r}");
    }
}
