//! Where to look: detection windows around the predicted markers, with
//! full-frame sweeps on the first frame, periodically, and while an expected
//! robot is missing.
//!
//! Prediction is in pixels: each tag's last corners shifted by its pixel
//! velocity times the frames elapsed. The window is the bounding box of the
//! predicted black square plus a margin for the white border, the
//! prediction's error (growing with speed, rotation and frames unseen).
//!
//! A robot going missing triggers sweeps with a back-off: 1, 2, 4, 8 …
//! frames after it was last seen, until the periodic cadence takes over, so
//! a robot that left the view does not make every frame a sweep. Its window
//! stays open where it was last seen, grown, so a robot freed from under a
//! hand is found in the first frame it shows again. At real time these
//! windows of lost robots are planned apart from the tracked ones
//! ([`Background::lost`]) and searched off the frame's critical path; the
//! robot is then found for a later frame than the one it shows again in
//! (the next one at the earliest).

use std::collections::HashMap;
use std::ops::Range;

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
    corners: [[f64; 2]; 4],
    velocity: [f64; 2],
    frame: u64,
}

impl PixelTrack {
    fn centre(&self) -> [f64; 2] {
        let c = &self.corners;
        [
            c.iter().map(|p| p[0]).sum::<f64>() / 4.0,
            c.iter().map(|p| p[1]).sum::<f64>() / 4.0,
        ]
    }

    /// The black square's diagonal, pixels.
    fn diagonal(&self) -> f64 {
        let c = &self.corners;
        (c[0][0] - c[2][0])
            .hypot(c[0][1] - c[2][1])
            .max((c[1][0] - c[3][0]).hypot(c[1][1] - c[3][1]))
    }
}

/// Plans detection windows frame by frame.
#[derive(Debug, Clone)]
pub struct RoiPlanner {
    sweep_every: u64,
    frame: u64,
    last_full: Option<u64>,
    /// While a robot is missing: the frame of the next back-off sweep and
    /// the current step.
    missing_since: Option<(u64, u64)>,
    tracks: HashMap<u32, PixelTrack>,
}

impl RoiPlanner {
    /// Full sweeps every `sweep_every` frames, and with a back-off while a
    /// robot is missing.
    pub fn new(sweep_every: u64) -> Self {
        Self {
            sweep_every: sweep_every.max(1),
            frame: 0,
            last_full: None,
            missing_since: None,
            tracks: HashMap::new(),
        }
    }

    /// Whether this frame sweeps: first frame, periodic, or a back-off step
    /// of an absence. When `can` is false (the sweep thread is busy), none
    /// is, and a sweep due now stays due for the next frame.
    fn sweeps(&mut self, missing: bool, can: bool) -> bool {
        let frame = self.frame;
        if !missing {
            self.missing_since = None;
        } else if self.missing_since.is_none() {
            self.missing_since = Some((frame + 1, 1));
        }
        let Some(last) = self.last_full else { return true };
        if !can {
            return false;
        }
        if frame - last >= self.sweep_every {
            return true;
        }
        match self.missing_since {
            Some((next, step)) if frame >= next && step < self.sweep_every => {
                self.missing_since = Some((frame + 2 * step, 2 * step));
                true
            }
            _ => false,
        }
    }

    /// The plan for the next frame of a `width × height` image; `missing`
    /// says that an expected robot was not seen in the previous frame.
    pub fn plan(&mut self, width: i32, height: i32, missing: bool) -> Plan {
        let full = self.sweeps(missing, true);
        let windows = if full {
            Vec::new()
        } else {
            self.all_windows(width, height)
        };
        if full || windows.is_empty() {
            self.last_full = Some(self.frame);
            return Plan::Full;
        }
        Plan::Windows(windows)
    }

