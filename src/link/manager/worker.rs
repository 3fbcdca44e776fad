//! One robot's link task: connect, serve the connection (commands out as they
//! come, answers matched to them, silence judged per window), reconnect with
//! back-off. The rules are described in [`super`].

use std::sync::Arc;
use std::time::Duration;

use rand::Rng;
use tokio::sync::watch;
use tokio::time::{timeout, Instant};

use super::{wire_of, Connector, LinkStatus, Slot, Timing, Transport};
use crate::link::exchange::{Event, Exchanges};
use crate::link::protocol::{Battery, Reply, Wire};
use crate::link::Command;

pub(super) struct Worker {
    pub(super) robot: String,
    pub(super) connector: Arc<dyn Connector>,
    pub(super) exchanges: Exchanges,
    pub(super) timing: Timing,
    pub(super) rx: watch::Receiver<Slot>,
    pub(super) status: watch::Sender<LinkStatus>,
    pub(super) last_battery: Option<Instant>,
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

    pub(super) async fn run(mut self) {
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
            let guardian = crate::link::guardian::Guardian::current().zip(transport.raw_fd());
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
    /// A stop cuts it short (the session may be ending, or the operator
    /// pressed e-stop): it is worth a connect attempt at once.
    async fn back_off(&mut self, delay: &mut Duration) -> bool {
        let jitter = rand::rng().random_range(0.5..1.5);
        let end = Instant::now() + delay.mul_f64(jitter);
        *delay = (*delay * 2).min(self.timing.backoff_max);
        let mut fresh = false;
        let alive = loop {
            tokio::select! {
                _ = tokio::time::sleep_until(end) => break true,
                r = self.rx.changed() => {
                    if r.is_err() {
                        break false;
                    }
                    fresh = true;
                    if matches!(self.rx.borrow().command, Some(Command::Stop(_))) {
                        break true;
                    }
                }
            }
        };
        if fresh {
            // The newest command stays marked as changed for serve().
            self.rx.mark_changed();
        }
        alive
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
                    // The robot may have missed it: the newest command again,
                    // first; a stale one becomes stop.
                    let slot = *self.rx.borrow_and_update();
                    if let Some(cmd) = slot.command {
                        let cmd = match cmd {
                            Command::Drive(_) if slot.at.elapsed() > self.timing.staleness => {
                                Command::Stop(crate::link::StopReason::Stale)
                            }
                            cmd => cmd,
                        };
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
