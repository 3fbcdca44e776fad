//! The link manager: one task per robot between the control loop and a
//! byte transport (serial tty, RFCOMM socket, BLE characteristic).
//!
//! - **Latest command wins.** The control loop's [`ManagedLink::send`] puts
//!   the command in a `watch` channel and returns at once; the robot's task
//!   takes the newest value when it is ready, so a slow link skips stale
//!   commands instead of queueing them.
//! - **Pipelined.** A command is written when it comes, whether or not the
//!   previous one was answered yet; which reply answers which command is
//!   [`super::exchange::Exchanges`]' business, so a late reply never
//!   acknowledges a newer command.
//! - **Timeouts.** Every connect and write has its own; the robot's silence
//!   with answers owed is judged per read-timeout window (the first answer of
//!   a connection may take the first-answer time). One silent window is a
//!   failed exchange: the newest command is written again at once. Only
//!   `max_failures` failed exchanges in a row tear the connection down.
//! - **Reconnects** with exponential back-off and jitter; the back-off grows
//!   across connections that fail soon after connecting and resets only after a
//!   connection has stayed healthy for `healthy_after`. After a reconnect the
//!   newest command is sent only if it is younger than the staleness limit;
//!   otherwise the robot is sent stop.
//! - **Isolation.** Each robot has its own task: one that never connects or
//!   keeps dropping does not delay the others.
//! - **Status** per robot ([`LinkStatus`]) in a `watch` channel, for the
//!   runtime's summary and the live view.

use std::sync::Arc;
use std::time::Duration;

use tokio::sync::watch;
use tokio::time::{timeout, Instant};

mod worker;

use super::exchange::Exchanges;
use super::protocol::{Codec, Wire};
use super::{Command, Link, LinkError, Outgoing};
use crate::drive::WheelCommand;
use worker::Worker;

/// Any transport error (BlueZ, D-Bus) as an I/O error with its message.
pub(crate) fn to_io_error(e: impl std::fmt::Display) -> std::io::Error {
    std::io::Error::other(e.to_string())
}

/// A connected byte transport to one robot.
#[async_trait::async_trait]
pub trait Transport: Send {
    /// Write all of `bytes`.
    async fn write_all(&mut self, bytes: &[u8]) -> std::io::Result<()>;
    /// Read what is available (at least one byte); `Ok(0)` when closed.
    async fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize>;
    /// The descriptor behind it, for the guardian ([`super::guardian`]); `None`
    /// when the connection is not a descriptor of this process (BLE).
    fn raw_fd(&self) -> Option<std::os::fd::RawFd> {
        None
    }
}

/// A transport over any async byte stream (a tty, an RFCOMM socket):
/// writes are flushed at once, so a command leaves when it is written.
pub struct StreamTransport<S>(pub S);

#[async_trait::async_trait]
impl<S: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin + Send + std::os::fd::AsRawFd> Transport
    for StreamTransport<S>
{
    async fn write_all(&mut self, bytes: &[u8]) -> std::io::Result<()> {
        use tokio::io::AsyncWriteExt;
        self.0.write_all(bytes).await?;
        self.0.flush().await
    }

    async fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        use tokio::io::AsyncReadExt;
        self.0.read(buf).await
    }

    fn raw_fd(&self) -> Option<std::os::fd::RawFd> {
        Some(self.0.as_raw_fd())
    }
}

/// Opens transports to one robot (again after a drop).
#[async_trait::async_trait]
pub trait Connector: Send + Sync {
    /// One connection attempt.
    async fn connect(&self) -> std::io::Result<Box<dyn Transport>>;
    /// What it connects to, e.g. `serial /dev/rfcomm0 @115200`.
    fn describe(&self) -> String;
}

/// Timing of one robot's link.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Timing {
    /// Per connect attempt.
    pub connect: Duration,
    /// Per write.
    pub write: Duration,
    /// Silence tolerated while answers are owed; one such window is a failed exchange.
    pub read: Duration,
    /// Silence tolerated before the first answer of a connection (a tty bound
    /// with `rfcomm bind` opens at once and pages the robot on the first write).
    pub first_answer: Duration,
    /// Failed exchanges in a row that tear a connection down.
    pub max_failures: u32,
    /// A connection answered for this long resets the reconnect back-off.
    pub healthy_after: Duration,
    /// After a reconnect, a command older than this is replaced by stop.
    pub staleness: Duration,
    /// First reconnect delay; doubles up to `backoff_max`, with ±50 % jitter.
    pub backoff_min: Duration,
    /// Longest reconnect delay.
    pub backoff_max: Duration,
    /// How often to ask for the battery, where the protocol can.
    pub battery_every: Duration,
}

