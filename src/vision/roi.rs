//! Where to look: detection windows around the predicted markers, with
//! full-frame sweeps on the first frame, periodically, and more often while
//! an expected robot is missing.
//!
//! Prediction is in pixels: each tag's last centre plus its pixel velocity
//! times the frames elapsed; the window is the tag's size (white border
//! included) plus a margin that grows with speed and time unseen.

use std::collections::HashMap;

use opencv::core::Rect;

use super::detect::Detection;

/// What to detect in this frame.
#[derive(Debug, Clone, PartialEq)]
pub enum Plan {
    /// The whole frame.
    Full,
    /// Only these windows.
    Windows(Vec<Rect>),
}

#[derive(Debug, Clone, Copy)]
struct PixelTrack {
    centre: [f64; 2],
    velocity: [f64; 2],
    size: f64,
    frame: u64,
}

/// Plans detection windows frame by frame.
#[derive(Debug, Clone)]
pub struct RoiPlanner {
    sweep_every: u64,
    missing_every: u64,
    stale_frames: u64,
    frame: u64,
    last_full: Option<u64>,
    tracks: HashMap<u32, PixelTrack>,
}

impl RoiPlanner {
    /// Full sweeps every `sweep_every` frames, every `missing_every` frames
    /// while a robot is missing; tags unseen for `stale_frames` get no window.
    pub fn new(sweep_every: u64, missing_every: u64, stale_frames: u64) -> Self {
        Self {
            sweep_every: sweep_every.max(1),
            missing_every: missing_every.max(1),
            stale_frames,
            frame: 0,
            last_full: None,
            tracks: HashMap::new(),
        }
    }

    /// The plan for the next frame of a `width × height` image.
    pub fn plan(&mut self, width: i32, height: i32, missing: bool) -> Plan {
        let frame = self.frame;
        let since_full = self.last_full.map(|f| frame - f);
        let full = match since_full {
            None => true,
            Some(n) => n >= self.sweep_every || (missing && n >= self.missing_every),
        };
        let mut windows: Vec<Rect> = Vec::new();
        if !full {
            for t in self.tracks.values() {
                let age = frame - t.frame;
                if age > self.stale_frames {
                    continue;
                }
                let k = age as f64;
                let c = [t.centre[0] + t.velocity[0] * k, t.centre[1] + t.velocity[1] * k];
                let speed = t.velocity[0].hypot(t.velocity[1]);
                let half = 0.75 * t.size + 6.0 + 2.0 * speed * k.max(1.0);
                let x0 = ((c[0] - half).floor() as i32).clamp(0, width);
                let y0 = ((c[1] - half).floor() as i32).clamp(0, height);
                let x1 = ((c[0] + half).ceil() as i32).clamp(0, width);
                let y1 = ((c[1] + half).ceil() as i32).clamp(0, height);
                if x1 - x0 >= 8 && y1 - y0 >= 8 {
                    windows.push(Rect::new(x0, y0, x1 - x0, y1 - y0));
                }
            }
        }
        if full || windows.is_empty() {
            self.last_full = Some(frame);
            return Plan::Full;
        }
        Plan::Windows(merge(windows))
    }

    /// Record this frame's detections and advance to the next frame.
    pub fn observe(&mut self, detections: &[Detection]) {
        let frame = self.frame;
        for d in detections {
            let c = [
                d.corners.iter().map(|p| p[0]).sum::<f64>() / 4.0,
                d.corners.iter().map(|p| p[1]).sum::<f64>() / 4.0,
            ];
            let size = d
                .corners
                .iter()
                .flat_map(|a| d.corners.iter().map(move |b| (a[0] - b[0]).hypot(a[1] - b[1])))
                .fold(0.0, f64::max);
            let velocity = match self.tracks.get(&d.id) {
                Some(prev) if frame > prev.frame => {
                    let n = (frame - prev.frame) as f64;
                    [(c[0] - prev.centre[0]) / n, (c[1] - prev.centre[1]) / n]
                }
                _ => [0.0, 0.0],
            };
            self.tracks.insert(
                d.id,
                PixelTrack {
                    centre: c,
                    velocity,
                    size,
                    frame,
                },
            );
        }
        self.frame += 1;
    }
}

