//! Drive: planar velocities from the controller become unicycle commands
//! (v, ω) and then wheel speeds for each robot's hardware model.
//!
//! Two mappings ([`Mapping`]):
//! - **offset point** (static): steer a point `l` ahead of the axle,
//!   `v = cosθ ẋ + sinθ ẏ`, `ω = (−sinθ ẋ + cosθ ẏ)/l`;
//! - **dynamic feedback linearisation** (De Luca, Oriolo, Vendittelli 2000):
//!   an extra state ξ = v per robot, `ξ̇ = u₁cosθ + u₂sinθ`,
//!   `ω = (u₂cosθ − u₁sinθ)/ξ`, with `u = a_d + k_d (v_d − ṗ)`. The
//!   feed-forward `a_d` is the controller's own planned acceleration where it
//!   has one ([`DriveInput::acceleration`]), otherwise the change of `v_d`
//!   between ticks. The references are velocities (the controllers replan
//!   every tick from where the robot is), so there is no position gain.
//!
//! The wheels saturate (both scaled alike, keeping the curvature), and ξ then
//! follows the speed the wheels really realise: integrating ξ from the
//! commanded speed would wind it up beyond what the robot can do, and it would
//! overshoot when the desired speed falls again.
//!
//! Singularity policy of the DFL (ξ = 0):
//! - a desired speed below `xi_min` means *stop*: ξ is reset to 0;
//! - starting from rest (ξ < `xi_min`) with a desired velocity ahead of the
//!   robot (within ±60°), ξ is re-initialised to the desired velocity's
//!   component along the heading, at least `xi_min`;
//! - with the desired velocity more than 60° off the heading the robot turns
//!   in place (v = 0, ω proportional to the heading error) until it is within
//!   that cone, then re-initialises as above;
//! - while moving, ξ never drops below `xi_min` (the floor), so ω stays bounded;
//! - where the sampled law would overshoot (k_d·dt·|v_d| > ξ: low ξ against
//!   the desired speed), ω turns the robot at most half-way to the desired
//!   direction per tick (|ω| ≤ ½ |error| / dt); otherwise the continuous law
//!   at the control rate chatters between the wheel limits.

mod model;
mod settings;

use crate::geometry::{wrap_angle, Pose2, Vec2};
pub use model::{ModelKind, RobotModel, WheelCommand};
pub use settings::{DriveSection, DriveSettings, Mapping};

/// Cone (radians) inside which the DFL starts moving instead of turning in place.
pub const START_CONE: f64 = std::f64::consts::FRAC_PI_3;
/// Gain of the turn-in-place heading controller, 1/s.
pub const TURN_GAIN: f64 = 3.0;
/// The share of the heading error DFL may turn in one tick, beyond the
/// desired direction's own turn rate (|ω − ω_ref| ≤ share · |error| / dt).
pub const TURN_SHARE: f64 = 0.5;
/// Smoothing of the desired direction's turn rate per tick (exponential average).
pub const REF_SMOOTHING: f64 = 0.1;
/// Bound on the desired direction's turn rate taken into account, rad/s
/// (about what an e-puck turns on the spot).
pub const MAX_TURN_RATE: f64 = 5.0;

/// Static offset-point mapping.
pub fn offset_point(theta: f64, vel: Vec2, l: f64) -> (f64, f64) {
    let (s, c) = theta.sin_cos();
    (c * vel.x + s * vel.y, (-s * vel.x + c * vel.y) / l)
}

/// Per-robot DFL state.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct DflState {
    /// ξ = v, the compensator state, m/s.
    pub xi: f64,
    /// The previous desired velocity, for the feed-forward acceleration.
    pub last_vd: Option<Vec2>,
    /// ξ̇ of the last step while moving (to integrate ξ from the realised speed).
    pub xi_dot: Option<f64>,
    /// The desired direction's turn rate, smoothed, rad/s.
    pub turn_rate: f64,
}

