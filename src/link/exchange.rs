//! Which reply answers which command, and when a robot's silence counts as a
//! failed exchange: the link manager's bookkeeping, pure (no I/O, time comes
//! in), so that its rules are tested on their own.
//!
//! - Commands are written as they come (a slow answer never holds the next
//!   command back); each one that the protocol answers waits in order.
//! - The robot answers in order, so a reply belongs to the oldest waiting
//!   command it can answer, and the commands before that one will never be
//!   answered (lost). A late reply therefore never acknowledges a newer command
//!   while its own command still waits; one given up on (a reconnect, or more
//!   than [`MAX_WAITING`] waiting) is no longer known, and a content-free ASCII
//!   `d` then acknowledges the oldest waiting drive. Binary answers echo the
//!   speeds, and a stop's `s` is its own, so neither is ever mistaken.
//! - Silence is judged per window: with answers owed and no answer for the
//!   read timeout (the connect timeout before the first answer of a
//!   connection: a tty bound with `rfcomm bind` makes its radio connection on
//!   the first write), one exchange has failed. Any answer resets the count;
//!   the link manager reconnects only after several failures in a row.

use std::collections::VecDeque;
use std::time::Duration;

use tokio::time::Instant;

use super::protocol::{Codec, Reply, Wire};

/// Most commands waiting for an answer at once; older ones count as lost.
pub const MAX_WAITING: usize = 32;

#[derive(Debug, Clone, Copy)]
struct Waiting {
    wire: Wire,
    seq: u64,
    sent: Instant,
}

/// What came of received bytes.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// Command `seq` (0: one of the link's own, such as a battery query) was answered.
    Answered {
        /// Its number.
        seq: u64,
        /// The command.
        wire: Wire,
        /// The answer.
        reply: Reply,
        /// From writing the command to its answer.
        rtt: Duration,
    },
    /// Commands the robot will not answer (a later one was answered first, or
    /// too many were waiting).
    Lost(usize),
    /// Bytes that are no valid reply.
    Malformed(String),
    /// A valid reply that answers no waiting command (a duplicate, or the
    /// answer to a command from before a reconnect).
    Unowned(Reply),
}

/// The exchanges of one link.
pub struct Exchanges {
    codec: Box<dyn Codec>,
    waiting: VecDeque<Waiting>,
    read: Duration,
    first: Duration,
    answered: bool,
    quiet_since: Option<Instant>,
    failures: u32,
}

impl Exchanges {
    /// Exchanges in `codec`'s protocol: an answer is due within `read`, the
    /// first of a connection within `first`.
    pub fn new(codec: Box<dyn Codec>, read: Duration, first: Duration) -> Self {
        Self {
            codec,
            waiting: VecDeque::new(),
            read,
            first: first.max(read),
            answered: false,
            quiet_since: None,
            failures: 0,
        }
    }

    /// A new connection: nothing waits, partial input is forgotten, and the
    /// first answer may take the first-answer time.
    pub fn connected(&mut self) {
        self.waiting.clear();
        self.codec.resync();
        self.answered = false;
        self.quiet_since = None;
        self.failures = 0;
    }

    /// Bytes to write once when a connection opens.
    pub fn greeting(&self) -> Option<Vec<u8>> {
        self.codec.greeting()
    }

    /// The bytes of command `seq`, written at `now`; the number of older
    /// commands given up on to make room for its answer.
    pub fn send(&mut self, wire: Wire, seq: u64, now: Instant) -> (Vec<u8>, usize) {
        let bytes = self.codec.encode(&wire);
        if !self.codec.expects_reply(&wire) {
            return (bytes, 0);
        }
        if self.waiting.is_empty() {
            self.quiet_since = Some(now);
        }
        self.waiting.push_back(Waiting { wire, seq, sent: now });
        let mut lost = 0;
        while self.waiting.len() > MAX_WAITING {
            self.waiting.pop_front();
            lost += 1;
        }
        (bytes, lost)
    }

    /// Bytes received at `now`.
    pub fn receive(&mut self, bytes: &[u8], now: Instant) -> Vec<Event> {
        let expected: Vec<Wire> = self.waiting.iter().map(|w| w.wire).collect();
        let replies = self.codec.decode(bytes, &expected);
        let mut events = Vec::with_capacity(replies.len());
        for reply in replies {
            if let Reply::Malformed(why) = reply {
                events.push(Event::Malformed(why));
                continue;
            }
            let Some(j) = self.waiting.iter().position(|w| reply.acknowledges(&w.wire)) else {
                events.push(Event::Unowned(reply));
                continue;
            };
            if j > 0 {
                self.waiting.drain(..j);
                events.push(Event::Lost(j));
            }
            let w = self.waiting.pop_front().expect("found at j");
            self.answered = true;
            self.failures = 0;
            self.quiet_since = (!self.waiting.is_empty()).then_some(now);
            events.push(Event::Answered {
                seq: w.seq,
                wire: w.wire,
                reply,
                rtt: now.saturating_duration_since(w.sent),
            });
        }
        events
    }

    /// The bytes of a stop command.
    pub fn stop_bytes(&self) -> Vec<u8> {
        self.codec.encode(&Wire::Stop)
    }

    /// Whether the robot answers `wire`.
    pub fn answers(&self, wire: &Wire) -> bool {
        self.codec.expects_reply(wire)
    }

