//! The clustering experiment (Fig. 3.2): robots of K balanced types start
//! uniformly in a square with zero velocity, no two closer than a minimum
//! spacing, and segregate under the differential potential.
//!
//! The verdict is checked, not assumed: every step counts contact events
//! (a pair of robots closer than two body radii, counted when it comes
//! into contact), and a run whose state stops being finite or whose swarm
//! flies apart is void (`invalid`), never "segregated" because its robots
//! are too far apart for their hulls to overlap.

use std::collections::BTreeSet;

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
    /// Smallest distance between two robots at the start, in units of d_AA.
    pub min_spacing: f64,
    /// Body radius of a robot, in units of d_AA: two robots closer than
    /// twice this are in contact.
    pub body_radius: f64,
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
            min_spacing: 0.25,
            body_radius: 0.05,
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
        if self.params.alpha * self.dt > segclu::MAX_ALPHA_DT {
            return Err(format!(
                "α·dt = {} exceeds {}: the potential's force is integrated explicitly and a step this long does not resolve its stiffness (take dt ≤ {})",
                self.params.alpha * self.dt,
                segclu::MAX_ALPHA_DT,
                segclu::MAX_ALPHA_DT / self.params.alpha
            ));
        }
        if !(self.spread.is_finite() && self.spread > 0.0) {
            return Err(format!("spread must be positive, got {}", self.spread));
        }
        if self.metric_every == 0 {
            return Err("metric_every must be at least 1".into());
        }
        if !(self.body_radius.is_finite() && self.body_radius >= 0.0) {
            return Err(format!("body radius must be ≥ 0, got {}", self.body_radius));
        }
        if !(self.min_spacing.is_finite() && self.min_spacing >= 2.0 * self.body_radius) {
            return Err(format!(
                "the minimum spacing ({} d_AA) must be at least two body radii ({} d_AA): robots would start in contact",
                self.min_spacing,
                2.0 * self.body_radius
            ));
        }
        // Random sequential placement jams near 55 % of the plane covered
        // (38 % of space); ask for well below that.
        let (side, r) = (self.spread, self.min_spacing / 2.0);
        let covered = match self.dims {
            2 => self.robots as f64 * std::f64::consts::PI * r * r / (side * side),
            _ => self.robots as f64 * 4.0 / 3.0 * std::f64::consts::PI * r.powi(3) / side.powi(3),
        };
        if covered > 0.3 {
            return Err(format!(
                "{} robots at least {} d_AA apart cover {:.0} % of a side-{} square (cube): raise the spread to place them",
                self.robots,
                self.min_spacing,
                covered * 100.0,
                self.spread
            ));
        }
        Ok(())
    }

    /// Uniform initial positions in the square of side `spread · d_AA`, no
    /// two closer than `min_spacing · d_AA` (each drawn again until it is
    /// far enough from those placed; a grid finds the near ones).
    pub fn initial(&self, seed: u64) -> Particles {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let side = self.spread * self.params.d_aa;
        let spacing = self.min_spacing * self.params.d_aa;
        let cell = spacing.max(side / 1024.0);
        let cells = (side / cell).ceil() as i64 + 1;
        let key = |p: &[f64; 3]| -> [i64; 3] {
            let mut k = [0; 3];
            for d in 0..3 {
                k[d] = (p[d] / cell).floor() as i64;
            }
            k
        };
        let mut grid: std::collections::HashMap<[i64; 3], Vec<usize>> = Default::default();
        let mut q: Vec<[f64; 3]> = Vec::with_capacity(self.robots);
        let reach = |k: i64| (k - 1).max(0)..=(k + 1).min(cells);
        while q.len() < self.robots {
            let mut p = [0.0; 3];
            for v in p.iter_mut().take(self.dims) {
                *v = rng.random::<f64>() * side;
            }
            let k = key(&p);
            let zs = if self.dims == 3 { reach(k[2]) } else { 0..=0 };
            // The robots placed in this cell and the ones around it.
            let cells = reach(k[0]).flat_map(|x| {
                let zs = zs.clone();
                reach(k[1]).flat_map(move |y| zs.clone().map(move |z| [x, y, z]))
            });
            let near = cells.filter_map(|c| grid.get(&c)).flatten().any(|&j| {
                let d2: f64 = (0..3).map(|d| (p[d] - q[j][d]).powi(2)).sum();
                d2 < spacing * spacing
            });
            if !near {
                grid.entry(k).or_default().push(q.len());
                q.push(p);
            }
        }
        Particles {
            q,
            v: vec![[0.0; 3]; self.robots],
            types: (0..self.robots).map(|i| i % self.types).collect(),
        }
    }

    /// How far from the swarm's centroid a robot may be before the run is
    /// void: ten times what a finished clustering spans (the initial square,
    /// and every robot in one row at d_AB), far beyond any physical state.
    pub fn escape_radius(&self) -> f64 {
        let side = self.spread * self.params.d_aa * (self.dims as f64).sqrt();
        10.0 * (side + self.robots as f64 * self.params.d_ab)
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
    let contact = 2.0 * setup.body_radius * setup.params.d_aa;
    let mut in_contact: BTreeSet<(usize, usize)> = BTreeSet::new();
    let (mut contacts, mut min_sep) = (0u64, f64::INFINITY);
    let mut zero_since: Option<u64> = None;
    let mut last_m = None;
    let mut invalid = None;
    let mut steps = setup.steps;
    for step in 0..=setup.steps {
        if step % setup.metric_every == 0 || step == setup.steps {
            if let Some(why) = broken(&s, setup.escape_radius()) {
                invalid = Some(format!("at step {step}: {why}"));
                steps = step;
                break;
            }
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
        // Every step: the pairs in contact (from the force pass), each
        // counted once when it comes into contact.
        let proximity = if step < setup.steps {
            segclu::step_with(&mut s, &setup.params, setup.dt, contact)
        } else {
            segclu::proximity(&s, contact)
        };
        min_sep = min_sep.min(proximity.min_distance);
        let now: BTreeSet<(usize, usize)> = proximity.contacts.into_iter().collect();
        contacts += now.difference(&in_contact).count() as u64;
        in_contact = now;
    }
    series.last = planar(&s);
    let result = RunResult {
        seed,
        steps,
        // A void run has no verdict.
        segregated: invalid.is_none().then_some(zero_since.is_some()),
        final_m: last_m,
        max_m: None,
        collisions: contacts,
        min_separation: min_sep,
        completion_step: zero_since.filter(|_| invalid.is_none()),
        all_at_goal_step: None,
        min_kumar_margin: None,
        final_at_goal: None,
        invalid,
    };
    (result, series)
}

/// Why a state makes no verdict: not finite, or a robot beyond `escape`
/// from the centroid (the integration diverged, or the swarm flew apart).
fn broken(s: &Particles, escape: f64) -> Option<String> {
    if let Some(i) = (0..s.q.len()).find(|&i| s.q[i].iter().chain(&s.v[i]).any(|x| !x.is_finite())) {
        return Some(format!("robot {i}'s state is not finite: the integration diverged"));
    }
    let n = s.q.len().max(1) as f64;
    let mut c = [0.0; 3];
    for q in &s.q {
        for k in 0..3 {
            c[k] += q[k] / n;
        }
    }
    let (i, r) =
        s.q.iter()
            .map(|q| (0..3).map(|k| (q[k] - c[k]).powi(2)).sum::<f64>().sqrt())
            .enumerate()
            .fold((0, 0.0), |m, (i, r)| if r > m.1 { (i, r) } else { m });
    (r > escape)
        .then(|| format!("robot {i} is {r:.3e} from the centroid (more than {escape:.3e}): the swarm flew apart"))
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
        assert_eq!(a.invalid, None);
    }

    #[test]
    fn starts_keep_the_minimum_spacing_and_crowds_are_refused() {
        let setup = ClusteringSetup {
            robots: 200,
            ..Default::default()
        };
        let s = setup.initial(7);
        let spacing = setup.min_spacing * setup.params.d_aa;
        let side = setup.spread * setup.params.d_aa;
        for i in 0..s.q.len() {
            assert!(s.q[i].iter().all(|&x| (0.0..=side).contains(&x)) && s.q[i][2] == 0.0);
            for j in i + 1..s.q.len() {
                let d = ((s.q[i][0] - s.q[j][0]).powi(2) + (s.q[i][1] - s.q[j][1]).powi(2)).sqrt();
                assert!(d >= spacing, "robots {i} and {j} start {d} apart");
            }
        }
        assert_eq!(s, setup.initial(7), "deterministic");
        let crowded = ClusteringSetup {
            robots: 1000,
            ..Default::default()
        };
        let e = crowded.check().unwrap_err();
        assert!(e.contains("raise the spread"), "{e}");
        assert!(ClusteringSetup {
            spread: 17.0,
            ..crowded
        }
        .check()
        .is_ok());
        // 3D: the same spacing in a cube.
        let cube = ClusteringSetup {
            robots: 300,
            dims: 3,
            ..Default::default()
        };
        let s = cube.initial(2);
        for i in 0..s.q.len() {
            for j in i + 1..s.q.len() {
                let d: f64 = (0..3).map(|k| (s.q[i][k] - s.q[j][k]).powi(2)).sum::<f64>().sqrt();
                assert!(d >= spacing, "3D: robots {i} and {j} start {d} apart");
            }
        }
        assert!(s.q.iter().any(|q| q[2] > side / 2.0), "spread in z too");
        let touching = ClusteringSetup {
            body_radius: 0.2,
            ..setup
        };
        assert!(touching.check().unwrap_err().contains("start in contact"));
    }

    /// Contact events are counted at every step, each when a pair comes
    /// into contact: the same count as a brute-force recount of every
    /// step's pairs (robots large enough to touch as they cluster).
    #[test]
    fn contact_events_are_counted_every_step() {
        let setup = ClusteringSetup {
            robots: 30,
            types: 3,
            steps: 1500,
            min_spacing: 0.6,
            body_radius: 0.3,
            ..Default::default()
        };
        let (r, _) = run(&setup, 3);
        let contact = 2.0 * setup.body_radius * setup.params.d_aa;
        let mut s = setup.initial(3);
        let (mut events, mut before) = (0u64, BTreeSet::new());
        for step in 0..=setup.steps {
            let mut now = BTreeSet::new();
            for i in 0..s.q.len() {
                for j in i + 1..s.q.len() {
                    let d: f64 = (0..3).map(|k| (s.q[i][k] - s.q[j][k]).powi(2)).sum::<f64>().sqrt();
                    if d < contact {
                        now.insert((i, j));
                    }
                }
            }
            events += now.difference(&before).count() as u64;
            before = now;
            if step < setup.steps {
                segclu::step(&mut s, &setup.params, setup.dt);
            }
        }
        assert!(events > 0, "these robots touch");
        assert_eq!(r.collisions, events);
        assert!(r.min_separation < contact);
    }

    /// A run whose integration blows up, or whose robots fly apart, gives no
    /// verdict: never "segregated" because its hulls are far apart.
    #[test]
    fn a_run_that_flies_apart_is_void_not_segregated() {
        let setup = ClusteringSetup {
            robots: 30,
            types: 3,
            steps: 200,
            dt: 1e3,
            ..Default::default()
        };
        assert!(setup.check().unwrap_err().contains("α·dt"), "refused up front");
        let (r, _) = run(&setup, 1);
        assert_eq!(r.segregated, None, "{r:?}");
        let why = r.invalid.expect("void");
        assert!(why.contains("flew apart") || why.contains("not finite"), "{why}");
        assert!(r.steps < setup.steps && r.completion_step.is_none());
        let mut s = setup.initial(1);
        assert_eq!(broken(&s, 1e9), None);
        s.q[4][1] = 1e12;
        assert!(broken(&s, 1e9).is_some_and(|w| w.contains("robot 4")));
        s.v[2][0] = f64::NAN;
        assert!(broken(&s, 1e9).is_some_and(|w| w.contains("robot 2") && w.contains("not finite")));
    }
}
