use super::*;
use crate::geometry::Pose2;

fn names() -> Vec<String> {
    vec!["a".into(), "b".into(), "c".into()]
}

fn states() -> Vec<RobotState> {
    (0..3)
        .map(|i| RobotState {
            pose: Pose2::new(0.1 * i as f64, 0.0, 0.0),
            velocity: Vec2::zeros(),
            team: usize::from(i == 2),
            active: true,
            target: Vec2::new(1.0, 0.0),
        })
        .collect()
}

/// Team 0 (robots a, b) external, team 1 (c) built-in; 0.1 m/s, 1 m/s².
fn gate() -> Gate {
    Gate::new(
        &names(),
        &[0, 0, 1],
        &[true, false],
        Duration::from_millis(20),
        0.1,
        1.0,
    )
}

fn answer(v: &[(&str, [Option<f64>; 2])]) -> VelocitiesMsg {
    VelocitiesMsg {
        session: 1,
        tick: 1,
        velocities: v.iter().map(|(n, v)| (n.to_string(), *v)).collect(),
    }
}

#[test]
fn no_answer_holds_the_driven_robots_only() {
    let mut g = gate();
    let (out, refused) = g.apply(None, &states(), 0.05);
    assert_eq!(
        out,
        vec![
            Err(StopReason::ControllerLate),
            Err(StopReason::ControllerLate),
            Ok(Vec2::zeros())
        ]
    );
    assert!(refused.is_empty());
}

#[test]
fn nan_unknown_names_other_teams_and_missing_robots_are_refused() {
    let mut g = gate();
    let a = answer(&[
        ("a", [None, Some(0.0)]),
        ("zz", [Some(0.01), Some(0.0)]),
        ("c", [Some(0.01), Some(0.0)]),
    ]);
    let (out, refused) = g.apply(Some(&a), &states(), 0.05);
    assert_eq!(out[0], Err(StopReason::ControllerRefused), "NaN: held");
    assert_eq!(out[1], Err(StopReason::ControllerRefused), "missing: held");
    assert_eq!(out[2], Ok(Vec2::zeros()), "c is the built-in controller's");
    let reasons: Vec<_> = refused.iter().map(|r| (r.reason, r.robot.as_str())).collect();
    assert_eq!(
        reasons,
        vec![
            ("controller-non-finite", "a"),
            ("controller-not-its-robot", "c"),
            ("controller-unknown-robot", "zz"),
            ("controller-missing-robot", "b"),
        ]
    );
}

#[test]
fn speed_and_acceleration_are_clamped() {
    let mut g = gate();
    // 5 m/s asked from rest: clamped to 0.1 m/s, then to 1 m/s² × 0.05 s = 0.05 m/s.
    let a = answer(&[("a", [Some(5.0), Some(0.0)]), ("b", [Some(0.0), Some(0.02)])]);
    let (out, refused) = g.apply(Some(&a), &states(), 0.05);
    let va = out[0].unwrap();
    assert!((va - Vec2::new(0.05, 0.0)).norm() < 1e-12, "{va:?}");
    assert_eq!(out[1], Ok(Vec2::new(0.0, 0.02)));
    let reasons: Vec<_> = refused.iter().map(|r| r.reason).collect();
    assert_eq!(reasons, vec!["controller-over-speed", "controller-over-accel"]);
    // The control loop sends it as it is: its acceleration is the limit's.
    g.settle(0, va);
    assert!((g.acceleration(0).unwrap() - Vec2::new(1.0, 0.0)).norm() < 1e-9);
    // A barrier halved it instead: the feed-forward is what was sent.
    g.settle(1, Vec2::new(0.0, 0.01));
    assert!((g.acceleration(1).unwrap() - Vec2::new(0.0, 0.2)).norm() < 1e-9);
    // Next tick it may reach the limit.
    let (out, _) = g.apply(Some(&a), &states(), 0.05);
    assert!((out[0].unwrap() - Vec2::new(0.1, 0.0)).norm() < 1e-12);
    // A stop ramps up from rest again.
    g.settle(0, Vec2::zeros());
    let (out, _) = g.apply(Some(&a), &states(), 0.05);
    assert!((out[0].unwrap() - Vec2::new(0.05, 0.0)).norm() < 1e-12);
}

