//! Camera frames in the recording: JPEG-compressed on the writer thread
//! and written as Foxglove's `foxglove.CompressedImage` (protobuf, from the
//! Foxglove SDK), so the footage plays beside the tracks with the tags
//! outlined (`scene::annotations`).

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

use foxglove::messages::{CompressedImage, Timestamp};
use opencv::core::{Mat, Vector};
use opencv::prelude::*;

/// JPEG quality of recorded frames.
pub const JPEG_QUALITY: i32 = 80;
/// Frames that may wait for the writer at once; later ones are dropped
/// (a frame is megabytes, the other entries bytes).
pub const MAX_QUEUED: usize = 8;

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

/// The message of frame `image` captured at `stamp` in camera `frame_id`:
/// JPEG at [`JPEG_QUALITY`].
pub fn message(stamp: Timestamp, frame_id: &str, image: &Mat) -> Result<CompressedImage, String> {
    let mut jpeg = Vector::<u8>::new();
    let params = Vector::from_slice(&[opencv::imgcodecs::IMWRITE_JPEG_QUALITY, JPEG_QUALITY]);
    opencv::imgcodecs::imencode(".jpg", image, &mut jpeg, &params).map_err(|e| e.to_string())?;
    Ok(CompressedImage {
        timestamp: Some(stamp),
        frame_id: frame_id.to_string(),
        data: jpeg.to_vec().into(),
        format: "jpeg".into(),
    })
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
        let msg = message(Timestamp::new(1, 500_000_000), "camera", &image).unwrap();
        assert_eq!((msg.format.as_str(), msg.frame_id.as_str()), ("jpeg", "camera"));
        assert_eq!(msg.timestamp, Some(Timestamp::new(1, 500_000_000)));
        // JPEG's start-of-image marker.
        assert_eq!(&msg.data[..2], &[0xff, 0xd8]);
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
