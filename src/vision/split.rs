//! Detecting a crowd's windows on several cores at once.
//!
//! A frame whose windows cover many pixels (a hundred robots in a 4K view)
//! is too slow on one thread. The AprilTag library's own worker pool scales
//! it poorly (one call wakes the workers once per stage of the pipeline, and
//! on a small VM each wake-up can cost milliseconds), and it can crash the
//! process ([`super::TagDetector::with_library_pool`]). [`SplitDetector`]
//! instead splits the windows into parts of about equal area
//! ([`split`]), gives each part its own single-threaded detector, and
//! detects the parts at the same time: the calling thread does one part,
//! and each other part runs on a thread spawned for the frame (scoped).
//!
//! Each window is packed into its part's mosaic as it would be into one
//! mosaic, and a tag is still reported in the window holding its centre, so
//! the split finds the same tags. Their corners can differ by hundredths of
//! a pixel: the library's local threshold looks a few pixels past a window's
//! edge, into its neighbours in the mosaic, and those differ.
//!
//! A whole frame (swept in line: the first one, or any with every robot
//! lost; or every frame without ROI tracking) is split the same way into
//! bands of rows ([`bands`]), which overlap so that a tag cut by one band's
//! edge lies whole in its neighbour.

use std::ops::Range;

use opencv::core::{Mat, Rect};
use opencv::prelude::MatTraitConst;

use super::detect::{DetectError, Detection, TagDetector};
use super::settings::DetectorSettings;

/// One part's detector, owned by the [`SplitDetector`] and lent to one
/// thread at a time.
struct Part(TagDetector);

// SAFETY: a `TagDetector` is the C library's detector and image buffer,
// plain heap memory with no tie to the thread that made it: a detector made
// with one thread runs its pipeline inline on the calling thread (no worker
// pool threads exist). `SplitDetector` lends each part, by `&mut`, to
// exactly one thread for the duration of one scoped call, so no two threads
// ever touch the same detector.
unsafe impl Send for Part {}

/// Window detection split between threads.
pub struct SplitDetector {
    parts: Vec<Part>,
}

impl SplitDetector {
    /// One single-threaded detector per configured thread; `None` with one
    /// thread (nothing to split).
    pub fn new(settings: &DetectorSettings) -> Result<Option<Self>, DetectError> {
        if settings.threads < 2 {
            return Ok(None);
        }
        let mut one = settings.clone();
        one.threads = 1;
        let parts = (0..settings.threads)
            .map(|_| TagDetector::new(&one).map(Part))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Some(Self { parts }))
    }

    /// How many parts the windows are split into.
    pub fn parts(&self) -> usize {
        self.parts.len()
    }

    /// Detect tags in `windows` of `gray` (as [`TagDetector::detect_windows`]:
    /// frame coordinates, windows that do not overlap), the parts at once.
    /// Detections come sorted by id, as the library gives them, whatever the
    /// number of parts.
    pub fn detect_windows(&mut self, gray: &Mat, windows: &[Rect]) -> Result<Vec<Detection>, DetectError> {
        let groups = split(windows, self.parts.len());
        self.on_parts(&groups, |detector, group| detector.detect_windows(gray, group))
    }

    /// Detect tags in the whole of `gray`, one band of rows per part,
    /// overlapping by [`band_overlap`].
    pub fn detect_frame(&mut self, gray: &Mat) -> Result<Vec<Detection>, DetectError> {
        self.detect_bands(gray, band_overlap(gray.rows()))
    }

    /// Detect tags in the whole of `gray`, one band of rows per part
    /// ([`bands`], overlapping by `overlap` rows), the parts at once. A tag
    /// is reported by the band that owns the row of its centre, so a tag in
    /// an overlap is reported once; one whose extent is under `overlap` is
    /// whole in that band. Sorted by id.
    pub fn detect_bands(&mut self, gray: &Mat, overlap: i32) -> Result<Vec<Detection>, DetectError> {
        let size = gray.size()?;
        let bands = bands(size.height, self.parts.len(), overlap, self.parts[0].0.grid());
        self.on_parts(&bands, |detector, band| {
            let rows = &band.read;
            let found = detector.detect_roi(gray, Rect::new(0, rows.start, size.width, rows.end - rows.start))?;
            let owned = f64::from(band.owned.start)..f64::from(band.owned.end);
            Ok(found.into_iter().filter(|d| owned.contains(&d.center[1])).collect())
        })
    }

    /// Run `detect` on each part with its job, the calling thread doing the
    /// first and a scoped thread each of the others; the detections of all,
    /// sorted by id.
    fn on_parts<J: Sync>(
        &mut self,
        jobs: &[J],
        detect: impl Fn(&mut TagDetector, &J) -> Result<Vec<Detection>, DetectError> + Sync,
    ) -> Result<Vec<Detection>, DetectError> {
        assert_eq!(jobs.len(), self.parts.len(), "one job per part");
        let (first, rest) = self.parts.split_first_mut().expect("at least two parts");
        let detect = &detect;
        let results: Vec<Result<Vec<Detection>, DetectError>> = std::thread::scope(|scope| {
            let others: Vec<_> = rest
                .iter_mut()
                .zip(&jobs[1..])
                .map(|(part, job)| scope.spawn(move || detect(&mut part.0, job)))
                .collect();
            let mut results = vec![detect(&mut first.0, &jobs[0])];
            results.extend(
                others
                    .into_iter()
                    .map(|h| h.join().unwrap_or_else(|panic| std::panic::resume_unwind(panic))),
            );
            results
        });
        let mut found = Vec::new();
        for r in results {
            found.extend(r?);
        }
        found.sort_by_key(|d| d.id);
        Ok(found)
    }
}

