//! Packing detection windows into one mosaic image.
//!
//! Detecting a dozen small windows one call at a time pays the AprilTag
//! library's per-call cost a dozen times and uses one core. Packed side by
//! side into one image, separated by white gaps (the colour of a tag's
//! border, so no black region joins two windows), they are detected in one
//! call that the library's worker threads share. [`Mosaic::to_frame`] maps a
//! mosaic point back to the frame.

use opencv::core::Rect;

/// Gap between windows, pixels. Gap pixels are white, so they never join
/// black regions of two windows, whatever the local threshold.
pub const GAP: i32 = 4;

/// Where each window sits in the mosaic.
#[derive(Debug, Clone, PartialEq)]
pub struct Mosaic {
    /// Mosaic width, pixels.
    pub width: i32,
    /// Mosaic height, pixels.
    pub height: i32,
    /// `(window in the frame, its top-left corner in the mosaic)`.
    pub tiles: Vec<(Rect, [i32; 2])>,
}

impl Mosaic {
    /// Shelf-pack `windows` (tallest first) into rows of about square total shape.
    pub fn pack(windows: &[Rect]) -> Self {
        let mut order: Vec<Rect> = windows
            .iter()
            .copied()
            .filter(|r| r.width > 0 && r.height > 0)
            .collect();
        order.sort_by_key(|r| std::cmp::Reverse((r.height, r.width)));
        let area: i64 = order
            .iter()
            .map(|r| i64::from(r.width + GAP) * i64::from(r.height + GAP))
            .sum();
        let widest = order.iter().map(|r| r.width).max().unwrap_or(0);
        let row = ((area as f64).sqrt() * 1.1).ceil() as i32;
        // Rounded up so that similar frames reuse one buffer size.
        let width = round_up(widest.max(row) + 2 * GAP, 16);
        let (mut x, mut y, mut shelf) = (GAP, GAP, 0);
        let mut tiles = Vec::with_capacity(order.len());
        for r in order {
            if x + r.width + GAP > width {
                x = GAP;
                y += shelf + GAP;
                shelf = 0;
            }
            tiles.push((r, [x, y]));
            x += r.width + GAP;
            shelf = shelf.max(r.height);
        }
        Self {
            width,
            height: round_up(y + shelf + GAP, 16),
            tiles,
        }
    }

    /// The offset that maps a mosaic point inside a tile back to the frame,
    /// or `None` for a point in a gap.
    pub fn to_frame(&self, p: [f64; 2]) -> Option<[f64; 2]> {
        self.tiles.iter().find_map(|(r, [x, y])| {
            let (u, v) = (p[0] - f64::from(*x), p[1] - f64::from(*y));
            (u >= 0.0 && v >= 0.0 && u <= f64::from(r.width) && v <= f64::from(r.height))
                .then(|| [f64::from(r.x - x), f64::from(r.y - y)])
        })
    }
}

fn round_up(v: i32, k: i32) -> i32 {
    (v + k - 1) / k * k
}

#[cfg(test)]
mod tests {
    use super::*;

    fn disjoint(a: &Rect, b: &Rect) -> bool {
        a.x + a.width + GAP <= b.x
            || b.x + b.width + GAP <= a.x
            || a.y + a.height + GAP <= b.y
            || b.y + b.height + GAP <= a.y
    }

    #[test]
    fn tiles_fit_without_touching_and_map_back() {
        let windows: Vec<Rect> = (0..12)
            .map(|i| Rect::new(40 * i, 30 * i, 50 + i % 3 * 7, 60 - i % 4 * 5))
            .collect();
        let m = Mosaic::pack(&windows);
        assert_eq!(m.tiles.len(), 12);
        let placed: Vec<Rect> = m
            .tiles
            .iter()
            .map(|(r, [x, y])| Rect::new(*x, *y, r.width, r.height))
            .collect();
        for (i, a) in placed.iter().enumerate() {
            assert!(a.x >= GAP && a.y >= GAP && a.x + a.width + GAP <= m.width && a.y + a.height + GAP <= m.height);
            for b in &placed[i + 1..] {
                assert!(disjoint(a, b), "{a:?} {b:?}");
            }
        }
        // Roughly square, not one long strip.
        assert!(
            m.width < 4 * m.height && m.height < 4 * m.width,
            "{} × {}",
            m.width,
            m.height
        );
        for (r, [x, y]) in &m.tiles {
            let off = m.to_frame([f64::from(*x) + 3.5, f64::from(*y) + 2.5]).unwrap();
            assert_eq!(
                [f64::from(*x) + 3.5 + off[0], f64::from(*y) + 2.5 + off[1]],
                [f64::from(r.x) + 3.5, f64::from(r.y) + 2.5]
            );
        }
        assert_eq!(m.to_frame([1.0, 1.0]), None, "gap");
    }

    #[test]
    fn empty_and_single() {
        assert!(Mosaic::pack(&[]).tiles.is_empty());
        let m = Mosaic::pack(&[Rect::new(5, 5, 100, 20)]);
        assert!(m.width >= 100 + 2 * GAP);
    }
}
