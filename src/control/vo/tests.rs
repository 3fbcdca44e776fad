use super::*;
use crate::control::geom::ray_circle_exit;

fn state(q: &[(f64, f64)], v: &[(f64, f64)], team: &[usize], goal: &[(f64, f64)]) -> SwarmState {
    SwarmState {
        q: q.iter().map(|&(x, y)| Vec2::new(x, y)).collect(),
        v: v.iter().map(|&(x, y)| Vec2::new(x, y)).collect(),
        team: team.to_vec(),
        goal: goal.iter().map(|&(x, y)| Vec2::new(x, y)).collect(),
        radius: vec![0.5; q.len()],
    }
}

#[test]
fn free_robot_takes_its_preferred_velocity_within_limits() {
    let s = state(&[(0.0, 0.0)], &[(0.0, 0.0)], &[0], &[(10.0, 0.0)]);
    let p = VoParams::rvo();
    let v = step(&s, &p, 0.1, 1, 0)[0];
    // Δv limited to a_max·dt = 0.2, straight at the goal.
    assert!((v - Vec2::new(0.2, 0.0)).norm() < 1e-9, "{v:?}");
}

#[test]
fn head_on_pair_swaps_without_collision() {
    let mut s = state(
        &[(-5.0, 0.0), (5.0, 0.0)],
        &[(0.0, 0.0); 2],
        &[0, 1],
        &[(5.0, 0.0), (-5.0, 0.0)],
    );
    let p = VoParams::rvo();
    let mut min_d = f64::INFINITY;
    for k in 0..300 {
        let v = step(&s, &p, 0.1, 7, k);
        for (q, vi) in s.q.iter_mut().zip(&v) {
            *q += vi * 0.1;
        }
        s.v = v;
        min_d = min_d.min((s.q[0] - s.q[1]).norm());
    }
    assert!(min_d >= 1.0, "collided: {min_d}");
    assert!((s.q[0] - Vec2::new(5.0, 0.0)).norm() < 0.5 && (s.q[1] - Vec2::new(-5.0, 0.0)).norm() < 0.5);
}

#[test]
fn overlapping_robots_move_apart() {
    let s = state(
        &[(0.0, 0.0), (0.6, 0.0)],
        &[(0.0, 0.0); 2],
        &[0, 0],
        &[(0.0, 0.0), (0.6, 0.0)],
    );
    let v = step(&s, &VoParams::rvo(), 0.1, 1, 0);
    assert!(v[0].x < 0.0 && v[1].x > 0.0, "escape: {v:?}");
}

/// Known answers: robot j 1.0 m ahead inside the 1.07 m avoidance disc.
#[test]
fn escaping_an_overlap_moves_apart_and_never_through() {
    let (q, other, r) = (Vec2::zeros(), Vec2::new(1.0, 0.0), 1.07);
    // Backing off at 0.1 m/s leaves the disc in 0.7 s.
    let apart = escape_penalty(q, Vec2::new(-0.1, 0.0), other, r);
    assert!((apart - 0.7).abs() < 1e-9, "{apart}");
    // Straight through at 4 m/s leaves it by the far side sooner (0.52 s),
    // which the time along the ray alone would prefer; here it is dearer
    // than any way apart, and dearer than closing more slowly.
    let through = Vec2::new(4.0, 0.0);
    assert!(ray_circle_exit(q, through, other, r).unwrap() < apart);
    let fast = escape_penalty(q, through, other, r);
    let slow = escape_penalty(q, Vec2::new(0.6, 0.0), other, r);
    assert!(fast > slow && slow > 1e6 * apart, "{fast} {slow}");
    assert!((fast - slow - 3.4).abs() < 1e-6, "closing speeds 4 and 0.6");
}

