//! Sampling-based velocity-obstacle update: the Virtual Group Velocity
//! Obstacle (dissertation eqs. 4.9–4.15) and, with α = β = 0 and no group
//! obstacles, the Reciprocal Velocity Obstacle baseline (van den Berg 2008).
//!
//! Per robot and step:
//! 1. η_i from the grid (eq. 4.9), split by team into Φ_k;
//! 2. the flocking-biased preferred velocity (eq. 4.13);
//! 3. `samples` candidates drawn uniformly from the admissible set (eq. 4.12),
//!    plus the preferred velocity projected into it and the current velocity;
//! 4. each candidate's time to collision: RVOs of individual neighbours (ray
//!    direction `2v − v_i − v_j`, eq. 4.6) and VGVOs of other teams (ray
//!    `v − v(Φ_k)` against the team's shape grown by the radii, eqs. 4.10–4.11);
//! 5. the penalty `ω / T + ‖v_flock − v‖` (eq. 4.14) and its argmin (eq. 4.15).
//!
//! Special cases, after the original RVO library and the notes on prototypes
//! (the flocking terms also fade out within `fade_distance` of the goal):
//! "no collision ahead" is T = ∞ (penalty 0); entering a group's shape within
//! one step is entering it now (its T is taken as at least `dt`, so its ω/T is
//! at most ω/dt; a neighbour's RVO is not clamped); robots avoid
//! each other at the avoidance radius (physical radius × `margin`, grown by
//! the distance the pair needs to stop at its closing speed under a_max:
//! [`VoParams::stopping_band`]); a robot overlapping neighbours at that
//! radius considers only them, ignores its preferred velocity and escapes by
//! moving apart ([`escape_penalty`]).
//!
//! A robot already inside another team's grown shape is in collision with that
//! group obstacle now (T = 0), where eq. 4.14 is infinite for every candidate
//! and its argmin says nothing. It is charged [`inside_penalty`]: ω/dt, at
//! least what any entering candidate pays for that group (hence the clamp
//! above), plus ω/`inside_scale` over the horizon by the time the candidate
//! needs to leave the shape. The ω/dt is common to all of the robot's
//! candidates and does not change its choice; the exit term does: the robot
//! prefers the candidates that get it out soonest, and the individual RVO
//! terms, unbounded as a real collision nears, still count beside it.
//!
//! [`VoParams::vgvo`] is eqs. 4.9–4.15 with only these special cases, which
//! every controller of this module shares; additions are named variants
//! ([`VoParams::vgvo_social`]).

use rand::{Rng, SeedableRng};
use rayon::prelude::*;

use super::alpha::AlphaShape;
use super::geom::{self, convex_hull, smallest_enclosing_disc};
use super::grid::Grid;
use super::group::Group;
use super::swarm::SwarmState;
use crate::geometry::Vec2;

mod kinematics;
mod penalty;
pub use kinematics::{closing_speed, steer_past, stopping_distance};
pub use penalty::{collision_penalty, escape_penalty, inside_penalty};

/// The shape operator of eq. 4.11.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Shape {
    /// Smallest enclosing disc.
    Disc,
    /// Convex hull.
    ConvexHull,
    /// α-shape (Edelsbrunner et al. 1983) of radius `alpha_radius`: the
    /// Delaunay triangles whose circumradius is at most that radius, which
    /// follows a concave team where the hull would bridge it.
    AlphaShape,
}

/// Where candidates are drawn from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Sampling {
    /// Uniformly from the admissible set of eq. 4.12 (the dissertation).
    Admissible,
    /// Uniformly from the max-speed disc, the chosen velocity then clamped to
    /// `max_accel·dt` of the current one (the original RVO library, 2008).
    SpeedDisc,
}

/// Where the social rule ([`VoParams::side_bias`]) measures the side of
/// another team from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SideReference {
    /// From the robot itself: each robot picks its own side of the other team.
    Robot,
    /// From the centroid of the robot's team in η_i (itself included): the
    /// robots of a team pick the same side, so the team passes as one body.
    Team,
}

