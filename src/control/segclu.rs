//! SEG-CLU: segregated clustering by the differential potential (dissertation
//! eqs. 3.2–3.7) on double-integrator robots in 2D or 3D.
//!
//! `u_i = −Σ_{j≠i} ∇U_ij(‖q_ij‖) − Σ_{j≠i} (v_i − v_j)` with
//! `U_ij = α(½(‖q_ij‖ − d_ij)² + ln‖q_ij‖ + d_ij/‖q_ij‖)` (ours, eq. 3.3) or
//! `U'_ij = α(ln‖q_ij‖ + d_ij/‖q_ij‖)` (Kumar et al., eq. 3.16), and
//! `d_ij = d_AA` for robots of the same type, `d_AB` otherwise (eq. 3.5).
//! Sensing is all-to-all. Integration follows the author's code:
//! `q += v·dt + ½·u·dt²`, then `v += u·dt`.

use rayon::prelude::*;

/// Which pair potential.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Potential {
    /// Eq. 3.3.
    Ours,
    /// Eq. 3.16.
    Kumar,
}

/// Parameters of the differential potential.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct SegCluParams {
    /// α.
    pub alpha: f64,
    /// d_AA.
    pub d_aa: f64,
    /// d_AB.
    pub d_ab: f64,
    /// Potential.
    pub potential: Potential,
}

impl Default for SegCluParams {
    fn default() -> Self {
        Self {
            alpha: 2.0,
            d_aa: 2.0,
            d_ab: 5.0,
            potential: Potential::Ours,
        }
    }
}

impl SegCluParams {
    /// Check eq. 3.6 and the gain.
    pub fn check(&self) -> Result<(), String> {
        if !(self.d_aa.is_finite() && self.d_aa > 0.0) {
            return Err(format!("d_AA must be positive, got {}", self.d_aa));
        }
        if !(self.d_ab.is_finite() && self.d_ab > self.d_aa) {
            return Err(format!(
                "d_AB must exceed d_AA (eq. 3.6): d_AA = {}, d_AB = {}",
                self.d_aa, self.d_ab
            ));
        }
        if !(self.alpha.is_finite() && self.alpha > 0.0) {
            return Err(format!("alpha must be positive, got {}", self.alpha));
        }
        Ok(())
    }

    /// Scalar part of ∇U at distance `r` (eq. 3.7 without the unit vector).
    pub fn force(&self, r: f64, d: f64) -> f64 {
        let base = 1.0 / r - d / (r * r);
        match self.potential {
            Potential::Ours => self.alpha * (r - d + base),
            Potential::Kumar => self.alpha * base,
        }
    }
}

/// Positions and velocities of a clustering run; 2D runs keep z = 0.
#[derive(Debug, Clone, PartialEq)]
pub struct Particles {
    /// Positions.
    pub q: Vec<[f64; 3]>,
    /// Velocities.
    pub v: Vec<[f64; 3]>,
    /// Type per robot.
    pub types: Vec<usize>,
}

/// Control inputs u_i of eq. 3.2 for every robot.
pub fn accelerations(s: &Particles, p: &SegCluParams) -> Vec<[f64; 3]> {
    let n = s.q.len();
    let mut vsum = [0.0; 3];
    for v in &s.v {
        for k in 0..3 {
            vsum[k] += v[k];
        }
    }
    (0..n)
        .into_par_iter()
        .map(|i| {
            let qi = s.q[i];
            let mut u = [0.0; 3];
            for j in 0..n {
                if j == i {
                    continue;
                }
                let d = [qi[0] - s.q[j][0], qi[1] - s.q[j][1], qi[2] - s.q[j][2]];
                let r = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt().max(1e-9);
                let dij = if s.types[i] == s.types[j] { p.d_aa } else { p.d_ab };
                let f = p.force(r, dij) / r;
                for k in 0..3 {
                    u[k] -= f * d[k];
                }
            }
            // Damping: −Σ_j (v_i − v_j) = −(n v_i − Σ_j v_j).
            for k in 0..3 {
                u[k] -= n as f64 * s.v[i][k] - vsum[k];
            }
            u
        })
        .collect()
}

/// One integration step.
pub fn step(s: &mut Particles, p: &SegCluParams, dt: f64) {
    let u = accelerations(s, p);
    for ((q, v), a) in s.q.iter_mut().zip(s.v.iter_mut()).zip(&u) {
        for k in 0..3 {
            q[k] += v[k] * dt + 0.5 * a[k] * dt * dt;
            v[k] += a[k] * dt;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn force_vanishes_at_d_and_pair_settles_there() {
        let p = SegCluParams::default();
        assert!(p.force(2.0, 2.0).abs() < 1e-12);
        assert!(p.force(3.0, 2.0) > 0.0, "attractive beyond d");
        assert!(p.force(1.0, 2.0) < 0.0, "repulsive inside d");
        let mut s = Particles {
            q: vec![[0.0, 0.0, 0.0], [4.0, 0.0, 0.0]],
            v: vec![[0.0; 3]; 2],
            types: vec![0, 0],
        };
        for _ in 0..5000 {
            step(&mut s, &p, 0.01);
        }
        let r = (s.q[1][0] - s.q[0][0]).abs();
        assert!((r - 2.0).abs() < 1e-3, "{r}");
        let mut s2 = s.clone();
        s2.types = vec![0, 1];
        for _ in 0..5000 {
            step(&mut s2, &p, 0.01);
        }
        let r = (s2.q[1][0] - s2.q[0][0]).abs();
        assert!((r - 5.0).abs() < 1e-3, "{r}");
    }

    #[test]
    fn rejects_d_ab_not_above_d_aa() {
        let p = SegCluParams {
            d_ab: 2.0,
            ..Default::default()
        };
        assert!(p.check().is_err());
    }
}