/// Two robots closing head-on at 0.8 m/s each, already inside each other's
/// avoidance disc: each brakes as hard as a_max allows (0.2 m/s in a step)
/// instead of driving on through the other.
#[test]
fn overlapping_robots_closing_head_on_brake() {
    let s = state(
        &[(0.0, 0.0), (1.03, 0.0)],
        &[(0.8, 0.0), (-0.8, 0.0)],
        &[0, 1],
        &[(10.0, 0.0), (-10.0, 0.0)],
    );
    for seed in 1..=5 {
        let v = step(&s, &VoParams::vgvo(), 0.1, seed, 0);
        assert!(v[0].x < 0.65 && v[1].x > -0.65, "seed {seed}: {v:?}");
    }
}

/// Known answers: c²/(4·a_max) + c·dt, and the closing speed along the line of centres.
#[test]
fn the_stopping_band_is_the_distance_a_closing_pair_needs_to_stop() {
    assert!((stopping_distance(0.7, 2.0, 0.1) - (0.49 / 8.0 + 0.07)).abs() < 1e-12);
    assert_eq!(stopping_distance(0.0, 2.0, 0.1), 0.0);
    // Robot 1.2 m to the left of the other, relative velocity +x 1.6: closing at 1.6.
    let w = Vec2::new(-1.2, 0.0);
    assert!((closing_speed(w, Vec2::new(1.6, 0.0)) - 1.6).abs() < 1e-12);
    // Moving apart, or sideways: not closing.
    assert_eq!(closing_speed(w, Vec2::new(-1.6, 0.0)), 0.0);
    assert!(closing_speed(w, Vec2::new(0.0, 1.0)).abs() < 1e-12);
    // At 45°: the part along the line of centres.
    assert!((closing_speed(w, Vec2::new(1.0, 1.0)) - 1.0).abs() < 1e-12);
}

/// A robot escaping a teammate it overlaps (1.0 m away, inside the 1.07 m
/// avoidance disc) while a robot of another team, 1.2 m ahead and outside
/// that disc, closes on it at 1.6 m/s: the stopping band (0.48 m at that
/// speed) puts the closing robot in the overlap rule too, so the escape
/// brakes instead of driving on into it. Without the band the escape looks at
/// the teammate alone: the contacts of the four-team jam (docs/results.md).
#[test]
fn a_robot_escaping_one_neighbour_brakes_for_another_closing_fast() {
    let s = state(
        &[(0.0, 0.0), (0.0, 1.0), (1.2, 0.0)],
        &[(0.8, 0.0), (0.0, 0.0), (-0.8, 0.0)],
        &[0, 0, 1],
        &[(10.0, 0.0), (0.0, 1.0), (-10.0, 0.0)],
    );
    let bare = VoParams {
        stopping_band: false,
        ..VoParams::vgvo()
    };
    for seed in 1..=5 {
        // As hard as a_max allows (0.2 m/s a step): about 0.6 m/s.
        let v = step(&s, &VoParams::vgvo(), 0.1, seed, 0)[0];
        assert!(v.x < 0.65, "seed {seed}: {v:?}");
        let v = step(&s, &bare, 0.1, seed, 0)[0];
        assert!(v.x > 0.75 && v.y < -0.15, "seed {seed}, no band: {v:?}");
    }
}

#[test]
fn group_obstacle_blocks_the_way_into_another_team() {
    // Robot 0 (team 0) heads for a gap in a sparse line of team 1: the RVOs
    // alone let it through at speed; the VGVO of the line does not.
    let mut q = vec![(0.0, 1.5)];
    let mut team = vec![0];
    for k in -2..=2 {
        q.push((4.0, k as f64 * 3.0));
        team.push(1);
    }
    let n = q.len();
    let mut goals = vec![(20.0, 1.5)];
    goals.extend(q[1..].iter().copied());
    let s = state(&q, &vec![(0.0, 0.0); n], &team, &goals);
    let mut s1 = s.clone();
    s1.v[0] = Vec2::new(1.0, 0.0);
    // Sensing two of the line (at 9 m the robot would be inside the disc of all five).
    let vgvo = VoParams {
        sensing_radius: 6.0,
        ..VoParams::vgvo()
    };
    let with = step(&s1, &vgvo, 0.1, 3, 0)[0];
    let without = step(
        &s1,
        &VoParams {
            group_obstacles: false,
            ..vgvo
        },
        0.1,
        3,
        0,
    )[0];
    assert!(
        (without - Vec2::new(1.0, 0.0)).norm() < 0.05,
        "RVO keeps going: {without:?}"
    );
    assert!(with.x < without.x - 0.05, "VGVO {with:?} vs RVO {without:?}");
}