/// Parameters of the sampled update. Defaults are the crossroad values that
/// kept eq. 4.16 on prototypes (β = 0.3, α = 0.5, ω = 10, 150 samples);
/// docs/results.md says which seeds chose what.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VoParams {
    /// Candidates sampled per robot and step (S).
    pub samples: usize,
    /// v_max.
    pub max_speed: f64,
    /// Speed of the preferred velocity far from the goal (≤ v_max).
    pub pref_speed: f64,
    /// a_max.
    pub max_accel: f64,
    /// Sensing radius r of eq. 4.9.
    pub sensing_radius: f64,
    /// Nearest neighbours given an individual RVO (all of η_i still shape the VGVOs).
    pub max_neighbours: Option<usize>,
    /// Distance to the goal inside which the flocking terms fade out.
    pub fade_distance: f64,
    /// ω, weight of the collision term.
    pub omega: f64,
    /// α, velocity alignment with teammates.
    pub alpha: f64,
    /// β, cohesion towards the teammates' centroid.
    pub beta: f64,
    /// Avoidance radius as a multiple of the physical radius (a safety margin).
    pub margin: f64,
    /// Build VGVOs of other teams (false: plain RVO).
    pub group_obstacles: bool,
    /// Shape operator for VGVOs.
    pub shape: Shape,
    /// Radius of the α-shape (`shape = "alpha-shape"`), metres.
    pub alpha_radius: f64,
    /// Time horizon over which the time to exit another team's shape is
    /// charged ([`inside_penalty`]), seconds.
    pub horizon: f64,
    /// Staying inside another team's shape for the whole horizon costs as
    /// much more as a collision this many seconds ahead ([`inside_penalty`]).
    pub inside_scale: f64,
    /// Candidate distribution.
    pub sampling: Sampling,
    /// Social rule, not in the dissertation (its future work; `vgvo-social`):
    /// penalty per unit of passing another team ahead on its wrong side
    /// (keeping it on the left of the relative motion is free), charged to
    /// every candidate whose relative motion heads towards the team, so that
    /// teams agree early on which side to pass (0 = off, the dissertation's VGVO).
    pub side_bias: f64,
    /// Where the social rule measures the side from.
    pub side_reference: SideReference,
    /// Steer round other teams (not in the dissertation; `vgvo-steer`): when
    /// the flocking velocity's motion relative to another team's group heads
    /// into the disc enclosing its sensed members (grown by the radii), it is
    /// turned to that disc's tangent on the side the social rule keeps free,
    /// at the same relative speed, before candidates are scored.
    #[serde(default)]
    pub steer: bool,
    /// Grow each pair's avoidance radius by the distance the pair needs to
    /// stop at its closing speed, both braking at a_max, after one step
    /// ([`stopping_distance`]), for the RVOs and the overlap rule alike. A
    /// velocity obstacle takes a new velocity as reached at once; under the
    /// a_max of eq. 4.12 a pair closing faster than it can stop within the
    /// margin touches whatever it picks (false: the bare margin).
    #[serde(default = "stopping_band_default")]
    pub stopping_band: bool,
}

fn stopping_band_default() -> bool {
    true
}

impl VoParams {
    /// VGVO defaults.
    pub fn vgvo() -> Self {
        Self {
            samples: 150,
            max_speed: 1.0,
            pref_speed: 1.0,
            max_accel: 2.0,
            // Chosen on tuning seeds 1–30 (docs/results.md): with 6, eq. 4.16 held in 4 of 10
            // four-team runs; with 9, in 18 of 20.
            sensing_radius: 9.0,
            max_neighbours: None,
            fade_distance: 2.0,
            omega: 10.0,
            alpha: 0.5,
            beta: 0.3,
            margin: 1.07,
            group_obstacles: true,
            shape: Shape::Disc,
            alpha_radius: 3.0,
            horizon: 10.0,
            inside_scale: 1.0,
            sampling: Sampling::Admissible,
            side_bias: 0.0,
            side_reference: SideReference::Robot,
            steer: false,
            stopping_band: true,
        }
    }

    /// `vgvo-social`: VGVO with the keep-left social rule of `side_bias` 2
    /// (the dissertation's suggestion for its reciprocal dances).
    pub fn vgvo_social() -> Self {
        Self {
            side_bias: 2.0,
            ..Self::vgvo()
        }
    }

    /// `vgvo-fast`: `vgvo-social` with weaker cohesion (β 0.1)
    /// and a bolder avoidance weight (ω 5), chosen on tuning seeds 1–20 for
    /// completion time (docs/results.md).
    pub fn vgvo_fast() -> Self {
        Self {
            beta: 0.1,
            omega: 5.0,
            ..Self::vgvo_social()
        }
    }

    /// `vgvo-steer`: `vgvo-social` steering round the other teams
    /// ([`VoParams::steer`]) with cohesion β 0.05 and ω 3, chosen on tuning
    /// seeds 1–60 for completion time (docs/results.md).
    pub fn vgvo_steer() -> Self {
        Self {
            steer: true,
            beta: 0.05,
            omega: 3.0,
            ..Self::vgvo_social()
        }
    }