/// One part's rows of a frame swept in bands.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Band {
    /// The rows the part reads.
    pub read: Range<i32>,
    /// The rows whose tags it reports (the centre's row): the bands' owned
    /// rows tile the frame.
    pub owned: Range<i32>,
}

/// Rows by which the bands of a whole frame overlap: an eighth of the
/// frame (270 rows at 4K, 90 at 720p), so that a tag up to that wide is
/// whole in the band owning its centre. In a session a larger tag cut by a
/// band's edge is found by the next background sweep instead.
pub fn band_overlap(height: i32) -> i32 {
    height / 8
}

/// Cut `height` rows into `parts` bands of about equal height, each read
/// `overlap` rows past its owned rows on either side (within the frame),
/// from a multiple of `align` rows (the detector's threshold grid,
/// [`super::detect::grid`]). On the bundled fixture at decimate 1 with
/// edges unrefined, two bands then found every tag at the whole frame's
/// corners to 3e-5 px; started anywhere, corners moved by up to 0.1 px.
/// (Windows are not aligned so: at 4K, aligned windows missed as many tags
/// at decimate 4, 963 against 940 robot-frames of 30 000.)
pub fn bands(height: i32, parts: usize, overlap: i32, align: i32) -> Vec<Band> {
    let align = align.max(1);
    let parts = parts.max(1) as i64;
    let edge = |k: i64| (i64::from(height) * k / parts) as i32;
    (0..parts)
        .map(|k| {
            let owned = edge(k)..edge(k + 1);
            Band {
                read: (owned.start - overlap).max(0) / align * align..(owned.end + overlap).min(height),
                owned,
            }
        })
        .collect()
}

