//! 3D stand-in for M(q, τ): whether the convex hulls of two point sets
//! intersect, decided exactly (up to floating point) by GJK on the Minkowski
//! difference. The 3D clustering experiment reports the number of ordered
//! type pairs whose hulls intersect, which is 0 exactly when the 3D analogue
//! of eq. 3.15 (intersection volumes) would be 0 for full-dimensional hulls.

type V3 = [f64; 3];

fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn cross(a: V3, b: V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
fn neg(a: V3) -> V3 {
    [-a[0], -a[1], -a[2]]
}
fn triple(a: V3, b: V3, c: V3) -> V3 {
    // (a × b) × c
    cross(cross(a, b), c)
}

fn support(a: &[V3], b: &[V3], d: V3) -> V3 {
    let pa = a
        .iter()
        .copied()
        .max_by(|x, y| dot(*x, d).total_cmp(&dot(*y, d)))
        .expect("non-empty");
    let pb = b
        .iter()
        .copied()
        .min_by(|x, y| dot(*x, d).total_cmp(&dot(*y, d)))
        .expect("non-empty");
    sub(pa, pb)
}

/// Whether the convex hulls of `a` and `b` share a point.
pub fn hulls_intersect(a: &[V3], b: &[V3]) -> bool {
    if a.is_empty() || b.is_empty() {
        return false;
    }
    let mut d = sub(a[0], b[0]);
    if dot(d, d) == 0.0 {
        return true;
    }
    let mut simplex: Vec<V3> = vec![support(a, b, d)];
    d = neg(simplex[0]);
    for _ in 0..128 {
        if dot(d, d) < 1e-24 {
            return true;
        }
        let p = support(a, b, d);
        if dot(p, d) < 0.0 {
            return false;
        }
        simplex.push(p);
        if do_simplex(&mut simplex, &mut d) {
            return true;
        }
    }
    // No progress: the origin lies on the boundary (touching).
    true
}

/// Reduce the simplex to the feature nearest the origin and set the next
/// search direction; true if the origin is enclosed.
fn do_simplex(s: &mut Vec<V3>, d: &mut V3) -> bool {
    match s.len() {
        2 => {
            let (b, a) = (s[0], s[1]);
            let ab = sub(b, a);
            let ao = neg(a);
            if dot(ab, ao) > 0.0 {
                *d = triple(ab, ao, ab);
                if dot(*d, *d) < 1e-24 {
                    return true; // origin on the segment
                }
            } else {
                *s = vec![a];
                *d = ao;
            }
            false
        }
        3 => {
            let (c, b, a) = (s[0], s[1], s[2]);
            let (ab, ac, ao) = (sub(b, a), sub(c, a), neg(a));
            let abc = cross(ab, ac);
            if dot(cross(abc, ac), ao) > 0.0 {
                if dot(ac, ao) > 0.0 {
                    *s = vec![c, a];
                    *d = triple(ac, ao, ac);
                } else {
                    *s = vec![b, a];
                    return do_simplex(s, d);
                }
            } else if dot(cross(ab, abc), ao) > 0.0 {
                *s = vec![b, a];
                return do_simplex(s, d);
            } else {
                let side = dot(abc, ao);
                if side.abs() < 1e-18 {
                    return true; // origin in the triangle
                }
                if side > 0.0 {
                    *d = abc;
                } else {
                    *s = vec![b, c, a];
                    *d = neg(abc);
                }
            }
            false
        }
        4 => {
            let (d0, c, b, a) = (s[0], s[1], s[2], s[3]);
            let (ab, ac, ad, ao) = (sub(b, a), sub(c, a), sub(d0, a), neg(a));
            let (abc, acd, adb) = (cross(ab, ac), cross(ac, ad), cross(ad, ab));
            if dot(abc, ao) > 0.0 {
                *s = vec![c, b, a];
                return do_simplex(s, d);
            }
            if dot(acd, ao) > 0.0 {
                *s = vec![d0, c, a];
                return do_simplex(s, d);
            }
            if dot(adb, ao) > 0.0 {
                *s = vec![b, d0, a];
                return do_simplex(s, d);
            }
            true
        }
        _ => false,
    }
}

/// Number of ordered type pairs (k ≠ l) whose convex hulls intersect.
pub fn intersecting_pairs(q: &[V3], types: &[usize], k: usize) -> usize {
    let sets: Vec<Vec<V3>> = (0..k)
        .map(|t| {
            q.iter()
                .zip(types)
                .filter(|(_, &ty)| ty == t)
                .map(|(p, _)| *p)
                .collect()
        })
        .collect();
    let mut n = 0;
    for a in 0..k {
        for b in a + 1..k {
            if hulls_intersect(&sets[a], &sets[b]) {
                n += 2;
            }
        }
    }
    n
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cube(o: V3, s: f64) -> Vec<V3> {
        let mut v = Vec::new();
        for i in 0..8 {
            v.push([
                o[0] + s * (i & 1) as f64,
                o[1] + s * ((i >> 1) & 1) as f64,
                o[2] + s * ((i >> 2) & 1) as f64,
            ]);
        }
        v
    }

    #[test]
    fn separated_and_overlapping_cubes() {
        let a = cube([0.0, 0.0, 0.0], 1.0);
        assert!(hulls_intersect(&a, &cube([0.5, 0.5, 0.5], 1.0)));
        assert!(!hulls_intersect(&a, &cube([1.5, 0.0, 0.0], 1.0)));
        assert!(!hulls_intersect(&a, &cube([1.2, 1.2, 1.2], 1.0)));
        assert!(hulls_intersect(&a, &cube([0.2, 0.2, 0.2], 0.3)), "nested");
        // Interleaved tetrahedra whose vertices are all outside the other hull.
        let t1 = vec![[0.0, 0.0, -1.0], [0.0, 0.0, 1.0], [-1.0, -1.0, 0.0], [-1.0, 1.0, 0.0]];
        let t2 = vec![[-0.5, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 2.0, 0.5], [0.0, -2.0, 0.5]];
        assert!(hulls_intersect(&t1, &t2));
        let types = [0; 8].iter().chain([1; 8].iter()).copied().collect::<Vec<_>>();
        let pts: Vec<V3> = a.iter().chain(cube([3.0, 0.0, 0.0], 1.0).iter()).copied().collect();
        assert_eq!(intersecting_pairs(&pts, &types, 2), 0);
    }
}
