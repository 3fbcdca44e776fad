//! Full-frame sweeps off the frame's critical path.
//!
//! With ROI tracking most frames are detected in small windows, but every
//! so often (and while a robot is missing) the whole frame is swept for
//! tags that appeared elsewhere. A sweep costs several times a windowed
//! frame, so doing it in line sets the latency's p99. The [`Sweeper`] runs
//! sweeps on its own thread: a frame due for a sweep is handed over (a copy
//! of its grayscale image) and is itself detected in its windows only; the
//! sweep's detections are collected at the next frame, where windows around
//! them join the planned ones. Replays as fast as they go collect with
//! [`Collect::Wait`]: the next frame waits for the sweep if it is not done,
//! so which frame uses a sweep never depends on timing and the replay is
//! deterministic. Real time collects with [`Collect::IfDone`]: a sweep that
//! is not done joins a later frame, so a sweep never delays a frame. (The
//! sweep thread runs at a lower priority; where the cores are busy a
//! waiting frame would wait for a thread that yields to everything else:
//! under load this made waits of 30–95 ms at 720p, measured with
//! `RUST_LOG=swarmrig::vision=trace`.)
//!
//! At real time the sweep thread runs in Linux's idle scheduling class
//! ([`Sweeper::in_real_time`]) rather than at nice +10: a core running only
//! an idle-class thread counts as idle when a thread wakes, so the frame's
//! threads (vision, control) take it at once. At nice +10 a 1080p sweep
//! (about 45 ms, longer than a frame period) kept its core while the vision
//! thread and the control tick woke together on the other, and the tick's
//! share of the latency grew: p99 9.2–15.4 ms (median 12.9, ten lab-exit
//! 1080p replays at `--speed 1`) against 9.6–13.1 ms (median 10.4, six) in
//! the idle class. The price: while other processes keep every core busy, a
//! sweep waits for a free core (the tracked windows are unaffected;
//! [`Swept::frames_old`] says how late it is).
//!
//! The copy goes into a buffer that travels to the thread and back with the
//! result, so no frame-sized allocation is made per sweep: copying into a
//! fresh one took 0.4–0.6 ms at 720p on this project's 2-core machine,
//! against 0.09 ms into the reused one. (An earlier reading put the whole
//! 1–3.5 ms of a hand-over on the allocation; timed apart, most of it was
//! waking the thread, now done after the frame: [`Sweeper::hand_over`].)

use std::sync::atomic::{AtomicBool, AtomicI32, Ordering};
use std::sync::{mpsc, Arc};

use opencv::core::Mat;
use opencv::prelude::*;

use super::detect::{DetectError, Detection, TagDetector};
use super::settings::DetectorSettings;

/// Collections (frames) after its hand-over past which a sweep is late: a
/// second at 30 fps.
pub const LATE_SWEEP_FRAMES: u32 = 30;

/// The sweep thread's scheduling class, shared between it and the [`Sweeper`].
#[derive(Debug, Default)]
struct Scheduling {
    /// Set for real time: the thread moves to the idle scheduling class.
    want_idle: AtomicBool,
    /// Set by the thread once it runs in the idle class (read back from
    /// the kernel).
    idle: AtomicBool,
    /// The thread's kernel id (0 until it has started), to take it out of
    /// the idle class at the end.
    tid: AtomicI32,
}

/// Whether collecting a sweep that is not done waits for it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Collect {
    /// Wait for it (deterministic replays).
    Wait,
    /// Leave it for a later frame (real time).
    IfDone,
}

/// A finished sweep's detections.
#[derive(Debug, Clone)]
pub struct Swept {
    /// The tags it found, in the coordinates of the frame it swept.
    pub detections: Vec<Detection>,
    /// Frames since the swept one: 1 when collected at the next frame.
    pub frames_old: u32,
}

