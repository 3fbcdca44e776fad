//! MJPG video read as its JPEG packets and decoded by libjpeg: in colour
//! through `imdecode`, in grayscale through [`super::jpeg`]'s row decoder
//! (OpenCV's `imdecode` for what that one refuses). OpenCV's FFmpeg backend hands out a video's packets
//! undecoded when `CAP_PROP_FORMAT` is −1 (its "raw stream" mode); an MJPG
//! packet is one JPEG image. A frame wanted in grayscale only is then
//! decoded from its luma plane alone: no chroma, no colour conversion and
//! no BGR→gray pass, which is what the vision stage needs and most of what
//! decoding a frame for it used to cost beyond the entropy decoding. A frame
//! whose detection reads only some rows decodes only those ([`super::jpeg`]).

use opencv::core::Mat;
use opencv::imgcodecs;
use opencv::prelude::*;
use opencv::videoio::{self, VideoCapture};

/// Switch `cap` to hand out packets when its video is MJPG and its backend
/// can; whether it did. Other codecs keep OpenCV's decoding.
pub(super) fn packets_mode(cap: &mut VideoCapture) -> bool {
    let fourcc = cap.get(videoio::CAP_PROP_FOURCC).unwrap_or(0.0) as u32;
    if &fourcc.to_le_bytes() != b"MJPG" {
        return false;
    }
    cap.set(videoio::CAP_PROP_FORMAT, -1.0).unwrap_or(false)
}

/// Decode one packet: `(image, gray)`, the image empty unless `colour`;
/// `None` when the packet is not a JPEG libjpeg can read (a damaged frame).
/// Gray only, it is decoded as [`decode_rows`] decodes every row (a large
/// image with restart markers on two threads: a 4K frame in 6–9 ms
/// against 10–11 ms), or by OpenCV when the row decoder refuses it.
pub(super) fn decode(packet: &Mat, colour: bool) -> Result<Option<(Mat, Mat)>, opencv::Error> {
    if !colour {
        if let Some(gray) = by_row_decoder(packet, super::jpeg::decode_gray_whole)? {
            return Ok(Some((Mat::default(), gray)));
        }
    }
    decode_with_opencv(packet, colour)
}

/// [`decode`] by OpenCV's `imdecode` alone.
pub(super) fn decode_with_opencv(packet: &Mat, colour: bool) -> Result<Option<(Mat, Mat)>, opencv::Error> {
    if packet.empty() {
        return Ok(None);
    }
    let flag = if colour {
        imgcodecs::IMREAD_COLOR
    } else {
        imgcodecs::IMREAD_GRAYSCALE
    };
    // A corrupt packet fails inside OpenCV or decodes to nothing.
    let Ok(image) = imgcodecs::imdecode(packet, flag) else {
        return Ok(None);
    };
    if image.empty() {
        return Ok(None);
    }
    Ok(Some(if colour {
        let gray = super::to_gray(&image)?;
        (image, gray)
    } else {
        (Mat::default(), image)
    }))
}

/// Decode the luma of one packet in the rows of `spans` only (the others
/// flat, [`super::jpeg::UNDECODED`]); `None` when the packet is not a JPEG
/// libjpeg can read (a damaged frame).
pub(super) fn decode_rows(packet: &Mat, spans: &[std::ops::Range<i32>]) -> Result<Option<Mat>, opencv::Error> {
    by_row_decoder(packet, |data| super::jpeg::decode_gray_rows(data, spans))
}

/// One packet through the row decoder `decode`; `None` (logged) when the
/// decoder refuses it. Any failure is the packet's (a damaged header can ask
/// for an image too large to make): the caller decodes it by OpenCV instead.
fn by_row_decoder(
    packet: &Mat,
    decode: impl FnOnce(&[u8]) -> Result<Mat, super::jpeg::JpegError>,
) -> Result<Option<Mat>, opencv::Error> {
    if packet.empty() {
        return Ok(None);
    }
    match decode(packet.data_bytes()?) {
        Ok(gray) => Ok(Some(gray)),
        Err(e) => {
            tracing::debug!(error = %e, "packet not decoded by the row decoder");
            Ok(None)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frames::jpeg::tests::{jpeg, jpeg_restarts};

    /// A JPEG image as a one-row `Mat`, the way the capture hands a packet out.
    fn packet(data: &[u8]) -> Mat {
        Mat::from_slice(data).unwrap().try_clone().unwrap()
    }

    #[test]
    fn a_gray_frame_is_opencvs_gray_decoding_with_or_without_restart_markers() {
        for restart in [false, true] {
            let data = if restart {
                jpeg_restarts(200, 120)
            } else {
                jpeg(200, 120)
            };
            let p = packet(data.as_slice());
            if restart {
                let layout = super::super::restart::Layout::parse(p.data_bytes().unwrap());
                assert!(layout.is_some(), "a restart marker every MCU row");
            }
            // By the row decoder (not by the fallback, which gives the same).
            super::super::jpeg::decode_gray_whole(p.data_bytes().unwrap()).unwrap();
            let (image, gray) = decode(&p, false).unwrap().unwrap();
            assert!(image.empty());
            let theirs = imgcodecs::imdecode(&p, imgcodecs::IMREAD_GRAYSCALE).unwrap();
            assert_eq!(
                opencv::core::norm2_def(&gray, &theirs).unwrap(),
                0.0,
                "restart {restart}"
            );
            let (image, gray) = decode(&p, true).unwrap().unwrap();
            assert_eq!((image.cols(), image.rows(), gray.cols()), (200, 120, 200));
        }
    }

    #[test]
    fn a_packet_that_is_no_jpeg_is_none() {
        let junk = packet(&[0xff, 0xd8, 0xff, 0x00, 1, 2, 3]);
        assert!(decode(&junk, false).unwrap().is_none());
        assert!(decode(&junk, true).unwrap().is_none());
        assert!(decode(&Mat::default(), false).unwrap().is_none());
    }
}
