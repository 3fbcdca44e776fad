//! Pacing frames against real time: the one rule every frame loop (the
//! session's vision thread, a camera node) applies to each frame it reads.
//!
//! - A live source skips the exposures nobody read while the loop was busy:
//!   a gap in the frame indices counts as dropped frames. Its frame is the
//!   newest there is (the capture thread keeps only the latest), so it is
//!   never dropped for its age: nothing newer would take its place.
//! - At real time (or a multiple of it), recorded frame `t` is due
//!   `t / speed` after time zero. A recorded frame read more than one frame
//!   period after it was due is late: it is dropped, not processed, so that
//!   the loop does not fall further behind.
//!
//! The pacer is pure: the caller says how much wall-clock time has passed
//! since time zero, so that tests run on virtual time.

use std::time::Duration;

/// What to do with one frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pace {
    /// Process it; at real time it is due this long after time zero (the
    /// caller may wait for that moment, or not).
    Process {
        /// Due time since time zero, on the wall clock; `None` when not paced.
        due: Option<Duration>,
    },
    /// Behind real time by more than a frame period: drop it.
    Late,
}

/// The frame-loop pacer of one source.
#[derive(Debug, Clone)]
pub struct Pacer {
    live: bool,
    speed: Option<f64>,
    period: Duration,
    next_index: u64,
    dropped: u64,
}

impl Pacer {
    /// A pacer for a source at `fps`, live or recorded, played at `speed` times
    /// real time (`None`: as fast as it can be processed, nothing is late).
    pub fn new(live: bool, fps: f64, speed: Option<f64>) -> Self {
        Self {
            live,
            speed: speed.filter(|k| k.is_finite() && *k > 0.0),
            period: Duration::from_secs_f64(1.0 / fps.max(1e-3)),
            next_index: 0,
            dropped: 0,
        }
    }

    /// Decide on frame `index` captured at `t`, read `elapsed` after time zero
    /// on the wall clock; counts what it drops.
    pub fn admit(&mut self, index: u64, t: Duration, elapsed: Duration) -> Pace {
        if self.live && index > self.next_index {
            self.dropped += index - self.next_index;
        }
        self.next_index = self.next_index.max(index + 1);
        let Some(k) = self.speed else {
            return Pace::Process { due: None };
        };
        let due = t.div_f64(k);
        if !self.live && elapsed > due + self.period.div_f64(k) {
            self.dropped += 1;
            return Pace::Late;
        }
        Pace::Process { due: Some(due) }
    }

    /// Frames dropped so far: exposures a live source skipped, and late frames.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: Duration = Duration::from_millis(1);

    #[test]
    fn recorded_footage_is_due_at_its_time_and_late_after_a_period() {
        let mut p = Pacer::new(false, 10.0, Some(1.0));
        assert_eq!(
            p.admit(0, Duration::ZERO, Duration::ZERO),
            Pace::Process {
                due: Some(Duration::ZERO)
            }
        );
        // Frame 1 at 100 ms, read at 150 ms: within a period of its due time.
        assert_eq!(p.admit(1, 100 * MS, 150 * MS), Pace::Process { due: Some(100 * MS) });
        // Frame 2 at 200 ms, read at 301 ms: late.
        assert_eq!(p.admit(2, 200 * MS, 301 * MS), Pace::Late);
        // Index gaps of recorded footage are not drops (it does not skip).
        assert_eq!(p.admit(5, 500 * MS, 500 * MS), Pace::Process { due: Some(500 * MS) });
        assert_eq!(p.dropped(), 1);
    }

    #[test]
    fn speed_scales_due_times_and_the_tolerance() {
        let mut p = Pacer::new(false, 10.0, Some(2.0));
        assert_eq!(p.admit(4, 400 * MS, 240 * MS), Pace::Process { due: Some(200 * MS) });
        assert_eq!(p.admit(5, 500 * MS, 301 * MS), Pace::Late);
    }

    #[test]
    fn a_live_source_counts_the_exposures_it_skipped() {
        let mut p = Pacer::new(true, 30.0, Some(1.0));
        p.admit(0, Duration::ZERO, Duration::ZERO);
        p.admit(3, 100 * MS, 100 * MS);
        assert_eq!(p.dropped(), 2);
        // A repeated or older index counts nothing.
        p.admit(3, 100 * MS, 100 * MS);
        assert_eq!(p.dropped(), 2);
        // The newest frame is processed however old: a V4L2 frame's capture
        // time is the driver's, tens of milliseconds before it is read.
        assert_eq!(p.admit(4, 133 * MS, 233 * MS), Pace::Process { due: Some(133 * MS) });
        assert_eq!(p.dropped(), 2);
    }

    #[test]
    fn unpaced_frames_are_never_late() {
        let mut p = Pacer::new(false, 30.0, None);
        assert_eq!(
            p.admit(0, Duration::ZERO, Duration::from_secs(60)),
            Pace::Process { due: None }
        );
        assert_eq!(p.dropped(), 0);
    }
}