/// A team of six ahead on the course, its centre `offset` to the side
/// (+y), coming the other way.
fn team_ahead(robot_v: (f64, f64), dir: f64, offset: f64) -> SwarmState {
    let mut q = vec![(0.0, 0.0)];
    let mut v = vec![robot_v];
    let mut team = vec![0];
    for k in 0..6 {
        q.push((dir * (5.0 + (k / 2) as f64 * 1.2), (k % 2) as f64 * 1.2 - 0.6 + offset));
        v.push((-dir * 0.5, 0.0));
        team.push(1);
    }
    let mut goals = vec![(dir * 20.0, 0.0)];
    goals.extend(q[1..].iter().map(|&(x, y)| (x - dir * 20.0, y)));
    state(&q, &v, &team, &goals)
}

/// A team ahead, a little to the right of the course: the dissertation's
/// VGVO dodges it by the short way, to the left, passing it on its wrong
/// side; the social rule keeps the other team on the left of the relative
/// motion and dodges right (−y going +x; mirrored, +y going −x).
#[test]
fn side_rule_passes_another_team_keeping_it_on_the_left() {
    assert_eq!(
        VoParams::vgvo().side_bias,
        0.0,
        "vgvo is the dissertation's, without the rule"
    );
    let (social, plain) = (VoParams::vgvo_social(), VoParams::vgvo());
    let (east, west) = (team_ahead((1.0, 0.0), 1.0, -0.5), team_ahead((-1.0, 0.0), -1.0, 0.5));
    let mut short_way = Vec::new();
    for seed in 1..=8 {
        assert!(
            step(&east, &social, 0.1, seed, 0)[0].y < -0.02,
            "seed {seed}: keep it on the left"
        );
        assert!(
            step(&west, &social, 0.1, seed, 0)[0].y > 0.02,
            "seed {seed}: keep it on the left"
        );
        short_way.push((
            step(&east, &plain, 0.1, seed, 0)[0].y,
            -step(&west, &plain, 0.1, seed, 0)[0].y,
        ));
    }
    // Sampled: the plain update's dodge is the short way on most seeds.
    let left = short_way.iter().filter(|(e, w)| *e > 0.0 && *w > 0.0).count();
    assert!(left >= 5, "plain VGVO: {short_way:?}");
}

/// The team-referenced social rule measures the side from the robot's
/// team, not the robot: a robot just above a team ahead, its teammates well
/// below, is told by its own position to pass below (keeping the team on its
/// left) and by its team's centroid that the team already is on the left,
/// so, unbiased, it mostly takes the short way, above. Cohesion off, so only
/// the rule differs.
#[test]
fn team_referenced_side_rule_follows_the_team() {
    let mut q = vec![(0.0, 0.5), (0.0, -3.5), (0.0, -4.5)];
    let mut v = vec![(1.0, 0.0); 3];
    let mut team = vec![0, 0, 0];
    for k in 0..6 {
        q.push((6.0 + (k / 2) as f64 * 1.2, (k % 2) as f64 * 1.2 - 0.6));
        v.push((-0.5, 0.0));
        team.push(1);
    }
    let goals: Vec<(f64, f64)> = q
        .iter()
        .zip(&team)
        .map(|(&(x, y), &t)| (x + if t == 0 { 20.0 } else { -20.0 }, y))
        .collect();
    let s = state(&q, &v, &team, &goals);
    let robot = VoParams {
        alpha: 0.0,
        beta: 0.0,
        ..VoParams::vgvo_social()
    };
    let team_ref = VoParams {
        side_reference: SideReference::Team,
        ..robot
    };
    let mut short_way = Vec::new();
    for seed in 1..=8 {
        assert!(
            step(&s, &robot, 0.1, seed, 0)[0].y < -0.02,
            "seed {seed}: robot-referenced goes below"
        );
        short_way.push(step(&s, &team_ref, 0.1, seed, 0)[0].y);
    }
    // Unbiased, the sampled dodge is the short way on most seeds (as plain VGVO's).
    let above = short_way.iter().filter(|&&y| y > 0.02).count();
    assert!(above >= 5, "team-referenced: {short_way:?}");
}