/// One step of dynamic feedback linearisation towards `vd` (with the
/// planned acceleration `ad`, if known); returns (v, ω). ξ is integrated from
/// the commanded v; [`Drive::step`] re-integrates it from the realised one.
pub fn dfl_step(
    state: &mut DflState,
    pose: Pose2,
    vd: Vec2,
    ad: Option<Vec2>,
    dt: f64,
    s: &DriveSettings,
) -> (f64, f64) {
    state.xi_dot = None;
    let speed = vd.norm();
    let finite = speed.is_finite() && pose.x.is_finite() && pose.y.is_finite() && pose.theta.is_finite();
    if !finite || speed < s.xi_min || dt.is_nan() || dt <= 0.0 {
        // Stop (and forget): nothing to steer towards, or nothing to trust.
        *state = DflState::default();
        return (0.0, 0.0);
    }
    let ad = ad
        .filter(|a| a.x.is_finite() && a.y.is_finite())
        .unwrap_or(match state.last_vd {
            Some(prev) => (vd - prev) / dt,
            None => Vec2::zeros(),
        });
    // How fast the desired direction itself turns, averaged over ticks (a
    // steady turn persists, a replanning controller's jitter averages out);
    // no faster than the robot can turn.
    let turn = match state.last_vd {
        Some(prev) if prev.norm() >= s.xi_min => wrap_angle(vd.y.atan2(vd.x) - prev.y.atan2(prev.x)) / dt,
        _ => 0.0,
    };
    state.last_vd = Some(vd);
    state.turn_rate += REF_SMOOTHING * (turn.clamp(-MAX_TURN_RATE, MAX_TURN_RATE) - state.turn_rate);
    let w_ref = state.turn_rate;
    let heading = pose.heading();
    if state.xi < s.xi_min {
        let err = wrap_angle(vd.y.atan2(vd.x) - pose.theta);
        if err.abs() > START_CONE {
            return (0.0, TURN_GAIN * err);
        }
        state.xi = vd.dot(&heading).max(s.xi_min);
    }
    let pdot = heading * state.xi;
    let u = ad + (vd - pdot) * s.kd;
    let (sin, cos) = pose.theta.sin_cos();
    let w = (u.y * cos - u.x * sin) / state.xi;
    // Sampled at the control rate, the law overshoots when k_d·dt·|v_d|/ξ > 1
    // (the heading error is corrected by more than itself in one tick, and at
    // low ξ the heading chatters between the wheel limits). There, turn
    // towards the desired direction by at most a share of the error per tick.
    let err = wrap_angle(vd.y.atan2(vd.x) - pose.theta);
    let w_max = TURN_SHARE * err.abs() / dt;
    let w = w.max(w_ref - w_max).min(w_ref + w_max);
    let xi_dot = u.x * cos + u.y * sin;
    let v = state.xi;
    state.xi = (state.xi + xi_dot * dt).max(s.xi_min);
    state.xi_dot = Some(xi_dot);
    (v, w)
}

/// Input for one robot at one control tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveInput {
    /// Current pose estimate.
    pub pose: Pose2,
    /// Desired planar velocity of the robot, m/s.
    pub velocity: Vec2,
    /// The controller's planned acceleration, m/s², where it has one.
    pub acceleration: Option<Vec2>,
}

/// The drive stage: one state per robot, stepped every control tick.
#[derive(Debug, Clone)]
pub struct Drive {
    settings: DriveSettings,
    models: Vec<RobotModel>,
    dfl: Vec<DflState>,
}

impl Drive {
    /// A drive stage for robots of the given models.
    pub fn new(settings: DriveSettings, models: Vec<RobotModel>) -> Self {
        let n = models.len();
        Self {
            settings,
            models,
            dfl: vec![DflState::default(); n],
        }
    }

    /// Forget a robot's compensator state (after a stop).
    pub fn reset(&mut self, robot: usize) {
        self.dfl[robot] = DflState::default();
    }

