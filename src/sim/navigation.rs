//! Navigation experiments: the crossroad (teams swap places; Figs. 4.4–4.6)
//! and RVO2's Circle benchmark (agents swap to their antipodes).

use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

use super::metrics::{average_distances, contacts, hull_overlap, kumar_margin};
use super::{RunResult, Series};
use crate::control::swarm::{SwarmController, SwarmState};
use crate::geometry::Vec2;

/// A navigation run's world and limits.
#[derive(Debug, Clone)]
pub struct NavSetup {
    /// Initial state (velocities zero).
    pub state: SwarmState,
    /// Time step.
    pub dt: f64,
    /// Step limit.
    pub max_steps: u64,
    /// Distance to its goal at which a robot has arrived.
    pub goal_radius: f64,
    /// Team goal regions (centre, radius): where given, a robot has arrived
    /// when it is inside its team's region rather than at its own slot.
    pub team_goals: Vec<(Vec2, f64)>,
    /// Whether to evaluate the team metrics (eq. 4.16, M).
    pub team_metrics: bool,
}

/// Crossroad: `groups` teams (2 or 4) of `robots / groups`, normally
/// distributed around their start at distance `distance` from the centre,
/// swapping to the opposite side. Radius 0.5; robots start without overlap.
pub fn crossroad(robots: usize, groups: usize, distance: f64, sigma: f64, seed: u64) -> Result<NavSetup, String> {
    if groups != 2 && groups != 4 {
        return Err(format!("groups must be 2 or 4, got {groups}"));
    }
    if robots == 0 || !robots.is_multiple_of(groups) {
        return Err(format!("{robots} robots cannot be split into {groups} equal teams"));
    }
    let radius = 0.5;
    let per = robots / groups;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let normal = Normal::new(0.0, sigma).map_err(|e| e.to_string())?;
    let starts: Vec<Vec2> = (0..groups)
        .map(|g| {
            let a = g as f64 * std::f64::consts::TAU / groups as f64;
            Vec2::new(a.cos(), a.sin()) * distance
        })
        .collect();
    let mut s = SwarmState::default();
    for (g, c) in starts.iter().enumerate() {
        let mut placed = 0;
        let mut tries = 0;
        while placed < per {
            tries += 1;
            if tries > 1_000_000 {
                return Err("could not place robots without overlap; increase sigma".into());
            }
            let p = c + Vec2::new(normal.sample(&mut rng), normal.sample(&mut rng));
            if s.q.iter().any(|q| (q - p).norm() < 2.2 * radius) {
                continue;
            }
            s.q.push(p);
            s.v.push(Vec2::zeros());
            s.team.push(g);
            // The goal keeps the robot's place in its formation, mirrored through the centre.
            s.goal.push(-c + (p - c));
            s.radius.push(radius);
            placed += 1;
        }
    }
    // A team has arrived when all its robots are within the disc that held
    // its initial formation, moved to the goal side.
    let team_goals = starts
        .iter()
        .enumerate()
        .map(|(g, c)| {
            let spread = (0..s.len())
                .filter(|&i| s.team[i] == g)
                .map(|i| (s.q[i] - c).norm())
                .fold(0.0, f64::max);
            (-c, spread + radius)
        })
        .collect();
    Ok(NavSetup {
        state: s,
        dt: 0.1,
        max_steps: 4000,
        goal_radius: 1.0,
        team_goals,
        team_metrics: true,
    })
}

/// RVO2's Circle: `agents` on a circle of radius 200 swap to their antipodes.
pub fn circle(agents: usize) -> NavSetup {
    let mut s = SwarmState::default();
    for i in 0..agents {
        let a = i as f64 * std::f64::consts::TAU / agents as f64;
        let p = Vec2::new(a.cos(), a.sin()) * 200.0;
        s.q.push(p);
        s.v.push(Vec2::zeros());
        s.team.push(0);
        s.goal.push(-p);
        s.radius.push(1.5);
    }
    NavSetup {
        state: s,
        dt: 0.25,
        max_steps: 10_000,
        goal_radius: 1.5,
        team_goals: Vec::new(),
        team_metrics: false,
    }
}

fn arrived(setup: &NavSetup, s: &SwarmState, i: usize) -> bool {
    match setup.team_goals.get(s.team[i]) {
        Some((c, r)) => (s.q[i] - c).norm() <= *r,
        None => (s.goal[i] - s.q[i]).norm() <= setup.goal_radius,
    }
}

/// The mean of d_avg over the pairs of distinct teams.
fn mean_between(d: &[Vec<f64>]) -> f64 {
    let (mut sum, mut n) = (0.0, 0.0);
    for (a, da) in d.iter().enumerate() {
        for &dab in &da[a + 1..] {
            sum += dab;
            n += 1.0;
        }
    }
    sum / n
}

