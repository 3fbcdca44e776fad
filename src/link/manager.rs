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

use rand::Rng;
use tokio::sync::watch;
use tokio::time::{timeout, Instant};

use super::exchange::{Event, Exchanges};
use super::protocol::{Battery, Codec, Reply, Wire};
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
        let limit = t.write + t.read * (t.max_failures + 1) + t.connect;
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
    exchanges: Exchanges,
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

/// What woke the connection's loop.
enum Wake {
    Command(Result<(), watch::error::RecvError>),
    Read(std::io::Result<usize>),
    Silence,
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
            self.update(|s| {
                s.connected = true;
                s.connects += 1;
            });
            tracing::info!(robot = %self.robot, target = %self.connector.describe(), "link connected");
            let opened = Instant::now();
            // The guardian gets a duplicate of the connection, to stop the
            // robot if this process ends without doing so itself.
            let guardian = super::guardian::Guardian::current().zip(transport.raw_fd());
            if let Some((g, fd)) = guardian {
                g.register(&self.robot, fd, &self.exchanges.stop_bytes());
            }
            let ended = self.serve(transport).await;
            if let Some((g, _)) = guardian {
                g.release(&self.robot);
            }
            self.update(|s| s.connected = false);
            // Only a connection that stayed up and answered resets the back-off:
            // one that drops right after connecting must not reconnect in a tight loop.
            let answered = self.status.borrow().last_ack.is_some_and(|a| a >= opened);
            if answered && opened.elapsed() >= self.timing.healthy_after {
                delay = self.timing.backoff_min;
            }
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
                // A stop is worth a connect attempt at once (the session may be
                // ending); anything else waits out the back-off.
                let stopping = matches!(self.rx.borrow().command, Some(Command::Stop(_)));
                if !stopping {
                    tokio::time::sleep(wait).await;
                }
                true
            }
        }
    }

    /// Serve one connection until it fails or the control loop closes.
    async fn serve(&mut self, mut t: Box<dyn Transport>) -> Ended {
        self.exchanges.connected();
        if let Some(greeting) = self.exchanges.greeting() {
            if !self.write(&mut *t, &greeting).await {
                return Ended::Failed;
            }
        }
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
            if !self.command(&mut *t, &cmd, first.seq).await {
                return Ended::Failed;
            }
        }
        let mut buf = [0u8; 256];
        loop {
            let deadline = self.exchanges.deadline();
            let wake = tokio::select! {
                biased;
                r = self.rx.changed() => Wake::Command(r),
                r = t.read(&mut buf) => Wake::Read(r),
                _ = sleep_until(deadline) => Wake::Silence,
            };
            match wake {
                Wake::Command(Err(_)) => return Ended::Closed,
                Wake::Command(Ok(())) => {
                    let slot = *self.rx.borrow_and_update();
                    if let Some(cmd) = slot.command {
                        if !self.command(&mut *t, &cmd, slot.seq).await {
                            return Ended::Failed;
                        }
                    }
                }
                Wake::Read(Ok(0)) => {
                    self.io_error("connection closed by the robot".into());
                    return Ended::Failed;
                }
                Wake::Read(Ok(n)) => self.received(&buf[..n]),
                Wake::Read(Err(e)) => {
                    self.io_error(format!("read failed: {e}"));
                    return Ended::Failed;
                }
                Wake::Silence => {
                    let failures = self.exchanges.fail(Instant::now());
                    self.timed_out(format!(
                        "no answer within {:?} ({failures} of {} failed exchanges)",
                        self.timing.read, self.timing.max_failures
                    ));
                    if failures >= self.timing.max_failures {
                        return Ended::Failed;
                    }
                    // The robot may have missed it: the newest command again, first.
                    let slot = *self.rx.borrow_and_update();
                    if let Some(cmd) = slot.command {
                        if !self.command(&mut *t, &cmd, slot.seq).await {
                            return Ended::Failed;
                        }
                    }
                }
            }
        }
    }

    /// Write a command (and the battery query after it, when due); false when
    /// the connection must be re-established.
    async fn command(&mut self, t: &mut dyn Transport, cmd: &Command, seq: u64) -> bool {
        if !self.send(t, wire_of(cmd), seq).await {
            return false;
        }
        let due = self
            .last_battery
            .is_none_or(|b| b.elapsed() >= self.timing.battery_every);
        // Only where the robot answers it (a NUS robot written without response does not).
        if due && self.exchanges.answers(&Wire::Battery) {
            self.last_battery = Some(Instant::now());
            return self.send(t, Wire::Battery, 0).await;
        }
        true
    }

    async fn send(&mut self, t: &mut dyn Transport, wire: Wire, seq: u64) -> bool {
        let (bytes, lost) = self.exchanges.send(wire, seq, Instant::now());
        if lost > 0 {
            self.update(|s| s.lost += lost as u64);
        }
        if !self.write(t, &bytes).await {
            return false;
        }
        self.update(|s| {
            s.written += u64::from(seq > 0);
            s.written_seq = s.written_seq.max(seq);
        });
        true
    }

    async fn write(&mut self, t: &mut dyn Transport, bytes: &[u8]) -> bool {
        match timeout(self.timing.write, t.write_all(bytes)).await {
            Ok(Ok(())) => true,
            Ok(Err(e)) => {
                self.io_error(format!("write failed: {e}"));
                false
            }
            Err(_) => {
                self.timed_out(format!("write timed out after {:?}", self.timing.write));
                false
            }
        }
    }

    fn received(&mut self, bytes: &[u8]) {
        for event in self.exchanges.receive(bytes, Instant::now()) {
            match event {
                Event::Answered { seq, reply, rtt, .. } => {
                    if let Reply::Battery(b) = reply {
                        self.update(|s| match b {
                            Battery::Reading { raw, percent } => {
                                s.battery = Some(raw);
                                s.battery_percent = percent;
                            }
                            Battery::Flag { ok } => s.battery_low = Some(!ok),
                        });
                    }
                    self.update(|s| {
                        if seq > 0 {
                            s.acked += 1;
                            s.acked_seq = s.acked_seq.max(seq);
                        }
                        s.last_ack = Some(Instant::now());
                        s.rtt = Some(rtt);
                    });
                }
                Event::Lost(n) => self.update(|s| s.lost += n as u64),
                Event::Malformed(why) => {
                    let first = self.status.borrow().malformed == 0;
                    if first {
                        tracing::warn!(robot = %self.robot, reply = %why, "malformed reply (counted from here on)");
                    } else {
                        tracing::debug!(robot = %self.robot, reply = %why, "malformed reply");
                    }
                    self.update(|s| s.malformed += 1);
                }
                Event::Unowned(r) => {
                    tracing::debug!(robot = %self.robot, reply = ?r, "reply that answers no waiting command");
                    self.update(|s| s.unowned += 1);
                }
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

/// Sleep until `deadline`; never, without one.
async fn sleep_until(deadline: Option<Instant>) {
    match deadline {
        Some(d) => tokio::time::sleep_until(d).await,
        None => std::future::pending().await,
    }
}
