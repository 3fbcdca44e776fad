//! How far a camera node's clock is from the server's, from the messages
//! alone. Every message carries the node's clock at sending (`sent_ns`);
//! the server notes its own clock at receipt. `received − sent` is the
//! offset (server minus node) plus the network's delay, which is never
//! negative, so the smallest value over the recent messages is the best
//! estimate of the offset (a node whose clock runs ahead shows a negative
//! offset at once; the delay only ever inflates a sample).
//!
//! The offset is measured, not applied: fusion needs the lab's clocks to
//! agree (NTP or PTP), and a node whose clock disagrees by more than the
//! tolerance is left out, like a silent camera, until it agrees again.

use std::collections::VecDeque;
use std::time::Duration;

/// Messages the estimate looks back over (several seconds of a node's
/// traffic: 10 health messages a second, plus its frames).
pub const WINDOW: usize = 128;

/// The running estimate of one node's clock offset.
#[derive(Debug, Clone, Default)]
pub struct ClockOffset {
    samples: VecDeque<i64>,
}

/// A capture time judged against the server's clock.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Plausible: use it.
    Fresh,
    /// The node's clock is further than the tolerance from the server's.
    ClockOff,
    /// Captured (once corrected) later than now, beyond the tolerance.
    Future,
    /// Captured longer ago than the frame may be used.
    Stale,
}

impl ClockOffset {
    /// Note a message sent at `sent_ns` (node clock) and received at
    /// `received_ns` (server clock).
    pub fn observe(&mut self, received_ns: u64, sent_ns: u64) {
        let sample = (i128::from(received_ns) - i128::from(sent_ns)).clamp(i64::MIN.into(), i64::MAX.into());
        self.samples.push_back(sample as i64);
        if self.samples.len() > WINDOW {
            self.samples.pop_front();
        }
    }

    /// The estimated offset, server clock minus node clock, nanoseconds.
    pub fn offset_ns(&self) -> Option<i64> {
        self.samples.iter().copied().min()
    }

    /// Judge a frame captured at `capture_ns` (node clock), now being
    /// `now_ns` (server clock): the node's clock must be within `tolerance`
    /// of the server's, and the corrected capture time no later than now
    /// (plus the tolerance) and no older than `max_age`.
    pub fn judge(&self, capture_ns: u64, now_ns: u64, tolerance: Duration, max_age: Duration) -> Verdict {
        let Some(offset) = self.offset_ns() else {
            return Verdict::ClockOff;
        };
        let tol = i128::try_from(tolerance.as_nanos()).unwrap_or(i128::MAX);
        if i128::from(offset).abs() > tol {
            return Verdict::ClockOff;
        }
        let corrected = i128::from(capture_ns) + i128::from(offset);
        let now = i128::from(now_ns);
        let age_limit = i128::try_from(max_age.as_nanos()).unwrap_or(i128::MAX);
        if corrected > now + tol {
            Verdict::Future
        } else if now - corrected > age_limit {
            Verdict::Stale
        } else {
            Verdict::Fresh
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;
    const T0: u64 = 1_700_000_000_000_000_000;

    #[test]
    fn the_smallest_delay_gives_the_offset() {
        let mut c = ClockOffset::default();
        assert_eq!(c.offset_ns(), None);
        // The node runs 30 ms ahead; delays of 1 to 9 ms.
        for (i, delay) in [5, 1, 9, 3].iter().enumerate() {
            let sent = T0 + i as u64 * 100 * MS + 30 * MS;
            c.observe(T0 + i as u64 * 100 * MS + delay * MS, sent);
        }
        assert_eq!(c.offset_ns(), Some(-29 * MS as i64));
    }

    #[test]
    fn judges_capture_times() {
        let tol = Duration::from_millis(50);
        let age = Duration::from_millis(500);
        let mut c = ClockOffset::default();
        assert_eq!(c.judge(T0, T0, tol, age), Verdict::ClockOff, "no estimate yet");
        c.observe(T0 + MS, T0);
        assert_eq!(c.judge(T0 - 10 * MS, T0, tol, age), Verdict::Fresh);
        assert_eq!(
            c.judge(T0 + 3_600_000 * MS, T0, tol, age),
            Verdict::Future,
            "an hour ahead"
        );
        assert_eq!(c.judge(T0 - 600 * MS, T0, tol, age), Verdict::Stale);
        assert_eq!(c.judge(0, T0, tol, age), Verdict::Stale);
        assert_eq!(c.judge(u64::MAX, T0, tol, age), Verdict::Future);
        // A node whose clock is an hour ahead, consistently: its clock is off.
        let mut fast = ClockOffset::default();
        fast.observe(T0, T0 + 3_600_000 * MS);
        assert_eq!(fast.judge(T0 + 3_600_000 * MS, T0, tol, age), Verdict::ClockOff);
        // One message sent "from the future" is enough to show it.
        c.observe(T0, u64::MAX);
        assert_eq!(c.judge(T0, T0, tol, age), Verdict::ClockOff);
    }

    #[test]
    fn the_window_forgets_old_samples() {
        let mut c = ClockOffset::default();
        c.observe(T0, T0 + 100 * MS);
        for i in 0..WINDOW as u64 {
            c.observe(T0 + i * MS + MS, T0 + i * MS);
        }
        assert_eq!(c.offset_ns(), Some(MS as i64));
    }
}
