//! Tag detection: grayscale frames in, AprilTag detections out.
//!
//! Coordinates stay in the AprilTag library's own convention (the top-left
//! corner of the first pixel is (0, 0), so its centre is (0.5, 0.5)) and its
//! corner order (counter-clockwise around the tag as printed, starting at the
//! printed bottom-left corner). [`crate::camera::apriltag_to_opencv`] converts.
//!
//! The AprilTag detector is not `Send`: a [`TagDetector`] lives on the thread
//! that created it (only [`super::split`] lends single-threaded ones to
//! other threads, one call at a time). Each runs the library on one thread
//! ([`TagDetector::with_library_pool`] says why).

use opencv::core::{Mat, Rect};
use opencv::prelude::*;
use serde::{Deserialize, Serialize};

use super::settings::DetectorSettings;

/// One detected tag.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Detection {
    /// Family name, e.g. `tag36h11`.
    pub family: String,
    /// Tag id.
    pub id: u32,
    /// Bits corrected.
    pub hamming: u32,
    /// Decoder decision margin.
    pub decision_margin: f32,
    /// Centre, AprilTag pixel convention.
    pub center: [f64; 2],
    /// Corners, AprilTag convention and order.
    pub corners: [[f64; 2]; 4],
}

/// Detection errors.
#[derive(Debug, thiserror::Error)]
pub enum DetectError {
    /// The family is not one the library knows.
    #[error("unknown tag family `{0}`")]
    UnknownFamily(String),
    /// The AprilTag library refused.
    #[error("AprilTag: {0}")]
    AprilTag(String),
    /// OpenCV failed while preparing the image.
    #[error("OpenCV: {0}")]
    OpenCv(#[from] opencv::Error),
    /// The frame is not 8-bit single-channel.
    #[error("expected an 8-bit grayscale frame, got OpenCV type {0}")]
    NotGray(i32),
}

/// Number of codes in a family, or `None` if unknown.
pub fn family_size(name: &str) -> Option<u32> {
    Some(match name {
        "tag16h5" => 30,
        "tag25h9" => 35,
        "tag36h11" => 587,
        "tagCircle21h7" => 38,
        "tagCircle49h12" => 65535,
        "tagStandard41h12" => 2115,
        "tagStandard52h13" => 48714,
        "tagCustom48h12" => 42211,
        _ => return None,
    })
}

/// Bits of error the library's decode table is built for: `bits_corrected`,
/// but never more than `max_hamming`, since a code decoded farther than that
/// is rejected anyway ([`TagDetector::accepted`]). The table is what a
/// detector's memory is: for tag36h11 it holds every code within that many
/// bit flips, 1 MB at one bit and 37 MB at two (measured with heaptrack on
/// `swarmrig localize`), and a vision stage holds three detectors.
fn table_bits(s: &DetectorSettings) -> usize {
    s.bits_corrected.min(s.max_hamming as usize)
}

/// `detector` with its quad thresholds' `min_white_black_diff` set to
/// `diff`, the other thresholds left at the library's defaults. (The
/// crate's `set_thresholds` writes every field, and in apriltag 0.4 it
/// writes `cos_critical_rad` as an angle in radians, not its cosine.)
fn with_min_white_black_diff(detector: apriltag::Detector, diff: u8) -> apriltag::Detector {
    let mut ptr = detector.into_raw();
    // SAFETY: `ptr` is the live detector `into_raw` released: no other
    // reference to it exists. Writing one plain `int` field of its
    // parameters is what the C API expects callers to do before detecting,
    // and `from_raw` takes ownership back (the pointer came from
    // `apriltag_detector_create` through the crate's builder).
    unsafe {
        ptr.as_mut().qtp.min_white_black_diff = i32::from(diff);
        apriltag::Detector::from_raw(ptr.as_ptr())
    }
}

/// The library's threshold grid at `decimate`, in frame pixels: it
/// decimates by keeping every `decimate`-th pixel (1.5: two of every three)
/// and thresholds the result in tiles of 4 × 4, counted from the image's
/// first pixel. An image cut from a frame at a multiple of this is
/// decimated and thresholded in the frame's own tiles. (Its detections can
/// still differ a little: the library orders a cluster's points by a hash
/// of where its pixels lie.)
pub fn grid(decimate: f32) -> i32 {
    if decimate == 1.5 {
        6
    } else {
        4 * (decimate as i32).max(1)
    }
}

/// An AprilTag detector configured from [`DetectorSettings`].
pub struct TagDetector {
    detector: apriltag::Detector,
    family: String,
    max_hamming: u32,
    min_margin: f32,
    /// [`grid`] at its decimation.
    grid: i32,
    /// Reused image buffer, resized on demand.
    buffer: Option<apriltag::Image>,
}

impl TagDetector {
    /// Build a detector.
    pub fn new(s: &DetectorSettings) -> Result<Self, DetectError> {
        let family: apriltag::Family = s
            .family
            .parse()
            .map_err(|_| DetectError::UnknownFamily(s.family.clone()))?;
        let mut detector = apriltag::DetectorBuilder::new()
            .add_family_bits(family, table_bits(s))
            .build()
            .map_err(|e| DetectError::AprilTag(e.to_string()))?;
        detector.set_decimation(s.quad_decimate);
        detector.set_sigma(s.quad_sigma);
        detector.set_refine_edges(s.refine_edges);
        // One thread: the library's worker pool can crash the process
        // ([`TagDetector::with_library_pool`]); several cores are used by
        // splitting the work between detectors ([`super::split`]).
        detector.set_thread_number(1);
        let detector = with_min_white_black_diff(detector, s.min_white_black_diff);
        Ok(Self {
            detector,
            family: s.family.clone(),
            max_hamming: s.max_hamming,
            min_margin: s.min_decision_margin,
            grid: grid(s.quad_decimate),
            buffer: None,
        })
    }