    /// RVO baseline: the same update with α = β = 0 and no VGVO.
    pub fn rvo() -> Self {
        Self {
            alpha: 0.0,
            beta: 0.0,
            group_obstacles: false,
            side_bias: 0.0,
            ..Self::vgvo()
        }
    }

    /// Check for values the update cannot work with.
    pub fn check(&self) -> Result<(), String> {
        if self.samples == 0 {
            return Err("samples must be at least 1".into());
        }
        for (name, v) in [
            ("max_speed", self.max_speed),
            ("pref_speed", self.pref_speed),
            ("max_accel", self.max_accel),
            ("sensing_radius", self.sensing_radius),
            ("margin", self.margin),
            ("horizon", self.horizon),
            ("alpha_radius", self.alpha_radius),
            ("inside_scale", self.inside_scale),
            ("fade_distance", self.fade_distance),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{name} must be positive, got {v}"));
            }
        }
        for (name, v) in [
            ("omega", self.omega),
            ("alpha", self.alpha),
            ("beta", self.beta),
            ("side_bias", self.side_bias),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("{name} must be zero or positive, got {v}"));
            }
        }
        Ok(())
    }
}

/// Clamp `v` into the admissible set of eq. 4.12 around `current`.
pub fn admissible(v: Vec2, current: Vec2, max_speed: f64, max_dv: f64) -> Vec2 {
    let dv = v - current;
    let n = dv.norm();
    let mut out = if n > max_dv { current + dv * (max_dv / n) } else { v };
    let s = out.norm();
    if s > max_speed {
        out *= max_speed / s;
    }
    out
}

/// Deterministic per-robot, per-step random stream.
fn rng_for(seed: u64, step: u64, i: usize) -> rand_chacha::ChaCha8Rng {
    let mix = seed
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(step.wrapping_mul(0xD1B5_4A32_D192_ED03))
        .wrapping_add((i as u64).wrapping_mul(0x8CB9_2BA7_2F3D_8DD7));
    rand_chacha::ChaCha8Rng::seed_from_u64(mix)
}

/// Uniform sample from the admissible set: the disc of radius `max_dv`
/// around `current`, intersected with the disc of radius `max_speed`.
fn sample_admissible(rng: &mut impl Rng, current: Vec2, max_speed: f64, max_dv: f64) -> Vec2 {
    for _ in 0..16 {
        let r = max_dv * rng.random::<f64>().sqrt();
        let a = rng.random::<f64>() * std::f64::consts::TAU;
        let v = current + Vec2::new(r * a.cos(), r * a.sin());
        if v.norm() <= max_speed {
            return v;
        }
    }
    admissible(current, current, max_speed, max_dv)
}

/// New velocities for every robot after one sampled update.
pub fn step(state: &SwarmState, p: &VoParams, dt: f64, seed: u64, step_index: u64) -> Vec<Vec2> {
    step_with_pref(state, p, dt, seed, step_index, None)
}

/// Like [`step`], with the preferred velocity of every robot given instead of
/// derived from its goal (the hierarchical baseline's vector field uses this).
pub fn step_with_pref(
    state: &SwarmState,
    p: &VoParams,
    dt: f64,
    seed: u64,
    step_index: u64,
    pref: Option<&[Vec2]>,
) -> Vec<Vec2> {
    let grid = Grid::new(&state.q, p.sensing_radius);
    (0..state.len())
        .into_par_iter()
        .map_init(Vec::new, |buf, i| {
            grid.neighbours(&state.q, i, p.sensing_radius, None, buf);
            robot_update(state, p, dt, seed, step_index, i, buf, pref.map(|v| v[i]))
        })
        .collect()
}

/// One neighbour's RVO, with the per-candidate constants precomputed.
struct Rvo {
    /// q_i − q_j.
    w: Vec2,
    /// −v_i − v_j: the ray direction is 2v + base.
    base: Vec2,
    /// |w|² − R².
    cc: f64,
}

impl Rvo {
    /// Time to collision for candidate `v`; `None` if the ray misses.
    #[inline]
    fn time(&self, v: Vec2) -> Option<f64> {
        let rel = v * 2.0 + self.base;
        // Ray from the origin (robot i) to the disc around −w… equivalently,
        // |w + t·rel|² = R² with w = q_i − q_j.
        let b = self.w.dot(&rel);
        if b >= 0.0 {
            return None;
        }
        let a = rel.norm_squared();
        let disc = b * b - a * self.cc;
        if disc < 0.0 {
            return None;
        }
        Some((-b - disc.sqrt()) / a)
    }
}

