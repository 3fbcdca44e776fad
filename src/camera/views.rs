//! Choosing chessboard views from a live camera for the intrinsic
//! calibration (`swarmrig capture chessboard`): a view is kept when the
//! board is found, sharp and still, and differs from every view already
//! kept; coverage of the image says when there are enough.
//!
//! [`Picker::step`] is pure given the corners and the board's sharpness, so
//! the rule is tested without a camera.

use opencv::core::{Point2f, Vector};

/// When a view is kept, and when there are enough.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PickRules {
    /// Views wanted.
    pub views: usize,
    /// Fraction of the image's grid cells the kept corners must reach.
    pub coverage: f64,
    /// Largest mean corner motion since the previous frame, pixels.
    pub still_px: f64,
    /// Largest edge rise width (OpenCV's `estimateChessboardSharpness`),
    /// pixels: above it the view is blurred.
    pub max_blur_px: f64,
    /// Smallest mean corner distance to every kept view, as a fraction of
    /// the image diagonal.
    pub novelty: f64,
}

impl Default for PickRules {
    fn default() -> Self {
        Self {
            views: 15,
            coverage: 0.6,
            still_px: 1.0,
            max_blur_px: 3.0,
            novelty: 0.05,
        }
    }
}

/// What became of one frame.
#[derive(Debug, Clone, PartialEq)]
pub enum Verdict {
    /// No board in view.
    NoBoard,
    /// The board is blurred (its edges rise over this many pixels).
    Blurred(f64),
    /// The board moved this far since the previous frame (pixels).
    Moving(f64),
    /// Too close to a view already kept (mean corner distance, pixels).
    Similar(f64),
    /// Kept: the number of views now, and the coverage.
    Kept {
        /// Views kept so far.
        views: usize,
        /// Fraction of the grid covered.
        coverage: f64,
    },
}

/// The grid coverage is counted on.
const GRID: (usize, usize) = (8, 6);

/// Keeps views by [`PickRules`].
#[derive(Debug, Clone)]
pub struct Picker {
    rules: PickRules,
    size: (f64, f64),
    kept: Vec<Vec<[f64; 2]>>,
    previous: Option<Vec<[f64; 2]>>,
    covered: Vec<bool>,
}

fn points(corners: &Vector<Point2f>) -> Vec<[f64; 2]> {
    corners.iter().map(|p| [p.x as f64, p.y as f64]).collect()
}

fn mean_distance(a: &[[f64; 2]], b: &[[f64; 2]]) -> f64 {
    let n = a.len().min(b.len()).max(1);
    a.iter()
        .zip(b)
        .map(|(p, q)| ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt())
        .sum::<f64>()
        / n as f64
}

impl Picker {
    /// A picker for images of `width`×`height`.
    pub fn new(rules: PickRules, width: u32, height: u32) -> Self {
        Self {
            rules,
            size: (width as f64, height as f64),
            kept: Vec::new(),
            previous: None,
            covered: vec![false; GRID.0 * GRID.1],
        }
    }

    /// Judge one frame: the board's corners if found, and its blur (edge
    /// rise width, pixels) when measured.
    pub fn step(&mut self, corners: Option<&Vector<Point2f>>, blur_px: f64) -> Verdict {
        let Some(corners) = corners else {
            self.previous = None;
            return Verdict::NoBoard;
        };
        let now = points(corners);
        let previous = self.previous.replace(now.clone());
        if blur_px.is_nan() || blur_px > self.rules.max_blur_px {
            return Verdict::Blurred(blur_px);
        }
        let moved = match previous {
            Some(p) if p.len() == now.len() => mean_distance(&p, &now),
            _ => return Verdict::Moving(f64::INFINITY),
        };
        if moved > self.rules.still_px {
            return Verdict::Moving(moved);
        }
        let diagonal = self.size.0.hypot(self.size.1);
        if let Some(closest) = self.kept.iter().map(|k| mean_distance(k, &now)).min_by(f64::total_cmp) {
            if closest < self.rules.novelty * diagonal {
                return Verdict::Similar(closest);
            }
        }
        for p in &now {
            let cx = ((p[0] / self.size.0) * GRID.0 as f64).clamp(0.0, GRID.0 as f64 - 1.0) as usize;
            let cy = ((p[1] / self.size.1) * GRID.1 as f64).clamp(0.0, GRID.1 as f64 - 1.0) as usize;
            self.covered[cy * GRID.0 + cx] = true;
        }
        self.kept.push(now);
        Verdict::Kept {
            views: self.kept.len(),
            coverage: self.coverage(),
        }
    }

