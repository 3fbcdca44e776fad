//! Planar geometry for the swarm controllers and metrics: convex hulls,
//! smallest enclosing discs, convex polygon clipping, and the ray tests that
//! give velocity obstacles their time to collision.

use crate::geometry::Vec2;

/// 2D cross product (z of the 3D cross).
pub fn cross(a: Vec2, b: Vec2) -> f64 {
    a.x * b.y - a.y * b.x
}

/// Convex hull, counter-clockwise, without collinear points (Andrew's monotone chain).
pub fn convex_hull(points: &[Vec2]) -> Vec<Vec2> {
    let mut p: Vec<Vec2> = points.to_vec();
    p.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    p.dedup();
    if p.len() < 3 {
        return p;
    }
    let mut hull: Vec<Vec2> = Vec::with_capacity(2 * p.len());
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &Vec2>> = if pass == 0 {
            Box::new(p.iter())
        } else {
            Box::new(p.iter().rev())
        };
        for &q in iter {
            while hull.len() >= start + 2
                && cross(hull[hull.len() - 1] - hull[hull.len() - 2], q - hull[hull.len() - 2]) <= 0.0
            {
                hull.pop();
            }
            hull.push(q);
        }
        hull.pop();
    }
    hull
}

/// Signed area of a polygon (positive when counter-clockwise).
pub fn polygon_area(poly: &[Vec2]) -> f64 {
    if poly.len() < 3 {
        return 0.0;
    }
    let mut a = 0.0;
    for i in 0..poly.len() {
        a += cross(poly[i], poly[(i + 1) % poly.len()]);
    }
    a / 2.0
}

/// Intersection of two convex counter-clockwise polygons (Sutherland–Hodgman).
pub fn clip_convex(subject: &[Vec2], clip: &[Vec2]) -> Vec<Vec2> {
    if subject.len() < 3 || clip.len() < 3 {
        return Vec::new();
    }
    let mut out = subject.to_vec();
    for i in 0..clip.len() {
        if out.is_empty() {
            break;
        }
        let (a, b) = (clip[i], clip[(i + 1) % clip.len()]);
        let inside = |p: Vec2| cross(b - a, p - a) >= 0.0;
        let input = std::mem::take(&mut out);
        for j in 0..input.len() {
            let (p, q) = (input[j], input[(j + 1) % input.len()]);
            let (pin, qin) = (inside(p), inside(q));
            if pin {
                out.push(p);
            }
            if pin != qin {
                let d = q - p;
                let denom = cross(b - a, d);
                if denom.abs() > 1e-300 {
                    let t = cross(b - a, a - p) / denom;
                    out.push(p + d * t);
                }
            }
        }
    }
    out
}

/// Area of the intersection of two convex polygons.
pub fn intersection_area(a: &[Vec2], b: &[Vec2]) -> f64 {
    polygon_area(&clip_convex(a, b)).max(0.0)
}

/// A disc.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Disc {
    /// Centre.
    pub centre: Vec2,
    /// Radius.
    pub radius: f64,
}

impl Disc {
    fn contains(&self, p: Vec2) -> bool {
        (p - self.centre).norm() <= self.radius * (1.0 + 1e-12) + 1e-12
    }
}

fn disc2(a: Vec2, b: Vec2) -> Disc {
    let c = (a + b) / 2.0;
    Disc {
        centre: c,
        radius: (a - c).norm(),
    }
}

/// The centre of the circle through three points, as an offset from `a`
/// (`None` for collinear points).
pub fn circumcentre_offset(a: Vec2, b: Vec2, c: Vec2) -> Option<Vec2> {
    let (bx, by, cx, cy) = (b.x - a.x, b.y - a.y, c.x - a.x, c.y - a.y);
    let d = 2.0 * (bx * cy - by * cx);
    if d.abs() < 1e-300 {
        return None;
    }
    let ux = (cy * (bx * bx + by * by) - by * (cx * cx + cy * cy)) / d;
    let uy = (bx * (cx * cx + cy * cy) - cx * (bx * bx + by * by)) / d;
    Some(Vec2::new(ux, uy))
}

