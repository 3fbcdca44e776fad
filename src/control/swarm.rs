//! The swarm as the navigation controllers see it: point robots with a
//! radius, a velocity, a team and a goal. Shared by the simulator and the
//! runtime adapter.

use crate::geometry::Vec2;

/// Positions, velocities, teams, goals and radii of every robot.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SwarmState {
    /// Positions.
    pub q: Vec<Vec2>,
    /// Velocities.
    pub v: Vec<Vec2>,
    /// Team index per robot.
    pub team: Vec<usize>,
    /// Goal per robot.
    pub goal: Vec<Vec2>,
    /// Radius per robot.
    pub radius: Vec<f64>,
}

impl SwarmState {
    /// Number of robots.
    pub fn len(&self) -> usize {
        self.q.len()
    }

    /// Whether there are no robots.
    pub fn is_empty(&self) -> bool {
        self.q.is_empty()
    }

    /// Number of teams (largest index + 1).
    pub fn teams(&self) -> usize {
        self.team.iter().copied().max().map_or(0, |t| t + 1)
    }
}

/// A navigation controller over the whole swarm: new velocities from the
/// current state. `step` is the step index, for deterministic sampling.
pub trait SwarmController: Send {
    /// Short name.
    fn name(&self) -> &'static str;
    /// New velocity per robot.
    fn velocities(&mut self, state: &SwarmState, dt: f64, step: u64) -> Vec<Vec2>;
}

/// VGVO or RVO through the sampled update.
#[derive(Debug, Clone)]
pub struct Sampled {
    /// The controller's name, as configured (`vgvo`, `vgvo-social`, `rvo`).
    pub name: &'static str,
    /// Parameters.
    pub params: super::vo::VoParams,
    /// Seed of the sampling streams.
    pub seed: u64,
}

impl SwarmController for Sampled {
    fn name(&self) -> &'static str {
        self.name
    }

    fn velocities(&mut self, state: &SwarmState, dt: f64, step: u64) -> Vec<Vec2> {
        super::vo::step(state, &self.params, dt, self.seed, step)
    }
}
