//! α-shapes (Edelsbrunner, Kirkpatrick & Seidel 1983) of a team's sensed
//! members, the shape operator the dissertation's VGVO experiments used
//! (eq. 4.11): the Delaunay triangles whose circumcircle has a radius of at
//! most `radius`, the Delaunay edges that bound no such triangle but are
//! α-exposed (an empty disc of radius `radius` passes through both ends), and
//! the points on neither. Unlike the convex hull it follows a concave team (a
//! crescent, an L) instead of bridging the gap.
//!
//! The VGVO needs the shape grown by the robots' radii: a point is in it when
//! it lies in a kept triangle or within `grow` of the shape's boundary, and a
//! ray from outside first meets it where it comes within `grow` of a
//! boundary edge or a lone point. The ray's exit from inside is exact: the
//! grown shape is a union of convex pieces (the kept triangles, a capsule
//! around every boundary edge, a disc around every lone point), and the exit
//! is where the ray's intervals in them stop overlapping.

use super::geom::{circumcentre_offset, cross, point_segment_distance, ray_rounded_polygon};
use crate::geometry::Vec2;

/// Delaunay triangulation (Bowyer–Watson), counter-clockwise index triples.
/// Meant for the few dozen points one robot senses of a team: quadratic time.
/// Duplicate points are triangulated once.
pub fn delaunay(points: &[Vec2]) -> Vec<[usize; 3]> {
    let n = points.len();
    triangulate(points)
        .into_iter()
        .filter(|t| t.iter().all(|&k| k < n))
        .collect()
}