    /// The threshold grid of its decimation ([`grid`]).
    pub fn grid(&self) -> i32 {
        self.grid
    }

    /// A detector running the library's own worker pool with `s.threads`
    /// workers: only for the benchmarks' baseline, the library as shipped.
    /// Never in a session: in the library's source that apriltag-sys 0.3
    /// bundles, a worker woken spuriously can take a task while the tasks'
    /// array is reallocated and call through a stale pointer
    /// (AprilRobotics/apriltag pull request 339, fixed upstream in 2024).
    /// A test making two dozen pooled detectors crashed about once in 40
    /// runs with a worker's stack in `worker_thread`.
    pub fn with_library_pool(s: &DetectorSettings) -> Result<Self, DetectError> {
        let mut d = Self::new(s)?;
        d.detector.set_thread_number(s.threads.max(1));
        Ok(d)
    }

    /// Detect tags in a whole grayscale frame.
    pub fn detect(&mut self, gray: &Mat) -> Result<Vec<Detection>, DetectError> {
        let size = gray.size()?;
        self.detect_roi(gray, Rect::new(0, 0, size.width, size.height))
    }

    /// Detect tags inside `roi` of a grayscale frame; coordinates are those
    /// of the whole frame.
    pub fn detect_roi(&mut self, gray: &Mat, roi: Rect) -> Result<Vec<Detection>, DetectError> {
        if gray.typ() != opencv::core::CV_8UC1 {
            return Err(DetectError::NotGray(gray.typ()));
        }
        let (w, h) = (roi.width.max(0) as usize, roi.height.max(0) as usize);
        if w < 8 || h < 8 {
            return Ok(Vec::new());
        }
        let img = self.buffer_of(w, h)?;
        let stride = img.stride();
        let dst = img.as_slice_mut();
        for row in 0..h {
            let src = gray.at_row::<u8>(roi.y + row as i32)?;
            let start = roi.x as usize;
            dst[row * stride..row * stride + w].copy_from_slice(&src[start..start + w]);
        }
        let (ox, oy) = (roi.x as f64, roi.y as f64);
        let found = self.detector.detect(self.buffer.as_ref().expect("buffer just set"));
        Ok(found
            .into_iter()
            .filter(|d| self.accepted(d))
            .map(|d| self.convert(&d, ox, oy))
            .collect())
    }
}

impl TagDetector {
    /// Detect tags in several windows of a frame in one library call: the
    /// windows are packed into a mosaic (see [`super::mosaic`]); coordinates
    /// are those of the frame. A tag is reported in the window holding its
    /// centre, so windows should not overlap.
    pub fn detect_windows(&mut self, gray: &Mat, windows: &[Rect]) -> Result<Vec<Detection>, DetectError> {
        if gray.typ() != opencv::core::CV_8UC1 {
            return Err(DetectError::NotGray(gray.typ()));
        }
        let size = gray.size()?;
        let inside = |r: &&Rect| r.x >= 0 && r.y >= 0 && r.x + r.width <= size.width && r.y + r.height <= size.height;
        let windows: Vec<Rect> = windows.iter().filter(inside).copied().collect();
        let mosaic = super::mosaic::Mosaic::pack(&windows);
        if mosaic.tiles.is_empty() {
            return Ok(Vec::new());
        }
        let (w, h) = (mosaic.width as usize, mosaic.height as usize);
        let img = self.buffer_of(w, h)?;
        let stride = img.stride();
        let dst = img.as_slice_mut();
        dst.fill(255);
        for (r, [x, y]) in &mosaic.tiles {
            let (x, len) = (*x as usize, r.width as usize);
            for row in 0..r.height {
                let src = gray.at_row::<u8>(r.y + row)?;
                let at = (*y + row) as usize * stride + x;
                dst[at..at + len].copy_from_slice(&src[r.x as usize..r.x as usize + len]);
            }
        }
        let found = self.detector.detect(self.buffer.as_ref().expect("buffer just set"));
        Ok(found
            .into_iter()
            .filter(|d| self.accepted(d))
            .filter_map(|d| {
                let c = d.center();
                let [ox, oy] = mosaic.to_frame([c[0], c[1]])?;
                Some(self.convert(&d, ox, oy))
            })
            .collect())
    }

