//! Full-frame sweeps, and searches for lost robots, off the frame's
//! critical path.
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
//! At real time the thread also searches the windows where lost robots
//! were last seen ([`Task::Search`], with the window detector's settings),
//! one job at a time with the sweeps; its finds join the next frame's
//! windows the same way. A frame decoded only in its windows' rows
//! (recorded MJPG at real time,
//! [`crate::frames::FrameSource::next_frame_rows`]) is handed over as its
//! JPEG image, and the sweep thread decodes what the job needs: all of it
//! for a sweep, the searched windows' rows for a search.
//!
//! The copy goes into a buffer that travels to the thread and back with the
//! result, so no frame-sized allocation is made per sweep: copying into a
//! fresh one took 0.4–0.6 ms at 720p on this project's 2-core machine,
//! against 0.09 ms into the reused one. (An earlier reading put the whole
//! 1–3.5 ms of a hand-over on the allocation; timed apart, most of it was
//! waking the thread, now done after the frame: [`Sweeper::hand_over`].)

use std::sync::atomic::{AtomicBool, AtomicI32, Ordering};
use std::sync::{mpsc, Arc};

use opencv::core::{Mat, Rect};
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

/// A frame handed to the sweep thread.
#[derive(Debug, Clone, Copy)]
pub enum Handed<'a> {
    /// Its grayscale image, whole.
    Gray(&'a Mat),
    /// The JPEG image of a frame decoded only in its windows' rows: the
    /// thread decodes what it needs, off the frame's critical path (at 720p,
    /// lab-exit at `--speed 1`, decoding a sweep frame's other rows took
    /// 0.5 ms more at the median, and its copy 0.1–0.8 ms).
    Jpeg(&'a [u8]),
}

/// What the sweep thread does with a frame.
#[derive(Debug, Clone, PartialEq)]
pub enum Task {
    /// Sweep the whole frame (coarsely: the sweep detector).
    Sweep,
    /// Search these windows (lost robots' last places, grown) with the
    /// window detector's settings.
    Search(Vec<Rect>),
}

/// A copy of a handed frame, in a buffer that comes back with the result.
#[derive(Debug)]
enum Image {
    Gray(Mat),
    Jpeg(Vec<u8>),
}

type Job = (Image, Task);

/// A sweep thread with its own detector.
pub struct Sweeper {
    /// Frames to sweep, with when they were handed over.
    jobs: Option<mpsc::SyncSender<(Job, std::time::Instant)>>,
    /// A sweep's detections, and the job (its buffer) back.
    results: mpsc::Receiver<(Result<Vec<Detection>, DetectError>, Job)>,
    pending: bool,
    /// A frame copied for a sweep and not yet handed to the thread.
    queued: Option<Job>,
    /// Collections since the pending sweep was handed over.
    polls: u32,
    /// The buffers for the next sweep's copy, once one came back.
    spare_gray: Option<Mat>,
    spare_jpeg: Option<Vec<u8>>,
    /// The thread's scheduling, shared with it.
    scheduling: Arc<Scheduling>,
    /// Whether a sweep was later than [`LATE_SWEEP_FRAMES`] (said once).
    warned_late: bool,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Sweeper {
    /// Start a sweep thread sweeping with `settings` and searching windows
    /// with `windows` (the detectors are made on that thread, as AprilTag's
    /// are not `Send`: there before its first job, not during a session's
    /// first frames).
    pub fn start(settings: &DetectorSettings, windows: &DetectorSettings) -> std::io::Result<Self> {
        let (job_tx, job_rx) = mpsc::sync_channel::<(Job, std::time::Instant)>(1);
        let (res_tx, res_rx) = mpsc::sync_channel(1);
        let settings = settings.clone();
        let window_settings = windows.clone();
        let scheduling = Arc::new(Scheduling::default());
        let shared = Arc::clone(&scheduling);
        let thread = std::thread::Builder::new().name("sweep".into()).spawn(move || {
            let tid = gettid();
            shared.tid.store(tid, Ordering::Relaxed);
            lower_priority(tid);
            let mut asked_idle = false;
            let detectors = TagDetector::new(&settings).and_then(|d| Ok((d, TagDetector::new(&window_settings)?)));
            let (mut detector, mut window_detector) = match detectors {
                Ok(d) => d,
                Err(e) => {
                    // Reported at the first collection.
                    let _ = res_tx.send((Err(e), (Image::Gray(Mat::default()), Task::Sweep)));
                    return;
                }
            };
            for (job, handed) in job_rx {
                if !asked_idle && shared.want_idle.load(Ordering::Relaxed) {
                    asked_idle = true;
                    let idle = set_scheduling_class(0, libc::SCHED_IDLE);
                    if !idle {
                        tracing::debug!("could not move the sweep thread to the idle scheduling class");
                    }
                    shared.idle.store(idle, Ordering::Relaxed);
                }
                let started = std::time::Instant::now();
                let found = run(&job, &mut detector, &mut window_detector);
                tracing::trace!(
                    queued_us = started.duration_since(handed).as_micros() as u64,
                    sweep_us = started.elapsed().as_micros() as u64,
                    searched = match &job.1 {
                        Task::Sweep => 0,
                        Task::Search(w) => w.len(),
                    },
                    found = found.as_ref().map_or(0, Vec::len),
                    "frame swept"
                );
                if res_tx.send((found, job)).is_err() {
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
            spare_gray: None,
            spare_jpeg: None,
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

    /// Take a copy of a frame to sweep or search (ignored while a sweep is
    /// under way); the thread gets it at [`Sweeper::hand_over`], or at the
    /// next collection at the latest.
    pub fn submit(&mut self, frame: Handed<'_>, task: Task) -> Result<(), DetectError> {
        if self.pending || self.queued.is_some() {
            return Ok(());
        }
        let image = match frame {
            Handed::Gray(gray) => {
                let mut copy = self.spare_gray.take().unwrap_or_default();
                gray.copy_to(&mut copy)?;
                Image::Gray(copy)
            }
            Handed::Jpeg(data) => {
                let mut copy = self.spare_jpeg.take().unwrap_or_default();
                copy.clear();
                copy.extend_from_slice(data);
                Image::Jpeg(copy)
            }
        };
        self.queued = Some((image, task));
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
                "a full-frame sweep or search is late: the cores are busy; robots are tracked in their windows, but one that \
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
            Some((r, (image, _))) => {
                match image {
                    Image::Gray(buffer) => self.spare_gray = Some(buffer),
                    Image::Jpeg(buffer) => self.spare_jpeg = Some(buffer),
                }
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

/// Do a job on the sweep thread: a sweep with `detector`, a search with
/// `window_detector`.
fn run(
    (image, task): &Job,
    detector: &mut TagDetector,
    window_detector: &mut TagDetector,
) -> Result<Vec<Detection>, DetectError> {
    let decoded;
    let gray = match image {
        Image::Gray(gray) => gray,
        Image::Jpeg(data) => {
            let decoding = match task {
                Task::Sweep => crate::frames::jpeg::decode_gray_whole(data),
                Task::Search(windows) => crate::frames::jpeg::decode_gray_rows(data, &super::roi::row_spans(windows)),
            };
            match decoding {
                Ok(gray) => {
                    decoded = gray;
                    &decoded
                }
                Err(e) => {
                    // Its windows' rows decoded for the frame, the rest did not.
                    tracing::warn!(error = %e, "a frame to sweep could not be decoded");
                    return Ok(Vec::new());
                }
            }
        }
    };
    match task {
        Task::Sweep => detector.detect(gray),
        Task::Search(windows) => window_detector.detect_windows(gray, windows),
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
        let mut sweeper = Sweeper::start(&DetectorSettings::default(), &DetectorSettings::default()).unwrap();
        let frame = frame_with_tag();
        assert!(
            sweeper.collect(Collect::IfDone).unwrap().is_none(),
            "nothing handed over"
        );
        // Waiting: the next frame has it, one frame old (handed over by the
        // collection itself when nobody did earlier).
        sweeper.submit(Handed::Gray(&frame), Task::Sweep).unwrap();
        assert!(sweeper.pending());
        let swept = sweeper.collect(Collect::Wait).unwrap().expect("a sweep");
        assert_eq!(swept.frames_old, 1);
        assert_eq!(swept.detections.iter().map(|d| d.id).collect::<Vec<_>>(), [9]);
        assert!(!sweeper.pending() && sweeper.collect(Collect::Wait).unwrap().is_none());
        // Not waiting: frames go on until it is done, and it says how many did.
        sweeper.submit(Handed::Gray(&frame), Task::Sweep).unwrap();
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
    fn a_frame_handed_over_as_jpeg_is_swept_as_its_whole_decoded_image() {
        let mut sweeper = Sweeper::start(&DetectorSettings::default(), &DetectorSettings::default()).unwrap();
        let mut jpeg = opencv::core::Vector::<u8>::new();
        opencv::imgcodecs::imencode(".jpg", &frame_with_tag(), &mut jpeg, &opencv::core::Vector::new()).unwrap();
        let whole = crate::frames::jpeg::decode_gray_whole(jpeg.as_slice()).unwrap();
        sweeper.submit(Handed::Gray(&whole), Task::Sweep).unwrap();
        let from_gray = sweeper.collect(Collect::Wait).unwrap().expect("a sweep");
        sweeper.submit(Handed::Jpeg(jpeg.as_slice()), Task::Sweep).unwrap();
        let from_jpeg = sweeper.collect(Collect::Wait).unwrap().expect("a sweep");
        assert_eq!(from_jpeg.detections.iter().map(|d| d.id).collect::<Vec<_>>(), [9]);
        assert_eq!(from_jpeg.detections, from_gray.detections);
        // A JPEG it cannot decode is a sweep that finds nothing.
        sweeper.submit(Handed::Jpeg(b"not a jpeg"), Task::Sweep).unwrap();
        assert!(sweeper
            .collect(Collect::Wait)
            .unwrap()
            .expect("a sweep")
            .detections
            .is_empty());
        // And the buffers are reused: a gray frame again.
        sweeper.submit(Handed::Gray(&whole), Task::Sweep).unwrap();
        assert_eq!(
            sweeper.collect(Collect::Wait).unwrap().unwrap().detections,
            from_gray.detections
        );
    }

    #[test]
    fn the_sessions_sweeper_sweeps_at_the_sweep_decimation() {
        // The tag's black square is 80 px wide: 40 px after decimating by
        // 2, 5 px by 16 (too small to be found).
        let found = |sweep_decimate| {
            let d = DetectorSettings {
                sweep_decimate,
                ..Default::default()
            };
            let mut sweeper = crate::vision::sweeper(&d)
                .unwrap()
                .expect("background sweeps by default");
            sweeper.submit(Handed::Gray(&frame_with_tag()), Task::Sweep).unwrap();
            sweeper.collect(Collect::Wait).unwrap().unwrap().detections.len()
        };
        assert_eq!(found(2.0), 1);
        assert_eq!(found(16.0), 0);
    }

    #[test]
    fn a_search_finds_a_tag_in_its_windows_only() {
        let coarse = DetectorSettings {
            quad_decimate: 2.0,
            ..Default::default()
        };
        let mut sweeper = Sweeper::start(&coarse, &DetectorSettings::default()).unwrap();
        let frame = frame_with_tag();
        let mut jpeg = opencv::core::Vector::<u8>::new();
        opencv::imgcodecs::imencode(".jpg", &frame, &mut jpeg, &opencv::core::Vector::new()).unwrap();
        // The tag's black square spans 310..370 × 210..270.
        let around = vec![Rect::new(290, 190, 100, 100)];
        let elsewhere = vec![Rect::new(20, 20, 100, 100), Rect::new(400, 300, 120, 120)];
        let decoded = crate::frames::jpeg::decode_gray_whole(jpeg.as_slice()).unwrap();
        let mut fine = TagDetector::new(&DetectorSettings::default()).unwrap();
        for (handed, image) in [
            (Handed::Gray(&frame), &frame),
            (Handed::Jpeg(jpeg.as_slice()), &decoded),
        ] {
            sweeper.submit(handed, Task::Search(around.clone())).unwrap();
            let found = sweeper.collect(Collect::Wait).unwrap().expect("a search").detections;
            assert_eq!(found.iter().map(|d| d.id).collect::<Vec<_>>(), [9], "{handed:?}");
            // Measured as windows are (full resolution), not as sweeps (coarse).
            assert_eq!(found, fine.detect_windows(image, &around).unwrap());
            sweeper.submit(handed, Task::Search(elsewhere.clone())).unwrap();
            assert!(sweeper
                .collect(Collect::Wait)
                .unwrap()
                .expect("a search")
                .detections
                .is_empty());
        }
    }

    #[test]
    fn at_real_time_the_thread_sweeps_in_the_idle_scheduling_class() {
        let mut sweeper = Sweeper::start(&DetectorSettings::default(), &DetectorSettings::default()).unwrap();
        let frame = frame_with_tag();
        sweeper.submit(Handed::Gray(&frame), Task::Sweep).unwrap();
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
        sweeper.submit(Handed::Gray(&frame), Task::Sweep).unwrap();
        assert_eq!(sweeper.collect(Collect::Wait).unwrap().unwrap().detections.len(), 1);
        assert!(sweeper.in_idle_class());
        assert_eq!(policy(&sweeper), libc::SCHED_IDLE);
    }
}