    /// Fraction of the grid the kept views' corners reach.
    pub fn coverage(&self) -> f64 {
        self.covered.iter().filter(|c| **c).count() as f64 / self.covered.len() as f64
    }

    /// Views kept.
    pub fn views(&self) -> usize {
        self.kept.len()
    }

    /// Whether there are enough views, covering enough of the image.
    pub fn enough(&self) -> bool {
        self.kept.len() >= self.rules.views && self.coverage() >= self.rules.coverage
    }

    /// The grid cells no kept corner reached, as `(column, row)` (0, 0 top left).
    pub fn uncovered(&self) -> Vec<(usize, usize)> {
        (0..self.covered.len())
            .filter(|i| !self.covered[*i])
            .map(|i| (i % GRID.0, i / GRID.0))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 3×2 grid of corners at `(x, y)` spaced `s` pixels.
    fn board(x: f32, y: f32, s: f32) -> Vector<Point2f> {
        (0..6)
            .map(|i| Point2f::new(x + (i % 3) as f32 * s, y + (i / 3) as f32 * s))
            .collect()
    }

    #[test]
    fn a_view_is_kept_only_when_sharp_still_and_new() {
        let mut p = Picker::new(
            PickRules {
                views: 2,
                coverage: 0.0,
                ..Default::default()
            },
            1280,
            720,
        );
        assert_eq!(p.step(None, 0.0), Verdict::NoBoard);
        assert_eq!(
            p.step(Some(&board(100.0, 100.0, 50.0)), 1.0),
            Verdict::Moving(f64::INFINITY),
            "first sight"
        );
        assert!(matches!(
            p.step(Some(&board(100.0, 100.0, 50.0)), 1.0),
            Verdict::Kept { views: 1, .. }
        ));
        assert!(matches!(p.step(Some(&board(100.0, 100.0, 50.0)), 1.0), Verdict::Similar(d) if d == 0.0));
        assert!(matches!(p.step(Some(&board(130.0, 100.0, 50.0)), 1.0), Verdict::Moving(d) if d == 30.0));
        assert_eq!(p.step(Some(&board(600.0, 400.0, 50.0)), 4.5), Verdict::Blurred(4.5));
        assert!(matches!(
            p.step(Some(&board(600.0, 400.0, 50.0)), f64::NAN),
            Verdict::Blurred(_)
        ));
        assert!(!p.enough());
        assert!(matches!(
            p.step(Some(&board(600.0, 400.0, 50.0)), 1.0),
            Verdict::Kept { views: 2, .. }
        ));
        assert!(p.enough());
    }

    #[test]
    fn coverage_counts_the_grid_cells_the_corners_reach() {
        let mut p = Picker::new(PickRules::default(), 800, 600);
        p.step(Some(&board(10.0, 10.0, 100.0)), 1.0);
        p.step(Some(&board(10.0, 10.0, 100.0)), 1.0);
        // Corners at x 10, 110, 210 and y 10, 110: cells (0,0), (1,0), (2,0), (0,1), (1,1), (2,1).
        assert!((p.coverage() - 6.0 / 48.0).abs() < 1e-12);
        assert_eq!(p.uncovered().len(), 42);
        assert!(!p.enough());
    }
}
