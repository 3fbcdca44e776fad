//! Controllers: the tracked world in, one desired planar velocity per robot out.
//!
//! Controllers are pure: no I/O, time comes in as `dt`. The runtime builds the
//! [`World`] from the tracks each control tick; robots that are lost or
//! stopped for safety are marked inactive and get no velocity.
//!
//! The swarm controllers of the dissertation live in submodules: [`vo`]
//! (VGVO and the RVO baseline), [`apf`], [`hierarchical`] and [`segclu`]
//! (the clustering potential), over the helpers [`geom`] and [`grid`]
//! (virtual neighbour sensing).

pub mod alpha;
pub mod apf;
pub mod external;
pub mod formation;
pub mod geom;
pub mod grid;
mod group;
pub mod hierarchical;
pub mod segclu;
mod settings;
pub mod swarm;
pub mod vo;

use crate::geometry::{Pose2, Vec2};
pub use settings::{
    apply_params, ControllerKind, ControllerSection, ControllerSettings, LabScale, ParamError, SwarmParams,
};

/// How much further apart than the safety separation the controller plans
/// to keep robots, per robot (metres).
pub const SEPARATION_MARGIN: f64 = 0.01;

/// The radius a controller plans a robot with: its body, or half the safety
/// separation plus [`SEPARATION_MARGIN`], whichever is larger (so the
/// separation stop stays a backstop).
pub fn planning_radius(body_radius: f64, min_separation: f64) -> f64 {
    body_radius.max(0.5 * min_separation + SEPARATION_MARGIN)
}

/// One robot as the controller sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotState {
    /// Pose on the floor.
    pub pose: Pose2,
    /// Estimated velocity, m/s.
    pub velocity: Vec2,
    /// Team index.
    pub team: usize,
    /// Whether the robot takes part in this tick.
    pub active: bool,
    /// Where this robot is going: its place in its team's formation,
    /// shifted to the team goal (the goal itself when the formation is not known).
    pub target: Vec2,
}

/// How close to its target a robot has arrived, metres (at most the team goal's radius).
pub const ARRIVAL_TOLERANCE: f64 = 0.03;

/// Whether robot `r` has arrived at its target, for its team's `goal`.
pub fn arrived(r: &RobotState, goal: &Goal) -> bool {
    (r.target - r.pose.position()).norm() <= goal.radius.min(ARRIVAL_TOLERANCE)
}

/// A team goal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Goal {
    /// Position, metres.
    pub position: Vec2,
    /// Arrival radius, metres.
    pub radius: f64,
}

/// Everything a controller may look at in one tick.
#[derive(Debug, Clone, Copy)]
pub struct World<'a> {
    /// All robots, in configuration order.
    pub robots: &'a [RobotState],
    /// Goals by team index.
    pub goals: &'a [Goal],
}

/// A swarm controller.
pub trait Controller: Send {
    /// Short name for logs and summaries.
    fn name(&self) -> &'static str;
    /// Desired velocity per robot (zero for inactive robots).
    fn step(&mut self, world: &World<'_>, dt: f64) -> Vec<Vec2>;
    /// The acceleration the last step planned for robot `robot` (its new
    /// velocity against the one it started from), where the controller has
    /// one: dynamic feedback linearisation feeds it forward.
    fn acceleration(&self, _robot: usize) -> Option<Vec2> {
        None
    }
}

/// Build the configured controller for robots of the given body radii.
pub fn build(settings: &ControllerSettings, radii: &[f64], seed: u64) -> Box<dyn Controller> {
    use ControllerKind as K;
    // By kind, so that a new controller does not compile until it is built here.
    let swarm: Box<dyn swarm::SwarmController> = match (settings.kind, settings.swarm) {
        (K::GoToGoal, _) => return Box::new(GoToGoal::new(settings, radii.len())),
        // Its velocities come from outside, through the runtime (`external::Gate`).
        (K::External, _) => return Box::new(Held("external")),
        (K::Vgvo | K::VgvoSocial | K::VgvoFast | K::VgvoSteer | K::Rvo, Some(SwarmParams::Vo(params))) => {
            Box::new(swarm::Sampled {
                name: settings.kind.as_str(),
                params,
                seed,
            })
        }
        (K::Apf, Some(SwarmParams::Apf(params))) => Box::new(apf::Apf { params }),
        (K::Hierarchical, Some(SwarmParams::Hierarchical(params))) => {
            Box::new(hierarchical::Hierarchical::new(params, seed))
        }
        // Validation gives every swarm controller its own parameters; anything
        // else is a bug, and the robots are held rather than driven by another controller.
        (K::Vgvo | K::VgvoSocial | K::VgvoFast | K::VgvoSteer | K::Rvo | K::Apf | K::Hierarchical, _) => {
            tracing::error!(
                controller = settings.kind.as_str(),
                "controller without its parameters: robots held"
            );
            return Box::new(Held("held"));
        }
    };
    Box::new(SwarmAdapter {
        inner: swarm,
        radii: radii.to_vec(),
        step: 0,
        accel: Vec::new(),
    })
}

/// Holds every robot (no velocity): what runs when a controller cannot be
/// built, and in place of a built-in one when an external controller drives every team.
struct Held(&'static str);

impl Controller for Held {
    fn name(&self) -> &'static str {
        self.0
    }

    fn step(&mut self, world: &World<'_>, _dt: f64) -> Vec<Vec2> {
        vec![Vec2::zeros(); world.robots.len()]
    }
}

/// Runs a swarm controller on the tracked world: every robot is an obstacle
/// (inactive ones standing still where last seen), only active ones move.
pub struct SwarmAdapter {
    inner: Box<dyn swarm::SwarmController>,
    radii: Vec<f64>,
    step: u64,
    /// Each robot's planned acceleration in the last step.
    accel: Vec<Vec2>,
}

impl Controller for SwarmAdapter {
    fn name(&self) -> &'static str {
        self.inner.name()
    }

