//! Artificial potential field baseline (Khatib 1985; potentials after Choset
//! et al. 2005): a conic attraction to the goal (quadratic within
//! `attract_distance`) and a repulsion from every neighbour whose surface is
//! closer than `influence`.

use super::grid::Grid;
use super::swarm::{SwarmController, SwarmState};
use super::vo::admissible;
use crate::geometry::Vec2;

/// APF parameters.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ApfParams {
    /// Attraction gain.
    pub attract_gain: f64,
    /// Distance beyond which the attraction stops growing.
    pub attract_distance: f64,
    /// Repulsion gain η.
    pub repel_gain: f64,
    /// Surface distance ρ₀ inside which neighbours repel.
    pub influence: f64,
    /// Sensing radius.
    pub sensing_radius: f64,
    /// v_max.
    pub max_speed: f64,
    /// a_max.
    pub max_accel: f64,
}

impl Default for ApfParams {
    fn default() -> Self {
        Self {
            attract_gain: 1.0,
            attract_distance: 3.0,
            repel_gain: 2.0,
            influence: 1.5,
            sensing_radius: 6.0,
            max_speed: 1.0,
            max_accel: 2.0,
        }
    }
}

/// The APF controller.
#[derive(Debug, Clone)]
pub struct Apf {
    /// Parameters.
    pub params: ApfParams,
}

impl SwarmController for Apf {
    fn name(&self) -> &'static str {
        "apf"
    }

    fn velocities(&mut self, s: &SwarmState, dt: f64, _step: u64) -> Vec<Vec2> {
        let p = &self.params;
        let grid = Grid::new(&s.q, p.sensing_radius);
        let mut near = Vec::new();
        (0..s.len())
            .map(|i| {
                let to_goal = s.goal[i] - s.q[i];
                let d = to_goal.norm();
                let mut f = if d <= p.attract_distance {
                    to_goal * p.attract_gain
                } else {
                    to_goal * (p.attract_gain * p.attract_distance / d)
                };
                grid.neighbours(&s.q, i, p.sensing_radius, None, &mut near);
                for &(_, j) in &near {
                    let w = s.q[i] - s.q[j];
                    let centre = w.norm().max(1e-9);
                    let rho = (centre - s.radius[i] - s.radius[j]).max(1e-3);
                    if rho < p.influence {
                        f += w / centre * (p.repel_gain * (1.0 / rho - 1.0 / p.influence) / (rho * rho));
                    }
                }
                admissible(f, s.v[i], p.max_speed, p.max_accel * dt)
            })
            .collect()
    }
}