    /// Like [`RoiPlanner::plan`] for a sweep that runs in the background:
    /// the windows around the predicted tags (merged), and whether this frame
    /// is due for a sweep. With `lost_apart` the windows of tags not seen in
    /// the last frame are apart, in [`Background::lost`]. When `can_sweep`
    /// is false (the sweep thread is busy), no sweep is due, and one due now
    /// is due at the next frame. With no windows at all the caller sweeps in
    /// line.
    pub fn plan_background(
        &mut self,
        width: i32,
        height: i32,
        missing: bool,
        lost_apart: bool,
        can_sweep: bool,
    ) -> Background {
        let sweep_due = self.sweeps(missing, can_sweep);
        if sweep_due {
            self.last_full = Some(self.frame);
        }
        let (tracked, lost) = if lost_apart {
            (self.windows(width, height, true), self.windows(width, height, false))
        } else {
            (
                self.windows(width, height, true)
                    .into_iter()
                    .chain(self.windows(width, height, false))
                    .collect(),
                Vec::new(),
            )
        };
        Background {
            tracked: merge(tracked),
            lost: merge(lost),
            sweep_due,
        }
    }

    /// Windows around every tracked tag's predicted corners, merged.
    fn all_windows(&self, width: i32, height: i32) -> Vec<Rect> {
        let mut windows = self.windows(width, height, true);
        windows.extend(self.windows(width, height, false));
        merge(windows)
    }

    /// Windows (not merged) around the predicted corners of the tags seen in
    /// the last frame (`seen`), or of the others.
    fn windows(&self, width: i32, height: i32, seen: bool) -> Vec<Rect> {
        let frame = self.frame;
        let mut windows: Vec<Rect> = Vec::new();
        for t in self.tracks.values().filter(|t| (t.frame + 1 == frame) == seen) {
            // Tags unseen for a while keep a window where they were last
            // seen (a hand lifted off a robot frees it there), grown to
            // at most twice the tag's size.
            let k = (frame - t.frame) as f64;
            // Extrapolate a few frames at most.
            let (dx, dy) = (t.velocity[0] * k.min(3.0), t.velocity[1] * k.min(3.0));
            let speed = t.velocity[0].hypot(t.velocity[1]);
            // A ring of white border (AprilTag needs a few pixels of it
            // around the black square), prediction error (speed, and a
            // rotation of up to ~0.2 rad per frame), growth while unseen.
            let d = t.diagonal();
            let margin = (0.05 * d + 2.0 + 0.1 * d * k.max(1.0) + 0.5 * speed * k.max(1.0) + 2.0 * (k - 1.0).max(0.0))
                .min(d + 4.0);
            let xs = t.corners.iter().map(|p| p[0] + dx);
            let ys = t.corners.iter().map(|p| p[1] + dy);
            let (x0, x1) = xs.fold((f64::MAX, f64::MIN), |(a, b), v| (a.min(v), b.max(v)));
            let (y0, y1) = ys.fold((f64::MAX, f64::MIN), |(a, b), v| (a.min(v), b.max(v)));
            let x0 = ((x0 - margin).floor() as i32).clamp(0, width);
            let y0 = ((y0 - margin).floor() as i32).clamp(0, height);
            let x1 = ((x1 + margin).ceil() as i32).clamp(0, width);
            let y1 = ((y1 + margin).ceil() as i32).clamp(0, height);
            if x1 - x0 >= 8 && y1 - y0 >= 8 {
                windows.push(Rect::new(x0, y0, x1 - x0, y1 - y0));
            }
        }
        windows
    }

    /// Whether tag `id` was seen in the previous frame: its window is
    /// planned around where it is now, so a sweep that found it adds nothing.
    pub fn tracking(&self, id: u32) -> bool {
        self.tracks.get(&id).is_some_and(|t| t.frame + 1 == self.frame)
    }

