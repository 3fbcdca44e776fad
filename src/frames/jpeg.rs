//! A JPEG frame's luma decoded only in the rows that will be read.
//!
//! A frame tracked in windows is read only in the windows' rows (in the
//! bundled 720p fixture, a quarter of them).
//! - A JPEG with restart markers every whole number of MCU rows (as the
//!   project's renderer writes them) is decoded band by band
//!   ([`super::restart`]): only the bands holding wanted rows are decoded
//!   at all, and a large image's bands are shared between two threads.
//! - Any other JPEG cannot be entered in the middle: libjpeg-turbo still
//!   entropy-decodes every row above the last one wanted, but skips the
//!   inverse DCT of the rows between spans (`jpeg_skip_scanlines`) and stops
//!   after the last span.
//!
//! The C side (`jpeg_rows.c`, built by `build.rs`) is there for libjpeg's
//! error handling, which leaves by `longjmp`.

use std::ffi::{c_char, c_int, c_uchar, c_ulong, CStr};
use std::ops::Range;

use opencv::core::{Mat, Scalar, CV_8UC1};
use opencv::prelude::*;

use super::restart::{self, Layout};

unsafe extern "C" {
    fn swarmrig_jpeg_size(
        data: *const c_uchar,
        len: c_ulong,
        width: *mut c_int,
        height: *mut c_int,
        message: *mut c_char,
        message_len: usize,
    ) -> c_int;
    #[allow(clippy::too_many_arguments)]
    fn swarmrig_jpeg_gray_rows(
        data: *const c_uchar,
        len: c_ulong,
        out: *mut c_uchar,
        width: c_int,
        height: c_int,
        stride: usize,
        spans: *const c_int,
        n_spans: c_int,
        message: *mut c_char,
        message_len: usize,
    ) -> c_int;
}

/// Gray level of the rows not decoded: flat, so no marker is ever found there.
pub const UNDECODED: u8 = 128;