/// Split `windows` into `parts` groups of about equal area: largest first,
/// each to the group with the least area so far (ties to the lower group),
/// so the result depends only on the windows. Empty groups are possible when
/// there are fewer windows than parts.
pub fn split(windows: &[Rect], parts: usize) -> Vec<Vec<Rect>> {
    let parts = parts.max(1);
    let area = |r: &Rect| i64::from(r.width.max(0)) * i64::from(r.height.max(0));
    let mut order: Vec<Rect> = windows.to_vec();
    order.sort_by_key(|r| (std::cmp::Reverse(area(r)), r.y, r.x));
    let mut groups = vec![Vec::new(); parts];
    let mut load = vec![0i64; parts];
    for r in order {
        let least = (0..parts).min_by_key(|&i| (load[i], i)).expect("at least one part");
        load[least] += area(&r);
        groups[least].push(r);
    }
    groups
}

#[cfg(test)]
mod tests {
    use super::*;
    use opencv::prelude::*;

    fn total(group: &[Rect]) -> i64 {
        group.iter().map(|r| i64::from(r.width * r.height)).sum()
    }

    #[test]
    fn split_balances_area_and_keeps_every_window_once() {
        let windows: Vec<Rect> = (0..10).map(|i| Rect::new(i * 100, 0, 40 + 5 * i, 50)).collect();
        let groups = split(&windows, 2);
        assert_eq!(groups.len(), 2);
        let mut all: Vec<Rect> = groups.concat();
        all.sort_by_key(|r| r.x);
        assert_eq!(all, windows);
        let (a, b) = (total(&groups[0]), total(&groups[1]));
        // Largest first to the lighter group: the groups never differ by
        // more than the largest window (here 85 x 50 of 31 250 px in all).
        assert!((a - b).abs() <= 85 * 50, "{a} against {b}");
        assert_eq!(a + b, 31_250);
    }

    #[test]
    fn split_with_fewer_windows_than_parts_leaves_groups_empty() {
        let one = [Rect::new(0, 0, 10, 10)];
        let groups = split(&one, 3);
        assert_eq!(groups, vec![one.to_vec(), Vec::new(), Vec::new()]);
        assert_eq!(split(&[], 2), vec![Vec::<Rect>::new(), Vec::new()]);
    }

    /// Draw tag36h11 `id` on `page`, `cell` px per bit, its top-left corner at (`x0`, `y0`).
    fn draw_tag(page: &mut Mat, id: u32, x0: i32, y0: i32, cell: i32) {
        let bits = super::super::detect::tag_bitmap("tag36h11", id).expect("bitmap");
        let stride = page.cols() as usize;
        let at = (x0 as usize, y0 as usize);
        super::super::detect::paint_bitmap(
            page.data_bytes_mut().expect("pixels"),
            stride,
            &bits,
            at,
            cell as usize,
            (0, 255),
        );
    }

    /// Tags 0..n drawn 6 px per cell, each in its own 100 px cell of a
    /// white page, with the windows around them.
    fn page_of_tags(n: i32) -> (Mat, Vec<Rect>) {
        let (cell, side) = (6, 100);
        let mut page =
            Mat::new_rows_cols_with_default(side * 2, side * ((n + 1) / 2), opencv::core::CV_8UC1, 255.into())
                .expect("page");
        let mut windows = Vec::new();
        for id in 0..n {
            // Each tag a little off its cell's centre, so no two sit alike
            // on the library's threshold tiles.
            let (x0, y0) = ((id / 2) * side + 17 + id % 3, (id % 2) * side + 19 + id % 5);
            draw_tag(&mut page, id as u32, x0, y0, cell);
            windows.push(Rect::new(x0 - 8, y0 - 8, 10 * cell + 16, 10 * cell + 16));
        }
        (page, windows)
    }