/// Being inside another team's grown shape costs at least what entering it
/// costs, and more the longer a candidate stays in.
#[test]
fn inside_never_costs_less_than_entering() {
    let (omega, dt, horizon, scale) = (10.0, 0.1, 10.0, 1.0);
    for t_enter in [0.0, 1e-6, 0.05, 0.1, 0.5, 3.0, 100.0] {
        // Group hit times are taken as at least one step.
        let entering = collision_penalty(omega, f64::max(t_enter, dt));
        for t_exit in [0.0, 0.1, 2.0, 10.0, f64::INFINITY] {
            assert!(
                inside_penalty(omega, dt, t_exit, horizon, scale) >= entering,
                "{t_enter} {t_exit}"
            );
        }
    }
    assert!(inside_penalty(omega, dt, 1.0, horizon, scale) < inside_penalty(omega, dt, 2.0, horizon, scale));
    assert_eq!(
        inside_penalty(omega, dt, f64::INFINITY, horizon, scale),
        omega / dt + omega
    );
}

/// A robot inside another team's grown disc (at its rim), its goal
/// straight across the team: it leaves by the near side instead of crossing.
#[test]
fn a_robot_inside_another_team_leaves_it_by_the_nearest_way() {
    let mut q = vec![(3.6, 0.0)];
    let mut team = vec![0];
    for k in 0..10 {
        let a = (k as f64 + 0.5) * std::f64::consts::TAU / 10.0;
        q.push((3.0 * a.cos(), 3.0 * a.sin()));
        team.push(1);
    }
    let n = q.len();
    let mut goals = vec![(-20.0, 0.0)];
    goals.extend(q[1..].iter().copied());
    let s = state(&q, &vec![(0.0, 0.0); n], &team, &goals);
    for seed in 1..=5 {
        let v = step(&s, &VoParams::vgvo(), 0.1, seed, 0)[0];
        assert!(v.x > 0.1, "seed {seed}: {v:?} heads into the team");
    }
}

/// The VGVO ray is v − v(Φ): a team moving away as fast as the robot
/// blocks nothing, the same team coming towards it does.
#[test]
fn a_moving_team_is_an_obstacle_by_its_relative_velocity() {
    let mut s = team_ahead((1.0, 0.0), 1.0, 0.0);
    for v in &mut s.v[1..] {
        *v = Vec2::new(1.0, 0.0);
    }
    for g in &mut s.goal[1..] {
        *g += Vec2::new(40.0, 0.0);
    }
    let away = step(&s, &VoParams::vgvo(), 0.1, 2, 0)[0];
    assert!((away - Vec2::new(1.0, 0.0)).norm() < 0.02, "following: {away:?}");
    for v in &mut s.v[1..] {
        *v = Vec2::new(-1.0, 0.0);
    }
    let towards = step(&s, &VoParams::vgvo(), 0.1, 2, 0)[0];
    assert!((towards - Vec2::new(1.0, 0.0)).norm() > 0.05, "head-on: {towards:?}");
}

