//! Relative motion in the sampled update: how fast a pair closes, how far
//! it needs to stop under a_max (the stopping band), and the tangent that
//! steers a robot past another team's group (`vgvo-steer`).

use super::geom;
use crate::geometry::Vec2;

/// The speed at which a robot at offset `w` from another closes on it, at
/// relative velocity `rel` (its own less the other's): the part of `rel`
/// along the line of centres towards the other, 0 if they move apart.
pub fn closing_speed(w: Vec2, rel: Vec2) -> f64 {
    let d = w.norm();
    if d > 1e-9 {
        (-w.dot(&rel) / d).max(0.0)
    } else {
        0.0
    }
}

/// The stopping band: how much nearer a pair closing at `closing` m/s comes
/// before it has stopped, when both brake at `max_accel` (the closing speed
/// falls by 2·a_max a second) after one more step of `dt` at that speed:
/// c²/(4·a_max) + c·dt. At 0.7 m/s, a_max 2 and dt 0.1 it is 13 cm, where the
/// margin of 1.07 leaves 7 cm between two robots of radius 0.5.
pub fn stopping_distance(closing: f64, max_accel: f64, dt: f64) -> f64 {
    closing * closing / (4.0 * max_accel) + closing * dt
}

/// `v` for a robot at `q`, turned if its motion relative to a disc of
/// radius `r` at `c` moving at `u` would enter it: the relative motion goes
/// along the disc's tangent that keeps the disc on its left (the side the
/// social rule leaves free), at the same relative speed. From inside the
/// disc, or passing it already, `v` is returned as it is.
pub fn steer_past(q: Vec2, v: Vec2, c: Vec2, r: f64, u: Vec2) -> Vec2 {
    let rel = v - u;
    let d = c - q;
    let dist = d.norm();
    if dist <= r || geom::ray_circle(q, rel, c, r).is_none() {
        return v;
    }
    // Turn d clockwise by the tangent's angle φ = asin(r / |d|): the disc ends up on
    // the left. (sin(asin x) rounds differently from x: the results.md rows came
    // from this form, and the crossroad amplifies the last bit.)
    let (s, k) = ((r / dist).asin().sin(), (r / dist).asin().cos());
    let dir = Vec2::new(k * d.x + s * d.y, -s * d.x + k * d.y) / dist;
    u + dir * rel.norm()
}
