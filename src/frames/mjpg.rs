//! MJPG video read as its JPEG packets and decoded by libjpeg through
//! `imdecode`. OpenCV's FFmpeg backend hands out a video's packets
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
pub(super) fn decode(packet: &Mat, colour: bool) -> Result<Option<(Mat, Mat)>, opencv::Error> {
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
