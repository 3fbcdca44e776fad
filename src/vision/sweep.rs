//! Full-frame sweeps off the frame's critical path.
//!
//! With ROI tracking most frames are detected in small windows, but every
//! so often (and while a robot is missing) the whole frame is swept for
//! tags that appeared elsewhere. A sweep costs several times a windowed
//! frame, so doing it in line sets the latency's p99. The [`Sweeper`] runs
//! sweeps on its own thread: a frame due for a sweep is handed over (a copy
//! of its grayscale image) and is itself detected in its windows only; the
//! sweep's detections are collected at the next frame, where windows around
//! them join the planned ones. Collection waits for the sweep if it is not
//! done yet, so which frame uses a sweep never depends on timing and replays
//! stay deterministic; in real time the sweep finishes within a frame
//! period and the wait is zero.
//!
//! The copy goes into a buffer that travels to the thread and back with the
//! result, so no frame-sized allocation is made per sweep: a fresh one cost
//! 1–3.5 ms of page faults on this project's 2-core machine (720p), on the
//! frame's critical path.

use std::sync::mpsc;

use opencv::core::Mat;
use opencv::prelude::*;

use super::detect::{DetectError, Detection, TagDetector};
use super::settings::DetectorSettings;

/// A sweep thread with its own detector.
pub struct Sweeper {
    jobs: Option<mpsc::SyncSender<Mat>>,
    /// A sweep's detections, and the buffer its frame was copied into.
    results: mpsc::Receiver<(Result<Vec<Detection>, DetectError>, Mat)>,
    pending: bool,
    /// The buffer for the next sweep's copy, once one came back.
    spare: Option<Mat>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Sweeper {
    /// Start a sweep thread detecting with `settings` (the detector is made
    /// on that thread, as AprilTag's is not `Send`).
    pub fn start(settings: &DetectorSettings) -> std::io::Result<Self> {
        let (job_tx, job_rx) = mpsc::sync_channel::<Mat>(1);
        let (res_tx, res_rx) = mpsc::sync_channel(1);
        let settings = settings.clone();
        let thread = std::thread::Builder::new().name("sweep".into()).spawn(move || {
            lower_priority();
            let mut detector = match TagDetector::new(&settings) {
                Ok(d) => d,
                Err(e) => {
                    // Reported at the first collection.
                    let _ = res_tx.send((Err(e), Mat::default()));
                    return;
                }
            };
            for gray in job_rx {
                let found = detector.detect(&gray);
                if res_tx.send((found, gray)).is_err() {
                    return;
                }
            }
        })?;
        Ok(Self {
            jobs: Some(job_tx),
            results: res_rx,
            pending: false,
            spare: None,
            thread: Some(thread),
        })
    }

    /// Whether a sweep is under way.
    pub fn pending(&self) -> bool {
        self.pending
    }

    /// Hand a frame over for a sweep (ignored while one is under way).
    pub fn submit(&mut self, gray: &Mat) -> Result<(), DetectError> {
        if self.pending {
            return Ok(());
        }
        let mut copy = self.spare.take().unwrap_or_default();
        gray.copy_to(&mut copy)?;
        if let Some(jobs) = &self.jobs {
            if jobs.send(copy).is_ok() {
                self.pending = true;
            }
        }
        Ok(())
    }

    /// The detections of the sweep under way (waiting for it), if any.
    pub fn collect(&mut self) -> Result<Option<Vec<Detection>>, DetectError> {
        if !self.pending {
            return Ok(None);
        }
        self.pending = false;
        match self.results.recv() {
            Ok((r, buffer)) => {
                self.spare = Some(buffer);
                r.map(Some)
            }
            // The thread is gone (it could not make its detector and said so earlier).
            Err(_) => Ok(None),
        }
    }
}

/// Give the calling thread a lower scheduling priority (nice +10), so that
/// where cores are few the frames' critical path runs first. Best effort.
fn lower_priority() {
    // SAFETY: plain system calls on the calling thread; no memory is shared.
    let ok = unsafe {
        let tid = libc::syscall(libc::SYS_gettid) as libc::id_t;
        libc::setpriority(libc::PRIO_PROCESS, tid, 10) == 0
    };
    if !ok {
        tracing::debug!("could not lower the sweep thread's priority");
    }
}

impl Drop for Sweeper {
    fn drop(&mut self) {
        // Closing the job channel ends the thread after its current sweep;
        // waiting for it means no detector outlives the vision stage (the
        // process must not exit while a thread is inside native code).
        self.jobs.take();
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}
