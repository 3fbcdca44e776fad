//! Recorded tracks as a session's input (`replay --log`): the frames of a
//! recording, streamed to the session in place of a camera.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use crate::vision::Track;

/// Recorded frames as the session reads them: capture time and one track
/// per configured robot, or what is wrong with the recording at that point.
pub type TrackStream = Box<dyn Iterator<Item = Result<(Duration, Vec<Track>), String>> + Send>;

/// Recorded tracks: a description of the recording, and its frames, read
/// as the session goes (a recording streams; it is never held whole).
#[derive(Clone)]
pub struct TrackLog {
    /// Where they come from, for the summary.
    pub desc: String,
    /// The frames; one session takes them.
    frames: Arc<Mutex<Option<TrackStream>>>,
}

impl TrackLog {
    /// The log of `frames`, described as `desc`.
    pub fn new(desc: String, frames: TrackStream) -> Self {
        Self {
            desc,
            frames: Arc::new(Mutex::new(Some(frames))),
        }
    }

    /// The frames, once.
    pub(super) fn take(&self) -> Option<TrackStream> {
        self.frames.lock().ok()?.take()
    }
}

impl std::fmt::Debug for TrackLog {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TrackLog")
            .field("desc", &self.desc)
            .finish_non_exhaustive()
    }
}