/// Run a navigation experiment to completion or the step limit.
pub fn run(
    setup: &NavSetup,
    controller: &mut dyn SwarmController,
    seed: u64,
    progress: &dyn Fn(u64),
) -> (RunResult, Series) {
    let mut s = setup.state.clone();
    let k = s.teams();
    let mut series = Series {
        columns: if setup.team_metrics {
            let mut c = Vec::new();
            for a in 0..k {
                for b in a..k {
                    c.push(format!("d_{a}{b}"));
                }
            }
            c.push("m".into());
            c.push("min_separation".into());
            c
        } else {
            vec!["min_separation".into()]
        },
        initial: s.q.clone(),
        teams: s.team.clone(),
        ..Default::default()
    };
    // Contacts need 2r; a wider search also gives a meaningful minimum separation.
    let search = 6.0 * s.radius.iter().copied().fold(0.0, f64::max) + 1e-9;
    let mut in_contact: std::collections::HashSet<(usize, usize)> = Default::default();
    let mut collisions = 0u64;
    let mut min_sep = f64::INFINITY;
    let mut min_margin = f64::INFINITY;
    // Completion is d_avg between teams back at 0.98 of what it is in the
    // goal configuration (the teams' average positions swapped, §4.4.1). The
    // goal formation is the start formation translated, so with the start's
    // d_avg as the reference the criterion would move with the draw (its
    // goal value differs from its start value by about ±2 %).
    let goal_between = setup
        .team_metrics
        .then(|| mean_between(&average_distances(&s.goal, &s.team, k)));
    let mut dipped = false;
    let mut completion = None;
    let mut at_goal = None;
    let mut last_m = None;
    let mut max_m: f64 = 0.0;
    let mut steps = 0;
    for step in 0..=setup.max_steps {
        let (pairs, sep) = contacts(&s.q, &s.radius, search);
        min_sep = min_sep.min(sep);
        let now: std::collections::HashSet<(usize, usize)> = pairs.into_iter().collect();
        collisions += now.difference(&in_contact).count() as u64;
        in_contact = now;
        let mut row = Vec::new();
        if let Some(reference) = goal_between {
            let d = average_distances(&s.q, &s.team, k);
            min_margin = min_margin.min(kumar_margin(&d));
            for (a, da) in d.iter().enumerate() {
                row.extend(da.iter().skip(a));
            }
            if mean_between(&d) < 0.98 * reference {
                dipped = true;
            } else if dipped && completion.is_none() {
                completion = Some(step);
            }
            let m = hull_overlap(&s.q, &s.team, k);
            row.push(m);
            last_m = Some(m);
            max_m = max_m.max(m);
        }
        row.push(sep);
        series.rows.push((step, row));
        let all_there = (0..s.len()).all(|i| arrived(setup, &s, i));
        if all_there && at_goal.is_none() {
            at_goal = Some(step);
        }
        steps = step;
        if all_there && (!setup.team_metrics || completion.is_some()) {
            break;
        }
        if step == setup.max_steps {
            break;
        }
        let v = controller.velocities(&s, setup.dt, step);
        for (q, vi) in s.q.iter_mut().zip(&v) {
            *q += vi * setup.dt;
        }
        s.v = v;
        if step % 50 == 0 {
            progress(step);
        }
    }
    series.last = s.q.clone();
    let result = RunResult {
        seed,
        steps,
        segregated: setup.team_metrics.then_some(min_margin > 0.0),
        final_m: last_m,
        max_m: setup.team_metrics.then_some(max_m),
        collisions,
        min_separation: min_sep,
        completion_step: completion,
        all_at_goal_step: at_goal,
        min_kumar_margin: setup.team_metrics.then_some(min_margin),
        final_at_goal: Some((0..s.len()).filter(|&i| arrived(setup, &s, i)).count() as f64 / s.len().max(1) as f64),
        invalid: None,
    };
    (result, series)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every robot straight to its goal at 1 m/s, through the others.
    struct Straight;

    impl SwarmController for Straight {
        fn name(&self) -> &'static str {
            "straight"
        }

        fn velocities(&mut self, s: &SwarmState, dt: f64, _step: u64) -> Vec<Vec2> {
            s.q.iter()
                .zip(&s.goal)
                .map(|(q, g)| {
                    let v = (g - q) / dt;
                    v * (1.0 / v.norm().max(1.0))
                })
                .collect()
        }
    }

    /// Two teams of two swap sides, but each team's goal is 0.5 m short of
    /// the other's start, so d_avg between them ends at 19.05 m against 20.05
    /// at the start. Completion is measured against the goal configuration:
    /// d_avg is back at 0.98 × 19.05 once the teams are 18.62 m apart
    /// along x (the y offsets add 0.05 m to the mean), 2 m/s apart after they
    /// cross, at t = 19.31 s: step 194. Against the start's 20.05 the run
    /// would never complete.
    #[test]
    fn completion_is_measured_against_the_goal_configuration() {
        let mut state = SwarmState::default();
        for (team, x, gx) in [(0, -10.0, 9.5), (1, 10.0, -9.5)] {
            for y in [-1.0, 1.0] {
                state.q.push(Vec2::new(x, y));
                state.v.push(Vec2::zeros());
                state.team.push(team);
                state.goal.push(Vec2::new(gx, y));
                state.radius.push(0.1);
            }
        }
        let setup = NavSetup {
            state,
            dt: 0.1,
            max_steps: 400,
            goal_radius: 0.05,
            team_goals: Vec::new(),
            team_metrics: true,
        };
        let (r, _) = run(&setup, &mut Straight, 1, &|_| {});
        assert_eq!(r.completion_step, Some(194), "{r:?}");
        assert_eq!(r.all_at_goal_step, Some(195), "{r:?}");
    }
}