    /// Commands waiting for an answer.
    pub fn waiting(&self) -> usize {
        self.waiting.len()
    }

    /// When the robot's silence becomes a failed exchange, if answers are owed.
    pub fn deadline(&self) -> Option<Instant> {
        let window = if self.answered { self.read } else { self.first };
        self.quiet_since
            .filter(|_| !self.waiting.is_empty())
            .map(|q| q + window)
    }

    /// The deadline has passed at `now`: one more failed exchange. Returns the
    /// failures in a row; the next window starts now. The commands waiting
    /// stay owed (their answers may still come, late).
    pub fn fail(&mut self, now: Instant) -> u32 {
        self.failures += 1;
        self.quiet_since = Some(now);
        // Only the first window of a connection is the long one.
        self.answered = true;
        self.failures
    }
}

#[cfg(test)]
mod tests {
    use super::super::protocol::{codec, BinaryCodec};
    use super::*;
    use crate::link::Protocol;

    const MS: Duration = Duration::from_millis(1);

    fn speeds(l: i16) -> Wire {
        Wire::Speeds { left: l, right: l }
    }

    fn answered(events: &[Event]) -> Vec<u64> {
        events
            .iter()
            .filter_map(|e| match e {
                Event::Answered { seq, .. } => Some(*seq),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn a_late_reply_answers_its_own_command_not_the_newer_one() {
        let t0 = Instant::now();
        let mut ex = Exchanges::new(codec(Protocol::Epuck1Ascii), 500 * MS, 2000 * MS);
        ex.send(speeds(1), 1, t0);
        ex.send(speeds(2), 2, t0 + 50 * MS);
        // One `d`: command 1's (late), not command 2's.
        let e = ex.receive(b"d\r\n", t0 + 700 * MS);
        assert_eq!(answered(&e), [1]);
        assert_eq!(ex.waiting(), 1);
        let e = ex.receive(b"d\r\n", t0 + 710 * MS);
        assert_eq!(answered(&e), [2]);
        // A reply nobody waits for is no acknowledgement.
        assert!(matches!(ex.receive(b"d\r\n", t0 + 720 * MS)[..], [Event::Unowned(_)]));
    }

    #[test]
    fn an_answer_to_a_later_command_means_the_earlier_ones_are_lost() {
        let t0 = Instant::now();
        let mut ex = Exchanges::new(Box::new(BinaryCodec::new()), 500 * MS, 500 * MS);
        for k in 1..=3 {
            ex.send(speeds(k as i16), k, t0);
        }
        let mut third = Vec::new();
        third.extend_from_slice(&3i16.to_le_bytes());
        third.extend_from_slice(&3i16.to_le_bytes());
        let e = ex.receive(&third, t0 + 10 * MS);
        assert_eq!(e[0], Event::Lost(2));
        assert_eq!(answered(&e), [3]);
        assert_eq!(ex.waiting(), 0);
    }

    #[test]
    fn silence_is_judged_per_window_and_any_answer_resets_it() {
        let t0 = Instant::now();
        let mut ex = Exchanges::new(codec(Protocol::Epuck1Ascii), 500 * MS, 2000 * MS);
        assert_eq!(ex.deadline(), None, "nothing owed");
        ex.send(speeds(1), 1, t0);
        // Before the first answer of a connection: the longer window.
        assert_eq!(ex.deadline(), Some(t0 + 2000 * MS));
        ex.receive(b"d\r\n", t0 + 1500 * MS);
        assert_eq!(ex.deadline(), None);
        ex.send(speeds(2), 2, t0 + 1600 * MS);
        assert_eq!(ex.deadline(), Some(t0 + 2100 * MS));
        // Many commands written during one silence make one failure per window.
        for k in 3..10 {
            ex.send(speeds(k as i16), k, t0 + (1600 + 50 * k as u32) * MS);
        }
        assert_eq!(ex.deadline(), Some(t0 + 2100 * MS));
        assert_eq!(ex.fail(t0 + 2100 * MS), 1);
        // After a failed window the read window applies, not the first one.
        assert_eq!(ex.deadline(), Some(t0 + 2600 * MS));
        assert_eq!(ex.fail(t0 + 2600 * MS), 2);
        // The late answers arrive: the count starts again.
        ex.receive(b"d\r\n", t0 + 2700 * MS);
        assert_eq!(ex.fail(t0 + 3200 * MS), 1);
        // A new connection forgets what waited.
        ex.connected();
        assert_eq!((ex.waiting(), ex.deadline()), (0, None));
    }

    #[test]
    fn waiting_commands_are_bounded() {
        let t0 = Instant::now();
        let mut ex = Exchanges::new(codec(Protocol::Epuck1Ascii), 500 * MS, 500 * MS);
        let lost: usize = (1..=(MAX_WAITING as u64 + 5))
            .map(|k| ex.send(speeds(1), k, t0).1)
            .sum();
        assert_eq!((lost, ex.waiting()), (5, MAX_WAITING));
        // A protocol written without response owes nothing.
        let mut nus = Exchanges::new(codec(Protocol::NusLine), 500 * MS, 500 * MS);
        nus.send(speeds(1), 1, t0);
        assert_eq!((nus.waiting(), nus.deadline()), (0, None));
    }
}
