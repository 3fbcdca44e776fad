//! Warming the detectors up before a session's clock starts.
//!
//! An AprilTag detector's first calls on a large frame are slower than the
//! later ones, although they do the same work: the allocator grows its heap
//! and the caches are cold. At real time that cost falls on the first frame,
//! which is also the slowest (nothing is tracked yet, so it is swept whole):
//! the 4K crowd's first in-line sweep took 30–41 ms in sessions, and swept
//! again, the same frame took 28–31 ms, then 21–24 ms (a probe timing each
//! call, on this project's 2-core machine; docs/results.md). Two calls on a
//! frame of the camera's size with tags drawn on it, before time zero,
//! bring the first real sweep to 23–24 ms; on a blank frame (no quads to
//! fit or decode) two calls left it at 27–36 ms, and it took three.
//! [`super::Vision::warm_up`] does this; [`frame`] draws the frame.

use opencv::core::Mat;
use opencv::prelude::*;

use super::detect::{paint_bitmap, tag_bitmap, DetectError};
use super::{Vision, VisionError};

/// Calls of the whole-frame detector on the warm-up frame.
const WARM_UP_SWEEPS: usize = 2;

/// Pixels per cell of a drawn tag: a tag36h11 (10 cells) is 50 px wide,
/// about the size of a crowd's tags in a 4K view.
const CELL_PX: usize = 5;

/// Distance between the drawn tags' top-left corners, in pixels.
const STEP_PX: usize = 200;

/// Background grey, and the grey of a tag's white and black cells (as a
/// printed tag under lab light, not pure white and black).
const GREY: u8 = 128;
const WHITE: u8 = 230;
const BLACK: u8 = 20;

/// A grey `width × height` frame with tags of `family` drawn on a grid, one
/// every [`STEP_PX`], ids counting up from 0 (wrapping at the family's size).
/// A family the library cannot draw gives a blank frame, which still warms
/// the allocator.
pub fn frame(family: &str, width: usize, height: usize) -> Result<Mat, DetectError> {
    let mut frame = Mat::new_rows_cols_with_default(
        height as i32,
        width as i32,
        opencv::core::CV_8UC1,
        opencv::core::Scalar::all(f64::from(GREY)),
    )?;
    let Some(ids) = super::detect::family_size(family) else {
        return Ok(frame);
    };
    let pixels = frame.data_bytes_mut()?;
    let mut id = 0;
    for y0 in (STEP_PX / 4..height).step_by(STEP_PX) {
        for x0 in (STEP_PX / 4..width).step_by(STEP_PX) {
            let Ok(bits) = tag_bitmap(family, id % ids) else {
                return Ok(frame);
            };
            let side = bits.len() * CELL_PX;
            if x0 + side > width || y0 + side > height {
                continue;
            }
            id += 1;
            paint_bitmap(pixels, width, &bits, (x0, y0), CELL_PX, (BLACK, WHITE));
        }
    }
    Ok(frame)
}

impl Vision {
    /// Before time zero: run the detectors the first frame uses on a frame
    /// of the calibrated size with tags drawn on it ([`frame`]), the
    /// whole-frame one twice and the window ones once, so that the first
    /// frame (swept whole, the slowest) does not also pay their first calls'
    /// costs. Nothing is tracked or planned from it.
    pub fn warm_up(&mut self) -> Result<(), VisionError> {
        let started = std::time::Instant::now();
        let c = self.localizer.calibration();
        let (width, height) = (c.image_width as i32, c.image_height as i32);
        let frame = frame(&self.family, width as usize, height as usize)?;
        let mut found = Vec::new();
        for _ in 0..WARM_UP_SWEEPS {
            found = self.detector.detect(&frame)?;
        }
        let windows = super::roi::windows_around(&found, width, height, 0);
        if let Some(windowed) = self.window_detector.as_mut() {
            windowed.detect_windows(&frame, &windows)?;
        }
        if let Some(wide) = self.wide_window_detector.as_mut() {
            wide.detect_windows(&frame, &windows)?;
        }
        tracing::debug!(
            tags = found.len(),
            took_us = started.elapsed().as_micros() as u64,
            "detectors warmed up"
        );
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vision::{DetectorSettings, TagDetector};

    /// The warm-up exercises what a real frame does: its tags are found
    /// and decoded, one per grid cell (6 × 4 at 1280 × 720, ids 0–23).
    #[test]
    fn the_warm_up_frame_has_tags_the_detector_decodes() {
        let frame = frame("tag36h11", 1280, 720).unwrap();
        let mut detector = TagDetector::new(&DetectorSettings::default()).unwrap();
        let mut ids: Vec<u32> = detector.detect(&frame).unwrap().iter().map(|d| d.id).collect();
        ids.sort_unstable();
        assert_eq!(ids, (0..24).collect::<Vec<_>>());
    }

    #[test]
    fn a_family_that_cannot_be_drawn_gives_a_blank_frame() {
        let frame = frame("tagCircle21h7", 320, 240).unwrap();
        assert_eq!((frame.cols(), frame.rows()), (320, 240));
        assert!(frame.data_bytes().unwrap().iter().all(|&p| p == GREY));
    }
}