fn disc3(a: Vec2, b: Vec2, c: Vec2) -> Disc {
    let Some(u) = circumcentre_offset(a, b, c) else {
        // Collinear: the widest pair.
        let cands = [disc2(a, b), disc2(a, c), disc2(b, c)];
        return cands
            .into_iter()
            .max_by(|x, y| x.radius.total_cmp(&y.radius))
            .expect("three");
    };
    let (ux, uy) = (u.x, u.y);
    let centre = Vec2::new(a.x + ux, a.y + uy);
    Disc {
        centre,
        radius: (centre - a).norm(),
    }
}

/// Smallest enclosing disc (Welzl's algorithm, iterative; expected linear
/// time for points in random order — callers pass small neighbour sets).
pub fn smallest_enclosing_disc(points: &[Vec2]) -> Option<Disc> {
    let p = points;
    let first = *p.first()?;
    let mut d = Disc {
        centre: first,
        radius: 0.0,
    };
    for i in 1..p.len() {
        if d.contains(p[i]) {
            continue;
        }
        d = Disc {
            centre: p[i],
            radius: 0.0,
        };
        for j in 0..i {
            if d.contains(p[j]) {
                continue;
            }
            d = disc2(p[i], p[j]);
            for k in 0..j {
                if !d.contains(p[k]) {
                    d = disc3(p[i], p[j], p[k]);
                }
            }
        }
    }
    Some(d)
}

/// Time at which the ray `o + t·v` (t ≥ 0) first meets the circle of `radius`
/// around `c`: `Some(0)` if `o` is inside, `None` if it never does.
pub fn ray_circle(o: Vec2, v: Vec2, c: Vec2, radius: f64) -> Option<f64> {
    let w = o - c;
    let cc = w.norm_squared() - radius * radius;
    if cc <= 0.0 {
        return Some(0.0);
    }
    let a = v.norm_squared();
    if a <= 0.0 {
        return None;
    }
    let b = w.dot(&v);
    if b >= 0.0 {
        return None;
    }
    let disc = b * b - a * cc;
    if disc < 0.0 {
        return None;
    }
    Some((-b - disc.sqrt()) / a)
}

/// Time at which the ray `o + t·v` leaves the circle it starts inside.
pub fn ray_circle_exit(o: Vec2, v: Vec2, c: Vec2, radius: f64) -> Option<f64> {
    let a = v.norm_squared();
    if a <= 0.0 {
        return None;
    }
    let w = o - c;
    let b = w.dot(&v);
    let cc = w.norm_squared() - radius * radius;
    let disc = b * b - a * cc;
    if disc < 0.0 {
        return Some(0.0);
    }
    Some(((-b + disc.sqrt()) / a).max(0.0))
}

/// Time at which the ray `o + t·v` crosses segment `a`–`b`.
pub fn ray_segment(o: Vec2, v: Vec2, a: Vec2, b: Vec2) -> Option<f64> {
    let e = b - a;
    let denom = cross(v, e);
    if denom.abs() < 1e-300 {
        return None;
    }
    let t = cross(a - o, e) / denom;
    let s = cross(a - o, v) / denom;
    (t >= 0.0 && (0.0..=1.0).contains(&s)).then_some(t)
}

/// Whether `p` lies inside the convex counter-clockwise polygon grown by `r`.
pub fn inside_rounded(poly: &[Vec2], r: f64, p: Vec2) -> bool {
    if poly.len() >= 3
        && poly
            .iter()
            .enumerate()
            .all(|(i, &a)| cross(poly[(i + 1) % poly.len()] - a, p - a) >= 0.0)
    {
        return true;
    }
    (0..poly.len()).any(|i| {
        let a = poly[i];
        let b = poly[(i + 1) % poly.len()];
        point_segment_distance(p, a, b) <= r
    })
}

/// Distance from `p` to segment `a`–`b`.
pub fn point_segment_distance(p: Vec2, a: Vec2, b: Vec2) -> f64 {
    let e = b - a;
    let l2 = e.norm_squared();
    if l2 <= 0.0 {
        return (p - a).norm();
    }
    let t = ((p - a).dot(&e) / l2).clamp(0.0, 1.0);
    (p - (a + e * t)).norm()
}

