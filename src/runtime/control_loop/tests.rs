use super::*;
use crate::geometry::Pose2;

/// Two robots of one team on a 2 m × 1 m floor (margin 0.05), go-to-goal.
fn settings(goal: [f64; 2]) -> Settings {
    let text = format!(
        r#"
[arena]
width = 2.0
height = 1.0
margin = 0.05
[camera]
source = "x.avi"
[[teams]]
name = "A"
goal = [{}, {}]
goal_radius = 0.05
[[robots]]
name = "a"
tag = 0
team = "A"
[[robots]]
name = "b"
tag = 1
team = "A"
"#,
        goal[0], goal[1]
    );
    crate::config::parse(&text, std::path::Path::new("t.toml"), &Default::default()).expect("valid")
}

fn tracks(poses: &[(f64, f64)]) -> Vec<Track> {
    poses
        .iter()
        .enumerate()
        .map(|(i, &(x, y))| Track {
            robot: i,
            pose: Some(Pose2::new(x, y, 0.0)),
            seen: true,
            age: Some(Duration::ZERO),
            lost: false,
            velocity: Vec2::zeros(),
        })
        .collect()
}

fn tick(c: &mut ControlLoop, k: u64, tr: &[Track]) -> Vec<Command> {
    let t = Duration::from_millis(50 * k);
    c.tick(t, tr, Some(t)).commands
}

#[test]
fn a_close_pair_is_stopped_unless_a_robot_moves_away() {
    // The goal is to the right of both: `b` (right) moves away from `a`, `a` towards `b`.
    let mut c = ControlLoop::new(&settings([1.8, 0.5]));
    let tr = tracks(&[(1.0, 0.5), (1.06, 0.5)]);
    let mut last = Vec::new();
    for k in 0..3 {
        last = tick(&mut c, k, &tr);
    }
    assert_eq!(last[0], Command::Stop(StopReason::Separation));
    assert!(matches!(last[1], Command::Drive(_)), "{:?}", last[1]);
}

#[test]
fn a_pair_closing_faster_than_a_stop_can_take_effect_is_stopped_in_time() {
    // `b` comes at `a` at 0.3 m/s from 12 cm: in the default 100 ms a stop
    // takes it closes 3 cm (9 cm left, above the 7.5 cm minimum); on a frame
    // 100 ms old, 6 cm. `a` heads right for the goal, towards `b`.
    let mut tr = tracks(&[(1.0, 0.5), (1.12, 0.5)]);
    tr[1].velocity = Vec2::new(-0.3, 0.0);
    let run = |tr: &[Track], frame_age: u64| {
        let mut c = ControlLoop::new(&settings([1.8, 0.5]));
        let mut last = Vec::new();
        for k in 0..3 {
            let t = Duration::from_millis(50 * k + 100);
            last = c.tick(t, tr, Some(t - Duration::from_millis(frame_age))).commands;
        }
        last
    };
    let fresh = run(&tr, 0);
    assert!(fresh.iter().all(|c| matches!(c, Command::Drive(_))), "{fresh:?}");
    let old = run(&tr, 100);
    assert_eq!(old[0], Command::Stop(StopReason::Separation));
    // `b`'s command (towards the goal) takes it away from `a`: it may go.
    assert!(matches!(old[1], Command::Drive(_)), "{:?}", old[1]);
    // At rest the same pair is far enough apart, however old the frame.
    tr[1].velocity = Vec2::zeros();
    let rest = run(&tr, 100);
    assert!(rest.iter().all(|c| matches!(c, Command::Drive(_))), "{rest:?}");
}

#[test]
fn closest_approach_looks_ahead_only_as_far_as_the_horizon() {
    let d = Vec2::new(-0.2, 0.0);
    // Receding: the distance now.
    assert!((closest_approach(d, Vec2::new(-1.0, 0.0), 1.0) - 0.2).abs() < 1e-12);
    // Closing at 1 m/s: 0.1 m after 0.1 s, contact at 0.2 s.
    assert!((closest_approach(d, Vec2::new(1.0, 0.0), 0.1) - 0.1).abs() < 1e-12);
    assert!(closest_approach(d, Vec2::new(1.0, 0.0), 1.0) < 1e-12);
    // Passing 5 cm to the side: the least distance is 5 cm.
    let side = Vec2::new(-0.2, 0.05);
    assert!((closest_approach(side, Vec2::new(1.0, 0.0), 1.0) - 0.05).abs() < 1e-12);
    // At rest relative to each other.
    assert!((closest_approach(d, Vec2::zeros(), 1.0) - 0.2).abs() < 1e-12);
}

