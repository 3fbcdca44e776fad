//! Robot hardware models and the unicycle-to-wheel conversion.

use std::f64::consts::PI;
use std::str::FromStr;

/// Which robot hardware.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ModelKind {
    /// GCtronic e-puck (first generation).
    Epuck1,
    /// GCtronic e-puck2.
    Epuck2,
}

impl FromStr for ModelKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "epuck1" | "e-puck1" | "epuck" => Ok(ModelKind::Epuck1),
            "epuck2" | "e-puck2" => Ok(ModelKind::Epuck2),
            other => Err(format!("unknown robot model `{other}`; expected epuck1 or epuck2")),
        }
    }
}

impl ModelKind {
    /// Config spelling.
    pub fn as_str(self) -> &'static str {
        match self {
            ModelKind::Epuck1 => "epuck1",
            ModelKind::Epuck2 => "epuck2",
        }
    }

    /// The model's geometry and limits.
    pub fn geometry(self) -> RobotModel {
        match self {
            // NickelsLab/epuck-player-driver (the UFMG rig's driver); e_motors.c limit.
            ModelKind::Epuck1 => RobotModel {
                wheel_radius: 0.0206,
                axle_length: 0.05255,
                steps_per_rev: 1000.0,
                max_steps_per_s: 1000,
                body_radius: 0.035,
                kind: ModelKind::Epuck1,
            },
            // The same 41 mm wheels as the e-puck1 (EPFL's e-puck2 course code: a
            // 13 cm wheel perimeter, a 5.35 cm axle); e-puck2 motors.h limit.
            ModelKind::Epuck2 => RobotModel {
                wheel_radius: 0.13 / (2.0 * PI),
                axle_length: 0.0535,
                steps_per_rev: 1000.0,
                max_steps_per_s: 1100,
                body_radius: 0.035,
                kind: ModelKind::Epuck2,
            },
        }
    }
}

impl ModelKind {
    /// The wheel speed (steps/s) the firmware really runs for a commanded
    /// `steps`: clamped to the limit, then quantised by the step timer.
    ///
    /// - e-puck1 (`e_motors.c`): one step every ⌊10000/|v|⌋ × 0.1 ms, so 600–625
    ///   all run at 625 and 950 runs at 1000;
    /// - e-puck2 (`motors.c`): two microsteps per step on a 100 kHz timer, a step
    ///   every 2·⌊50000/|v|⌋ × 10 µs.
    pub fn realised_steps(self, steps: i32) -> f64 {
        let limit = self.geometry().max_steps_per_s;
        let v = steps.clamp(-limit, limit);
        if v == 0 {
            return 0.0;
        }
        let period = match self {
            ModelKind::Epuck1 => (10_000 / v.abs()) as f64 * 1e-4,
            ModelKind::Epuck2 => 2.0 * (50_000 / v.abs()) as f64 * 1e-5,
        };
        (1.0 / period).copysign(v as f64)
    }
}

/// Geometry and wheel limits of a differential-drive robot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotModel {
    /// Wheel radius, metres.
    pub wheel_radius: f64,
    /// Distance between the wheels, metres.
    pub axle_length: f64,
    /// Motor steps per wheel revolution.
    pub steps_per_rev: f64,
    /// Wheel speed limit, steps per second.
    pub max_steps_per_s: i32,
    /// Body radius, metres.
    pub body_radius: f64,
    /// The hardware, whose firmware quantises wheel speeds ([`ModelKind::realised_steps`]).
    pub kind: ModelKind,
}

/// A unicycle command and the wheel speeds that realise it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WheelCommand {
    /// Forward speed actually commanded, m/s.
    pub v: f64,
    /// Turn rate actually commanded, rad/s (counter-clockwise positive).
    pub w: f64,
    /// Left wheel, steps/s.
    pub left: i32,
    /// Right wheel, steps/s.
    pub right: i32,
}

impl WheelCommand {
    /// Both wheels at rest.
    pub const STOP: WheelCommand = WheelCommand {
        v: 0.0,
        w: 0.0,
        left: 0,
        right: 0,
    };
}

impl RobotModel {
    /// Metres travelled per motor step.
    pub fn metres_per_step(&self) -> f64 {
        2.0 * PI * self.wheel_radius / self.steps_per_rev
    }

