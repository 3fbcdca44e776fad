//! Virtual neighbour sensing: η_i, the robots within an open ball of radius
//! r around robot i (eq. 4.9), found through a uniform grid so that the cost
//! grows with N·k rather than N².

use std::collections::HashMap;

use crate::geometry::Vec2;

/// A uniform grid over points, with cells the size of the sensing radius.
#[derive(Debug, Clone)]
pub struct Grid {
    cell: f64,
    cells: HashMap<(i64, i64), Vec<usize>>,
}

impl Grid {
    /// Index `points` for queries of radius up to `radius`.
    pub fn new(points: &[Vec2], radius: f64) -> Self {
        let cell = radius.max(1e-9);
        let mut cells: HashMap<(i64, i64), Vec<usize>> = HashMap::with_capacity(points.len());
        for (i, p) in points.iter().enumerate() {
            cells.entry(Self::key(cell, *p)).or_default().push(i);
        }
        Self { cell, cells }
    }

    fn key(cell: f64, p: Vec2) -> (i64, i64) {
        ((p.x / cell).floor() as i64, (p.y / cell).floor() as i64)
    }

    /// η_i: indices within distance `< radius` of `points[i]`, excluding `i`,
    /// nearest first, at most `max` of them. Appends into `out` (cleared first).
    pub fn neighbours(&self, points: &[Vec2], i: usize, radius: f64, max: Option<usize>, out: &mut Vec<(f64, usize)>) {
        out.clear();
        let p = points[i];
        let (cx, cy) = Self::key(self.cell, p);
        let reach = (radius / self.cell).ceil() as i64;
        let r2 = radius * radius;
        for dx in -reach..=reach {
            for dy in -reach..=reach {
                if let Some(list) = self.cells.get(&(cx + dx, cy + dy)) {
                    for &j in list {
                        if j != i {
                            let d2 = (points[j] - p).norm_squared();
                            if d2 < r2 {
                                out.push((d2, j));
                            }
                        }
                    }
                }
            }
        }
        if let Some(k) = max {
            if out.len() > k {
                out.select_nth_unstable_by(k, |a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
                out.truncate(k);
            }
        }
        out.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_brute_force() {
        let pts: Vec<Vec2> = (0..200)
            .map(|i| Vec2::new(((i * 37) % 101) as f64 * 0.1, ((i * 53) % 97) as f64 * 0.1))
            .collect();
        let g = Grid::new(&pts, 1.5);
        let mut out = Vec::new();
        for i in 0..pts.len() {
            g.neighbours(&pts, i, 1.5, None, &mut out);
            let mut brute: Vec<usize> = (0..pts.len())
                .filter(|&j| j != i && (pts[j] - pts[i]).norm() < 1.5)
                .collect();
            let mut got: Vec<usize> = out.iter().map(|x| x.1).collect();
            brute.sort();
            got.sort();
            assert_eq!(got, brute);
            g.neighbours(&pts, i, 1.5, Some(3), &mut out);
            assert!(out.len() <= 3);
            assert!(out.windows(2).all(|w| w[0].0 <= w[1].0));
        }
    }
}
