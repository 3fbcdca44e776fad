//! A JPEG frame's luma decoded only in the rows that will be read.
//!
//! A frame tracked in windows is read only in the windows' rows (in the
//! bundled 720p fixture, a quarter of them). libjpeg-turbo still has to
//! entropy-decode every row above the last one wanted (a JPEG without
//! restart markers cannot be entered in the middle), but it skips the
//! inverse DCT of the rows between spans (`jpeg_skip_scanlines`) and stops
//! after the last span. The C side (`jpeg_rows.c`, built by `build.rs`) is
//! there for libjpeg's error handling, which leaves by `longjmp`.

use std::ffi::{c_char, c_int, c_uchar, c_ulong, CStr};
use std::ops::Range;

use opencv::core::{Mat, Scalar, CV_8UC1};
use opencv::prelude::*;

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

/// Decode the luma of the JPEG `data`, only in the rows of `spans`
/// (ascending, disjoint, half-open); the other rows are [`UNDECODED`]. The
/// decoded rows are exactly those of decoding the whole image to grayscale.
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
    let stride = w as usize;
    let bytes = out.data_bytes_mut()?;
    let flat: Vec<c_int> = spans.iter().flat_map(|s| [s.start, s.end]).collect();
    let mut msg = [0u8; 200];
    // SAFETY: `bytes` is `h` rows of `stride` bytes (a continuous 8-bit
    // image of `w` × `h`), and the C side writes only rows inside the spans,
    // checked above to lie inside it; `data`, `flat` and `msg` are live
    // buffers of the lengths passed.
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
        0 => Ok(out),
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
mod tests {
    use super::*;
    use opencv::core::{Vector, CV_8UC3};
    use opencv::imgcodecs;

    /// A colour 4:2:0 JPEG (libjpeg's default, as MJPG cameras send) of a
    /// pattern with detail in every 8 × 8 block.
    fn jpeg(w: i32, h: i32) -> Vector<u8> {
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

    fn full_gray(data: &Vector<u8>) -> Mat {
        imgcodecs::imdecode(data, imgcodecs::IMREAD_GRAYSCALE).unwrap()
    }

    #[test]
    fn the_rows_decoded_are_those_of_the_whole_image_and_the_rest_are_flat() {
        let data = jpeg(160, 123);
        let whole = full_gray(&data);
        // Spans starting and ending inside an MCU row (16 rows at 4:2:0).
        let spans = [3..21, 40..41, 57..90, 122..123];
        let out = decode_gray_rows(data.as_slice(), &spans).unwrap();
        assert_eq!((out.cols(), out.rows()), (160, 123));
        for y in 0..123 {
            let (ours, theirs) = (out.at_row::<u8>(y).unwrap(), whole.at_row::<u8>(y).unwrap());
            if spans.iter().any(|s| s.contains(&y)) {
                assert_eq!(ours, theirs, "row {y}");
            } else {
                assert!(ours.iter().all(|&v| v == UNDECODED), "row {y} not decoded");
            }
        }
        // Every row: the whole image; none: a flat one.
        let out = decode_gray_rows(data.as_slice(), &[0..123]).unwrap();
        assert_eq!(opencv::core::norm2_def(&out, &whole).unwrap(), 0.0);
        let out = decode_gray_whole(data.as_slice()).unwrap();
        assert_eq!(opencv::core::norm2_def(&out, &whole).unwrap(), 0.0);
        let out = decode_gray_rows(data.as_slice(), &[]).unwrap();
        assert_eq!(opencv::core::count_non_zero(&out).unwrap(), 160 * 123);
        assert_eq!(opencv::core::mean_def(&out).unwrap()[0], f64::from(UNDECODED));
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