/// A sweep thread with its own detector.
pub struct Sweeper {
    /// Frames to sweep, with when they were handed over.
    jobs: Option<mpsc::SyncSender<(Mat, std::time::Instant)>>,
    /// A sweep's detections, and the buffer its frame was copied into.
    results: mpsc::Receiver<(Result<Vec<Detection>, DetectError>, Mat)>,
    pending: bool,
    /// A frame copied for a sweep and not yet handed to the thread.
    queued: Option<Mat>,
    /// Collections since the pending sweep was handed over.
    polls: u32,
    /// The buffer for the next sweep's copy, once one came back.
    spare: Option<Mat>,
    /// The thread's scheduling, shared with it.
    scheduling: Arc<Scheduling>,
    /// Whether a sweep was later than [`LATE_SWEEP_FRAMES`] (said once).
    warned_late: bool,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Sweeper {
    /// Start a sweep thread detecting with `settings` (the detector is made
    /// on that thread, as AprilTag's is not `Send`).
    pub fn start(settings: &DetectorSettings) -> std::io::Result<Self> {
        let (job_tx, job_rx) = mpsc::sync_channel::<(Mat, std::time::Instant)>(1);
        let (res_tx, res_rx) = mpsc::sync_channel(1);
        let settings = settings.clone();
        let scheduling = Arc::new(Scheduling::default());
        let shared = Arc::clone(&scheduling);
        let thread = std::thread::Builder::new().name("sweep".into()).spawn(move || {
            let tid = gettid();
            shared.tid.store(tid, Ordering::Relaxed);
            lower_priority(tid);
            let mut asked_idle = false;
            let mut detector = match TagDetector::new(&settings) {
                Ok(d) => d,
                Err(e) => {
                    // Reported at the first collection.
                    let _ = res_tx.send((Err(e), Mat::default()));
                    return;
                }
            };
            for (gray, handed) in job_rx {
                if !asked_idle && shared.want_idle.load(Ordering::Relaxed) {
                    asked_idle = true;
                    let idle = set_scheduling_class(0, libc::SCHED_IDLE);
                    if !idle {
                        tracing::debug!("could not move the sweep thread to the idle scheduling class");
                    }
                    shared.idle.store(idle, Ordering::Relaxed);
                }
                let started = std::time::Instant::now();
                let found = detector.detect(&gray);
                tracing::trace!(
                    queued_us = started.duration_since(handed).as_micros() as u64,
                    sweep_us = started.elapsed().as_micros() as u64,
                    found = found.as_ref().map_or(0, Vec::len),
                    "frame swept"
                );
                if res_tx.send((found, gray)).is_err() {
                    return;
                }
            }
        })?;
        Ok(Self {
            jobs: Some(job_tx),
            results: res_rx,
            pending: false,
            queued: None,
            polls: 0,
            spare: None,
            scheduling,
            warned_late: false,
            thread: Some(thread),
        })
    }

    /// For real time: from its next sweep on, the thread runs in the idle
    /// scheduling class, so that it never holds a core a frame's thread
    /// wants (see the module docs). Replays as fast as they go keep nice
    /// +10: there a frame waits for the sweep, which must not starve.
    pub fn in_real_time(&self) {
        self.scheduling.want_idle.store(true, Ordering::Relaxed);
    }

    /// Whether the thread has moved to the idle scheduling class (at its
    /// first sweep after [`Sweeper::in_real_time`], where Linux allows it).
    pub fn in_idle_class(&self) -> bool {
        self.scheduling.idle.load(Ordering::Relaxed)
    }

    /// Whether a sweep is under way (or submitted and not yet handed over).
    pub fn pending(&self) -> bool {
        self.pending || self.queued.is_some()
    }

    /// Take a copy of a frame to sweep (ignored while a sweep is under way);
    /// the thread gets it at [`Sweeper::hand_over`], or at the next
    /// collection at the latest.
    pub fn submit(&mut self, gray: &Mat) -> Result<(), DetectError> {
        if self.pending || self.queued.is_some() {
            return Ok(());
        }
        let mut copy = self.spare.take().unwrap_or_default();
        gray.copy_to(&mut copy)?;
        self.queued = Some(copy);
        self.polls = 0;
        Ok(())
    }

    /// Hand the submitted frame to the sweep thread. Waking a thread can
    /// cost milliseconds (on this project's 2-core VM, 1–4 ms when the
    /// other core was idle, against 15 µs when it was busy), so real time
    /// calls this once the frame's own result is done (on its way to
    /// control), before it waits for anything.
    pub fn hand_over(&mut self) {
        let (Some(copy), Some(jobs)) = (self.queued.take(), &self.jobs) else {
            return;
        };
        if jobs.send((copy, std::time::Instant::now())).is_ok() {
            self.pending = true;
        }
    }

    /// The detections of the sweep under way, if there is one and it is
    /// done (or, with [`Collect::Wait`], once it is done). Called once per frame.
    pub fn collect(&mut self, how: Collect) -> Result<Option<Swept>, DetectError> {
        self.hand_over();
        if !self.pending {
            return Ok(None);
        }
        self.polls += 1;
        if self.polls > LATE_SWEEP_FRAMES && !self.warned_late {
            self.warned_late = true;
            tracing::warn!(
                frames = self.polls,
                "a full-frame sweep is late: the cores are busy; robots are tracked in their windows, but one that \
                 appears elsewhere is found late (said once)"
            );
        }
        let result = match how {
            Collect::Wait => self.results.recv().ok(),
            Collect::IfDone => match self.results.try_recv() {
                Ok(r) => Some(r),
                Err(mpsc::TryRecvError::Empty) => return Ok(None),
                Err(mpsc::TryRecvError::Disconnected) => None,
            },
        };
        self.pending = false;
        match result {
            Some((r, buffer)) => {
                self.spare = Some(buffer);
                r.map(|detections| {
                    Some(Swept {
                        detections,
                        frames_old: self.polls,
                    })
                })
            }
            // The thread is gone (it could not make its detector and said so earlier).
            None => Ok(None),
        }
    }
}

/// Give thread `tid` a lower scheduling priority (nice +10), so that
/// where cores are few the frames' critical path runs first. Best effort.
fn lower_priority(tid: i32) {
    // SAFETY: a plain system call on one of our threads; no memory is shared.
    let ok = unsafe { libc::setpriority(libc::PRIO_PROCESS, tid as libc::id_t, 10) == 0 };
    if !ok {
        tracing::debug!("could not lower the sweep thread's priority");
    }
}

/// Move thread `tid` (0: the calling thread) to a scheduling class without
/// a static priority: `SCHED_IDLE` (it runs only on a core nothing else
/// wants) or `SCHED_OTHER` (the normal class; the nice value is kept).
/// Whether the kernel now has it in that class: best effort, where it is
/// refused the thread stays where it was.
fn set_scheduling_class(tid: i32, policy: libc::c_int) -> bool {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: plain system calls on one of our threads, with a parameter
    // that outlives them; no memory is shared.
    unsafe { libc::sched_setscheduler(tid, policy, &param) == 0 && libc::sched_getscheduler(tid) == policy }
}

/// The calling thread's kernel id.
fn gettid() -> i32 {
    // SAFETY: a system call without arguments or shared memory.
    unsafe { libc::syscall(libc::SYS_gettid) as i32 }
}

impl Drop for Sweeper {
    fn drop(&mut self) {
        // Closing the job channel ends the thread after its current sweep;
        // waiting for it means no detector outlives the vision stage (the
        // process must not exit while a thread is inside native code).
        self.jobs.take();
        // Out of the idle class, so that a sweep on busy cores still ends
        // promptly (back to nice +10 in the normal class).
        // (The thread is alive until the join below.)
        let tid = self.scheduling.tid.load(Ordering::Relaxed);
        if self.in_idle_class() && tid > 0 {
            set_scheduling_class(tid, libc::SCHED_OTHER);
        }
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vision::detect::tag_bitmap;

    /// A 640 × 480 white frame with tag 9 of tag36h11, 10 px per cell.
    fn frame_with_tag() -> Mat {
        let bits = tag_bitmap("tag36h11", 9).unwrap();
        let mut page = Mat::new_rows_cols_with_default(480, 640, opencv::core::CV_8UC1, 255.into()).unwrap();
        for (r, row) in bits.iter().enumerate() {
            for (c, &white) in row.iter().enumerate() {
                for y in 0..10 {
                    for x in 0..10 {
                        *page
                            .at_2d_mut::<u8>(200 + r as i32 * 10 + y, 300 + c as i32 * 10 + x)
                            .unwrap() = if white { 255 } else { 0 };
                    }
                }
            }
        }
        page
    }

    #[test]
    fn a_sweep_is_collected_once_and_says_how_old_it_is() {
        let mut sweeper = Sweeper::start(&DetectorSettings::default()).unwrap();
        let frame = frame_with_tag();
        assert!(
            sweeper.collect(Collect::IfDone).unwrap().is_none(),
            "nothing handed over"
        );
        // Waiting: the next frame has it, one frame old (handed over by the
        // collection itself when nobody did earlier).
        sweeper.submit(&frame).unwrap();
        assert!(sweeper.pending());
        let swept = sweeper.collect(Collect::Wait).unwrap().expect("a sweep");
        assert_eq!(swept.frames_old, 1);
        assert_eq!(swept.detections.iter().map(|d| d.id).collect::<Vec<_>>(), [9]);
        assert!(!sweeper.pending() && sweeper.collect(Collect::Wait).unwrap().is_none());
        // Not waiting: frames go on until it is done, and it says how many did.
        sweeper.submit(&frame).unwrap();
        sweeper.hand_over();
        let mut polls = 0;
        let swept = loop {
            polls += 1;
            if let Some(s) = sweeper.collect(Collect::IfDone).unwrap() {
                break s;
            }
            assert!(sweeper.pending());
            std::thread::sleep(std::time::Duration::from_millis(1));
        };
        assert_eq!(swept.frames_old, polls);
        assert_eq!(swept.detections.len(), 1);
        assert!(!sweeper.pending());
    }

    #[test]
    fn at_real_time_the_thread_sweeps_in_the_idle_scheduling_class() {
        let mut sweeper = Sweeper::start(&DetectorSettings::default()).unwrap();
        let frame = frame_with_tag();
        sweeper.submit(&frame).unwrap();
        assert_eq!(sweeper.collect(Collect::Wait).unwrap().unwrap().detections.len(), 1);
        // The thread's policy as the kernel has it (needs Linux's SCHED_IDLE).
        // SAFETY: a system call naming the live sweep thread.
        let policy = |s: &Sweeper| unsafe { libc::sched_getscheduler(s.scheduling.tid.load(Ordering::Relaxed)) };
        assert!(
            !sweeper.in_idle_class(),
            "a replay as fast as it goes stays at nice +10"
        );
        assert_eq!(policy(&sweeper), libc::SCHED_OTHER);
        sweeper.in_real_time();
        sweeper.submit(&frame).unwrap();
        assert_eq!(sweeper.collect(Collect::Wait).unwrap().unwrap().detections.len(), 1);
        assert!(sweeper.in_idle_class());
        assert_eq!(policy(&sweeper), libc::SCHED_IDLE);
    }
}
