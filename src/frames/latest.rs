//! Newest frame wins: a capture thread reads a live source as fast as it
//! delivers and keeps only the latest frame, so the session never processes
//! a frame that sat in the driver's or the network's queue. Frames replaced
//! before anyone took them are counted (`stale`).
//!
//! Without it, OpenCV hands out every queued frame in order: a reader slower
//! than the camera falls behind by the whole queue (four V4L2 buffers; for
//! an HTTP stream, seconds of frames in the socket buffers).

use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use opencv::core::Mat;

use super::{to_gray, FrameError, MAX_CONSECUTIVE_FAILURES};

/// One read from a live source.
pub(super) enum Grabbed {
    /// A frame and the instant it was captured.
    Frame(Mat, Instant),
    /// A frame that could not be decoded.
    Unreadable,
}

/// A live source the capture thread reads.
pub(super) trait Grab: Send {
    /// The next frame, blocking until the source delivers one; an error when
    /// the source is gone for good.
    fn grab(&mut self) -> Result<Grabbed, FrameError>;
}

/// A frame the capture thread kept.
pub(super) struct Kept {
    /// Its number among the frames the source delivered.
    pub index: u64,
    /// When it was captured.
    pub at: Instant,
    /// As decoded.
    pub image: Mat,
    /// Grayscale, for detection.
    pub gray: Mat,
}

#[derive(Default)]
struct Slot {
    frame: Option<Kept>,
    /// Reads made (frames and unreadable ones).
    reads: u64,
    /// Frames delivered: the next frame's index. An unreadable frame takes
    /// none, so that index gaps are exactly the frames replaced unread.
    delivered: u64,
    stale: u64,
    unreadable: Vec<u64>,
    end: Option<FrameError>,
    /// The thread has ended (and `end` may have been taken already): why.
    ended: Option<String>,
    stop: bool,
}

/// The consumer's side of the capture thread.
pub(super) struct Latest {
    desc: String,
    shared: Arc<(Mutex<Slot>, Condvar)>,
}

impl Latest {
    /// Start the capture thread on `source`.
    pub fn start(name: &str, mut source: Box<dyn Grab>) -> Result<Self, FrameError> {
        let shared = Arc::new((Mutex::new(Slot::default()), Condvar::new()));
        let theirs = shared.clone();
        let desc = name.to_string();
        std::thread::Builder::new()
            .name(format!("capture {name}"))
            .spawn(move || {
                let (lock, ready) = &*theirs;
                let mut failures = 0;
                loop {
                    let read = source.grab();
                    let mut slot = lock.lock().expect("capture slot");
                    if slot.stop {
                        return;
                    }
                    slot.reads += 1;
                    let index = slot.delivered;
                    let kept = match read {
                        Ok(Grabbed::Frame(image, at)) => to_gray(&image).map(|gray| Kept { index, at, image, gray }),
                        Ok(Grabbed::Unreadable) => Err(opencv::Error::new(0, "unreadable frame")),
                        Err(e) => {
                            slot.ended = Some(e.to_string());
                            slot.end = Some(e);
                            ready.notify_all();
                            return;
                        }
                    };
                    match kept {
                        Ok(kept) => {
                            failures = 0;
                            slot.delivered += 1;
                            if slot.frame.replace(kept).is_some() {
                                slot.stale += 1;
                            }
                        }
                        Err(_) => {
                            failures += 1;
                            slot.unreadable.push(index);
                            if failures >= MAX_CONSECUTIVE_FAILURES {
                                let e = FrameError::Lost {
                                    source_desc: desc,
                                    count: failures,
                                };
                                slot.ended = Some(e.to_string());
                                slot.end = Some(e);
                                ready.notify_all();
                                return;
                            }
                        }
                    }
                    ready.notify_all();
                }
            })
            .map_err(|e| FrameError::Open {
                source_desc: name.to_string(),
                reason: format!("cannot start its capture thread: {e}"),
            })?;
        Ok(Self {
            desc: name.to_string(),
            shared,
        })
    }

