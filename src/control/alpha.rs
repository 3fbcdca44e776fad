//! α-shapes (Edelsbrunner, Kirkpatrick & Seidel 1983) of a team's sensed
//! members, the shape operator the dissertation's VGVO experiments used
//! (eq. 4.11): the Delaunay triangles whose circumcircle has a radius of at
//! most `radius`, the Delaunay edges no longer than `2·radius` that no such
//! triangle covers, and the points on neither. Unlike the convex hull it
//! follows a concave team (a crescent, an L) instead of bridging the gap.
//!
//! The VGVO needs the shape grown by the robots' radii: a point is in it when
//! it lies in a kept triangle or within `grow` of the shape's boundary, and a
//! ray from outside first meets it where it comes within `grow` of a
//! boundary edge or a lone point.

use super::geom::{cross, point_segment_distance, ray_rounded_polygon};
use crate::geometry::Vec2;

/// Delaunay triangulation (Bowyer–Watson), counter-clockwise index triples.
/// Meant for the few dozen points one robot senses of a team: quadratic time.
/// Duplicate points are triangulated once.
pub fn delaunay(points: &[Vec2]) -> Vec<[usize; 3]> {
    let n = points.len();
    if n < 3 {
        return Vec::new();
    }
    let (mut lo, mut hi) = (points[0], points[0]);
    for p in points {
        lo = lo.inf(p);
        hi = hi.sup(p);
    }
    let span = (hi - lo).amax().max(1e-9);
    let mid = (lo + hi) / 2.0;
    let mut pts = points.to_vec();
    pts.push(mid + Vec2::new(-40.0 * span, -30.0 * span));
    pts.push(mid + Vec2::new(40.0 * span, -30.0 * span));
    pts.push(mid + Vec2::new(0.0, 40.0 * span));
    let mut tris = vec![Circum::new([n, n + 1, n + 2], &pts)];
    let mut hole: Vec<(usize, usize)> = Vec::new();
    for i in 0..n {
        let p = pts[i];
        if points[..i].contains(&p) {
            continue;
        }
        hole.clear();
        tris.retain(|t| {
            if (p - t.centre).norm_squared() < t.r2 {
                hole.extend([(t.v[0], t.v[1]), (t.v[1], t.v[2]), (t.v[2], t.v[0])]);
                false
            } else {
                true
            }
        });
        // The cavity's boundary: the edges of exactly one removed triangle
        // (a shared edge appears once in each direction).
        let edges: Vec<(usize, usize)> = hole.iter().copied().filter(|&(a, b)| !hole.contains(&(b, a))).collect();
        for (a, b) in edges {
            tris.push(Circum::new([a, b, i], &pts));
        }
    }
    tris.into_iter()
        .filter(|t| t.v.iter().all(|&k| k < n))
        .map(|t| t.v)
        .collect()
}

/// A triangle with its circumcircle.
struct Circum {
    v: [usize; 3],
    centre: Vec2,
    r2: f64,
}

impl Circum {
    fn new(mut v: [usize; 3], pts: &[Vec2]) -> Self {
        if cross(pts[v[1]] - pts[v[0]], pts[v[2]] - pts[v[0]]) < 0.0 {
            v.swap(1, 2);
        }
        let (centre, r2) = circumcircle(pts[v[0]], pts[v[1]], pts[v[2]]);
        Self { v, centre, r2 }
    }
}

/// Centre and squared radius of the circle through three points (an
/// infinitely large one for collinear points).
fn circumcircle(a: Vec2, b: Vec2, c: Vec2) -> (Vec2, f64) {
    let (bx, by, cx, cy) = (b.x - a.x, b.y - a.y, c.x - a.x, c.y - a.y);
    let d = 2.0 * (bx * cy - by * cx);
    if d.abs() < 1e-300 {
        return (a, f64::INFINITY);
    }
    let ux = (cy * (bx * bx + by * by) - by * (cx * cx + cy * cy)) / d;
    let uy = (bx * (cx * cx + cy * cy) - cx * (bx * bx + by * by)) / d;
    (Vec2::new(a.x + ux, a.y + uy), ux * ux + uy * uy)
}

/// The α-shape of a point set.
#[derive(Debug, Clone, PartialEq)]
pub struct AlphaShape {
    /// Kept triangles, counter-clockwise.
    pub triangles: Vec<[Vec2; 3]>,
    /// Edges on the shape's boundary: of exactly one kept triangle, or of none
    /// (a kept edge that bounds no kept triangle).
    pub boundary: Vec<[Vec2; 2]>,
    /// Points on no kept edge.
    pub lone: Vec<Vec2>,
    centre: Vec2,
}

