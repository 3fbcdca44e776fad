//! Camera frames in the recording: JPEG-compressed on the writer thread
//! and written as Foxglove's `foxglove.CompressedImage` (JSON encoding, the
//! image bytes in base64), so the footage plays beside the tracks.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::Duration;

use base64::Engine;
use opencv::core::{Mat, Vector};
use opencv::prelude::*;
use serde::Serialize;

/// The MCAP topic of the frames.
pub const TOPIC: &str = "/camera/image";
/// Schema name, as Foxglove knows it.
pub const SCHEMA_NAME: &str = "foxglove.CompressedImage";
/// Foxglove's JSON schema of a compressed image.
pub const SCHEMA: &str = r#"{"title":"foxglove.CompressedImage","type":"object","properties":{"timestamp":{"type":"object","properties":{"sec":{"type":"integer","minimum":0},"nsec":{"type":"integer","minimum":0,"maximum":999999999}},"required":["sec","nsec"]},"frame_id":{"type":"string"},"data":{"type":"string","contentEncoding":"base64"},"format":{"type":"string"}},"required":["timestamp","frame_id","data","format"]}"#;
/// JPEG quality of recorded frames.
pub const JPEG_QUALITY: i32 = 80;
/// Frames that may wait for the writer at once; later ones are dropped
/// (a frame is megabytes, the other entries bytes).
pub const MAX_QUEUED: usize = 8;

#[derive(Serialize)]
struct Timestamp {
    sec: u64,
    nsec: u32,
}

/// `foxglove.CompressedImage`.
#[derive(Serialize)]
struct CompressedImage<'a> {
    timestamp: Timestamp,
    frame_id: &'a str,
    data: String,
    format: &'a str,
}

/// Frames waiting for the writer; a frame counts from hand-over to written.
#[derive(Debug, Clone, Default)]
pub struct InFlight(Arc<AtomicUsize>);

impl InFlight {
    /// Take a place, if one is free.
    pub fn take(&self) -> bool {
        self.0
            .fetch_update(Ordering::AcqRel, Ordering::Acquire, |n| {
                (n < MAX_QUEUED).then_some(n + 1)
            })
            .is_ok()
    }

    /// Give a place back.
    pub fn give(&self) {
        self.0.fetch_sub(1, Ordering::AcqRel);
    }
}

/// The message of frame `image` at time `t`: JPEG, base64, JSON.
pub fn message(t: Duration, image: &Mat) -> Result<Vec<u8>, String> {
    let mut jpeg = Vector::<u8>::new();
    let params = Vector::from_slice(&[opencv::imgcodecs::IMWRITE_JPEG_QUALITY, JPEG_QUALITY]);
    opencv::imgcodecs::imencode(".jpg", image, &mut jpeg, &params).map_err(|e| e.to_string())?;
    let msg = CompressedImage {
        timestamp: Timestamp {
            sec: t.as_secs(),
            nsec: t.subsec_nanos(),
        },
        frame_id: "camera",
        data: base64::engine::general_purpose::STANDARD.encode(jpeg.as_slice()),
        format: "jpeg",
    };
    serde_json::to_vec(&msg).map_err(|e| e.to_string())
}

/// Whether a frame is worth copying for the recording (non-empty).
pub fn recordable(image: &Mat) -> bool {
    !image.empty()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_frame_becomes_a_jpeg_compressed_image() {
        let image = Mat::new_rows_cols_with_default(48, 64, opencv::core::CV_8UC3, 128.into()).unwrap();
        let json: serde_json::Value =
            serde_json::from_slice(&message(Duration::from_millis(1500), &image).unwrap()).unwrap();
        assert_eq!(json["format"], "jpeg");
        assert_eq!(json["timestamp"]["sec"], 1);
        assert_eq!(json["timestamp"]["nsec"], 500_000_000);
        // JPEG's start-of-image marker, base64-encoded.
        assert!(json["data"].as_str().unwrap().starts_with("/9j/"));
    }

    #[test]
    fn only_a_few_frames_wait_at_once() {
        let f = InFlight::default();
        assert!((0..MAX_QUEUED).all(|_| f.take()));
        assert!(!f.take());
        f.give();
        assert!(f.take());
    }
}