    /// Record this frame's detections (of the tags to track) and advance to
    /// the next frame.
    pub fn observe(&mut self, detections: &[Detection]) {
        let frame = self.frame;
        for d in detections {
            let next = PixelTrack {
                corners: d.corners,
                velocity: [0.0, 0.0],
                frame,
            };
            let velocity = match self.tracks.get(&d.id) {
                Some(prev) if frame > prev.frame => {
                    let n = (frame - prev.frame) as f64;
                    let (a, b) = (prev.centre(), next.centre());
                    [(b[0] - a[0]) / n, (b[1] - a[1]) / n]
                }
                _ => [0.0, 0.0],
            };
            self.tracks.insert(d.id, PixelTrack { velocity, ..next });
        }
        self.frame += 1;
    }
}

/// What to detect in a frame whose sweeps run in the background
/// ([`RoiPlanner::plan_background`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Background {
    /// Windows around the tags seen in the last frame (and, unless apart,
    /// the lost ones), merged.
    pub tracked: Vec<Rect>,
    /// Apart: windows around the tags not seen in the last frame, merged.
    pub lost: Vec<Rect>,
    /// A full-frame sweep is due.
    pub sweep_due: bool,
}

/// The rows `windows` cover: ascending, disjoint, half-open spans.
pub fn row_spans(windows: &[Rect]) -> Vec<Range<i32>> {
    let mut spans: Vec<Range<i32>> = windows.iter().map(|r| r.y..r.y + r.height).collect();
    spans.sort_by_key(|s| s.start);
    let mut merged: Vec<Range<i32>> = Vec::with_capacity(spans.len());
    for s in spans {
        match merged.last_mut() {
            Some(last) if s.start <= last.end => last.end = last.end.max(s.end),
            _ => merged.push(s),
        }
    }
    merged
}