/// First time the ray `o + t·v` (starting outside) meets the convex polygon
/// `poly` grown by `r` (its Minkowski sum with a disc): the earliest hit among
/// the vertex circles and the outward-offset edges.
pub fn ray_rounded_polygon(o: Vec2, v: Vec2, poly: &[Vec2], r: f64) -> Option<f64> {
    let mut best: Option<f64> = None;
    let mut take = |t: Option<f64>| {
        if let Some(t) = t {
            if best.is_none_or(|b| t < b) {
                best = Some(t);
            }
        }
    };
    for (i, &a) in poly.iter().enumerate() {
        take(ray_circle(o, v, a, r));
        if poly.len() >= 2 {
            let b = poly[(i + 1) % poly.len()];
            let e = b - a;
            let n = e.norm();
            if n > 0.0 {
                // Outward normal of a counter-clockwise polygon edge.
                let out = Vec2::new(e.y, -e.x) / n * r;
                take(ray_segment(o, v, a + out, b + out));
            }
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(x: f64, y: f64) -> Vec2 {
        Vec2::new(x, y)
    }

    #[test]
    fn hull_of_square_with_inner_points() {
        let pts = [
            v(0.0, 0.0),
            v(1.0, 0.0),
            v(1.0, 1.0),
            v(0.0, 1.0),
            v(0.5, 0.5),
            v(0.5, 0.0),
        ];
        let h = convex_hull(&pts);
        assert_eq!(h.len(), 4);
        assert!((polygon_area(&h) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn clipping_gives_exact_overlap_areas() {
        let a = convex_hull(&[v(0.0, 0.0), v(2.0, 0.0), v(2.0, 2.0), v(0.0, 2.0)]);
        let b = convex_hull(&[v(1.0, 1.0), v(3.0, 1.0), v(3.0, 3.0), v(1.0, 3.0)]);
        assert!((intersection_area(&a, &b) - 1.0).abs() < 1e-12);
        let c = convex_hull(&[v(5.0, 5.0), v(6.0, 5.0), v(6.0, 6.0)]);
        assert_eq!(intersection_area(&a, &c), 0.0);
        // A triangle against a square: half the square.
        let t = convex_hull(&[v(0.0, 0.0), v(2.0, 0.0), v(0.0, 2.0)]);
        assert!((intersection_area(&a, &t) - 2.0).abs() < 1e-12);
    }

    #[test]
    fn enclosing_disc() {
        let d = smallest_enclosing_disc(&[v(0.0, 0.0), v(2.0, 0.0), v(1.0, 0.2), v(1.0, -0.3)]).unwrap();
        assert!((d.centre - v(1.0, 0.0)).norm() < 1e-9 && (d.radius - 1.0).abs() < 1e-9);
        let d = smallest_enclosing_disc(&[v(0.0, 0.0), v(2.0, 0.0), v(1.0, 2.0)]).unwrap();
        for p in [v(0.0, 0.0), v(2.0, 0.0), v(1.0, 2.0)] {
            assert!((p - d.centre).norm() <= d.radius + 1e-9);
        }
    }

    #[test]
    fn ray_tests() {
        assert_eq!(ray_circle(v(0.0, 0.0), v(1.0, 0.0), v(5.0, 0.0), 1.0), Some(4.0));
        assert_eq!(ray_circle(v(0.0, 0.0), v(-1.0, 0.0), v(5.0, 0.0), 1.0), None);
        assert_eq!(ray_circle(v(4.5, 0.0), v(1.0, 0.0), v(5.0, 0.0), 1.0), Some(0.0));
        assert_eq!(ray_circle_exit(v(5.0, 0.0), v(1.0, 0.0), v(5.0, 0.0), 1.0), Some(1.0));
        assert_eq!(
            ray_segment(v(0.0, 0.0), v(1.0, 0.0), v(3.0, -1.0), v(3.0, 1.0)),
            Some(3.0)
        );
        let sq = convex_hull(&[v(2.0, -1.0), v(4.0, -1.0), v(4.0, 1.0), v(2.0, 1.0)]);
        let t = ray_rounded_polygon(v(0.0, 0.0), v(1.0, 0.0), &sq, 0.5).unwrap();
        assert!((t - 1.5).abs() < 1e-12);
        // Grazing the rounded corner.
        let t = ray_rounded_polygon(v(0.0, 1.3), v(1.0, 0.0), &sq, 0.5).unwrap();
        assert!((t - (2.0 - (0.25f64 - 0.09).sqrt())).abs() < 1e-9);
        assert!(inside_rounded(&sq, 0.5, v(1.7, 0.0)) && !inside_rounded(&sq, 0.5, v(1.4, 0.0)));
    }
}