    /// The reused library image, reallocated when the size changes.
    fn buffer_of(&mut self, w: usize, h: usize) -> Result<&mut apriltag::Image, DetectError> {
        let reuse = matches!(&self.buffer, Some(b) if b.width() == w && b.height() == h);
        if !reuse {
            self.buffer =
                Some(apriltag::Image::zeros_with_stride(w, h, w).map_err(|e| DetectError::AprilTag(e.to_string()))?);
        }
        Ok(self.buffer.as_mut().expect("buffer just set"))
    }

    /// Whether a library detection passes the hamming and margin limits.
    fn accepted(&self, d: &apriltag::Detection) -> bool {
        d.hamming() as u32 <= self.max_hamming && d.decision_margin() >= self.min_margin
    }

    /// A library detection as ours, shifted by `(ox, oy)`.
    fn convert(&self, d: &apriltag::Detection, ox: f64, oy: f64) -> Detection {
        let c = d.center();
        Detection {
            family: self.family.clone(),
            id: d.id() as u32,
            hamming: d.hamming() as u32,
            decision_margin: d.decision_margin(),
            center: [c[0] + ox, c[1] + oy],
            corners: d.corners().map(|p| [p[0] + ox, p[1] + oy]),
        }
    }
}

/// The bitmap of tag `id` of `family` as the library draws it: a square of
/// `total_width` cells, `true` = white, row 0 at the top as printed.
pub fn tag_bitmap(family: &str, id: u32) -> Result<Vec<Vec<bool>>, DetectError> {
    use apriltag_sys as sys;
    let create: unsafe extern "C" fn() -> *mut sys::apriltag_family_t = match family {
        "tag36h11" => sys::tag36h11_create,
        "tag25h9" => sys::tag25h9_create,
        "tag16h5" => sys::tag16h5_create,
        "tagStandard41h12" => sys::tagStandard41h12_create,
        _ => return Err(DetectError::UnknownFamily(family.into())),
    };
    let destroy: unsafe extern "C" fn(*mut sys::apriltag_family_t) = match family {
        "tag36h11" => sys::tag36h11_destroy,
        "tag25h9" => sys::tag25h9_destroy,
        "tag16h5" => sys::tag16h5_destroy,
        _ => sys::tagStandard41h12_destroy,
    };
    // SAFETY: the family is created and destroyed here; the image returned by
    // apriltag_to_image is owned by us and freed with image_u8_destroy.
    unsafe {
        let fam = create();
        if fam.is_null() {
            return Err(DetectError::AprilTag("family creation failed".into()));
        }
        if id >= (*fam).ncodes {
            let n = (*fam).ncodes;
            destroy(fam);
            return Err(DetectError::AprilTag(format!("{family} has ids 0..{n}, not {id}")));
        }
        let im = sys::apriltag_to_image(fam, id as i32);
        let (w, h, stride) = ((*im).width as usize, (*im).height as usize, (*im).stride as usize);
        let buf = std::slice::from_raw_parts((*im).buf, stride * h);
        let bits = (0..h)
            .map(|y| (0..w).map(|x| buf[y * stride + x] > 127).collect())
            .collect();
        sys::image_u8_destroy(im);
        destroy(fam);
        Ok(bits)
    }
}

/// Paint a tag's `bits` ([`tag_bitmap`]) into the 8-bit pixels of an image
/// whose rows are `stride` bytes apart, `cell` px per cell, its top-left
/// corner at `(x0, y0)`, white cells in `white` and black ones in `black`.
/// The tag must fit in the image.
pub fn paint_bitmap(
    pixels: &mut [u8],
    stride: usize,
    bits: &[Vec<bool>],
    (x0, y0): (usize, usize),
    cell: usize,
    (black, white): (u8, u8),
) {
    for (r, row) in bits.iter().enumerate() {
        for (c, &is_white) in row.iter().enumerate() {
            let grey = if is_white { white } else { black };
            for y in 0..cell {
                let at = (y0 + r * cell + y) * stride + x0 + c * cell;
                pixels[at..at + cell].fill(grey);
            }
        }
    }
}

/// Fraction of the tag's total width taken by the black square (8/10 for tag36h11).
pub fn black_fraction(family: &str) -> f64 {
    match family {
        "tag36h11" => 8.0 / 10.0,
        "tag25h9" => 7.0 / 9.0,
        "tag16h5" => 6.0 / 8.0,
        _ => 0.8,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vision::LIBRARY_MIN_WHITE_BLACK_DIFF;

    #[test]
    fn tag_bitmap_has_white_border_and_black_ring() {
        let b = tag_bitmap("tag36h11", 0).unwrap();
        assert_eq!(b.len(), 10);
        assert!(b[0].iter().all(|&w| w), "outer ring is white");
        assert!(b[1][1..9].iter().all(|&w| !w), "inner ring is black");
        assert_ne!(tag_bitmap("tag36h11", 0).unwrap(), tag_bitmap("tag36h11", 1).unwrap());
        assert!(tag_bitmap("tag36h11", 587).is_err());
    }

    /// Tag 5 drawn 12 px per cell on a white page, with `flips` of its data
    /// cells (inside the black ring) inverted.
    fn page_with_flips(flips: &[(usize, usize)]) -> Mat {
        let mut bits = tag_bitmap("tag36h11", 5).unwrap();
        for &(r, c) in flips {
            bits[r][c] = !bits[r][c];
        }
        let (cell, pad) = (12, 40);
        let side = 10 * cell + 2 * pad;
        let mut page = Mat::new_rows_cols_with_default(side, side, opencv::core::CV_8UC1, 255.into()).unwrap();
        let (pad, cell) = (pad as usize, cell as usize);
        paint_bitmap(
            page.data_bytes_mut().unwrap(),
            side as usize,
            &bits,
            (pad, pad),
            cell,
            (0, 255),
        );
        page
    }

    /// The decode table is built only up to `max_hamming`: with the default
    /// `bits_corrected` 2 and `max_hamming` 1, a tag with one flipped bit is
    /// still corrected, and one with two is rejected, as it was with the
    /// two-bit table.
    #[test]
    fn the_decode_table_corrects_up_to_max_hamming() {
        let s = DetectorSettings::default();
        assert_eq!((s.bits_corrected, s.max_hamming, table_bits(&s)), (2, 1, 1));
        let mut det = TagDetector::new(&s).unwrap();
        let found = |det: &mut TagDetector, flips: &[(usize, usize)]| -> Vec<(u32, u32)> {
            det.detect(&page_with_flips(flips))
                .unwrap()
                .iter()
                .map(|d| (d.id, d.hamming))
                .collect()
        };
        assert_eq!(found(&mut det, &[]), [(5, 0)]);
        assert_eq!(found(&mut det, &[(4, 4)]), [(5, 1)]);
        assert_eq!(found(&mut det, &[(4, 4), (6, 5)]), []);
        let two = DetectorSettings {
            max_hamming: 2,
            ..DetectorSettings::default()
        };
        assert_eq!(table_bits(&two), 2);
        assert_eq!(found(&mut TagDetector::new(&two).unwrap(), &[(4, 4), (6, 5)]), [(5, 2)]);
    }

    /// Tag 5 drawn 6 px per cell, its black and white `contrast` grey
    /// levels apart around mid-grey, on a page of the same mid-grey with
    /// faint noise (a smooth floor and a camera's noise, ±3 levels).
    fn page_of_contrast(contrast: u8) -> Mat {
        let bits = tag_bitmap("tag36h11", 5).unwrap();
        let (cell, pad, side) = (6usize, 30usize, 120usize);
        let mut page =
            Mat::new_rows_cols_with_default(side as i32, side as i32, opencv::core::CV_8UC1, 128.into()).unwrap();
        let pixels = page.data_bytes_mut().unwrap();
        let mut state = 12345u32;
        for p in pixels.iter_mut() {
            state = state.wrapping_mul(1_103_515_245).wrapping_add(12345);
            *p = (125 + (state >> 16) % 7) as u8;
        }
        let half = contrast / 2;
        paint_bitmap(
            pixels,
            side,
            &bits,
            (pad, pad),
            cell,
            (128 - half, 128 + (contrast - half)),
        );
        page
    }

    /// `min_white_black_diff` reaches the library, and a tag the decision
    /// margin keeps is found with the same corners at the library's 5 and
    /// at our 20: its margin is under its contrast, so every tag above
    /// `min_decision_margin` 20 has a contrast over 20.
    #[test]
    fn the_contrast_threshold_drops_only_tags_the_margin_rejects() {
        let detector = |diff: u8, margin: f32| {
            TagDetector::new(&DetectorSettings {
                min_white_black_diff: diff,
                min_decision_margin: margin,
                ..DetectorSettings::default()
            })
            .unwrap()
        };
        let ids = |d: &[Detection]| d.iter().map(|d| d.id).collect::<Vec<_>>();
        // A faint tag (14 levels): found with the library's threshold when
        // no margin is asked, not with ours, and never with margin 20.
        let faint = page_of_contrast(14);
        let found = detector(LIBRARY_MIN_WHITE_BLACK_DIFF, 0.0).detect(&faint).unwrap();
        assert_eq!(ids(&found), [5]);
        assert!(found[0].decision_margin < 20.0, "margin {}", found[0].decision_margin);
        assert_eq!(ids(&detector(20, 0.0).detect(&faint).unwrap()), Vec::<u32>::new());
        assert_eq!(
            ids(&detector(LIBRARY_MIN_WHITE_BLACK_DIFF, 20.0).detect(&faint).unwrap()),
            Vec::<u32>::new()
        );
        // Once the margin passes 20 (contrast 24: 21.5), both thresholds
        // find the tag, with the same corners.
        for contrast in [24, 48, 200] {
            let page = page_of_contrast(contrast);
            let library = detector(LIBRARY_MIN_WHITE_BLACK_DIFF, 20.0).detect(&page).unwrap();
            let ours = detector(20, 20.0).detect(&page).unwrap();
            assert_eq!(ids(&library), [5], "contrast {contrast}");
            assert_eq!(library, ours, "contrast {contrast}");
        }
        // The margin stays under the contrast (about 0.9 of it, with the
        // library's decode sharpening): a tag under 20 levels, which our
        // threshold drops, has a margin under 20.
        for contrast in (10..=36).step_by(2) {
            let found = detector(LIBRARY_MIN_WHITE_BLACK_DIFF, 0.0)
                .detect(&page_of_contrast(contrast))
                .unwrap();
            assert_eq!(ids(&found), [5], "contrast {contrast}");
            assert!(
                found[0].decision_margin < f32::from(contrast),
                "contrast {contrast}: {found:?}"
            );
        }
    }
}