#[test]
fn lost_robots_and_a_stalled_camera_are_stopped() {
    let mut c = ControlLoop::new(&settings([1.8, 0.5]));
    let mut tr = tracks(&[(0.5, 0.3), (0.5, 0.7)]);
    tr[1].lost = true;
    let out = tick(&mut c, 0, &tr);
    assert!(matches!(out[0], Command::Drive(_)));
    assert_eq!(out[1], Command::Stop(StopReason::Lost));
    let t = Duration::from_secs(2);
    let out = c.tick(t, &tr, Some(Duration::from_secs(1))).commands;
    assert_eq!(out, vec![Command::Stop(StopReason::CameraStall); 2]);
    // Before the first frame the reason says so.
    let mut c = ControlLoop::new(&settings([1.8, 0.5]));
    let out = c.tick(Duration::ZERO, &tr, None).commands;
    assert_eq!(out, vec![Command::Stop(StopReason::WaitingForCamera); 2]);
}

#[test]
fn outside_the_arena_a_robot_may_only_head_back_in() {
    let mut c = ControlLoop::new(&settings([1.0, 0.5]));
    // In the margin band at the left wall; its goal is inside, so it drives.
    let out = tick(&mut c, 0, &tracks(&[(0.03, 0.5), (1.0, 0.8)]));
    assert!(matches!(out[0], Command::Drive(_)), "{:?}", out[0]);
    // The barrier: no speed towards a wall at the margin, less than full speed near it.
    let m = c.arena.margin;
    assert_eq!(c.keep_inside(Vec2::new(m, 0.5), Vec2::new(-0.1, 0.0)).x, 0.0);
    let near = c.keep_inside(Vec2::new(m + 0.03, 0.5), Vec2::new(-0.1, 0.0));
    assert!((near.x + WALL_GAIN * (0.03 - WALL_BUFFER)).abs() < 1e-12, "{near:?}");
    let along = c.keep_inside(Vec2::new(m, 0.5), Vec2::new(0.0, 0.1));
    assert_eq!(along, Vec2::new(0.0, 0.1), "sliding along a wall is free");
    assert!(!c.inward(Vec2::new(0.03, 0.5), Vec2::new(-0.05, 0.0)));
    assert!(c.inward(Vec2::new(0.03, 0.5), Vec2::new(0.05, 0.0)));
}

#[test]
fn robots_head_for_their_places_in_the_shifted_formation() {
    let mut c = ControlLoop::new(&settings([1.5, 0.5]));
    let tr = tracks(&[(0.5, 0.4), (0.5, 0.6)]);
    tick(&mut c, 0, &tr);
    let place = |c: &ControlLoop, i| c.formations.offset(i) + c.goals[0].position;
    assert!((place(&c, 0) - Vec2::new(1.5, 0.4)).norm() < 1e-12);
    assert!((place(&c, 1) - Vec2::new(1.5, 0.6)).norm() < 1e-12);
    // At their places: stopped as arrived.
    let out = tick(&mut c, 1, &tracks(&[(1.5, 0.4), (1.5, 0.6)]));
    assert_eq!(out, vec![Command::Stop(StopReason::AtGoal); 2]);
}

