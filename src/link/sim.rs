//! The `sim` link: in-process robots that integrate the wheel speeds they
//! are sent, for the virtual rig and for trying controllers without
//! hardware. Each command takes effect after the link latency, is clamped
//! to the robot model's wheel limit, and each wheel's speed carries a
//! seeded relative actuation noise. Motion between command changes is the
//! exact unicycle arc.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

use super::{Command, Link, LinkError, Outgoing};
use crate::drive::RobotModel;
use crate::geometry::Pose2;

/// Imperfections of the simulated robots and radio.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimParams {
    /// Delay from hand-off to the wheels turning.
    pub latency: Duration,
    /// Relative standard deviation of each wheel's speed (0.02 = 2 %).
    pub noise: f64,
    /// Seed of the noise.
    pub seed: u64,
}

impl Default for SimParams {
    fn default() -> Self {
        Self {
            latency: Duration::from_millis(30),
            noise: 0.02,
            seed: 1,
        }
    }
}

/// One simulated robot.
#[derive(Debug, Clone)]
pub struct SimRobot {
    /// True pose.
    pub pose: Pose2,
    /// Wheel speeds now, steps/s (after the firmware's limit and quantisation, and noise).
    pub wheels: (f64, f64),
    /// Geometry and limits.
    pub model: RobotModel,
    /// Distance driven, metres.
    pub odometer: f64,
    /// Commands not yet in effect: `(effective time, left, right)`.
    pending: VecDeque<(Duration, i32, i32)>,
    /// Commands handed over so far.
    pub commands: u64,
}

impl SimRobot {
    /// Its velocity on the floor now, m/s (the wheels' mean speed along its heading).
    pub fn velocity(&self) -> crate::geometry::Vec2 {
        let v = 0.5 * (self.wheels.0 + self.wheels.1) * self.model.metres_per_step();
        let (s, c) = self.pose.theta.sin_cos();
        crate::geometry::Vec2::new(v * c, v * s)
    }
}

/// The simulated robots, integrated in time.
#[derive(Debug)]
pub struct SimWorld {
    robots: Vec<SimRobot>,
    t: Duration,
    params: SimParams,
    rng: rand_chacha::ChaCha8Rng,
}

/// A world shared by the robots' links and whoever reads the true poses.
pub type SharedWorld = Arc<Mutex<SimWorld>>;

/// The exact unicycle motion for `dt` at wheel speeds `(left, right)` m/s.
pub fn arc(p: Pose2, left: f64, right: f64, axle: f64, dt: f64) -> Pose2 {
    let v = 0.5 * (left + right);
    let w = (right - left) / axle;
    if w.abs() < 1e-12 {
        let (s, c) = p.theta.sin_cos();
        return Pose2::new(p.x + v * dt * c, p.y + v * dt * s, p.theta);
    }
    let th = p.theta + w * dt;
    let r = v / w;
    Pose2::new(
        p.x + r * (th.sin() - p.theta.sin()),
        p.y - r * (th.cos() - p.theta.cos()),
        th,
    )
}

impl SimWorld {
    /// Robots of `models` at `poses`, at rest, at time zero.
    pub fn new(models: &[RobotModel], poses: &[Pose2], params: SimParams) -> Self {
        Self {
            robots: models
                .iter()
                .zip(poses)
                .map(|(m, p)| SimRobot {
                    pose: *p,
                    wheels: (0.0, 0.0),
                    model: *m,
                    odometer: 0.0,
                    pending: VecDeque::new(),
                    commands: 0,
                })
                .collect(),
            t: Duration::ZERO,
            rng: rand_chacha::ChaCha8Rng::seed_from_u64(params.seed),
            params,
        }
    }

    /// A shared world.
    pub fn shared(self) -> SharedWorld {
        Arc::new(Mutex::new(self))
    }

    /// The robots.
    pub fn robots(&self) -> &[SimRobot] {
        &self.robots
    }

    /// The simulation time.
    pub fn time(&self) -> Duration {
        self.t
    }

    /// Robot `i` was handed wheel speeds (steps/s) at time `at`.
    pub fn command(&mut self, i: usize, at: Duration, left: i32, right: i32) {
        let when = at + self.params.latency;
        if let Some(r) = self.robots.get_mut(i) {
            r.pending.push_back((when, left, right));
            r.commands += 1;
        }
    }

    fn apply(&mut self, i: usize, left: i32, right: i32) {
        let noise = Normal::new(1.0, self.params.noise.max(0.0)).expect("valid sigma");
        let (kl, kr) = if self.params.noise > 0.0 {
            (noise.sample(&mut self.rng), noise.sample(&mut self.rng))
        } else {
            (1.0, 1.0)
        };
        let r = &mut self.robots[i];
        // The firmware clamps and quantises the commanded speed; the wheel then
        // runs that speed with the motor's error.
        let kind = r.model.kind;
        r.wheels = (kind.realised_steps(left) * kl, kind.realised_steps(right) * kr);
    }

