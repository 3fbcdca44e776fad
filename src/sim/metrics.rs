//! Segregation and safety metrics of the dissertation's experiments.

use crate::control::geom::{convex_hull, intersection_area};
use crate::control::grid::Grid;
use crate::geometry::Vec2;

/// M(q, τ) of eq. 3.15: the pairwise intersection area of the teams' convex
/// hulls, summed over ordered pairs k ≠ l (so each pair counts twice).
pub fn hull_overlap(q: &[Vec2], types: &[usize], k: usize) -> f64 {
    let hulls: Vec<Vec<Vec2>> = (0..k)
        .map(|t| {
            let pts: Vec<Vec2> = q
                .iter()
                .zip(types)
                .filter(|(_, &ty)| ty == t)
                .map(|(p, _)| *p)
                .collect();
            convex_hull(&pts)
        })
        .collect();
    let mut m = 0.0;
    for a in 0..k {
        for b in a + 1..k {
            m += 2.0 * intersection_area(&hulls[a], &hulls[b]);
        }
    }
    m
}

/// Average pairwise distances within and between teams: `d[k][l]` is
/// d_avg^{kl} of eq. 4.16 (within a team: over unordered pairs).
pub fn average_distances(q: &[Vec2], teams: &[usize], k: usize) -> Vec<Vec<f64>> {
    let mut sum = vec![vec![0.0; k]; k];
    let mut count = vec![vec![0u64; k]; k];
    for i in 0..q.len() {
        for j in i + 1..q.len() {
            let (a, b) = (teams[i].min(teams[j]), teams[i].max(teams[j]));
            sum[a][b] += (q[i] - q[j]).norm();
            count[a][b] += 1;
        }
    }
    let mut d = vec![vec![0.0; k]; k];
    for a in 0..k {
        for b in a..k {
            let v = if count[a][b] > 0 {
                sum[a][b] / count[a][b] as f64
            } else {
                0.0
            };
            d[a][b] = v;
            d[b][a] = v;
        }
    }
    d
}

/// Eq. 4.16 for every pair of teams; returns the smallest margin
/// `d_kl − max(d_kk, d_ll)` (positive: the test holds).
pub fn kumar_margin(d: &[Vec<f64>]) -> f64 {
    let k = d.len();
    let mut margin = f64::INFINITY;
    for a in 0..k {
        for b in a + 1..k {
            margin = margin.min(d[a][b] - d[a][a].max(d[b][b]));
        }
    }
    margin
}

/// Pairs in contact (centre distance below the sum of radii) and the
/// smallest centre distance, using a grid over `search` (≥ 2 × max radius).
pub fn contacts(q: &[Vec2], radius: &[f64], search: f64) -> (Vec<(usize, usize)>, f64) {
    let grid = Grid::new(q, search);
    let mut near = Vec::new();
    let mut pairs = Vec::new();
    let mut min_sep = f64::INFINITY;
    for i in 0..q.len() {
        grid.neighbours(q, i, search, None, &mut near);
        for &(d2, j) in &near {
            if j <= i {
                continue;
            }
            let d = d2.sqrt();
            min_sep = min_sep.min(d);
            if d < radius[i] + radius[j] {
                pairs.push((i, j));
            }
        }
    }
    (pairs, min_sep)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overlap_counts_ordered_pairs() {
        let q = [
            Vec2::new(0.0, 0.0),
            Vec2::new(2.0, 0.0),
            Vec2::new(2.0, 2.0),
            Vec2::new(0.0, 2.0),
            Vec2::new(1.0, 1.0),
            Vec2::new(3.0, 1.0),
            Vec2::new(3.0, 3.0),
            Vec2::new(1.0, 3.0),
        ];
        let t = [0, 0, 0, 0, 1, 1, 1, 1];
        assert!((hull_overlap(&q, &t, 2) - 2.0).abs() < 1e-12);
    }

    #[test]
    fn kumar_test_on_separated_and_mixed_teams() {
        let sep = [
            Vec2::new(0.0, 0.0),
            Vec2::new(1.0, 0.0),
            Vec2::new(10.0, 0.0),
            Vec2::new(11.0, 0.0),
        ];
        let d = average_distances(&sep, &[0, 0, 1, 1], 2);
        assert!(kumar_margin(&d) > 0.0);
        let mixed = [
            Vec2::new(0.0, 0.0),
            Vec2::new(10.0, 0.0),
            Vec2::new(1.0, 0.0),
            Vec2::new(11.0, 0.0),
        ];
        let d = average_distances(&mixed, &[0, 0, 1, 1], 2);
        assert!(kumar_margin(&d) < 0.0);
    }

    /// Eq. 4.16 compares d_AB with the larger of d_AA and d_BB: teams of
    /// different spreads, with known averages.
    #[test]
    fn kumar_margin_takes_the_wider_team() {
        // A spans 4 m, B 1 m, 6–11 m apart: d_AB = (10 + 11 + 6 + 7)/4 = 8.5.
        let q = [
            Vec2::new(0.0, 0.0),
            Vec2::new(4.0, 0.0),
            Vec2::new(10.0, 0.0),
            Vec2::new(11.0, 0.0),
        ];
        let d = average_distances(&q, &[0, 0, 1, 1], 2);
        assert_eq!((d[0][0], d[1][1], d[0][1]), (4.0, 1.0, 8.5));
        assert!((kumar_margin(&d) - 4.5).abs() < 1e-12);
        // B inside A's span: d_AB = (4 + 5 + 6 + 5)/4 = 5, above d_BB = 1
        // but below d_AA = 10: the test fails, by 5 m.
        let q = [
            Vec2::new(0.0, 0.0),
            Vec2::new(10.0, 0.0),
            Vec2::new(4.0, 0.0),
            Vec2::new(5.0, 0.0),
        ];
        let d = average_distances(&q, &[0, 0, 1, 1], 2);
        assert!((kumar_margin(&d) + 5.0).abs() < 1e-12);
    }

    #[test]
    fn contacts_and_separation() {
        let q = [Vec2::new(0.0, 0.0), Vec2::new(0.9, 0.0), Vec2::new(5.0, 0.0)];
        let (pairs, min) = contacts(&q, &[0.5, 0.5, 0.5], 2.0);
        assert_eq!(pairs, vec![(0, 1)]);
        assert!((min - 0.9).abs() < 1e-12);
    }
}