#[test]
fn an_external_controller_drives_through_the_same_checks_or_holds_its_robots() {
    let mut s = settings([1.8, 0.5]);
    let mut section = crate::control::ControllerSection {
        kind: "external".into(),
        ..Default::default()
    };
    section.rate_hz = 20.0;
    let mut p = crate::checks::Problems::new();
    s.controller = section.validate(crate::control::LabScale::SIMULATION, &mut p);
    assert!(p.is_empty(), "{:?}", p.into_vec());
    let mut c = ControlLoop::new(&s);
    assert_eq!(c.deadline(), Some(Duration::from_millis(25)));
    let tr = tracks(&[(0.5, 0.3), (1.0, 0.5)]);
    // No answer: both held, as late.
    let plan = c.plan(Duration::ZERO, &tr, Some(Duration::ZERO));
    let world = c.world_msg(&plan).expect("a world");
    assert!(world.wait && world.robots.iter().all(|r| r.driven && r.active));
    assert!(
        world.robots[0].neighbours.is_empty(),
        "0.54 m apart, beyond the 0.5 m sensing radius"
    );
    let (out, refused) = c.finish(plan, None);
    assert_eq!(out.commands, vec![Command::Stop(StopReason::ControllerLate); 2]);
    assert!(refused.is_empty());
    // An answer: both drive.
    let t = Duration::from_millis(50);
    let plan = c.plan(t, &tr, Some(t));
    let answer = VelocitiesMsg {
        session: 0,
        tick: 0,
        velocities: [
            ("a".to_string(), [Some(0.01), Some(0.0)]),
            ("b".to_string(), [Some(0.0), Some(0.01)]),
        ]
        .into_iter()
        .collect(),
    };
    let (out, refused) = c.finish(plan, Some(&answer));
    assert!(refused.is_empty(), "{refused:?}");
    assert!(
        out.commands.iter().all(|c| matches!(c, Command::Drive(_))),
        "{:?}",
        out.commands
    );
    let plan = c.plan(Duration::from_millis(75), &tr, Some(t));
    assert_eq!(c.world_msg(&plan).unwrap().robots[1].commanded, [0.0, 0.01]);
    // An e-stop holds them whatever the controller says, and the world says it needs no answer.
    c.hold(StopReason::EStop);
    let t = Duration::from_millis(100);
    let plan = c.plan(t, &tr, Some(t));
    assert!(!c.world_msg(&plan).unwrap().wait);
    let (out, _) = c.finish(plan, Some(&answer));
    assert_eq!(out.commands, vec![Command::Stop(StopReason::EStop); 2]);
    // An e-stop pressed while the answer was awaited (between the two
    // halves) holds every robot in that very tick, whatever was answered.
    c.release();
    let t = Duration::from_millis(125);
    let plan = c.plan(t, &tr, Some(t));
    assert!(c.world_msg(&plan).unwrap().wait);
    c.hold(StopReason::EStop);
    let (out, _) = c.finish(plan, Some(&answer));
    assert_eq!(out.commands, vec![Command::Stop(StopReason::EStop); 2]);
    // Velocity the server passed on is reported back (zero after the stop).
    let plan = c.plan(Duration::from_millis(150), &tr, Some(t));
    assert_eq!(c.world_msg(&plan).unwrap().robots[0].commanded, [0.0, 0.0]);
}

fn extreme() -> impl proptest::strategy::Strategy<Value = f64> {
    use proptest::prelude::*;
    prop_oneof![
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(f64::NEG_INFINITY),
        Just(f64::MAX),
        Just(-1e300),
        Just(0.0),
        -5.0..5.0f64,
    ]
}

proptest::proptest! {
    /// Tracks with any values, including NaN and infinities: the tick
    /// never panics, and every robot gets a stop or a finite drive.
    #[test]
    fn the_tick_never_panics_and_never_drives_on_nonsense(
        values in proptest::collection::vec((extreme(), extreme(), extreme(), extreme(), extreme(), proptest::bool::ANY), 2),
        ticks in 1u64..4,
    ) {
        let mut c = ControlLoop::new(&settings([1.8, 0.5]));
        let tr: Vec<Track> = values
            .iter()
            .enumerate()
            .map(|(i, &(x, y, th, vx, vy, lost))| Track {
                robot: i,
                pose: Some(Pose2::new(x, y, th)),
                seen: !lost,
                age: Some(Duration::ZERO),
                lost,
                velocity: Vec2::new(vx, vy),
            })
            .collect();
        for k in 0..ticks {
            for cmd in tick(&mut c, k, &tr) {
                if let Command::Drive(d) = cmd {
                    proptest::prop_assert!(d.v.is_finite() && d.w.is_finite(), "{d:?}");
                }
            }
        }
        // A robot whose pose is not finite is stopped as lost.
        for (i, t) in tr.iter().enumerate() {
            let p = t.pose.unwrap();
            if !(p.x.is_finite() && p.y.is_finite() && p.theta.is_finite()) {
                let out = tick(&mut c, ticks, &tr);
                proptest::prop_assert_eq!(out[i], Command::Stop(StopReason::Lost));
            }
        }
    }
}
