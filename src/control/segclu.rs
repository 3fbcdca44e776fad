//! SEG-CLU: segregated clustering by the differential potential (dissertation
//! eqs. 3.2–3.7) on double-integrator robots in 2D or 3D.
//!
//! `u_i = −Σ_{j≠i} ∇U_ij(‖q_ij‖) − Σ_{j≠i} (v_i − v_j)` with
//! `U_ij = α(½(‖q_ij‖ − d_ij)² + ln‖q_ij‖ + d_ij/‖q_ij‖)` (ours, eq. 3.3) or
//! `U'_ij = α(ln‖q_ij‖ + d_ij/‖q_ij‖)` (Kumar et al., eq. 3.16), and
//! `d_ij = d_AA` for robots of the same type, `d_AB` otherwise (eq. 3.5).
//! Sensing is all-to-all.
//!
//! Integration. The damping term is `−Σ_j (v_i − v_j) = −n (v_i − v̄)`: it
//! leaves the mean velocity v̄ alone and pulls each robot's velocity
//! relative to it, w_i, towards zero at rate n, the number of robots. The
//! author's scheme (`q += v·dt + ½·u·dt²`, `v += u·dt`) multiplies w by
//! (1 − n·dt) each step and diverges once n·dt > 2 (about 200 robots at
//! dt = 0.01). Here the damping is integrated exactly, with the potential's
//! force f held over the step (an exponential integrator): with x = n·dt,
//! `w ← w·e^{−x} + f·dt·φ₁(x)` and `q ← q + v̄·dt + w·dt·φ₁(x) + f·dt²·φ₂(x)`,
//! `φ₁ = (1 − e^{−x})/x`, `φ₂ = (x − 1 + e^{−x})/x²` (f relative to the mean
//! force, which rounding leaves slightly non-zero, moves the mean). As
//! x → 0 this is the author's scheme; for large n it is the overdamped
//! limit. The damping never amplifies w, for any n and dt; the force is
//! still explicit, so the step must resolve the potential's stiffness:
//! `ClusteringSetup::check` refuses α·dt above [`MAX_ALPHA_DT`].

use rayon::prelude::*;

/// The largest α·dt accepted. The force is explicit: in the overdamped
/// limit a step moves a robot by f·dt/n, and the all-to-all stiffness grows
/// with n as about α·n (1.25·α·n at the equilibrium spacing, up to ~30·α·n
/// at the 0.25·d_AA start spacing), so a step is stable for roughly
/// α·dt < 2 at equilibrium and α·dt ≲ 0.07 at close range. Ten times below
/// the first, with margin for close encounters: α·dt ≤ 0.1 (dt ≤ 0.05 at α = 2).
pub const MAX_ALPHA_DT: f64 = 0.1;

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

/// Control inputs u_i of eq. 3.2 for every robot: the potential's force
/// and the damping `−n (v_i − v̄)`.
pub fn accelerations(s: &Particles, p: &SegCluParams) -> Vec<[f64; 3]> {
    let n = s.q.len();
    let mut vsum = [0.0; 3];
    for v in &s.v {
        for k in 0..3 {
            vsum[k] += v[k];
        }
    }
    let mut u = forces(s, p);
    for (u, v) in u.iter_mut().zip(&s.v) {
        for k in 0..3 {
            u[k] -= n as f64 * v[k] - vsum[k];
        }
    }
    u
}

/// `φ₁(x) = (1 − e^{−x})/x` and `φ₂(x) = (x − 1 + e^{−x})/x²`, accurate
/// for small x too (the series below 2·10⁻³, where the closed forms cancel;
/// its first left-out term is below 10⁻¹³ there).
fn phi(x: f64) -> (f64, f64) {
    if x < 2e-3 {
        let x2 = x * x;
        (
            1.0 - x / 2.0 + x2 / 6.0 - x2 * x / 24.0,
            0.5 - x / 6.0 + x2 / 24.0 - x2 * x / 120.0,
        )
    } else {
        let e = (-x).exp();
        ((1.0 - e) / x, (x - 1.0 + e) / (x * x))
    }
}

/// Pairs closer than a contact distance, and the smallest distance, from one
/// step's force pass.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Proximity {
    /// Pairs `(i, j)`, `i < j`, closer than the contact distance.
    pub contacts: Vec<(usize, usize)>,
    /// Smallest distance between any two robots.
    pub min_distance: f64,
}

/// One integration step of `dt`: the potential's force explicitly, the
/// damping exactly (module docs).
pub fn step(s: &mut Particles, p: &SegCluParams, dt: f64) {
    step_with(s, p, dt, 0.0);
}