/// Windows around detections (for example a coarse full-frame sweep's), merged.
pub fn windows_around(detections: &[Detection], width: i32, height: i32) -> Vec<Rect> {
    let rects = detections
        .iter()
        .filter_map(|d| {
            let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
            for p in &d.corners {
                x0 = x0.min(p[0]);
                y0 = y0.min(p[1]);
                x1 = x1.max(p[0]);
                y1 = y1.max(p[1]);
            }
            let pad = 0.5 * (x1 - x0).max(y1 - y0) + 6.0;
            let (ax, ay) = (
                ((x0 - pad).floor() as i32).clamp(0, width),
                ((y0 - pad).floor() as i32).clamp(0, height),
            );
            let (bx, by) = (
                ((x1 + pad).ceil() as i32).clamp(0, width),
                ((y1 + pad).ceil() as i32).clamp(0, height),
            );
            (bx - ax >= 8 && by - ay >= 8).then(|| Rect::new(ax, ay, bx - ax, by - ay))
        })
        .collect();
    merge(rects)
}

/// Merge overlapping rectangles into their bounding boxes until none overlap.
pub fn merge(mut rects: Vec<Rect>) -> Vec<Rect> {
    loop {
        let mut merged = false;
        'outer: for i in 0..rects.len() {
            for j in i + 1..rects.len() {
                let (a, b) = (rects[i], rects[j]);
                let overlap =
                    a.x < b.x + b.width && b.x < a.x + a.width && a.y < b.y + b.height && b.y < a.y + a.height;
                if overlap {
                    let x0 = a.x.min(b.x);
                    let y0 = a.y.min(b.y);
                    let x1 = (a.x + a.width).max(b.x + b.width);
                    let y1 = (a.y + a.height).max(b.y + b.height);
                    rects[i] = Rect::new(x0, y0, x1 - x0, y1 - y0);
                    rects.swap_remove(j);
                    merged = true;
                    break 'outer;
                }
            }
        }
        if !merged {
            rects.sort_by_key(|r| (r.y, r.x));
            return rects;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn det(id: u32, cx: f64, cy: f64) -> Detection {
        Detection {
            family: "tag36h11".into(),
            id,
            hamming: 0,
            decision_margin: 100.0,
            center: [cx, cy],
            corners: [
                [cx - 10.0, cy + 10.0],
                [cx + 10.0, cy + 10.0],
                [cx + 10.0, cy - 10.0],
                [cx - 10.0, cy - 10.0],
            ],
        }
    }

    #[test]
    fn sweeps_first_then_tracks_in_windows_then_sweeps_again() {
        let mut p = RoiPlanner::new(4, 2, 5);
        assert_eq!(p.plan(640, 480, false), Plan::Full);
        p.observe(&[det(1, 100.0, 100.0), det(2, 400.0, 300.0)]);
        let Plan::Windows(w) = p.plan(640, 480, false) else {
            panic!("expected windows")
        };
        assert_eq!(w.len(), 2);
        assert!(w.iter().any(|r| r.contains(opencv::core::Point::new(100, 100))));
        p.observe(&[det(1, 104.0, 100.0), det(2, 400.0, 300.0)]);
        // Robot missing: a sweep two frames after the last one.
        assert_eq!(p.plan(640, 480, true), Plan::Full);
        for _ in 0..3 {
            p.observe(&[det(1, 108.0, 100.0)]);
            let _ = p.plan(640, 480, false);
        }
        p.observe(&[]);
        assert_eq!(p.plan(640, 480, false), Plan::Full, "periodic sweep");
    }

    #[test]
    fn overlapping_windows_merge() {
        let m = merge(vec![
            Rect::new(0, 0, 10, 10),
            Rect::new(5, 5, 10, 10),
            Rect::new(50, 50, 5, 5),
        ]);
        assert_eq!(m, vec![Rect::new(0, 0, 15, 15), Rect::new(50, 50, 5, 5)]);
    }
}
