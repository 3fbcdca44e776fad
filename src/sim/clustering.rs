//! The clustering experiment (Fig. 3.2): robots of K balanced types start
//! uniformly in a square with zero velocity and segregate under the
//! differential potential.

use rand::{Rng, SeedableRng};

use super::metrics::hull_overlap;
use super::{RunResult, Series};
use crate::control::segclu::{self, Particles, SegCluParams};
use crate::geometry::Vec2;

/// Settings of a clustering run.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ClusteringSetup {
    /// Robots.
    pub robots: usize,
    /// Types (robots must divide evenly).
    pub types: usize,
    /// 2 or 3.
    pub dims: usize,
    /// Steps.
    pub steps: u64,
    /// Time step.
    pub dt: f64,
    /// Side of the initial square (cube), in units of d_AA.
    pub spread: f64,
    /// Evaluate M every this many steps.
    pub metric_every: u64,
    /// Potential parameters.
    pub params: SegCluParams,
}

impl Default for ClusteringSetup {
    fn default() -> Self {
        Self {
            robots: 150,
            types: 5,
            dims: 2,
            steps: 10_000,
            dt: 0.01,
            spread: 12.0,
            metric_every: 10,
            params: SegCluParams::default(),
        }
    }
}

impl ClusteringSetup {
    /// Check for impossible settings.
    pub fn check(&self) -> Result<(), String> {
        self.params.check()?;
        if self.types == 0 || self.robots == 0 {
            return Err("robots and types must be positive".into());
        }
        if !self.robots.is_multiple_of(self.types) {
            return Err(format!(
                "{} robots cannot be divided into {} balanced types (eq. 3.1 assumes |τ_j| = |τ_k|)",
                self.robots, self.types
            ));
        }
        if self.dims != 2 && self.dims != 3 {
            return Err(format!("dims must be 2 or 3, got {}", self.dims));
        }
        if !(self.dt.is_finite() && self.dt > 0.0) {
            return Err(format!("dt must be positive, got {}", self.dt));
        }
        if !(self.spread.is_finite() && self.spread > 0.0) {
            return Err(format!("spread must be positive, got {}", self.spread));
        }
        if self.metric_every == 0 {
            return Err("metric_every must be at least 1".into());
        }
        Ok(())
    }

    /// Uniform initial positions in the square of side `spread · d_AA`.
    pub fn initial(&self, seed: u64) -> Particles {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let side = self.spread * self.params.d_aa;
        let q = (0..self.robots)
            .map(|_| {
                let mut p = [0.0; 3];
                for v in p.iter_mut().take(self.dims) {
                    *v = rng.random::<f64>() * side;
                }
                p
            })
            .collect();
        Particles {
            q,
            v: vec![[0.0; 3]; self.robots],
            types: (0..self.robots).map(|i| i % self.types).collect(),
        }
    }
}

fn planar(s: &Particles) -> Vec<Vec2> {
    s.q.iter().map(|p| Vec2::new(p[0], p[1])).collect()
}

/// Run one clustering experiment; the series holds M (2D) every `metric_every` steps.
pub fn run(setup: &ClusteringSetup, seed: u64) -> (RunResult, Series) {
    let mut s = setup.initial(seed);
    let mut series = Series {
        columns: vec![if setup.dims == 2 { "m" } else { "intersecting_pairs" }.into()],
        initial: planar(&s),
        teams: s.types.clone(),
        ..Default::default()
    };
    let mut min_sep = f64::INFINITY;
    let mut zero_since: Option<u64> = None;
    let mut last_m = None;
    for step in 0..=setup.steps {
        if step % setup.metric_every == 0 || step == setup.steps {
            {
                // 2D: M of eq. 3.15; 3D: ordered type pairs whose hulls intersect (see hull3).
                let m = if setup.dims == 2 {
                    hull_overlap(&planar(&s), &s.types, setup.types)
                } else {
                    super::hull3::intersecting_pairs(&s.q, &s.types, setup.types) as f64
                };
                series.rows.push((step, vec![m]));
                if m <= 1e-9 {
                    zero_since.get_or_insert(step);
                } else {
                    zero_since = None;
                }
                last_m = Some(m);
            }
            min_sep = min_sep.min(min_distance(&s));
        }
        if step < setup.steps {
            segclu::step(&mut s, &setup.params, setup.dt);
        }
    }
    series.last = planar(&s);
    let result = RunResult {
        seed,
        steps: setup.steps,
        segregated: Some(zero_since.is_some()),
        final_m: last_m,
        collisions: u64::from(min_sep < 1e-6),
        min_separation: min_sep,
        completion_step: zero_since,
        all_at_goal_step: None,
        min_kumar_margin: None,
        final_at_goal: None,
    };
    (result, series)
}

fn min_distance(s: &Particles) -> f64 {
    let mut m = f64::INFINITY;
    for i in 0..s.q.len() {
        for j in i + 1..s.q.len() {
            let d: f64 = (0..3).map(|k| (s.q[i][k] - s.q[j][k]).powi(2)).sum::<f64>().sqrt();
            m = m.min(d);
        }
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_swarm_segregates_and_is_deterministic() {
        let setup = ClusteringSetup {
            robots: 30,
            types: 3,
            steps: 3000,
            ..Default::default()
        };
        let (a, _) = run(&setup, 1);
        let (b, _) = run(&setup, 1);
        assert_eq!(a, b);
        assert_eq!(a.segregated, Some(true), "{a:?}");
        assert!(a.min_separation > 0.3);
        assert!(ClusteringSetup { robots: 31, ..setup }.check().is_err());
    }
}