/// [`step`], reporting the pairs closer than `contact` at the step's start.
pub fn step_with(s: &mut Particles, p: &SegCluParams, dt: f64, contact: f64) -> Proximity {
    let (u, proximity) = forces_with(s, p, contact);
    let n = s.q.len();
    if n == 0 {
        return proximity;
    }
    // The pair forces cancel in sum (up to rounding): what is left moves the
    // mean, undamped; the rest acts on the relative velocities.
    let (mut mean, mut mean_f) = ([0.0; 3], [0.0; 3]);
    for (v, f) in s.v.iter().zip(&u) {
        for k in 0..3 {
            mean[k] += v[k] / n as f64;
            mean_f[k] += f[k] / n as f64;
        }
    }
    let x = n as f64 * dt;
    let (phi1, phi2) = phi(x);
    let decay = (-x).exp();
    for ((q, v), f) in s.q.iter_mut().zip(s.v.iter_mut()).zip(&u) {
        for k in 0..3 {
            let (w, g) = (v[k] - mean[k], f[k] - mean_f[k]);
            q[k] += mean[k] * dt + 0.5 * mean_f[k] * dt * dt + w * dt * phi1 + g * dt * dt * phi2;
            v[k] = mean[k] + mean_f[k] * dt + w * decay + g * dt * phi1;
        }
    }
    proximity
}

/// The pairs closer than `contact` and the smallest distance, without stepping.
pub fn proximity(s: &Particles, contact: f64) -> Proximity {
    forces_with(s, &SegCluParams::default(), contact).1
}

/// The potential's part of eq. 3.2 for every robot: `−Σ_{j≠i} ∇U_ij`.
pub fn forces(s: &Particles, p: &SegCluParams) -> Vec<[f64; 3]> {
    forces_with(s, p, 0.0).0
}