    #[test]
    fn split_detection_finds_what_one_detector_finds() {
        let (page, windows) = page_of_tags(9);
        let settings = DetectorSettings::default();
        assert_eq!(settings.threads, 2);
        let mut split = SplitDetector::new(&settings)
            .expect("detectors")
            .expect("two threads split");
        assert_eq!(split.parts(), 2);
        let mut one = TagDetector::new(&DetectorSettings {
            threads: 1,
            ..settings.clone()
        })
        .expect("detector");
        let by_id = |mut v: Vec<Detection>| {
            v.sort_by_key(|d| d.id);
            v
        };
        let whole = by_id(one.detect_windows(&page, &windows).expect("one"));
        // Sorted by id already, as the library sorts one call's.
        let parts = split.detect_windows(&page, &windows).expect("split");
        assert_eq!(
            whole.iter().map(|d| d.id).collect::<Vec<_>>(),
            (0..9).collect::<Vec<_>>()
        );
        assert_eq!(parts.len(), whole.len());
        for (a, b) in whole.iter().zip(&parts) {
            assert_eq!(a.id, b.id);
            for (p, q) in a.corners.iter().zip(&b.corners) {
                assert!(
                    (p[0] - q[0]).abs() < 0.05 && (p[1] - q[1]).abs() < 0.05,
                    "tag {}: {p:?} against {q:?}",
                    a.id
                );
            }
        }
        assert!(SplitDetector::new(&DetectorSettings { threads: 1, ..settings })
            .expect("one")
            .is_none());
    }

    #[test]
    fn bands_tile_the_frame_and_overlap_within_it() {
        let b = bands(2160, 2, 270, 12);
        assert_eq!(
            b,
            vec![
                Band {
                    read: 0..1350,
                    owned: 0..1080
                },
                Band {
                    read: 804..2160,
                    owned: 1080..2160
                },
            ]
        );
        let b = bands(721, 3, 90, 4);
        assert_eq!(
            b.iter().map(|b| b.owned.clone()).collect::<Vec<_>>(),
            vec![0..240, 240..480, 480..721]
        );
        assert_eq!(b[1].read, 148..570);
        assert_eq!(
            bands(100, 1, 30, 4),
            vec![Band {
                read: 0..100,
                owned: 0..100
            }]
        );
    }

    /// A page 240 rows tall with tags above, below and across the cut
    /// between two bands (row 120): each is found once, as by one detector
    /// on the whole page.
    #[test]
    fn band_detection_finds_each_tag_once_even_across_the_cut() {
        let cell = 6;
        let mut page = Mat::new_rows_cols_with_default(240, 400, opencv::core::CV_8UC1, 255.into()).expect("page");
        // (id, left, top): tag 1's 60 px square spans rows 95-154, its centre
        // below the cut; tag 2's spans 75-134, its centre above. Both have
        // black border rows past the cut, so a band cut there cannot read them.
        for (id, x0, y0) in [(0u32, 20, 20), (1, 120, 95), (2, 220, 75), (3, 320, 160)] {
            draw_tag(&mut page, id, x0, y0, cell);
        }
        let settings = DetectorSettings::default();
        let mut split = SplitDetector::new(&settings)
            .expect("detectors")
            .expect("two threads split");
        let mut one = TagDetector::new(&settings).expect("detector");
        let ids = |v: &[Detection]| v.iter().map(|d| d.id).collect::<Vec<_>>();
        let mut whole = one.detect(&page).expect("whole");
        whole.sort_by_key(|d| d.id);
        assert_eq!(ids(&whole), vec![0, 1, 2, 3]);
        let banded = split.detect_bands(&page, 45).expect("bands");
        assert_eq!(ids(&banded), vec![0, 1, 2, 3]);
        for (a, b) in whole.iter().zip(&banded) {
            assert!((a.center[0] - b.center[0]).abs() < 0.05 && (a.center[1] - b.center[1]).abs() < 0.05);
        }
        // With too little overlap the tags across the cut are whole in neither band.
        assert_eq!(ids(&split.detect_bands(&page, 5).expect("bands")), vec![0, 3]);
    }

    #[test]
    fn split_depends_only_on_the_windows() {
        let windows: Vec<Rect> = (0..7).map(|i| Rect::new(i * 50, i * 10, 30, 30)).collect();
        let mut reversed = windows.clone();
        reversed.reverse();
        assert_eq!(split(&windows, 2), split(&reversed, 2));
    }
}