#[test]
fn the_world_names_neighbours_within_the_sensing_radius_nearest_first() {
    let g = gate();
    let mut s = states();
    s[2].pose = Pose2::new(0.5, 0.0, 0.0);
    s[1].active = false;
    let (robot_names, teams) = (names(), vec!["A".to_string(), "B".to_string()]);
    let roster = Roster {
        names: &robot_names,
        team_names: &teams,
        arena: [2.0, 1.0, 0.05],
        sensing_radius: 0.3,
    };
    let goals = [
        Goal {
            position: Vec2::new(1.0, 0.5),
            radius: 0.2,
        },
        Goal {
            position: Vec2::new(0.2, 0.5),
            radius: 0.2,
        },
    ];
    let w = world_msg(
        &roster,
        &g,
        Robots {
            states: &s,
            seen: &[true; 3],
            placed: &[true; 3],
        },
        &goals,
        Duration::from_millis(500),
        0.05,
    );
    assert_eq!(w.robots[0].neighbours, vec![1], "c is 0.5 m away");
    assert_eq!(w.robots[1].neighbours, vec![0], "0.1 m; c is 0.4 m away");
    assert!(w.robots[2].neighbours.is_empty());
    // Never seen: at no position, nobody's neighbour.
    let w2 = world_msg(
        &roster,
        &g,
        Robots {
            states: &s,
            seen: &[true; 3],
            placed: &[true, false, true],
        },
        &goals,
        Duration::ZERO,
        0.05,
    );
    assert!(w2.robots[0].neighbours.is_empty() && w2.robots[1].neighbours.is_empty());
    assert_eq!((w.robots[2].team.as_str(), w.robots[2].driven), ("B", false));
    assert!(w.teams[0].external && !w.teams[1].external);
    assert!(w.wait, "robot a is driven and active");
    assert_eq!(w.t, 0.5);
    let json = serde_json::to_string(&w).unwrap();
    assert_eq!(serde_json::from_str::<WorldMsg>(&json).unwrap(), w);
}

#[test]
fn endpoints_are_an_address_or_a_host_name_and_a_port_and_nothing_more() {
    assert_eq!(host_port("10.0.0.5:7448"), Some(("10.0.0.5", 7448)));
    assert_eq!(host_port("[::1]:7448"), Some(("[::1]", 7448)));
    assert_eq!(host_port("lab-server.local:7448"), Some(("lab-server.local", 7448)));
    for bad in [
        "999.1.1.1:7448",
        "host:0",
        ":7448",
        "0.0.0.0:7448#enable_mtls=false",
        "host?x=1:7448",
        "[nonsense]:7448",
        "a..b:7448",
    ] {
        assert_eq!(host_port(bad), None, "{bad}");
    }
    // A NaN wait is a problem, not a panic.
    let mut p = Problems::new();
    let nan = ExternalSection {
        wait_s: Some(f64::NAN),
        ..Default::default()
    };
    nan.validate(Duration::from_millis(50), true, &mut p);
    assert_eq!(p.into_vec()[0].field, "external.wait_s");
}

#[test]
fn the_deadline_defaults_to_half_a_period_and_must_be_inside_it() {
    let period = Duration::from_millis(50);
    let mut p = Problems::new();
    let s = ExternalSection::default().validate(period, true, &mut p);
    assert!(p.is_empty());
    assert_eq!((s.deadline, s.endpoint), (Duration::from_millis(25), Endpoint::Local));
    let bad = ExternalSection {
        deadline_ms: Some(50),
        teams: vec!["A".into()],
        endpoint: Some("tcp/0.0.0.0:7448".into()),
        wait_s: Some(0.0),
    };
    let mut p = Problems::new();
    bad.validate(period, true, &mut p);
    let fields: Vec<_> = p.into_vec().into_iter().map(|p| p.field).collect();
    assert_eq!(
        fields,
        vec![
            "external.deadline_ms",
            "external.teams",
            "external.endpoint",
            "external.wait_s"
        ]
    );
}