impl AlphaShape {
    /// The α-shape of `points` with α-ball radius `radius`.
    pub fn new(points: &[Vec2], radius: f64) -> Self {
        let tris = delaunay(points);
        let mut edges: Vec<((usize, usize), usize)> = Vec::new();
        let mut count = |a: usize, b: usize, kept: bool| {
            let key = (a.min(b), a.max(b));
            match edges.iter_mut().find(|(k, _)| *k == key) {
                Some((_, c)) => *c += kept as usize,
                None => edges.push((key, kept as usize)),
            }
        };
        let mut triangles = Vec::new();
        for t in &tris {
            let (a, b, c) = (points[t[0]], points[t[1]], points[t[2]]);
            let kept = circumcircle(a, b, c).1 <= radius * radius;
            if kept {
                triangles.push([a, b, c]);
            }
            count(t[0], t[1], kept);
            count(t[1], t[2], kept);
            count(t[2], t[0], kept);
        }
        let mut boundary = Vec::new();
        let mut on_edge = vec![false; points.len()];
        for &((a, b), kept_by) in &edges {
            let short = (points[a] - points[b]).norm() <= 2.0 * radius;
            if kept_by == 1 || (kept_by == 0 && short) {
                boundary.push([points[a], points[b]]);
            }
            if kept_by > 0 || short {
                on_edge[a] = true;
                on_edge[b] = true;
            }
        }
        if points.len() == 2 && (points[0] - points[1]).norm() <= 2.0 * radius {
            boundary.push([points[0], points[1]]);
            on_edge = vec![true; 2];
        }
        let mut lone: Vec<Vec2> = Vec::new();
        for (k, p) in points.iter().enumerate() {
            if !on_edge[k] && !lone.contains(p) {
                lone.push(*p);
            }
        }
        let centre = points.iter().sum::<Vec2>() / points.len().max(1) as f64;
        Self {
            triangles,
            boundary,
            lone,
            centre,
        }
    }

    /// The members' centroid.
    pub fn centre(&self) -> Vec2 {
        self.centre
    }

    /// Whether `p` lies in the shape grown by `grow`.
    pub fn contains(&self, p: Vec2, grow: f64) -> bool {
        self.boundary
            .iter()
            .any(|e| point_segment_distance(p, e[0], e[1]) <= grow)
            || self.lone.iter().any(|q| (p - q).norm() <= grow)
            || self
                .triangles
                .iter()
                .any(|t| (0..3).all(|k| cross(t[(k + 1) % 3] - t[k], p - t[k]) >= 0.0))
    }

    /// First time the ray `o + t·v` from outside meets the shape grown by `grow`.
    pub fn hit(&self, o: Vec2, v: Vec2, grow: f64) -> Option<f64> {
        let edges = self.boundary.iter().filter_map(|e| ray_rounded_polygon(o, v, e, grow));
        let lone = self
            .lone
            .iter()
            .filter_map(|q| ray_rounded_polygon(o, v, std::slice::from_ref(q), grow));
        edges.chain(lone).min_by(f64::total_cmp)
    }