    /// Top linear speed, m/s.
    pub fn max_speed(&self) -> f64 {
        self.max_steps_per_s as f64 * self.metres_per_step()
    }

    /// Convert (v, ω) to wheel steps/s. If a wheel would exceed the limit,
    /// both are scaled by the same factor, so the path's curvature is kept.
    /// The returned `v`, `w` are the ones the rounded wheel speeds realise.
    pub fn wheels(&self, v: f64, w: f64) -> WheelCommand {
        if !(v.is_finite() && w.is_finite()) {
            return WheelCommand::STOP;
        }
        let k = 1.0 / self.metres_per_step();
        let half = self.axle_length / 2.0;
        let mut left = (v - w * half) * k;
        let mut right = (v + w * half) * k;
        let limit = self.max_steps_per_s as f64;
        let peak = left.abs().max(right.abs());
        if peak > limit {
            let s = limit / peak;
            left *= s;
            right *= s;
        }
        let left = (left.round() as i32).clamp(-self.max_steps_per_s, self.max_steps_per_s);
        let right = (right.round() as i32).clamp(-self.max_steps_per_s, self.max_steps_per_s);
        self.from_steps(left, right)
    }

    /// The unicycle command realised by given wheel speeds.
    pub fn from_steps(&self, left: i32, right: i32) -> WheelCommand {
        let m = self.metres_per_step();
        let (l, r) = (left as f64 * m, right as f64 * m);
        WheelCommand {
            v: (l + r) / 2.0,
            w: (r - l) / self.axle_length,
            left,
            right,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn epuck1_steps_from_geometry() {
        // 0.052 m/s on a 20.6 mm wheel with 1000 steps/rev is 401.8 steps/s.
        let m = ModelKind::Epuck1.geometry();
        let c = m.wheels(0.052, 0.0);
        assert_eq!((c.left, c.right), (402, 402));
        // Turning right at 0.21 rad/s: each wheel differs by ω·L/2 = 5.52 mm/s = 42.6 steps/s.
        let c = m.wheels(0.052, -0.21);
        assert_eq!((c.left, c.right), (444, 359));
        assert!((c.w + 0.21).abs() < 0.005 && (c.v - 0.052).abs() < 0.0002);
    }

    #[test]
    fn saturation_keeps_curvature_and_limit() {
        for kind in [ModelKind::Epuck1, ModelKind::Epuck2] {
            let m = kind.geometry();
            let (v, w) = (0.5, 3.0);
            let c = m.wheels(v, w);
            assert!(c.left.abs() <= m.max_steps_per_s && c.right.abs() <= m.max_steps_per_s);
            assert_eq!(c.right.abs().max(c.left.abs()), m.max_steps_per_s);
            let curvature = c.w / c.v;
            assert!((curvature - w / v).abs() < 0.02 * (w / v), "{curvature}");
        }
    }

    #[test]
    fn turning_in_place_and_straight() {
        let m = ModelKind::Epuck1.geometry();
        let c = m.wheels(0.0, 1.0);
        assert_eq!(c.left, -c.right);
        let c = m.wheels(0.1, 0.0);
        assert_eq!(c.left, c.right);
        assert!((c.v - 0.1).abs() < m.metres_per_step());
        assert_eq!(m.wheels(f64::NAN, 0.0), WheelCommand::STOP);
    }
}

#[cfg(test)]
mod quantisation_tests {
    use super::*;

    #[test]
    fn the_firmware_step_timers_quantise_speeds() {
        let e1 = |v| ModelKind::Epuck1.realised_steps(v);
        assert_eq!(e1(0), 0.0);
        assert!((e1(600) - 625.0).abs() < 1e-9 && (e1(625) - 625.0).abs() < 1e-9);
        assert!((e1(950) - 1000.0).abs() < 1e-9);
        assert!((e1(-2000) + 1000.0).abs() < 1e-9, "clamped to the limit");
        assert!((e1(100) - 100.0).abs() < 1e-9);
        let e2 = |v| ModelKind::Epuck2.realised_steps(v);
        assert!((e2(1100) - 50_000.0 / 45.0).abs() < 1e-9);
        assert!((e2(-1500) + 50_000.0 / 45.0).abs() < 1e-9);
    }
}
