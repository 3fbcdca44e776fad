//! Group obstacles of the VGVO (eq. 4.11): another team's sensed members as
//! one shape (smallest enclosing disc, convex hull or α-shape) grown by the
//! radii, moving at the members' mean velocity, with its ray tests.

use super::alpha::AlphaShape;
use super::geom::{self, ray_circle, ray_circle_exit, ray_rounded_polygon};
use crate::geometry::Vec2;

/// A group obstacle built from one other team's neighbours.
pub(super) enum Group {
    Disc {
        centre: Vec2,
        radius: f64,
        velocity: Vec2,
    },
    Hull {
        hull: Vec<Vec2>,
        grow: f64,
        velocity: Vec2,
    },
    Alpha {
        shape: AlphaShape,
        grow: f64,
        velocity: Vec2,
    },
}

impl Group {
    pub(super) fn velocity(&self) -> Vec2 {
        match self {
            Group::Disc { velocity, .. } | Group::Hull { velocity, .. } | Group::Alpha { velocity, .. } => *velocity,
        }
    }

    pub(super) fn centre(&self) -> Vec2 {
        match self {
            Group::Disc { centre, .. } => *centre,
            Group::Hull { hull, .. } => hull.iter().sum::<Vec2>() / hull.len().max(1) as f64,
            Group::Alpha { shape, .. } => shape.centre(),
        }
    }

    pub(super) fn contains(&self, p: Vec2) -> bool {
        match self {
            Group::Disc { centre, radius, .. } => (p - centre).norm() < *radius,
            Group::Hull { hull, grow, .. } => geom::inside_rounded(hull, *grow, p),
            Group::Alpha { shape, grow, .. } => shape.contains(p, *grow),
        }
    }

    /// Time until the ray from `p` along `rel` hits (outside) the shape.
    pub(super) fn hit(&self, p: Vec2, rel: Vec2) -> Option<f64> {
        match self {
            Group::Disc { centre, radius, .. } => ray_circle(p, rel, *centre, *radius),
            Group::Hull { hull, grow, .. } => ray_rounded_polygon(p, rel, hull, *grow),
            Group::Alpha { shape, grow, .. } => shape.hit(p, rel, *grow),
        }
    }

    /// Time until the ray from `p` (inside) along `rel` leaves the shape
    /// (`None`: it never does, `rel` being zero).
    pub(super) fn exit(&self, p: Vec2, rel: Vec2) -> Option<f64> {
        match self {
            Group::Alpha { shape, grow, .. } => shape.exit(p, rel, *grow),
            Group::Disc { centre, radius, .. } => ray_circle_exit(p, rel, *centre, *radius),
            Group::Hull { hull, grow, .. } => {
                if rel.norm_squared() <= 0.0 {
                    return None;
                }
                // March out along the ray: the grown hull is convex, so the
                // first point outside bounds the exit time; refine by bisection.
                let scale = hull.iter().map(|h| (h - p).norm()).fold(0.0, f64::max) + grow;
                let mut hi = scale / rel.norm() * 2.0 + 1e-9;
                while self.contains(p + rel * hi) {
                    hi *= 2.0;
                }
                let mut lo = 0.0;
                for _ in 0..30 {
                    let mid = 0.5 * (lo + hi);
                    if self.contains(p + rel * mid) {
                        lo = mid;
                    } else {
                        hi = mid;
                    }
                }
                Some(hi)
            }
        }
    }
}