#[test]
fn same_seed_same_velocities() {
    let s = state(
        &[(0.0, 0.0), (1.5, 0.2)],
        &[(0.3, 0.0), (-0.3, 0.0)],
        &[0, 1],
        &[(5.0, 0.0), (-5.0, 0.0)],
    );
    let p = VoParams::vgvo();
    assert_eq!(step(&s, &p, 0.1, 5, 3), step(&s, &p, 0.1, 5, 3));
    assert!(VoParams { samples: 0, ..p }.check().is_err());
}

/// Tangent steering, on cases worked by hand: a disc of radius 5 at 10 m
/// ahead is passed along the tangent 30° to the right (asin ½), keeping the
/// disc on the left; a course that misses the disc, a robot inside it, and
/// a disc behind are left alone; a group coming at the robot is steered by
/// the relative motion.
#[test]
fn steering_turns_to_the_tangent_that_keeps_the_group_on_the_left() {
    let (q, c) = (Vec2::zeros(), Vec2::new(10.0, 0.0));
    let still = Vec2::zeros();
    let v = steer_past(q, Vec2::new(1.0, 0.0), c, 5.0, still);
    let (s, k) = (0.5, 0.75f64.sqrt());
    assert!((v - Vec2::new(k, -s)).norm() < 1e-12, "{v:?}");
    // Already heading past it, inside it, away from it: unchanged.
    for (q, v) in [
        (Vec2::zeros(), Vec2::new(0.0, 1.0)),
        (Vec2::new(8.0, 0.0), Vec2::new(1.0, 0.0)),
        (Vec2::zeros(), Vec2::new(-1.0, 0.0)),
    ] {
        assert_eq!(steer_past(q, v, c, 5.0, still), v);
    }
    // Coming at 1 m/s: relative motion 2 m/s along +x, turned, then the group's velocity added back.
    let u = Vec2::new(-1.0, 0.0);
    let v = steer_past(q, Vec2::new(1.0, 0.0), c, 5.0, u);
    assert!((v - (u + Vec2::new(k, -s) * 2.0)).norm() < 1e-12, "{v:?}");
    // A group moving out of the way faster than the robot closes in: not hit, unchanged.
    let v = steer_past(q, Vec2::new(1.0, 0.0), c, 5.0, Vec2::new(2.0, 0.0));
    assert_eq!(v, Vec2::new(1.0, 0.0));
}

/// `vgvo-steer` turns before any penalty acts: with ω, the side rule and
/// flocking all off, the plain update holds its course into a team ahead
/// and the steering one veers right (−y going +x) on every seed.
#[test]
fn steering_acts_on_the_preferred_velocity() {
    assert!(VoParams::vgvo_steer().steer && !VoParams::vgvo_fast().steer && !VoParams::vgvo().steer);
    let bare = VoParams {
        omega: 0.0,
        side_bias: 0.0,
        alpha: 0.0,
        beta: 0.0,
        ..VoParams::vgvo()
    };
    let steering = VoParams { steer: true, ..bare };
    let east = team_ahead((1.0, 0.0), 1.0, 0.5);
    for seed in 1..=8 {
        assert!(step(&east, &bare, 0.1, seed, 0)[0].y.abs() < 1e-9, "seed {seed}");
        assert!(step(&east, &steering, 0.1, seed, 0)[0].y < -0.02, "seed {seed}");
    }
}

/// From outside the disc (a robot in the overlap rule by the stopping band
/// only), moving apart costs 0 and closing still costs more than any of it.
#[test]
fn outside_the_disc_every_way_apart_costs_nothing() {
    let (q, other, r) = (Vec2::zeros(), Vec2::new(1.2, 0.0), 1.07);
    assert_eq!(escape_penalty(q, Vec2::new(-1.0, 0.0), other, r), 0.0);
    assert_eq!(escape_penalty(q, Vec2::new(-0.1, 1.0), other, r), 0.0);
    assert!(escape_penalty(q, Vec2::new(0.1, 1.0), other, r) > 1e8);
}