/// Bowyer–Watson with a super-triangle (vertices `n`, `n + 1`, `n + 2`) a
/// thousand times the points' extent, whose triangles are kept: their edges
/// between real points are the hull's (and, for collinear points, the only
/// edges there are).
fn triangulate(points: &[Vec2]) -> Vec<[usize; 3]> {
    let n = points.len();
    if n < 2 {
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
    pts.push(mid + Vec2::new(-1000.0 * span, -800.0 * span));
    pts.push(mid + Vec2::new(1000.0 * span, -800.0 * span));
    pts.push(mid + Vec2::new(0.0, 1000.0 * span));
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
    tris.into_iter().map(|t| t.v).collect()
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
    match circumcentre_offset(a, b, c) {
        Some(u) => (Vec2::new(a.x + u.x, a.y + u.y), u.x * u.x + u.y * u.y),
        None => (a, f64::INFINITY),
    }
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
        let n = points.len();
        let mut edges: Vec<((usize, usize), usize)> = Vec::new();
        let mut count = |a: usize, b: usize, kept: bool| {
            if a >= n || b >= n {
                return;
            }
            let key = (a.min(b), a.max(b));
            match edges.iter_mut().find(|(k, _)| *k == key) {
                Some((_, c)) => *c += kept as usize,
                None => edges.push((key, kept as usize)),
            }
        };
        let mut triangles = Vec::new();
        for t in &triangulate(points) {
            let kept = t.iter().all(|&k| k < n) && {
                let (a, b, c) = (points[t[0]], points[t[1]], points[t[2]]);
                circumcircle(a, b, c).1 <= radius * radius
            };
            if kept {
                triangles.push(t.map(|k| points[k]));
            }
            count(t[0], t[1], kept);
            count(t[1], t[2], kept);
            count(t[2], t[0], kept);
        }
        let mut boundary = Vec::new();
        let mut on_edge = vec![false; n];
        for &((a, b), kept_by) in &edges {
            let exposed = kept_by == 0 && alpha_exposed(points[a], points[b], points, radius);
            if kept_by == 1 || exposed {
                boundary.push([points[a], points[b]]);
            }
            if kept_by > 0 || exposed {
                on_edge[a] = true;
                on_edge[b] = true;
            }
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
    /// `grow` (`None` if `v` is zero): the end of the run of overlapping
    /// intervals, from t = 0, that the ray spends in the shape's convex pieces.
    pub fn exit(&self, o: Vec2, v: Vec2, grow: f64) -> Option<f64> {
        if v.norm_squared() <= 0.0 {
            return None;
        }
        let mut spans: Vec<(f64, f64)> = Vec::new();
        spans.extend(self.triangles.iter().filter_map(|t| ray_interval_polygon(o, v, t)));
        spans.extend(
            self.boundary
                .iter()
                .filter_map(|e| ray_interval_capsule(o, v, e[0], e[1], grow)),
        );
        spans.extend(self.lone.iter().filter_map(|&q| ray_interval_circle(o, v, q, grow)));
        spans.sort_by(|a, b| a.0.total_cmp(&b.0));
        // Neighbouring pieces share a boundary computed twice: join across a
        // nanometre of rounding, whatever the speed.
        let slack = 1e-9 / v.norm();
        let mut t = 0.0f64;
        for (t0, t1) in spans {
            if t0 > t + slack {
                break;
            }
            t = t.max(t1);
        }
        Some(t)
    }
}

/// Whether an empty disc of radius `r` passes through `a` and `b` (no point
/// of `points` strictly inside it): the edge is α-exposed.
fn alpha_exposed(a: Vec2, b: Vec2, points: &[Vec2], r: f64) -> bool {
    let d = b - a;
    let l2 = d.norm_squared();
    if l2 > 4.0 * r * r || l2 <= 0.0 {
        return false;
    }
    let h = (r * r - l2 / 4.0).sqrt();
    let n = Vec2::new(-d.y, d.x) / l2.sqrt();
    let mid = (a + b) / 2.0;
    [mid + n * h, mid - n * h].iter().any(|c| {
        points
            .iter()
            .all(|p| *p == a || *p == b || (p - c).norm_squared() >= r * r * (1.0 - 1e-12))
    })
}

/// The times `[t0, t1]` (t0 ≥ 0) the ray `o + t·v` spends in the convex
/// counter-clockwise polygon `poly` (Cyrus–Beck).
fn ray_interval_polygon(o: Vec2, v: Vec2, poly: &[Vec2]) -> Option<(f64, f64)> {
    let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
    for (i, &a) in poly.iter().enumerate() {
        let e = poly[(i + 1) % poly.len()] - a;
        // Inside is cross(e, p − a) ≥ 0, linear in t along the ray.
        let (f0, fv) = (cross(e, o - a), cross(e, v));
        if fv == 0.0 {
            if f0 < 0.0 {
                return None;
            }
            continue;
        }
        let t = -f0 / fv;
        if fv > 0.0 {
            t0 = t0.max(t);
        } else {
            t1 = t1.min(t);
        }
        if t0 > t1 {
            return None;
        }
    }
    Some((t0, t1))
}

/// The times the ray spends in the disc of radius `r` around `c`.
fn ray_interval_circle(o: Vec2, v: Vec2, c: Vec2, r: f64) -> Option<(f64, f64)> {
    let w = o - c;
    let (a, b, cc) = (v.norm_squared(), w.dot(&v), w.norm_squared() - r * r);
    let disc = b * b - a * cc;
    if a <= 0.0 || disc < 0.0 {
        return None;
    }
    let s = disc.sqrt();
    let t1 = (-b + s) / a;
    (t1 >= 0.0).then(|| (((-b - s) / a).max(0.0), t1))
}

/// The times the ray spends within `r` of segment `a`–`b` (a capsule, convex:
/// the union of its two end discs and its band is one interval).
fn ray_interval_capsule(o: Vec2, v: Vec2, a: Vec2, b: Vec2, r: f64) -> Option<(f64, f64)> {
    let e = b - a;
    let len = e.norm();
    let band = (len > 0.0).then(|| {
        let n = Vec2::new(-e.y, e.x) / len * r;
        ray_interval_polygon(o, v, &[a - n, b - n, b + n, a + n])
    });
    [
        ray_interval_circle(o, v, a, r),
        ray_interval_circle(o, v, b, r),
        band.flatten(),
    ]
    .into_iter()
    .flatten()
    .reduce(|x, y| (x.0.min(y.0), x.1.max(y.1)))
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
        // Empty circumcircles (the Delaunay property) on random sets.
        for seed in 0..40 {
            let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(seed);
            let pts: Vec<Vec2> = (0..30)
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
            assert_eq!(t.len(), 2 * pts.len() - 2 - h, "seed {seed}");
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
        let te = shape.exit(v(0.0, 3.0), v(1.0, 0.0), grow).unwrap();
        assert!((te - 0.5).abs() < 1e-9, "{te}");
        // Along the bottom row from inside: out past the right arm, 5.5 m on.
        let te = shape.exit(v(1.0, 0.0), v(1.0, 0.0), grow).unwrap();
        assert!((te - 5.5).abs() < 1e-9, "{te}");
    }

    /// Two boundary edges of one long, thin triangle that is not kept: the ray
    /// from inside the first capsule leaves it through a gap of 0.18 m between
    /// the capsules (a march in steps of half the growth jumps it).
    #[test]
    fn exit_finds_a_narrow_gap() {
        let pts = [v(0.0, 0.0), v(6.5, 0.0), v(3.25, 1.169)];
        let shape = AlphaShape::new(&pts, 3.0);
        assert!(shape.triangles.is_empty(), "circumradius 5.1 > 3");
        assert_eq!(shape.boundary.len(), 2, "the two slanted edges: {:?}", shape.boundary);
        let grow = 1.07;
        let o = v(1.8, 0.0);
        assert!(shape.contains(o, grow));
        let te = shape.exit(o, v(1.0, 0.0), grow).unwrap();
        // Where the ray leaves the first capsule: its distance to the edge (0,0)–(3.25,1.169) is the growth.
        let (a, b) = (pts[0], pts[2]);
        let dist = |t: f64| point_segment_distance(v(1.8 + t, 0.0), a, b);
        assert!((dist(te) - grow).abs() < 1e-9 && te < 1.5, "{te}");
        assert!(!shape.contains(v(1.8 + te + 0.01, 0.0), grow), "in the gap");
    }

    /// Collinear members: no triangle, but the edges between neighbours are
    /// α-exposed, and a ray between two of them hits the capsule.
    #[test]
    fn collinear_members_form_edges() {
        let pts = [v(0.0, 0.0), v(2.5, 0.0), v(5.0, 0.0), v(7.5, 0.0)];
        let shape = AlphaShape::new(&pts, 3.0);
        assert_eq!(shape.boundary.len(), 3, "{:?}", shape.boundary);
        assert!(shape.lone.is_empty());
        assert_eq!(shape.hit(v(1.25, 5.0), v(0.0, -1.0), 0.5), Some(4.5));
        // An edge whose α-disc holds another point is not in the shape:
        // (0,0)–(6,0) is 2·radius long, its one α-disc holds (3, 2.9), and the
        // triangle's circumradius (3.002) is just over the radius.
        let pts = [v(0.0, 0.0), v(6.0, 0.0), v(3.0, 2.9)];
        let shape = AlphaShape::new(&pts, 3.0);
        assert!(shape.triangles.is_empty() && shape.boundary.len() == 2, "{shape:?}");
        assert!(!shape.contains(v(3.0, 0.5), 1.07), "{shape:?}");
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