    /// The newest frame not yet taken, waiting for one at most `wait`
    /// (`None`: as long as it takes); `Ok(None)` when none came in time. The
    /// source's end is an error, on this call and every later one.
    pub fn take(&self, wait: Option<Duration>) -> Result<Option<Kept>, FrameError> {
        let (lock, ready) = &*self.shared;
        let deadline = wait.map(|w| Instant::now() + w);
        let mut slot = lock.lock().expect("capture slot");
        loop {
            if let Some(kept) = slot.frame.take() {
                return Ok(Some(kept));
            }
            if let Some(e) = slot.end.take() {
                return Err(e);
            }
            if let Some(why) = &slot.ended {
                return Err(FrameError::Produce {
                    source_desc: self.desc.clone(),
                    reason: format!("the source has ended ({why})"),
                });
            }
            slot = match deadline {
                None => ready.wait(slot).expect("capture slot"),
                Some(d) => {
                    let Some(left) = d.checked_duration_since(Instant::now()) else {
                        return Ok(None);
                    };
                    ready.wait_timeout(slot, left).expect("capture slot").0
                }
            };
        }
    }

    /// Frames replaced by a newer one before they were taken.
    pub fn stale(&self) -> u64 {
        self.shared.0.lock().expect("capture slot").stale
    }

    /// Indices of the frames that could not be decoded, taken from the slot.
    pub fn unreadable(&self) -> Vec<u64> {
        std::mem::take(&mut self.shared.0.lock().expect("capture slot").unreadable)
    }
}

impl Drop for Latest {
    /// The capture thread ends after its current read and releases the
    /// source (it is not waited for: a stalled camera's read may block).
    fn drop(&mut self) {
        if let Ok(mut slot) = self.shared.0.lock() {
            slot.stop = true;
        }
        self.shared.1.notify_all();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use opencv::prelude::*;
    use std::sync::mpsc;

    /// A source the test feeds frame by frame.
    struct Fed(mpsc::Receiver<Option<u8>>);

    impl Grab for Fed {
        fn grab(&mut self) -> Result<Grabbed, FrameError> {
            match self.0.recv() {
                Ok(Some(v)) => {
                    let m = Mat::new_rows_cols_with_default(
                        2,
                        2,
                        opencv::core::CV_8UC1,
                        opencv::core::Scalar::all(v as f64),
                    )
                    .unwrap();
                    Ok(Grabbed::Frame(m, Instant::now()))
                }
                Ok(None) => Ok(Grabbed::Unreadable),
                Err(_) => Err(FrameError::Lost {
                    source_desc: "fed".into(),
                    count: 0,
                }),
            }
        }
    }

    fn wait_for(latest: &Latest, delivered: u64) {
        let deadline = Instant::now() + Duration::from_secs(5);
        while latest.shared.0.lock().unwrap().reads < delivered {
            assert!(Instant::now() < deadline, "capture thread stalled");
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    #[test]
    fn the_newest_frame_wins_and_the_replaced_ones_are_counted() {
        let (tx, rx) = mpsc::channel();
        let latest = Latest::start("fed", Box::new(Fed(rx))).unwrap();
        for v in [10, 20, 30] {
            tx.send(Some(v)).unwrap();
        }
        wait_for(&latest, 3);
        let kept = latest.take(None).unwrap().unwrap();
        assert_eq!(kept.index, 2);
        assert_eq!(*kept.gray.at_2d::<u8>(0, 0).unwrap(), 30);
        assert_eq!(latest.stale(), 2);
        tx.send(None).unwrap();
        tx.send(Some(40)).unwrap();
        wait_for(&latest, 5);
        let kept = latest.take(None).unwrap().unwrap();
        assert_eq!(
            kept.index, 3,
            "an unreadable read takes no index: gaps are stale frames only"
        );
        assert_eq!(*kept.gray.at_2d::<u8>(0, 0).unwrap(), 40);
        assert_eq!(latest.unreadable(), [3]);
        assert_eq!(latest.stale(), 2);
        let nothing = latest.take(Some(Duration::from_millis(20))).unwrap();
        assert!(nothing.is_none(), "nothing new: a bounded wait ends");
        drop(tx);
        let end = latest.take(None);
        assert!(
            matches!(end, Err(FrameError::Lost { .. })),
            "the source's end reaches the reader"
        );
        let again = latest.take(None).err().expect("an error").to_string();
        assert!(
            again.contains("the source has ended (fed: "),
            "and every later call, instead of waiting forever: {again}"
        );
    }
}
