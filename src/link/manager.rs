//! The link manager: one task per robot between the control loop and a
//! byte transport (serial tty, RFCOMM socket, BLE characteristic).
//!
//! - **Latest command wins.** The control loop's [`ManagedLink::send`] puts
//!   the command in a `watch` channel and returns at once; the robot's task
//!   takes the newest value when it is ready, so a slow link skips stale
//!   commands instead of queueing them.
//! - **Timeouts.** Every connect, write and read has its own.
//! - **Reconnects** with exponential back-off and jitter. After a reconnect
//!   the newest command is sent only if it is younger than the staleness
//!   limit; otherwise the robot is sent stop.
//! - **Isolation.** Each robot has its own task: one that never connects or
//!   keeps dropping does not delay the others.
//! - **Status** per robot ([`LinkStatus`]) in a `watch` channel, for the
//!   runtime's summary and the live view.

use std::sync::Arc;
use std::time::Duration;

use rand::Rng;
use tokio::sync::watch;
use tokio::time::{timeout, Instant};

use super::protocol::{Codec, Reply, Wire};
use super::{Command, Link, LinkError, Outgoing};
use crate::drive::WheelCommand;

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
}

/// A transport over any async byte stream (a tty, an RFCOMM socket):
/// writes are flushed at once, so a command leaves when it is written.
pub struct StreamTransport<S>(pub S);

#[async_trait::async_trait]
impl<S: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin + Send> Transport for StreamTransport<S> {
    async fn write_all(&mut self, bytes: &[u8]) -> std::io::Result<()> {
        use tokio::io::AsyncWriteExt;
        self.0.write_all(bytes).await?;
        self.0.flush().await
    }

    async fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        use tokio::io::AsyncReadExt;
        self.0.read(buf).await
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
    /// Per read (waiting for an acknowledgement).
    pub read: Duration,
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
            staleness: Duration::from_millis(100),
            backoff_min: Duration::from_millis(100),
            backoff_max: Duration::from_secs(5),
            battery_every: Duration::from_secs(10),
        }
    }
}