/// Windows around detections (for example a coarse full-frame sweep's),
/// merged; `frames_old` frames after the detected one (0 for this frame's),
/// each window grown by a tenth of the tag's size per frame, as
/// [`RoiPlanner`] grows the window of a tag it has not seen.
pub fn windows_around(detections: &[Detection], width: i32, height: i32, frames_old: u32) -> Vec<Rect> {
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
            // The white border (1/8 of the side) plus the coarse corners' error.
            let side = (x1 - x0).max(y1 - y0);
            let pad = 0.25 * side + 4.0 + 0.1 * side * f64::from(frames_old);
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
        let mut p = RoiPlanner::new(10);
        assert_eq!(p.plan(640, 480, false), Plan::Full);
        p.observe(&[det(1, 100.0, 100.0), det(2, 400.0, 300.0)]);
        let Plan::Windows(w) = p.plan(640, 480, false) else {
            panic!("expected windows")
        };
        assert_eq!(w.len(), 2);
        assert!(w.iter().any(|r| r.contains(opencv::core::Point::new(100, 100))));
        // Tight: the 20 px tag plus a margin, not a multiple of it.
        assert!(w.iter().all(|r| r.width <= 40 && r.height <= 40), "{w:?}");
        p.observe(&[det(1, 104.0, 100.0), det(2, 400.0, 300.0)]);
        let _ = p.plan(640, 480, false);
        p.observe(&[det(1, 108.0, 100.0)]);
        // Robot 2 missing: sweeps back off (1, 3, 7 frames after the loss);
        // in between its window stays open, grown.
        let plans: Vec<bool> = (0..8)
            .map(|_| {
                let plan = p.plan(640, 480, true);
                if let Plan::Windows(w) = &plan {
                    assert!(
                        w.iter().any(|r| r.contains(opencv::core::Point::new(400, 300))),
                        "{w:?}"
                    );
                }
                p.observe(&[det(1, 108.0, 100.0)]);
                plan == Plan::Full
            })
            .collect();
        assert_eq!(plans, [false, true, false, true, false, false, false, true]);
        // Found again: windows until the periodic sweep, ten frames after the last.
        for _ in 1..10 {
            assert!(matches!(p.plan(640, 480, false), Plan::Windows(_)));
            p.observe(&[det(1, 108.0, 100.0), det(2, 400.0, 300.0)]);
        }
        assert_eq!(p.plan(640, 480, false), Plan::Full, "periodic sweep");
    }

    #[test]
    fn a_tag_is_tracking_while_seen_in_the_previous_frame() {
        let mut p = RoiPlanner::new(10);
        let _ = p.plan(640, 480, false);
        assert!(!p.tracking(1));
        p.observe(&[det(1, 100.0, 100.0), det(2, 400.0, 300.0)]);
        assert!(p.tracking(1) && p.tracking(2) && !p.tracking(3));
        let _ = p.plan(640, 480, false);
        p.observe(&[det(1, 104.0, 100.0)]);
        assert!(p.tracking(1) && !p.tracking(2), "2 was not seen in the last frame");
    }

    #[test]
    fn an_older_sweep_gets_wider_windows() {
        let d = [det(1, 100.0, 100.0)];
        let fresh = windows_around(&d, 640, 480, 0);
        let old = windows_around(&d, 640, 480, 3);
        // A 20 px tag: pad 9 px fresh, 6 px more three frames later.
        assert_eq!(fresh, [Rect::new(81, 81, 38, 38)]);
        assert_eq!(old, [Rect::new(75, 75, 50, 50)]);
    }

    #[test]
    fn lost_tags_windows_can_be_planned_apart() {
        let mut p = RoiPlanner::new(100);
        let _ = p.plan_background(640, 480, false, true, true);
        p.observe(&[det(1, 100.0, 100.0), det(2, 400.0, 300.0)]);
        let b = p.plan_background(640, 480, false, true, true);
        assert_eq!((b.tracked.len(), b.lost.len(), b.sweep_due), (2, 0, false));
        p.observe(&[det(1, 104.0, 100.0)]);
        let apart = p.clone().plan_background(640, 480, true, true, true);
        let together = p.plan_background(640, 480, true, false, true);
        assert_eq!(apart.tracked.len(), 1);
        assert!(apart.tracked[0].contains(opencv::core::Point::new(106, 100)));
        assert_eq!(apart.lost.len(), 1);
        assert!(apart.lost[0].contains(opencv::core::Point::new(400, 300)));
        assert_eq!(together.tracked, merge([apart.tracked, apart.lost].concat()));
        assert!(together.lost.is_empty());
    }

    #[test]
    fn a_sweep_due_while_the_sweep_thread_is_busy_stays_due() {
        let mut p = RoiPlanner::new(3);
        assert!(p.plan_background(640, 480, false, false, true).sweep_due, "first frame");
        p.observe(&[det(1, 100.0, 100.0)]);
        let due: Vec<bool> = [true, true, false, false, true]
            .into_iter()
            .map(|can| {
                let b = p.plan_background(640, 480, false, false, can);
                p.observe(&[det(1, 100.0, 100.0)]);
                b.sweep_due
            })
            .collect();
        // Due at the third frame after the last; held back twice; then taken.
        assert_eq!(due, [false, false, false, false, true]);
        let b = p.plan_background(640, 480, false, false, true);
        assert!(!b.sweep_due, "counted from the sweep taken");
        p.observe(&[det(1, 100.0, 100.0)]);
        // A missing robot's first back-off sweep (the frame after the loss),
        // held back once, then taken; the next step is counted from there.
        let mut p = RoiPlanner::new(100);
        let _ = p.plan_background(640, 480, false, false, true);
        p.observe(&[det(1, 100.0, 100.0)]);
        let due: Vec<bool> = [true, false, true, true, true, true]
            .into_iter()
            .map(|can| {
                let b = p.plan_background(640, 480, true, false, can);
                p.observe(&[]);
                b.sweep_due
            })
            .collect();
        assert_eq!(due, [false, false, true, false, true, false]);
    }

    #[test]
    fn row_spans_are_the_rows_windows_cover_merged() {
        let w = [
            Rect::new(0, 50, 10, 10),
            Rect::new(100, 0, 10, 20),
            Rect::new(30, 55, 10, 20),
            Rect::new(0, 20, 5, 5),
        ];
        assert_eq!(row_spans(&w), [0..25, 50..75]);
        assert!(row_spans(&[]).is_empty());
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
