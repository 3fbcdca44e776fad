//! Hierarchical abstraction baseline (Santos & Chaimowicz 2011): each team is
//! abstracted as an ellipse steered to the team goal; ellipses avoid one
//! another with a social rule (always turn counter-clockwise); robots track
//! their ellipse through a potential-field vector field, which is their
//! preferred velocity in the sampled RVO update that keeps them from
//! colliding (local sensing only).
//!
//! The ellipse of a team has its centre at the abstraction's own state (it
//! starts at the team centroid), its major axis along its velocity, and an
//! area that holds the team at the packing density `density`.

use super::swarm::{SwarmController, SwarmState};
use super::vo::{self, VoParams};
use crate::geometry::Vec2;

/// Parameters.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HierParams {
    /// Speed of the abstraction, ≤ v_max.
    pub team_speed: f64,
    /// Major/minor axis ratio of the ellipse.
    pub aspect: f64,
    /// Fraction of the ellipse's area covered by robot discs.
    pub density: f64,
    /// Clearance kept between ellipses, beyond their radii.
    pub clearance: f64,
    /// Look-ahead for ellipse conflicts, seconds.
    pub lookahead: f64,
    /// Gain pulling robots into their ellipse.
    pub shape_gain: f64,
    /// RVO samples per robot and step for robot–robot avoidance.
    pub samples: usize,
    /// v_max.
    pub max_speed: f64,
    /// a_max.
    pub max_accel: f64,
    /// Sensing radius for robot–robot avoidance.
    pub sensing_radius: f64,
}

impl Default for HierParams {
    fn default() -> Self {
        Self {
            // The preferred speed of the other controllers (equal-speed comparison).
            team_speed: 1.0,
            aspect: 1.5,
            density: 0.5,
            clearance: 1.0,
            lookahead: 8.0,
            shape_gain: 1.0,
            samples: 100,
            max_speed: 1.0,
            max_accel: 2.0,
            sensing_radius: 6.0,
        }
    }
}

/// The abstraction of one team.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ellipse {
    /// Centre.
    pub centre: Vec2,
    /// Velocity.
    pub velocity: Vec2,
    /// Semi-major axis.
    pub a: f64,
    /// Semi-minor axis.
    pub b: f64,
}

impl Ellipse {
    fn axis(&self) -> Vec2 {
        let n = self.velocity.norm();
        if n > 1e-9 {
            self.velocity / n
        } else {
            Vec2::x()
        }
    }

    /// Level function: < 1 inside, 1 on the boundary.
    pub fn level(&self, p: Vec2) -> f64 {
        let e = self.axis();
        let d = p - self.centre;
        let (x, y) = (d.dot(&e), d.x * -e.y + d.y * e.x);
        (x / self.a).powi(2) + (y / self.b).powi(2)
    }

    /// Gradient of the level function.
    fn grad(&self, p: Vec2) -> Vec2 {
        let e = self.axis();
        let n = Vec2::new(-e.y, e.x);
        let d = p - self.centre;
        let (x, y) = (d.dot(&e), d.dot(&n));
        e * (2.0 * x / (self.a * self.a)) + n * (2.0 * y / (self.b * self.b))
    }
}

/// The hierarchical controller; keeps one ellipse per team.
#[derive(Debug, Clone)]
pub struct Hierarchical {
    /// Parameters.
    pub params: HierParams,
    /// Team abstractions, created on the first step.
    pub ellipses: Vec<Ellipse>,
    goals: Vec<Vec2>,
    seed: u64,
}

impl Hierarchical {
    /// A new controller.
    pub fn new(params: HierParams, seed: u64) -> Self {
        Self {
            params,
            ellipses: Vec::new(),
            goals: Vec::new(),
            seed,
        }
    }

    fn init(&mut self, s: &SwarmState) {
        let p = &self.params;
        let k = s.teams();
        self.ellipses.clear();
        self.goals.clear();
        for t in 0..k {
            let members: Vec<usize> = (0..s.len()).filter(|&i| s.team[i] == t).collect();
            let n = members.len().max(1) as f64;
            let centre = members.iter().map(|&i| s.q[i]).sum::<Vec2>() / n;
            let goal = members.iter().map(|&i| s.goal[i]).sum::<Vec2>() / n;
            let r = members.iter().map(|&i| s.radius[i]).fold(0.0, f64::max);
            let area = n * std::f64::consts::PI * r * r / p.density;
            let b = (area / (std::f64::consts::PI * p.aspect)).sqrt();
            self.ellipses.push(Ellipse {
                centre,
                velocity: Vec2::zeros(),
                a: b * p.aspect,
                b,
            });
            self.goals.push(goal);
        }
    }

    /// Steer the abstractions one step: towards the goal, turning
    /// counter-clockwise while another ellipse lies on the course.
    fn steer(&mut self, dt: f64) {
        let p = self.params;
        let snapshot = self.ellipses.clone();
        for (k, e) in self.ellipses.iter_mut().enumerate() {
            let to_goal = self.goals[k] - e.centre;
            let d = to_goal.norm();
            if d < 1e-6 {
                e.velocity = Vec2::zeros();
                continue;
            }
            let speed = p.team_speed.min(d);
            let mut dir = to_goal / d;
            for _ in 0..36 {
                let blocked = snapshot.iter().enumerate().any(|(l, o)| {
                    if l == k {
                        return false;
                    }
                    let rel_p = o.centre - e.centre;
                    let rel_v = dir * speed - o.velocity;
                    let rr = e.a + o.a + p.clearance;
                    let t = super::geom::ray_circle(Vec2::zeros(), rel_v, rel_p, rr);
                    matches!(t, Some(t) if t < p.lookahead) && rel_p.norm() < d + rr
                });
                if !blocked {
                    break;
                }
                // Social rule: always turn counter-clockwise.
                let (s, c) = (10f64.to_radians()).sin_cos();
                dir = Vec2::new(c * dir.x - s * dir.y, s * dir.x + c * dir.y);
            }
            e.velocity = dir * speed;
            e.centre += e.velocity * dt;
        }
    }
}

impl SwarmController for Hierarchical {
    fn name(&self) -> &'static str {
        "hierarchical"
    }

    fn velocities(&mut self, s: &SwarmState, dt: f64, step: u64) -> Vec<Vec2> {
        if self.ellipses.len() != s.teams() {
            self.init(s);
        }
        self.steer(dt);
        let p = self.params;
        // The vector field: move with the abstraction, fall into the ellipse when outside.
        let field: Vec<Vec2> = (0..s.len())
            .map(|i| {
                let e = &self.ellipses[s.team[i]];
                let level = e.level(s.q[i]);
                let mut v = e.velocity;
                if level > 1.0 {
                    let g = e.grad(s.q[i]);
                    v -= g / g.norm().max(1e-9) * (p.shape_gain * (level - 1.0).min(2.0));
                }
                v
            })
            .collect();
        let rvo = VoParams {
            samples: p.samples,
            max_speed: p.max_speed,
            pref_speed: p.max_speed,
            max_accel: p.max_accel,
            sensing_radius: p.sensing_radius,
            ..VoParams::rvo()
        };
        vo::step_with_pref(s, &rvo, dt, self.seed, step, Some(&field))
    }
}