/// What one robot's link is doing, for summaries and the live view.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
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
    /// Writes or reads that timed out.
    pub timeouts: u64,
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
    /// Battery as the firmware reports it.
    pub battery: Option<u32>,
    /// Sequence number of the last command written (see [`ManagedLink::flush`]).
    pub written_seq: u64,
    /// The last error, for reports.
    pub last_error: Option<String>,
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
    flush_timeout: Duration,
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
        let worker = Worker {
            robot: robot.to_string(),
            connector,
            codec,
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
            flush_timeout: timing.write + timing.read,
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

    /// Wait until the newest command was written, within the write and read timeouts.
    async fn flush(&mut self) -> Result<(), LinkError> {
        let seq = self.seq;
        let limit = self.flush_timeout;
        if self.wait_status(limit, |s| s.written_seq >= seq).await {
            Ok(())
        } else {
            Err(LinkError::Timeout {
                robot: self.robot.clone(),
                timeout: limit,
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

struct Worker {
    robot: String,
    connector: Arc<dyn Connector>,
    codec: Box<dyn Codec>,
    timing: Timing,
    rx: watch::Receiver<Slot>,
    status: watch::Sender<LinkStatus>,
    last_battery: Option<Instant>,
}

/// Why a connection ended.
enum Ended {
    /// The control loop is gone: stop the task.
    Closed,
    /// The transport failed: reconnect.
    Failed,
}

impl Worker {
    fn update(&self, f: impl FnOnce(&mut LinkStatus)) {
        self.status.send_modify(f);
    }

    async fn run(mut self) {
        let mut delay = self.timing.backoff_min;
        loop {
            let attempt = timeout(self.timing.connect, self.connector.connect()).await;
            let transport = match attempt {
                Ok(Ok(t)) => t,
                Ok(Err(e)) => {
                    self.failed_connect(e.to_string());
                    if !self.back_off(&mut delay).await {
                        return;
                    }
                    continue;
                }
                Err(_) => {
                    self.failed_connect(format!("connect timed out after {:?}", self.timing.connect));
                    if !self.back_off(&mut delay).await {
                        return;
                    }
                    continue;
                }
            };
            delay = self.timing.backoff_min;
            self.update(|s| {
                s.connected = true;
                s.connects += 1;
            });
            tracing::info!(robot = %self.robot, target = %self.connector.describe(), "link connected");
            let ended = self.serve(transport).await;
            self.update(|s| s.connected = false);
            match ended {
                Ended::Closed => return,
                Ended::Failed => {
                    tracing::warn!(robot = %self.robot, "link dropped; reconnecting");
                    if !self.back_off(&mut delay).await {
                        return;
                    }
                }
            }
        }
    }

    fn failed_connect(&self, error: String) {
        tracing::warn!(robot = %self.robot, target = %self.connector.describe(), %error, "connect failed");
        self.update(|s| {
            s.connect_failures += 1;
            s.last_error = Some(error);
        });
    }

    /// Sleep for the back-off with jitter; false if the control loop went away.
    async fn back_off(&mut self, delay: &mut Duration) -> bool {
        let jitter = rand::rng().random_range(0.5..1.5);
        let wait = delay.mul_f64(jitter);
        *delay = (*delay * 2).min(self.timing.backoff_max);
        tokio::select! {
            _ = tokio::time::sleep(wait) => true,
            // Keep the newest command waiting, but notice a closed channel.
            r = self.rx.changed() => {
                if r.is_err() {
                    return false;
                }
                // A new command arrived; it stays marked as changed for serve().
                self.rx.mark_changed();
                tokio::time::sleep(wait).await;
                true
            }
        }
    }

    /// Serve one connection until it fails or the control loop closes.
    async fn serve(&mut self, mut t: Box<dyn Transport>) -> Ended {
        // First, the command waiting (if any), replaced by stop when stale.
        let first = *self.rx.borrow_and_update();
        if let Some(cmd) = first.command {
            let cmd = if first.at.elapsed() > self.timing.staleness {
                self.update(|s| s.stale_replaced += 1);
                tracing::info!(robot = %self.robot, age_ms = first.at.elapsed().as_millis() as u64, "stale command replaced by stop");
                Command::Stop(crate::link::StopReason::Stale)
            } else {
                cmd
            };
            if !self.exchange(&mut *t, &wire_of(&cmd), first.seq).await || !self.battery(&mut *t).await {
                return Ended::Failed;
            }
        }
        loop {
            if self.rx.changed().await.is_err() {
                return Ended::Closed;
            }
            let slot = *self.rx.borrow_and_update();
            let Some(cmd) = slot.command else { continue };
            if !self.exchange(&mut *t, &wire_of(&cmd), slot.seq).await || !self.battery(&mut *t).await {
                return Ended::Failed;
            }
        }
    }

    /// After a command: ask for the battery when it is due (and the protocol
    /// can); false when the connection must be re-established.
    async fn battery(&mut self, t: &mut dyn Transport) -> bool {
        let due = self
            .last_battery
            .is_none_or(|b| b.elapsed() >= self.timing.battery_every);
        if !(due && self.codec.expects_reply(&Wire::Battery)) {
            return true;
        }
        self.last_battery = Some(Instant::now());
        self.exchange(t, &Wire::Battery, 0).await
    }

    /// Write one command and wait for its acknowledgement; false when the
    /// connection must be re-established.
    async fn exchange(&mut self, t: &mut dyn Transport, wire: &Wire, seq: u64) -> bool {
        let bytes = self.codec.encode(wire);
        let started = Instant::now();
        match timeout(self.timing.write, t.write_all(&bytes)).await {
            Ok(Ok(())) => {}
            Ok(Err(e)) => {
                self.io_error(format!("write failed: {e}"));
                return false;
            }
            Err(_) => {
                self.timed_out(format!("write timed out after {:?}", self.timing.write));
                return false;
            }
        }
        self.update(|s| {
            s.written += u64::from(seq > 0);
            s.written_seq = s.written_seq.max(seq);
        });
        if !self.codec.expects_reply(wire) {
            return true;
        }
        let deadline = started + self.timing.read;
        let mut buf = [0u8; 256];
        loop {
            let n = match tokio::time::timeout_at(deadline, t.read(&mut buf)).await {
                Ok(Ok(0)) => {
                    self.io_error("connection closed by the robot".into());
                    return false;
                }
                Ok(Ok(n)) => n,
                Ok(Err(e)) => {
                    self.io_error(format!("read failed: {e}"));
                    return false;
                }
                Err(_) => {
                    self.timed_out(format!("no acknowledgement within {:?}", self.timing.read));
                    return false;
                }
            };
            let mut acked = false;
            for reply in self.codec.decode(&buf[..n]) {
                match reply {
                    Reply::Malformed(why) => {
                        tracing::warn!(robot = %self.robot, reply = %why, "malformed reply");
                        self.update(|s| s.malformed += 1);
                    }
                    Reply::Battery(v) => {
                        self.update(|s| s.battery = Some(v));
                        acked |= matches!(wire, Wire::Battery);
                    }
                    r if r.acknowledges(wire) => acked = true,
                    // A late answer to an earlier command: not this one's.
                    _ => {}
                }
            }
            if acked {
                let rtt = started.elapsed();
                self.update(|s| {
                    s.acked += u64::from(seq > 0);
                    s.last_ack = Some(Instant::now());
                    s.rtt = Some(rtt);
                });
                return true;
            }
        }
    }

    fn io_error(&self, e: String) {
        tracing::warn!(robot = %self.robot, error = %e, "link error");
        self.update(|s| {
            s.io_errors += 1;
            s.last_error = Some(e);
        });
    }

    fn timed_out(&self, e: String) {
        tracing::warn!(robot = %self.robot, error = %e, "link timeout");
        self.update(|s| {
            s.timeouts += 1;
            s.last_error = Some(e);
        });
    }
}
