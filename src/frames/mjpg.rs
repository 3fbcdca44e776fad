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
    if !colour && !packet.empty() {
        match super::jpeg::decode_gray_whole(packet.data_bytes()?) {
            Ok(gray) => return Ok(Some((Mat::default(), gray))),
            Err(e) => tracing::debug!(error = %e, "packet not decoded by the row decoder; OpenCV's turn"),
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
    if packet.empty() {
        return Ok(None);
    }
    // Any failure is this packet's (a damaged header can ask for an image
    // too large to make); the caller decodes it whole instead.
    match super::jpeg::decode_gray_rows(packet.data_bytes()?, spans) {
        Ok(gray) => Ok(Some(gray)),
        Err(e) => {
            tracing::debug!(error = %e, "packet not decoded");
            Ok(None)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use opencv::core::{Scalar, Vec3b, Vector, CV_8UC3};

    /// A `w × h` colour JPEG packet, with a restart marker every `restart`
    /// MCUs (0: none), as a one-row `Mat` the way the capture hands it out.
    fn packet(w: i32, h: i32, restart: i32) -> Mat {
        let mut img = Mat::new_rows_cols_with_default(h, w, CV_8UC3, Scalar::all(0.0)).unwrap();
        for y in 0..h {
            for x in 0..w {
                *img.at_2d_mut::<Vec3b>(y, x).unwrap() =
                    Vec3b::from([(x * 7 % 256) as u8, ((x * y) % 251) as u8, ((x ^ y) % 256) as u8]);
            }
        }
        let params = Vector::from_slice(&[imgcodecs::IMWRITE_JPEG_RST_INTERVAL, restart]);
        let mut buf = Vector::<u8>::new();
        imgcodecs::imencode(".jpg", &img, &mut buf, &params).unwrap();
        Mat::from_slice(buf.as_slice()).unwrap().try_clone().unwrap()
    }

    #[test]
    fn a_gray_frame_is_opencvs_gray_decoding_with_or_without_restart_markers() {
        for restart in [0, 200 / 16 + 1] {
            let p = packet(200, 120, restart);
            if restart > 0 {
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
        let junk = Mat::from_slice(&[0xffu8, 0xd8, 0xff, 0x00, 1, 2, 3])
            .unwrap()
            .try_clone()
            .unwrap();
        assert!(decode(&junk, false).unwrap().is_none());
        assert!(decode(&junk, true).unwrap().is_none());
        assert!(decode(&Mat::default(), false).unwrap().is_none());
    }
}
