//! The penalty terms of the sampled update: eq. 4.14's collision term, and
//! the special cases of a robot inside another team's shape and of a robot
//! overlapping a neighbour's avoidance disc.

use super::super::geom::ray_circle_exit;
use crate::geometry::Vec2;

/// The collision term of eq. 4.14 for a time to collision `t` (∞: none ahead, 0).
pub fn collision_penalty(omega: f64, t: f64) -> f64 {
    if t.is_infinite() {
        0.0
    } else {
        omega / t.max(1e-9)
    }
}

/// The group term for a robot already inside another team's grown shape,
/// for a candidate that leaves it after `t_exit` seconds (∞ or beyond the
/// horizon: not within the horizon). It is at least ω/dt, the most a
/// candidate that would enter the shape is charged, and grows by
/// ω/`inside_scale` more for a candidate that stays in for the whole horizon
/// (a collision `inside_scale` seconds ahead).
pub fn inside_penalty(omega: f64, dt: f64, t_exit: f64, horizon: f64, inside_scale: f64) -> f64 {
    omega / dt + omega / inside_scale * t_exit.min(horizon) / horizon
}

/// Charged to a candidate on top of its closing speed when its relative
/// motion closes on a robot whose avoidance disc it overlaps: no candidate
/// that moves apart costs more.
const CLOSING: f64 = 1e9;

/// The escape term for a robot at `q` whose avoidance disc (radius
/// `radius` around `other`) it overlaps, for a candidate whose reciprocal
/// relative motion is `rel`: the time to leave the disc while moving apart,
/// and for a candidate that closes on the other robot [`CLOSING`] plus its
/// closing speed, so that every candidate that moves apart is preferred and
/// among the others the one that closes slowest.
///
/// The time along the ray alone (the RVO Library's rule) leaves a disc by
/// its far side too, which rewards passing through the other robot, and the
/// faster the sooner: under a_max a robot that cannot turn back in one step
/// then drives on into the robot it overlaps (with convex-hull shapes, four
/// teams, tuning seeds 21–40, 49 contact events came from it; 5 with this rule).
///
/// A robot in the overlap rule only by the stopping band
/// ([`super::VoParams::stopping_band`]) is outside the disc: every candidate
/// that moves apart then costs 0.
pub fn escape_penalty(q: Vec2, rel: Vec2, other: Vec2, radius: f64) -> f64 {
    let w = q - other;
    let apart = w.dot(&rel);
    let centred = w.norm_squared() < 1e-24;
    if apart > 0.0 || centred {
        // On the other robot's centre every way out moves apart.
        ray_circle_exit(q, rel, other, radius).map_or(CLOSING, |t| t.min(CLOSING))
    } else {
        CLOSING - apart / w.norm()
    }
}