/// [`forces`], and the pairs closer than `contact` (one pass over the pairs).
fn forces_with(s: &Particles, p: &SegCluParams, contact: f64) -> (Vec<[f64; 3]>, Proximity) {
    let n = s.q.len();
    let per_robot: Vec<([f64; 3], Vec<usize>, f64)> = (0..n)
        .into_par_iter()
        .map(|i| {
            let qi = s.q[i];
            let mut u = [0.0; 3];
            let mut close = Vec::new();
            let mut nearest = f64::INFINITY;
            for j in 0..n {
                if j == i {
                    continue;
                }
                let d = [qi[0] - s.q[j][0], qi[1] - s.q[j][1], qi[2] - s.q[j][2]];
                let r = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
                nearest = nearest.min(r);
                if r < contact && j > i {
                    close.push(j);
                }
                let r = r.max(1e-9);
                let dij = if s.types[i] == s.types[j] { p.d_aa } else { p.d_ab };
                let f = p.force(r, dij) / r;
                for k in 0..3 {
                    u[k] -= f * d[k];
                }
            }
            (u, close, nearest)
        })
        .collect();
    let mut proximity = Proximity {
        contacts: Vec::new(),
        min_distance: f64::INFINITY,
    };
    let mut u = Vec::with_capacity(n);
    for (i, (ui, close, nearest)) in per_robot.into_iter().enumerate() {
        u.push(ui);
        proximity.contacts.extend(close.into_iter().map(|j| (i, j)));
        proximity.min_distance = proximity.min_distance.min(nearest);
    }
    (u, proximity)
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

    /// The damping mode (velocities relative to the mean) decays as
    /// e^{−n t} whatever n·dt: 1000 robots at dt = 0.01 (n·dt = 10, where the
    /// author's scheme multiplies it by −9 a step) and at dt = 1.
    #[test]
    fn damping_decays_exactly_for_any_robot_count_and_step() {
        // No potential: the damping alone.
        let p = SegCluParams {
            alpha: 0.0,
            ..Default::default()
        };
        for (n, dt) in [(2usize, 0.01), (1000, 0.01), (1000, 1.0)] {
            // Velocities ±1 about a mean of 0.5 along x.
            let mut s = Particles {
                q: (0..n).map(|i| [i as f64 * 100.0, 0.0, 0.0]).collect(),
                v: (0..n)
                    .map(|i| [0.5 + if i % 2 == 0 { 1.0 } else { -1.0 }, 0.0, 0.0])
                    .collect(),
                types: vec![0; n],
            };
            let q0 = s.q.clone();
            step(&mut s, &p, dt);
            let x = n as f64 * dt;
            let expect = (-x).exp();
            for (i, v) in s.v.iter().enumerate() {
                let w0 = if i % 2 == 0 { 1.0 } else { -1.0 };
                assert!((v[0] - (0.5 + w0 * expect)).abs() < 1e-9, "n {n} dt {dt}: {v:?}");
                // Travelled: the mean's dt, and ∫ w₀e^{−ns} ds.
                let dq = s.q[i][0] - q0[i][0];
                let expect_dq = 0.5 * dt + w0 * (1.0 - expect) / n as f64;
                assert!((dq - expect_dq).abs() < 1e-9, "n {n} dt {dt}: {dq} vs {expect_dq}");
            }
        }
    }

    /// For small n·dt the step is the author's `q += v dt + ½ u dt²`, `v += u dt`.
    #[test]
    fn small_steps_are_the_authors_scheme() {
        let p = SegCluParams::default();
        let s0 = Particles {
            q: vec![[0.0, 0.0, 0.0], [3.0, 0.5, 0.0], [1.0, 2.0, 0.0]],
            v: vec![[0.1, 0.0, 0.0], [0.0, -0.2, 0.0], [0.05, 0.05, 0.0]],
            types: vec![0, 0, 1],
        };
        let dt = 1e-5;
        let u = accelerations(&s0, &p);
        let mut s = s0.clone();
        step(&mut s, &p, dt);
        for (i, ui) in u.iter().enumerate() {
            for (k, uk) in ui.iter().enumerate().take(2) {
                let q = s0.q[i][k] + s0.v[i][k] * dt + 0.5 * uk * dt * dt;
                let v = s0.v[i][k] + uk * dt;
                // The schemes differ by O(n·dt²) in v (~1e-9 here, of a
                // change ~1e-4) and O(n·dt³) in q.
                assert!((s.q[i][k] - q).abs() < 1e-12, "q[{i}][{k}]");
                assert!((s.v[i][k] - v).abs() < 1e-8, "v[{i}][{k}]");
            }
        }
    }

    #[test]
    fn phi_matches_its_closed_form_and_series() {
        // φ₁(1) = 1 − 1/e, φ₂(1) = 1/e.
        let (a, b) = phi(1.0);
        assert!((a - 0.632_120_558_828_557_7).abs() < 1e-15 && (b - 0.367_879_441_171_442_33).abs() < 1e-15);
        // Either side of the switch, and far into the series: the Taylor
        // values 1 − x/2 + x²/6, ½ − x/6 + x²/24 to their next term.
        for x in [1e-8, 1e-6, 1e-4, 1.999e-3, 2.001e-3, 1e-2] {
            let (a, b) = phi(x);
            let (ta, tb) = (1.0 - x / 2.0 + x * x / 6.0, 0.5 - x / 6.0 + x * x / 24.0);
            assert!((a - ta).abs() <= x.powi(3) / 24.0 * 1.01 + 1e-15, "φ₁({x}) = {a}");
            assert!((b - tb).abs() <= x.powi(3) / 120.0 * 1.01 + 1e-13, "φ₂({x}) = {b}");
        }
        let (a, b) = phi(50.0);
        assert!((a - 0.02).abs() < 1e-15 && (b - 49.0 / 2500.0).abs() < 1e-15);
    }

    /// One large step (n·dt = 5) with the force held fixed, against fine
    /// RK4 steps of the same equations: v̇ = f − n(v − v̄), q̇ = v.
    #[test]
    fn one_large_step_is_exact_for_a_held_force() {
        let (n, dt) = (5usize, 1.0);
        let q0: Vec<[f64; 3]> = (0..n).map(|i| [i as f64, 0.0, 0.0]).collect();
        let v0: Vec<[f64; 3]> = (0..n).map(|i| [0.3 * i as f64 - 0.2, 0.1, 0.0]).collect();
        let s0 = Particles {
            q: q0.clone(),
            v: v0.clone(),
            types: vec![0; n],
        };
        let p = SegCluParams::default();
        let f = forces(&s0, &p);
        let mut s = s0.clone();
        step(&mut s, &p, dt);
        // Reference: RK4 on (q, v) with f held.
        let deriv = |v: &[[f64; 3]]| -> Vec<[f64; 3]> {
            let mut mean = [0.0; 3];
            for vi in v {
                for k in 0..3 {
                    mean[k] += vi[k] / n as f64;
                }
            }
            (0..n)
                .map(|i| std::array::from_fn(|k| f[i][k] - n as f64 * (v[i][k] - mean[k])))
                .collect()
        };
        let (mut q, mut v) = (q0, v0);
        let h = dt / 20_000.0;
        let add = |a: &[[f64; 3]], b: &[[f64; 3]], c: f64| -> Vec<[f64; 3]> {
            a.iter()
                .zip(b)
                .map(|(x, y)| std::array::from_fn(|k| x[k] + c * y[k]))
                .collect()
        };
        for _ in 0..20_000 {
            let (k1v, k1q) = (deriv(&v), v.clone());
            let v2 = add(&v, &k1v, h / 2.0);
            let (k2v, k2q) = (deriv(&v2), v2.clone());
            let v3 = add(&v, &k2v, h / 2.0);
            let (k3v, k3q) = (deriv(&v3), v3.clone());
            let v4 = add(&v, &k3v, h);
            let (k4v, k4q) = (deriv(&v4), v4);
            for i in 0..n {
                for k in 0..3 {
                    v[i][k] += h / 6.0 * (k1v[i][k] + 2.0 * k2v[i][k] + 2.0 * k3v[i][k] + k4v[i][k]);
                    q[i][k] += h / 6.0 * (k1q[i][k] + 2.0 * k2q[i][k] + 2.0 * k3q[i][k] + k4q[i][k]);
                }
            }
        }
        for i in 0..n {
            for k in 0..3 {
                assert!(
                    (s.q[i][k] - q[i][k]).abs() < 1e-9,
                    "q[{i}][{k}]: {} vs {}",
                    s.q[i][k],
                    q[i][k]
                );
                assert!(
                    (s.v[i][k] - v[i][k]).abs() < 1e-9,
                    "v[{i}][{k}]: {} vs {}",
                    s.v[i][k],
                    v[i][k]
                );
            }
        }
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