impl Default for Timing {
    fn default() -> Self {
        Self {
            connect: Duration::from_secs(5),
            write: Duration::from_millis(200),
            read: Duration::from_millis(500),
            first_answer: Duration::from_secs(5),
            max_failures: 3,
            healthy_after: Duration::from_secs(5),
            staleness: Duration::from_millis(100),
            backoff_min: Duration::from_millis(100),
            backoff_max: Duration::from_secs(5),
            battery_every: Duration::from_secs(10),
        }
    }
}

/// What one robot's link is doing, for summaries and the live view.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, schemars::JsonSchema)]
pub struct LinkStatus {
    /// Robot name.
    pub robot: String,
    /// What the link connects to.
    pub target: String,
    /// Connected now.
    pub connected: bool,
    /// Successful connections so far.
    pub connects: u64,
    /// Failed connect attempts.
    pub connect_failures: u64,
    /// Commands written.
    pub written: u64,
    /// Commands acknowledged.
    pub acked: u64,
    /// Sequence number of the newest command acknowledged.
    pub acked_seq: u64,
    /// Failed exchanges: a read-timeout window of silence with answers owed, or a write that timed out.
    pub timeouts: u64,
    /// Commands the robot never answered (a later one was answered first).
    pub lost: u64,
    /// Valid replies that answered no waiting command.
    pub unowned: u64,
    /// Transport errors (write or read failed, connection closed).
    pub io_errors: u64,
    /// Replies that were not valid.
    pub malformed: u64,
    /// Commands replaced by stop because they were stale after a reconnect.
    pub stale_replaced: u64,
    /// When the last acknowledgement arrived.
    #[serde(skip)]
    pub last_ack: Option<Instant>,
    /// Round-trip time of the last acknowledged command.
    pub rtt: Option<Duration>,
    /// Battery as the firmware reports it: the raw reading.
    pub battery: Option<u32>,
    /// The firmware's battery percentage (unclamped), where it gives one.
    pub battery_percent: Option<i16>,
    /// Older e-puck1 boards report only a flag: whether it says low.
    pub battery_low: Option<bool>,
    /// Sequence number of the last command written (see [`ManagedLink::flush`]).
    pub written_seq: u64,
    /// The last error, for reports.
    pub last_error: Option<String>,
}

impl LinkStatus {
    /// How the newest command fared, once a flush of it has `flushed` (or
    /// not): `acknowledged`, `written` (a protocol without answers), or `not
    /// delivered`.
    pub fn delivery(&self, flushed: bool) -> &'static str {
        match flushed {
            true if self.acked_seq >= self.written_seq => "acknowledged",
            true => "written",
            false => "not delivered",
        }
    }
}

/// The command slot: the newest command, when it was handed over, and its number.
#[derive(Debug, Clone, Copy)]
struct Slot {
    command: Option<Command>,
    at: Instant,
    seq: u64,
}

/// The control loop's end of a managed robot link.
pub struct ManagedLink {
    robot: String,
    tx: watch::Sender<Slot>,
    status: watch::Receiver<LinkStatus>,
    seq: u64,
    timing: Timing,
    /// The protocol answers a stop (so delivering one means its answer came).
    answers_stop: bool,
    task: Option<tokio::task::JoinHandle<()>>,
}

impl ManagedLink {
    /// Start the robot's task on the current tokio runtime.
    pub fn spawn(robot: &str, connector: Arc<dyn Connector>, codec: Box<dyn Codec>, timing: Timing) -> Self {
        let (tx, rx) = watch::channel(Slot {
            command: None,
            at: Instant::now(),
            seq: 0,
        });
        let (status_tx, status) = watch::channel(LinkStatus {
            robot: robot.to_string(),
            target: connector.describe(),
            ..Default::default()
        });
        let answers_stop = codec.expects_reply(&Wire::Stop);
        let worker = Worker {
            robot: robot.to_string(),
            connector,
            exchanges: Exchanges::new(codec, timing.read, timing.first_answer),
            timing,
            rx,
            status: status_tx,
            last_battery: None,
        };
        let task = tokio::spawn(worker.run());
        Self {
            robot: robot.to_string(),
            tx,
            status,
            seq: 0,
            timing,
            answers_stop,
            task: Some(task),
        }
    }