    fn drive(&mut self, i: usize, dt: f64) {
        let r = &mut self.robots[i];
        let m = r.model.metres_per_step();
        let (l, rr) = (r.wheels.0 * m, r.wheels.1 * m);
        r.pose = arc(r.pose, l, rr, r.model.axle_length, dt);
        r.odometer += 0.5 * (l.abs() + rr.abs()) * dt;
    }

    /// Integrate every robot up to time `t`, applying commands as they take effect.
    pub fn advance_to(&mut self, t: Duration) {
        for i in 0..self.robots.len() {
            let mut now = self.t;
            while let Some(&(when, l, r)) = self.robots[i].pending.front() {
                if when > t {
                    break;
                }
                let when = when.max(now);
                self.drive(i, (when - now).as_secs_f64());
                now = when;
                self.robots[i].pending.pop_front();
                self.apply(i, l, r);
            }
            if t > now {
                self.drive(i, (t - now).as_secs_f64());
            }
        }
        self.t = self.t.max(t);
    }
}

/// One robot's link into a [`SimWorld`]: a command advances the world to
/// its time and is queued to take effect after the latency.
pub struct SimLink {
    robot: String,
    index: usize,
    world: SharedWorld,
}

impl SimLink {
    /// The link of robot `index` of `world`.
    pub fn new(robot: &str, index: usize, world: SharedWorld) -> Self {
        Self {
            robot: robot.to_string(),
            index,
            world,
        }
    }
}

#[async_trait::async_trait]
impl Link for SimLink {
    fn robot(&self) -> &str {
        &self.robot
    }

    async fn send(&mut self, out: Outgoing) -> Result<(), LinkError> {
        let (l, r) = match out.command {
            Command::Drive(c) => (c.left, c.right),
            Command::Stop(_) => (0, 0),
        };
        let mut w = self.world.lock().expect("sim world poisoned");
        w.advance_to(out.t);
        w.command(self.index, out.t, l, r);
        Ok(())
    }

    async fn flush(&mut self) -> Result<(), LinkError> {
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::drive::ModelKind;

    fn world(noise: f64, latency_ms: u64) -> SimWorld {
        let m = ModelKind::Epuck1.geometry();
        SimWorld::new(
            &[m],
            &[Pose2::new(0.0, 0.0, 0.0)],
            SimParams {
                latency: Duration::from_millis(latency_ms),
                noise,
                seed: 3,
            },
        )
    }

    #[test]
    fn straight_line_at_the_commanded_speed_after_the_latency() {
        let mut w = world(0.0, 50);
        let m = w.robots()[0].model;
        w.command(0, Duration::ZERO, 500, 500);
        w.advance_to(Duration::from_millis(40));
        assert_eq!(w.robots()[0].pose.x, 0.0, "not yet: latency");
        w.advance_to(Duration::from_millis(1050));
        let expect = 500.0 * m.metres_per_step();
        assert!(
            (w.robots()[0].pose.x - expect).abs() < 1e-9,
            "{} vs {expect}",
            w.robots()[0].pose.x
        );
        assert!(w.robots()[0].pose.y.abs() < 1e-12);
    }

    #[test]
    fn a_circle_of_known_radius_closes_and_limits_hold() {
        let mut w = world(0.0, 0);
        let m = w.robots()[0].model;
        // R = L/2 · (r + l)/(r − l) with l = 250, r = 500 → R = 1.5 L (both
        // speeds the e-puck1 step timer runs exactly).
        w.command(0, Duration::ZERO, 250, 500);
        let v = 375.0 * m.metres_per_step();
        let radius = 1.5 * m.axle_length;
        let period = 2.0 * std::f64::consts::PI * radius / v;
        w.advance_to(Duration::from_secs_f64(period));
        let p = w.robots()[0].pose;
        assert!(p.x.abs() < 1e-9 && p.y.abs() < 1e-9, "{p:?}");
        w.advance_to(Duration::from_secs_f64(period * 1.5));
        assert!((w.robots()[0].pose.y - 2.0 * radius).abs() < 1e-9);
        // Beyond the wheel limit: clamped.
        w.command(0, w.time(), 5000, -5000);
        w.advance_to(w.time() + Duration::from_millis(1));
        assert_eq!(w.robots()[0].wheels, (1000.0, -1000.0));
        // The firmware's step timer: 600 steps/s run at 625.
        w.command(0, w.time(), 600, -600);
        w.advance_to(w.time() + Duration::from_millis(1));
        assert_eq!(w.robots()[0].wheels, (625.0, -625.0));
    }

    #[test]
    fn noise_is_seeded_and_unbiased() {
        let run = || {
            let mut w = world(0.05, 0);
            for k in 0..200u64 {
                w.command(0, Duration::from_millis(k * 50), 400, 400);
            }
            w.advance_to(Duration::from_secs(10));
            w.robots()[0].odometer
        };
        let (a, b) = (run(), run());
        assert_eq!(a, b, "deterministic for a seed");
        let expect = 400.0 * ModelKind::Epuck1.geometry().metres_per_step() * 10.0;
        assert!((a / expect - 1.0).abs() < 0.02, "{a} vs {expect}");
    }
}