#[allow(clippy::too_many_arguments)]
fn robot_update(
    state: &SwarmState,
    p: &VoParams,
    dt: f64,
    seed: u64,
    step_index: u64,
    i: usize,
    near: &[(f64, usize)],
    pref_override: Option<Vec2>,
) -> Vec2 {
    let (qi, vi, ti, ri) = (state.q[i], state.v[i], state.team[i], state.radius[i]);
    let max_dv = p.max_accel * dt;
    // Preferred velocity towards the goal, slowing within one second of it.
    let to_goal = state.goal[i] - qi;
    let dist = to_goal.norm();
    let pref = pref_override.unwrap_or_else(|| {
        if dist > 1e-12 {
            to_goal * (p.pref_speed.min(dist) / dist)
        } else {
            Vec2::zeros()
        }
    });
    // Flocking (eq. 4.13) with the teammates in η_i, faded out near the goal
    // so that robots settle instead of chasing the flock past it.
    let mut flock = pref;
    if p.alpha > 0.0 || p.beta > 0.0 {
        let (mut n, mut vbar, mut qbar) = (0.0, Vec2::zeros(), Vec2::zeros());
        for &(_, j) in near {
            if state.team[j] == ti {
                n += 1.0;
                vbar += state.v[j];
                qbar += state.q[j];
            }
        }
        if n > 0.0 {
            let fade = (dist / p.fade_distance).min(1.0);
            flock += ((vbar / n - vi) * p.alpha + (qbar / n - qi) * p.beta) * fade;
        }
    }
    // Individual RVOs: the nearest `max_neighbours` (η_i is sorted by distance).
    let k = p.max_neighbours.unwrap_or(usize::MAX).min(near.len());
    let mut overlapping: Vec<usize> = Vec::new();
    let mut rvos: Vec<Rvo> = Vec::with_capacity(k);
    for &(d2, j) in &near[..k] {
        // The controller works with the avoidance radius (physical × margin,
        // grown by the stopping band) throughout, overlap rule included;
        // collisions are counted elsewhere at the physical radius.
        let w = qi - state.q[j];
        let mut rr = (ri + state.radius[j]) * p.margin;
        if p.stopping_band {
            rr += stopping_distance(closing_speed(w, vi - state.v[j]), p.max_accel, dt);
        }
        if d2 < rr * rr {
            overlapping.push(j);
        }
        rvos.push(Rvo {
            w,
            base: -vi - state.v[j],
            cc: d2 - rr * rr,
        });
    }
    // Group obstacles of the other teams in η_i.
    let mut groups: Vec<Group> = Vec::new();
    // Per group, the disc enclosing it and its velocity (for `steer`).
    let mut bounds: Vec<(Vec2, f64, Vec2)> = Vec::new();
    if p.group_obstacles && overlapping.is_empty() {
        let mut teams: Vec<usize> = near.iter().map(|x| state.team[x.1]).filter(|&t| t != ti).collect();
        teams.sort_unstable();
        teams.dedup();
        for team in teams {
            let members: Vec<usize> = near.iter().map(|x| x.1).filter(|&j| state.team[j] == team).collect();
            let pts: Vec<Vec2> = members.iter().map(|&j| state.q[j]).collect();
            let rmax = members.iter().map(|&j| state.radius[j]).fold(0.0, f64::max);
            let grow = (rmax + ri) * p.margin;
            let velocity = members.iter().map(|&j| state.v[j]).sum::<Vec2>() / members.len() as f64;
            if p.steer {
                let d = smallest_enclosing_disc(&pts).expect("non-empty team");
                bounds.push((d.centre, d.radius + grow, velocity));
            }
            groups.push(match p.shape {
                Shape::Disc => {
                    let d = smallest_enclosing_disc(&pts).expect("non-empty team");
                    Group::Disc {
                        centre: d.centre,
                        radius: d.radius + grow,
                        velocity,
                    }
                }
                Shape::ConvexHull => Group::Hull {
                    hull: convex_hull(&pts),
                    grow,
                    velocity,
                },
                Shape::AlphaShape => Group::Alpha {
                    shape: AlphaShape::new(&pts, p.alpha_radius),
                    grow,
                    velocity,
                },
            });
        }
    }
    let inside: Vec<bool> = groups.iter().map(|g| g.contains(qi)).collect();
    let flock = bounds.iter().fold(flock, |v, &(c, r, u)| steer_past(qi, v, c, r, u));
    // The point the social rule measures sides from.
    let side_from = match p.side_reference {
        SideReference::Robot => qi,
        SideReference::Team => {
            let (n, sum) = near
                .iter()
                .filter(|x| state.team[x.1] == ti)
                .fold((1.0, qi), |(n, sum), x| (n + 1.0, sum + state.q[x.1]));
            sum / n
        }
    };

    let mut rng = rng_for(seed, step_index, i);
    let mut best = (f64::INFINITY, vi);
    // Candidate 0 is the (flocking-biased) preferred velocity, then the current one.
    let (first, second, reach) = match p.sampling {
        Sampling::Admissible => (
            admissible(flock, vi, p.max_speed, max_dv),
            admissible(vi, vi, p.max_speed, max_dv),
            max_dv,
        ),
        // The original library: candidate 0 is the preferred velocity, the rest uniform in the disc.
        Sampling::SpeedDisc => {
            let pref = admissible(flock, Vec2::zeros(), p.max_speed, f64::INFINITY);
            (pref, pref, f64::INFINITY)
        }
    };
    let centre = if p.sampling == Sampling::SpeedDisc {
        Vec2::zeros()
    } else {
        vi
    };
    let candidates = std::iter::once(first)
        .chain(std::iter::once(second))
        .chain((0..p.samples).map(|_| sample_admissible(&mut rng, centre, p.max_speed, reach.min(2.0 * p.max_speed))));
    for v in candidates {
        let penalty = if !overlapping.is_empty() {
            // Escape from every overlap ([`escape_penalty`]), the worst one counting.
            // The disc escaped is the bare margin's: a robot that overlaps a
            // neighbour only by the stopping band is outside it, where every
            // candidate that moves apart costs 0 and the first of them wins
            // (the preferred velocity, then the current one, if they move apart).
            overlapping
                .iter()
                .map(|&j| {
                    let rel = v * 2.0 - vi - state.v[j];
                    escape_penalty(qi, rel, state.q[j], (ri + state.radius[j]) * p.margin)
                })
                .fold(0.0, f64::max)
        } else {
            // Penalties only grow as obstacles are added, so a candidate is
            // dropped as soon as it cannot beat the best one (same argmin).
            let dist = (flock - v).norm();
            if dist >= best.0 {
                continue;
            }
            let mut exit_penalty = 0.0;
            for (g, &is_inside) in groups.iter().zip(&inside) {
                let rel = v - g.velocity();
                if is_inside {
                    let te = g.exit(qi, rel).unwrap_or(f64::INFINITY);
                    exit_penalty += inside_penalty(p.omega, dt, te, p.horizon, p.inside_scale);
                } else if p.side_bias > 0.0 {
                    let to = g.centre() - side_from;
                    let (nr, nt) = (rel.norm(), to.norm());
                    if nr > 1e-9 && nt > 1e-9 && rel.dot(&to) > 0.0 {
                        // sin of the angle from the relative motion to the group: < 0 when the
                        // group would end up on the right, i.e. we would pass it on its wrong side.
                        let side = geom::cross(rel, to) / (nr * nt);
                        exit_penalty += p.side_bias * (-side).max(0.0);
                    }
                }
            }
            let floor = dist + exit_penalty;
            let mut t = f64::INFINITY;
            let mut beaten = floor >= best.0;
            for r in &rvos {
                if beaten {
                    break;
                }
                if let Some(tc) = r.time(v) {
                    if tc < t {
                        t = tc;
                        beaten = floor + collision_penalty(p.omega, t) >= best.0;
                    }
                }
            }
            for (g, &is_inside) in groups.iter().zip(&inside) {
                if beaten {
                    break;
                }
                if !is_inside {
                    // Entering a group's virtual shape within one step is
                    // entering it now: ω/dt at most, what being inside costs at least.
                    if let Some(tc) = g.hit(qi, v - g.velocity()).map(|tc| tc.max(dt)) {
                        if tc < t {
                            t = tc;
                            beaten = floor + collision_penalty(p.omega, t) >= best.0;
                        }
                    }
                }
            }
            if beaten {
                continue;
            }
            collision_penalty(p.omega, t) + floor
        };
        if penalty < best.0 {
            best = (penalty, v);
        }
    }
    match p.sampling {
        Sampling::Admissible => best.1,
        Sampling::SpeedDisc => admissible(best.1, vi, p.max_speed, max_dv),
    }
}

#[cfg(test)]
mod tests;