    /// Time at which the ray `o + t·v` from inside leaves the shape grown by
    /// `grow`, if it does within `horizon`: marched in steps of half the growth
    /// (the grown shape has no gap narrower than that), then bisected.
    pub fn exit(&self, o: Vec2, v: Vec2, grow: f64, horizon: f64) -> Option<f64> {
        let speed = v.norm();
        if speed <= 0.0 {
            return None;
        }
        let dt = 0.5 * grow / speed;
        let mut t = 0.0;
        while self.contains(o + v * t, grow) {
            if t > horizon {
                return None;
            }
            t += dt;
        }
        let (mut lo, mut hi) = ((t - dt).max(0.0), t);
        for _ in 0..12 {
            let mid = 0.5 * (lo + hi);
            if self.contains(o + v * mid, grow) {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        Some(hi)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(x: f64, y: f64) -> Vec2 {
        Vec2::new(x, y)
    }

    #[test]
    fn delaunay_of_a_square_with_its_centre() {
        let pts = [v(0.0, 0.0), v(2.0, 0.0), v(2.0, 2.0), v(0.0, 2.0), v(1.0, 1.0)];
        let t = delaunay(&pts);
        assert_eq!(t.len(), 4, "{t:?}");
        for tri in &t {
            assert!(tri.contains(&4), "every triangle uses the centre: {t:?}");
            let [a, b, c] = tri.map(|k| pts[k]);
            assert!(cross(b - a, c - a) > 0.0, "counter-clockwise");
        }
        // Empty circumcircles (the Delaunay property) on a random set.
        let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(3);
        let pts: Vec<Vec2> = (0..60)
            .map(|_| {
                v(
                    rand::Rng::random::<f64>(&mut rng) * 10.0,
                    rand::Rng::random::<f64>(&mut rng) * 10.0,
                )
            })
            .collect();
        let t = delaunay(&pts);
        // Euler: 2n − 2 − h triangles for n points with h on the hull.
        let h = super::super::geom::convex_hull(&pts).len();
        assert_eq!(t.len(), 2 * pts.len() - 2 - h);
        for tri in &t {
            let (c, r2) = circumcircle(pts[tri[0]], pts[tri[1]], pts[tri[2]]);
            for (k, p) in pts.iter().enumerate() {
                if !tri.contains(&k) {
                    assert!(
                        (p - c).norm_squared() >= r2 * (1.0 - 1e-9),
                        "point {k} in a circumcircle"
                    );
                }
            }
        }
    }

    /// A "U" of points: the convex hull covers the gap between the arms, the
    /// α-shape does not, so a ray down the middle of the gap hits the α-shape
    /// only at the bottom of the U.
    #[test]
    fn alpha_shape_follows_a_concave_team() {
        let mut pts = Vec::new();
        for k in 0..=6 {
            pts.push(v(0.0, k as f64)); // left arm
            pts.push(v(6.0, k as f64)); // right arm
        }
        for k in 1..6 {
            pts.push(v(k as f64, 0.0)); // bottom
        }
        let shape = AlphaShape::new(&pts, 1.0);
        let grow = 0.5;
        // Down the middle of the gap, from above: hits the bottom row grown by 0.5.
        let t = shape.hit(v(3.0, 10.0), v(0.0, -1.0), grow).unwrap();
        assert!((t - 9.5).abs() < 1e-9, "{t}");
        assert!(!shape.contains(v(3.0, 3.0), grow), "the gap is outside");
        assert!(shape.contains(v(0.3, 3.0), grow) && shape.contains(v(3.0, 0.4), grow));
        // The convex hull of the same points, grown alike, is hit at the top.
        let hull = super::super::geom::convex_hull(&pts);
        let th = ray_rounded_polygon(v(3.0, 10.0), v(0.0, -1.0), &hull, grow).unwrap();
        assert!((th - 3.5).abs() < 1e-9, "{th}");
        // From inside the left arm, moving right at 1 m/s: out of the grown arm after 0.5 s.
        let te = shape.exit(v(0.0, 3.0), v(1.0, 0.0), grow, 10.0).unwrap();
        assert!((te - 0.5).abs() < 1e-3, "{te}");
        // Along the bottom row from inside: never out within 3 s.
        assert_eq!(shape.exit(v(1.0, 0.0), v(1.0, 0.0), grow, 3.0), None);
    }

    #[test]
    fn a_large_radius_gives_the_convex_hull_and_a_small_one_the_points() {
        let pts = [v(0.0, 0.0), v(4.0, 0.0), v(4.0, 3.0), v(0.0, 3.0), v(1.0, 1.0)];
        let big = AlphaShape::new(&pts, 100.0);
        assert!(big.contains(v(3.5, 2.5), 0.0) && big.lone.is_empty());
        assert_eq!(big.boundary.len(), 4, "the hull's edges: {:?}", big.boundary);
        let small = AlphaShape::new(&pts, 0.1);
        assert!(small.triangles.is_empty() && small.boundary.is_empty());
        assert_eq!(small.lone.len(), 5);
        assert!(!small.contains(v(2.0, 1.5), 0.5) && small.contains(v(1.2, 1.2), 0.5));
        // Two points close enough form an edge; one point is a disc.
        let pair = AlphaShape::new(&[v(0.0, 0.0), v(1.0, 0.0)], 1.0);
        assert_eq!(pair.boundary.len(), 1);
        assert_eq!(pair.hit(v(0.5, 5.0), v(0.0, -1.0), 0.5), Some(4.5));
        let one = AlphaShape::new(&[v(0.0, 0.0)], 1.0);
        assert_eq!(one.hit(v(0.0, 5.0), v(0.0, -1.0), 0.5), Some(4.5));
    }
}