    fn step(&mut self, world: &World<'_>, dt: f64) -> Vec<Vec2> {
        let state = swarm::SwarmState {
            q: world.robots.iter().map(|r| r.pose.position()).collect(),
            v: world
                .robots
                .iter()
                .map(|r| if r.active { r.velocity } else { Vec2::zeros() })
                .collect(),
            team: world.robots.iter().map(|r| r.team).collect(),
            goal: world.robots.iter().map(|r| r.target).collect(),
            radius: self.radii.clone(),
        };
        let v = self.inner.velocities(&state, dt, self.step);
        self.step += 1;
        let out: Vec<Vec2> = world
            .robots
            .iter()
            .zip(v)
            .map(|(r, v)| {
                if !r.active || arrived(r, &world.goals[r.team]) {
                    Vec2::zeros()
                } else {
                    v
                }
            })
            .collect();
        self.accel = accelerations(&out, &state.v, dt);
        out
    }

    fn acceleration(&self, robot: usize) -> Option<Vec2> {
        self.accel.get(robot).copied()
    }
}

/// Straight to the robot's target: proportional, speed- and
/// acceleration-limited, zero once arrived.
#[derive(Debug, Clone)]
pub struct GoToGoal {
    gain: f64,
    max_speed: f64,
    max_accel: f64,
    last: Vec<Vec2>,
    accel: Vec<Vec2>,
}

impl GoToGoal {
    /// A go-to-goal controller for `robots` robots.
    pub fn new(s: &ControllerSettings, robots: usize) -> Self {
        Self {
            gain: s.gain,
            max_speed: s.max_speed,
            max_accel: s.max_accel,
            last: vec![Vec2::zeros(); robots],
            accel: vec![Vec2::zeros(); robots],
        }
    }
}

/// The accelerations that take velocities `from` to `to` in `dt`.
fn accelerations(to: &[Vec2], from: &[Vec2], dt: f64) -> Vec<Vec2> {
    to.iter()
        .zip(from)
        .map(|(new, old)| if dt > 0.0 { (new - old) / dt } else { Vec2::zeros() })
        .collect()
}

/// Limit `v` to `max` in norm.
pub fn clamp_norm(v: Vec2, max: f64) -> Vec2 {
    let n = v.norm();
    if n > max && n > 0.0 {
        v * (max / n)
    } else {
        v
    }
}

impl Controller for GoToGoal {
    fn name(&self) -> &'static str {
        "go-to-goal"
    }

    fn step(&mut self, world: &World<'_>, dt: f64) -> Vec<Vec2> {
        let out: Vec<Vec2> = world
            .robots
            .iter()
            .zip(&self.last)
            .map(|(r, last)| {
                if !r.active {
                    return Vec2::zeros();
                }
                let to_goal = r.target - r.pose.position();
                let wanted = if arrived(r, &world.goals[r.team]) {
                    Vec2::zeros()
                } else {
                    clamp_norm(to_goal * self.gain, self.max_speed)
                };
                last + clamp_norm(wanted - last, self.max_accel * dt)
            })
            .collect();
        self.accel = accelerations(&out, &self.last, dt);
        self.last.clone_from(&out);
        out
    }

    fn acceleration(&self, robot: usize) -> Option<Vec2> {
        self.accel.get(robot).copied()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn settings() -> ControllerSettings {
        ControllerSettings {
            kind: ControllerKind::GoToGoal,
            rate_hz: 20.0,
            max_speed: 0.1,
            max_accel: 1.0,
            gain: 1.0,
            sensing_radius: 0.5,
            swarm: None,
            external_section: None,
        }
    }

    #[test]
    fn heads_for_the_goal_limited_and_stops_inside_radius() {
        let mut c = GoToGoal::new(&settings(), 2);
        let robots = [
            RobotState {
                pose: Pose2::new(0.0, 0.0, 0.0),
                velocity: Vec2::zeros(),
                team: 0,
                active: true,
                target: Vec2::new(1.0, 1.0),
            },
            RobotState {
                pose: Pose2::new(1.0, 0.99, 0.0),
                velocity: Vec2::zeros(),
                team: 0,
                active: true,
                target: Vec2::new(1.0, 1.0),
            },
        ];
        let goals = [Goal {
            position: Vec2::new(1.0, 1.0),
            radius: 0.05,
        }];
        let world = World {
            robots: &robots,
            goals: &goals,
        };
        let mut v = Vec::new();
        for _ in 0..10 {
            v = c.step(&world, 0.05);
        }
        assert!((v[0].norm() - 0.1).abs() < 1e-9);
        assert!((v[0].x - v[0].y).abs() < 1e-9);
        assert_eq!(v[1], Vec2::zeros());
        // Acceleration limit: first step from rest is at most max_accel·dt.
        let mut c = GoToGoal::new(&settings(), 2);
        let v = c.step(&world, 0.05);
        assert!(v[0].norm() <= 0.05 + 1e-12);
    }
}