/// Why a JPEG could not be decoded.
#[derive(Debug, thiserror::Error)]
pub enum JpegError {
    /// libjpeg could not read it.
    #[error("not a JPEG image libjpeg reads: {0}")]
    Unreadable(String),
    /// Rows asked outside the image, or out of order.
    #[error("rows {0:?} are not ascending, disjoint spans inside the image's {1} rows")]
    Spans(Vec<Range<i32>>, i32),
    /// OpenCV could not make the image.
    #[error(transparent)]
    OpenCv(#[from] opencv::Error),
}

fn message(buf: &[u8]) -> String {
    CStr::from_bytes_until_nul(buf)
        .map(|m| m.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// Width and height of a JPEG image, from its header.
pub fn size(data: &[u8]) -> Result<(i32, i32), JpegError> {
    let (mut w, mut h) = (0, 0);
    let mut msg = [0u8; 200];
    // SAFETY: the pointers are to live buffers of the lengths passed; the C
    // side only reads `data` and writes within `msg`.
    let status = unsafe {
        swarmrig_jpeg_size(
            data.as_ptr(),
            data.len() as c_ulong,
            &mut w,
            &mut h,
            msg.as_mut_ptr().cast(),
            msg.len(),
        )
    };
    match status {
        0 => Ok((w, h)),
        _ => Err(JpegError::Unreadable(message(&msg))),
    }
}

/// Wanted pixels from which a JPEG's bands are decoded on two threads (the
/// second spawned for the image, scoped): more than a 1080p frame (2 Mpx,
/// about 3 ms on one core here), where starting a thread (up to 4 ms on
/// this project's 2-core VM) could cost more than it saves. A 4K frame
/// (8.3 Mpx, 7–9 ms) is decoded in two halves.
pub const PARALLEL_PX: i64 = 3_000_000;

/// Decode the luma of the JPEG `data`, only in the rows of `spans`
/// (ascending, disjoint, half-open); the other rows are [`UNDECODED`]. The
/// decoded rows are exactly those of decoding the whole image to grayscale
/// (of an image whose data is cut short, libjpeg's: the rows after the cut
/// come out flat, where OpenCV may leave them undefined).
/// With restart markers only the bands holding wanted rows are read, on two
/// threads when they are many (the module docs).
pub fn decode_gray_rows(data: &[u8], spans: &[Range<i32>]) -> Result<Mat, JpegError> {
    let (w, h) = size(data)?;
    if spans
        .iter()
        .enumerate()
        .any(|(i, s)| s.start > s.end || s.end > h || s.start < if i == 0 { 0 } else { spans[i - 1].end })
    {
        return Err(JpegError::Spans(spans.to_vec(), h));
    }
    let mut out = Mat::new_rows_cols_with_default(h, w, CV_8UC1, Scalar::all(f64::from(UNDECODED)))?;
    let bytes = out.data_bytes_mut()?;
    match Layout::parse(data) {
        Some(layout) if (layout.width, layout.height) == (w, h) => {
            decode_bands(data, &layout, bytes, spans, PARALLEL_PX)?
        }
        _ => decode_into(data, bytes, w, h, spans)?,
    }
    Ok(out)
}

/// Decode the bands of `layout` holding rows of `spans` into `bytes` (the
/// whole image's rows), on two threads when they hold `parallel_px` pixels
/// or more.
fn decode_bands(
    data: &[u8],
    layout: &Layout,
    bytes: &mut [u8],
    spans: &[Range<i32>],
    parallel_px: i64,
) -> Result<(), JpegError> {
    let bands = layout.bands_for(spans);
    let wanted_px = bands.len() as i64 * i64::from(layout.band_rows) * i64::from(layout.width);
    if wanted_px < parallel_px || bands.len() < 2 {
        return decode_runs(data, layout, bytes, 0, &restart::runs(&bands), spans);
    }
    // Two halves of the bands, the second from the first row of its first band.
    let (top, bottom) = bands.split_at(bands.len() / 2);
    let split_row = layout.rows_of(bottom[0]).start;
    let (top_rows, bottom_rows) = bytes.split_at_mut(split_row as usize * layout.width as usize);
    let (top_runs, bottom_runs) = (restart::runs(top), restart::runs(bottom));
    std::thread::scope(|scope| {
        let lower = scope.spawn(|| decode_runs(data, layout, bottom_rows, split_row, &bottom_runs, spans));
        let upper = decode_runs(data, layout, top_rows, 0, &top_runs, spans);
        let lower = lower.join().unwrap_or_else(|panic| std::panic::resume_unwind(panic));
        upper.and(lower)
    })
}

/// Decode each run of bands as a JPEG of its own into `rows`, the image's
/// rows from `first_row` on.
fn decode_runs(
    data: &[u8],
    layout: &Layout,
    rows: &mut [u8],
    first_row: i32,
    runs: &[Range<usize>],
    spans: &[Range<i32>],
) -> Result<(), JpegError> {
    let stride = layout.width as usize;
    let mut strip = Vec::new();
    for run in runs {
        let band = layout.rows_of(run.start).start..layout.rows_of(run.end - 1).end;
        let local: Vec<Range<i32>> = spans
            .iter()
            .map(|s| s.start.max(band.start) - band.start..s.end.min(band.end) - band.start)
            .filter(|s| s.start < s.end)
            .collect();
        layout.strip(data, run.clone(), &mut strip);
        let at = (band.start - first_row) as usize * stride;
        let len = band.len() * stride;
        decode_into(
            &strip,
            &mut rows[at..at + len],
            layout.width,
            band.end - band.start,
            &local,
        )?;
    }
    Ok(())
}

/// Decode the rows of `spans` (checked: ascending, disjoint, inside `h`) of
/// the `w` × `h` JPEG `data` into `bytes`, `h` rows of `w` bytes.
fn decode_into(data: &[u8], bytes: &mut [u8], w: i32, h: i32, spans: &[Range<i32>]) -> Result<(), JpegError> {
    let stride = w as usize;
    assert!(bytes.len() >= stride * h as usize, "the output holds the image");
    let flat: Vec<c_int> = spans.iter().flat_map(|s| [s.start, s.end]).collect();
    let mut msg = [0u8; 200];
    // SAFETY: `bytes` holds `h` rows of `stride` bytes (asserted), and the C
    // side writes only rows inside the spans, which it checks lie inside
    // them; `data`, `flat` and `msg` are live buffers of the lengths passed.
    let status = unsafe {
        swarmrig_jpeg_gray_rows(
            data.as_ptr(),
            data.len() as c_ulong,
            bytes.as_mut_ptr(),
            w,
            h,
            stride,
            flat.as_ptr(),
            spans.len() as c_int,
            msg.as_mut_ptr().cast(),
            msg.len(),
        )
    };
    match status {
        0 => Ok(()),
        3 => Err(JpegError::Spans(spans.to_vec(), h)),
        _ => Err(JpegError::Unreadable(message(&msg))),
    }
}

/// Decode the luma of the JPEG `data` whole.
pub fn decode_gray_whole(data: &[u8]) -> Result<Mat, JpegError> {
    let (_, h) = size(data)?;
    decode_gray_rows(data, std::slice::from_ref(&(0..h)))
}

#[cfg(test)]
#[allow(clippy::single_range_in_vec_init)] // lists of row spans, some of one span
pub(super) mod tests {
    use super::*;
    use opencv::core::{Vector, CV_8UC3};
    use opencv::imgcodecs;

    /// A colour 4:2:0 JPEG (libjpeg's default, as MJPG cameras send) of a
    /// pattern with detail in every 8 × 8 block.
    pub(in crate::frames) fn jpeg(w: i32, h: i32) -> Vector<u8> {
        let mut img = Mat::new_rows_cols_with_default(h, w, CV_8UC3, Scalar::all(0.0)).unwrap();
        for y in 0..h {
            for x in 0..w {
                let p = img.at_2d_mut::<opencv::core::Vec3b>(y, x).unwrap();
                *p = opencv::core::Vec3b::from([
                    ((x * 7 + y * 3) % 256) as u8,
                    ((x * y) % 251) as u8,
                    (((x / 5) ^ (y / 3)) * 17 % 256) as u8,
                ]);
            }
        }
        let mut buf = Vector::new();
        imgcodecs::imencode(".jpg", &img, &mut buf, &Vector::new()).unwrap();
        buf
    }

    /// `jpeg` with a restart marker every MCU row, as the renderer writes it.
    pub(in crate::frames) fn jpeg_restarts(w: i32, h: i32) -> Vector<u8> {
        let img = imgcodecs::imdecode(&jpeg(w, h), imgcodecs::IMREAD_COLOR).unwrap();
        let params = Vector::from_slice(&[imgcodecs::IMWRITE_JPEG_RST_INTERVAL, (w + 15) / 16]);
        let mut buf = Vector::new();
        imgcodecs::imencode(".jpg", &img, &mut buf, &params).unwrap();
        buf
    }

    fn full_gray(data: &Vector<u8>) -> Mat {
        imgcodecs::imdecode(data, imgcodecs::IMREAD_GRAYSCALE).unwrap()
    }

    /// Every row of `out` in `spans` is that row of `whole`; every other is
    /// flat [`UNDECODED`].
    fn assert_rows_as_whole(out: &Mat, whole: &Mat, spans: &[Range<i32>]) {
        for y in 0..whole.rows() {
            let (ours, theirs) = (out.at_row::<u8>(y).unwrap(), whole.at_row::<u8>(y).unwrap());
            if spans.iter().any(|s| s.contains(&y)) {
                assert_eq!(ours, theirs, "row {y} of {spans:?}");
            } else {
                assert!(ours.iter().all(|&v| v == UNDECODED), "row {y} of {spans:?} not decoded");
            }
        }
    }

    #[test]
    fn the_rows_decoded_are_those_of_the_whole_image_and_the_rest_are_flat() {
        let data = jpeg(160, 123);
        let whole = full_gray(&data);
        // Spans starting and ending inside an MCU row (16 rows at 4:2:0).
        let spans = [3..21, 40..41, 57..90, 122..123];
        let out = decode_gray_rows(data.as_slice(), &spans).unwrap();
        assert_eq!((out.cols(), out.rows()), (160, 123));
        assert_rows_as_whole(&out, &whole, &spans);
        // Every row: the whole image; none: a flat one.
        let out = decode_gray_rows(data.as_slice(), &[0..123]).unwrap();
        assert_eq!(opencv::core::norm2_def(&out, &whole).unwrap(), 0.0);
        let out = decode_gray_whole(data.as_slice()).unwrap();
        assert_eq!(opencv::core::norm2_def(&out, &whole).unwrap(), 0.0);
        let out = decode_gray_rows(data.as_slice(), &[]).unwrap();
        assert_eq!(opencv::core::count_non_zero(&out).unwrap(), 160 * 123);
        assert_eq!(opencv::core::mean_def(&out).unwrap()[0], f64::from(UNDECODED));
    }

    /// Decoded band by band, on one thread or two, the rows are those of
    /// the whole image, and the rows outside the spans stay flat, in bands
    /// with wanted rows too.
    #[test]
    fn with_restart_markers_the_bands_decode_as_the_whole_image() {
        let data = jpeg_restarts(168, 123);
        let layout = Layout::parse(data.as_slice()).expect("restart markers every MCU row");
        assert_eq!((layout.band_rows, layout.bands()), (16, 8));
        let whole = full_gray(&data);
        let check = |out: &Mat, spans: &[Range<i32>]| assert_rows_as_whole(out, &whole, spans);
        for spans in [
            vec![3..21, 40..41, 57..90, 122..123],
            vec![0..123],
            vec![100..101],
            vec![],
        ] {
            check(&decode_gray_rows(data.as_slice(), &spans).unwrap(), &spans);
            for parallel_px in [0, i64::MAX] {
                let mut out =
                    Mat::new_rows_cols_with_default(123, 168, CV_8UC1, Scalar::all(f64::from(UNDECODED))).unwrap();
                decode_bands(
                    data.as_slice(),
                    &layout,
                    out.data_bytes_mut().unwrap(),
                    &spans,
                    parallel_px,
                )
                .unwrap();
                check(&out, &spans);
            }
        }
    }

    #[test]
    fn rows_after_the_last_span_stay_flat_and_need_no_data() {
        // Rows below the last span are never written, and the data after
        // them may be missing altogether.
        let data = jpeg(96, 200);
        let whole = full_gray(&data);
        let cut = &data.as_slice()[..data.len() / 3];
        let out = decode_gray_rows(cut, &[8..24]).unwrap();
        for y in 8..24 {
            assert_eq!(out.at_row::<u8>(y).unwrap(), whole.at_row::<u8>(y).unwrap(), "row {y}");
        }
        assert!(out.at_row::<u8>(24).unwrap().iter().all(|&v| v == UNDECODED));
    }

    #[test]
    fn bad_spans_and_unreadable_data_are_errors_and_truncated_data_decodes() {
        let data = jpeg(64, 48);
        for spans in [
            vec![10..20, 15..30],
            vec![0..49],
            vec![
                #[allow(clippy::reversed_empty_ranges)]
                (20..10),
            ],
        ] {
            let e = decode_gray_rows(data.as_slice(), &spans).unwrap_err();
            assert!(matches!(e, JpegError::Spans(..)), "{spans:?}: {e}");
        }
        let e = decode_gray_rows(b"not a jpeg at all", &[0..1]).unwrap_err();
        assert!(e.to_string().starts_with("not a JPEG image libjpeg reads: "), "{e}");
        assert!(e.to_string().len() > "not a JPEG image libjpeg reads: ".len(), "{e}");
        // Truncated: libjpeg decodes what is there (as OpenCV accepts it).
        let cut = &data.as_slice()[..data.len() / 2];
        decode_gray_rows(cut, &[0..48]).unwrap();
        assert_eq!(size(cut).unwrap(), (64, 48));
    }
}