    /// A receiver of this robot's status.
    pub fn status(&self) -> watch::Receiver<LinkStatus> {
        self.status.clone()
    }

    /// Wait until `pred` holds for the status, at most `limit`.
    pub async fn wait_status(&mut self, limit: Duration, pred: impl Fn(&LinkStatus) -> bool) -> bool {
        timeout(limit, self.status.wait_for(|s| pred(s)))
            .await
            .is_ok_and(|r| r.is_ok())
    }

    /// End the task after it has written the last command it holds; when
    /// not connected, after its current connect attempt at most.
    pub async fn close(mut self) {
        let task = self.task.take();
        drop(self);
        if let Some(t) = task {
            let _ = t.await;
        }
    }
}

#[async_trait::async_trait]
impl Link for ManagedLink {
    fn robot(&self) -> &str {
        &self.robot
    }

    fn status(&self) -> Option<LinkStatus> {
        Some(self.status.borrow().clone())
    }

    async fn send(&mut self, out: Outgoing) -> Result<(), LinkError> {
        self.seq += 1;
        let seq = self.seq;
        self.tx.send_replace(Slot {
            command: Some(out.command),
            at: Instant::now(),
            seq,
        });
        Ok(())
    }

    /// Wait until the newest command is delivered: answered, where the
    /// protocol answers it, or written. The deadline is the link's own, long
    /// enough for a failing connection to be noticed (`max_failures` silent
    /// windows) and replaced (a connect attempt) before the command goes out:
    /// a healthy link returns as soon as the answer comes.
    async fn flush(&mut self) -> Result<(), LinkError> {
        let seq = self.seq;
        let t = self.timing;
        let limit = t.write + t.first_answer + t.read * t.max_failures + t.connect;
        let answers = self.answers_stop;
        let delivered = move |s: &LinkStatus| {
            if answers {
                s.acked_seq >= seq
            } else {
                s.written_seq >= seq
            }
        };
        if self.wait_status(limit, delivered).await {
            Ok(())
        } else {
            Err(LinkError::NotDelivered {
                robot: self.robot.clone(),
                within: limit,
            })
        }
    }
}

/// What a command becomes on the wire.
pub fn wire_of(command: &Command) -> Wire {
    match command {
        // Wheel speeds are already within the model's limit (±1100 at most).
        Command::Drive(WheelCommand { left, right, .. }) => Wire::Speeds {
            left: (*left).clamp(i16::MIN.into(), i16::MAX.into()) as i16,
            right: (*right).clamp(i16::MIN.into(), i16::MAX.into()) as i16,
        },
        Command::Stop(_) => Wire::Stop,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::protocol::codec;
    use crate::link::Protocol;
    use std::sync::atomic::{AtomicU64, Ordering};

    /// A robot whose connection opens and then drops at once, every time.
    struct Flaky {
        connects: Arc<AtomicU64>,
    }

    struct Dropping;

    #[async_trait::async_trait]
    impl Transport for Dropping {
        async fn write_all(&mut self, _bytes: &[u8]) -> std::io::Result<()> {
            Ok(())
        }
        async fn read(&mut self, _buf: &mut [u8]) -> std::io::Result<usize> {
            Ok(0)
        }
    }

    #[async_trait::async_trait]
    impl Connector for Flaky {
        async fn connect(&self) -> std::io::Result<Box<dyn Transport>> {
            self.connects.fetch_add(1, Ordering::Relaxed);
            Ok(Box::new(Dropping))
        }
        fn describe(&self) -> String {
            "flaky".into()
        }
    }

    #[tokio::test(start_paused = true)]
    async fn the_back_off_grows_across_connections_that_drop_at_once() {
        let connects = Arc::new(AtomicU64::new(0));
        let timing = Timing::default();
        let link = ManagedLink::spawn(
            "flaky",
            Arc::new(Flaky {
                connects: connects.clone(),
            }),
            codec(Protocol::Epuck1Ascii),
            timing,
        );
        tokio::time::sleep(Duration::from_secs(20)).await;
        let n = connects.load(Ordering::Relaxed);
        // Doubling from 100 ms to 5 s (±50 %): about 8 attempts in 20 s; a
        // back-off reset on every connect would make ~200.
        assert!((5..=14).contains(&n), "{n} connects in 20 s");
        link.close().await;
    }
}