    /// Convert one robot's desired velocity into wheel speeds.
    pub fn step(&mut self, robot: usize, input: DriveInput, dt: f64) -> WheelCommand {
        let s = &self.settings;
        let (v, w) = match s.mapping {
            Mapping::OffsetPoint => offset_point(input.pose.theta, input.velocity, s.offset),
            Mapping::Dfl => dfl_step(
                &mut self.dfl[robot],
                input.pose,
                input.velocity,
                input.acceleration,
                dt,
                s,
            ),
        };
        let cmd = self.models[robot].wheels(v, w);
        let st = &mut self.dfl[robot];
        if let (Mapping::Dfl, Some(xi_dot)) = (s.mapping, st.xi_dot) {
            // No wind-up: ξ goes on from the speed the saturated wheels
            // realise, and never beyond what they can.
            let top = self.models[robot].max_speed();
            st.xi = (cmd.v + xi_dot * dt).clamp(s.xi_min, top.max(s.xi_min));
        }
        cmd
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn settings(mapping: Mapping) -> DriveSettings {
        DriveSettings {
            mapping,
            offset: 0.03,
            kd: 4.0,
            xi_min: 0.005,
        }
    }

    /// Integrate a unicycle exactly over dt.
    fn integrate(p: Pose2, v: f64, w: f64, dt: f64) -> Pose2 {
        if w.abs() < 1e-9 {
            Pose2::new(p.x + v * dt * p.theta.cos(), p.y + v * dt * p.theta.sin(), p.theta)
        } else {
            let th = p.theta + w * dt;
            Pose2::new(
                p.x + v / w * (th.sin() - p.theta.sin()),
                p.y - v / w * (th.cos() - p.theta.cos()),
                th,
            )
        }
    }

    #[test]
    fn offset_point_straight_and_sideways() {
        let (v, w) = offset_point(0.0, Vec2::new(0.1, 0.0), 0.03);
        assert!((v - 0.1).abs() < 1e-12 && w.abs() < 1e-12);
        let (v, w) = offset_point(0.0, Vec2::new(0.0, 0.03), 0.03);
        assert!(v.abs() < 1e-12 && (w - 1.0).abs() < 1e-12);
    }

    #[test]
    fn dfl_straight_line_from_rest() {
        let s = settings(Mapping::Dfl);
        let mut st = DflState::default();
        let mut p = Pose2::new(0.0, 0.0, 0.0);
        for _ in 0..100 {
            let (v, w) = dfl_step(&mut st, p, Vec2::new(0.1, 0.0), None, 0.05, &s);
            p = integrate(p, v, w, 0.05);
        }
        assert!((p.x - 0.5).abs() < 0.01, "{p:?}");
        assert!(p.y.abs() < 1e-9 && p.theta.abs() < 1e-9);
    }

    #[test]
    fn dfl_turns_in_place_when_goal_is_behind() {
        let s = settings(Mapping::Dfl);
        let mut st = DflState::default();
        let p = Pose2::new(0.0, 0.0, 0.0);
        let (v, w) = dfl_step(&mut st, p, Vec2::new(-0.1, 0.0), None, 0.05, &s);
        assert_eq!(v, 0.0);
        assert!(w.abs() > 1.0);
        let (v, w) = dfl_step(&mut st, p, Vec2::new(0.0, 0.0), None, 0.05, &s);
        assert_eq!((v, w), (0.0, 0.0));
    }

    #[test]
    fn dfl_tracks_a_circle() {
        // Reference: circle of radius R at speed V; the commanded ω must settle to V/R
        // and the unicycle must stay on the circle within 5 mm.
        let (r, speed, dt) = (0.3, 0.1, 0.02);
        let s = settings(Mapping::Dfl);
        let mut st = DflState::default();
        let mut p = Pose2::new(r, 0.0, std::f64::consts::FRAC_PI_2);
        let mut worst: f64 = 0.0;
        let mut last_w = 0.0;
        for k in 0..2000 {
            let phi = p.y.atan2(p.x);
            let vd = Vec2::new(-phi.sin(), phi.cos()) * speed;
            let (v, w) = dfl_step(&mut st, p, vd, None, dt, &s);
            p = integrate(p, v, w, dt);
            if k > 200 {
                worst = worst.max((p.position().norm() - r).abs());
            }
            last_w = w;
        }
        assert!(worst < 0.005, "radial error {worst}");
        assert!((last_w - speed / r).abs() < 0.05, "{last_w}");
    }

    #[test]
    fn dfl_does_not_wind_up_when_the_wheels_saturate() {
        // Ask for 0.5 m/s, four times what an e-puck can do, then for 0.05 m/s.
        let model = ModelKind::Epuck1.geometry();
        let mut d = Drive::new(settings(Mapping::Dfl), vec![model]);
        let mut p = Pose2::new(0.0, 0.0, 0.0);
        let input = |p, v| DriveInput {
            pose: p,
            velocity: Vec2::new(v, 0.0),
            acceleration: None,
        };
        for _ in 0..100 {
            let c = d.step(0, input(p, 0.5), 0.05);
            p = integrate(p, c.v, c.w, 0.05);
        }
        assert!(d.dfl[0].xi <= model.max_speed() * 1.2, "ξ wound up to {}", d.dfl[0].xi);
        // Slowing down follows at once: within 10 ticks the robot is near 0.05 m/s.
        let mut v = 0.0;
        for _ in 0..10 {
            let c = d.step(0, input(p, 0.05), 0.05);
            p = integrate(p, c.v, c.w, 0.05);
            v = c.v;
        }
        assert!((v - 0.05).abs() < 0.01, "still at {v} m/s");
    }

    #[test]
    fn the_controller_s_acceleration_is_fed_forward() {
        let s = settings(Mapping::Dfl);
        let p = Pose2::new(0.0, 0.0, 0.0);
        let (mut a, mut b) = (DflState::default(), DflState::default());
        // Both moving at 0.05 m/s along x.
        for st in [&mut a, &mut b] {
            dfl_step(st, p, Vec2::new(0.05, 0.0), None, 0.05, &s);
        }
        // The same desired velocity, but one knows the controller plans to speed up.
        dfl_step(&mut a, p, Vec2::new(0.05, 0.0), Some(Vec2::new(0.2, 0.0)), 0.05, &s);
        dfl_step(&mut b, p, Vec2::new(0.05, 0.0), None, 0.05, &s);
        assert!(a.xi > b.xi, "{} vs {}", a.xi, b.xi);
    }
}
