//! Shutdown signalling in the style of mini-redis `shutdown.rs`: a broadcast
//! channel tells every task to stop, and a completion channel (an mpsc whose
//! senders the tasks hold) tells the main task when all of them are done.
//!
//! The first SIGINT/SIGTERM asks for a graceful stop (robots are sent stop,
//! links flushed within a bound); a second one escalates to immediate (stop
//! is still sent first, but nothing is waited for).

use tokio::sync::{broadcast, mpsc};

/// How urgently to stop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum ShutdownKind {
    /// Stop robots, flush links (bounded), close, exit 0.
    Graceful,
    /// Stop robots and exit without waiting for flushes.
    Immediate,
}

/// Listens for the shutdown broadcast.
#[derive(Debug)]
pub struct Shutdown {
    kind: Option<ShutdownKind>,
    notify: broadcast::Receiver<ShutdownKind>,
}

impl Shutdown {
    /// Wrap a receiver of the shutdown broadcast.
    pub fn new(notify: broadcast::Receiver<ShutdownKind>) -> Self {
        Self { kind: None, notify }
    }

    /// The strongest shutdown requested so far.
    pub fn kind(&self) -> Option<ShutdownKind> {
        self.kind
    }

    /// Check for a request without waiting.
    pub fn poll(&mut self) -> Option<ShutdownKind> {
        while let Ok(k) = self.notify.try_recv() {
            self.kind = self.kind.max(Some(k));
        }
        self.kind
    }

    /// Wait for the next request (returns at once if one already arrived and
    /// was not yet observed through `recv`).
    pub async fn recv(&mut self) -> ShutdownKind {
        match self.notify.recv().await {
            Ok(k) => {
                self.kind = self.kind.max(Some(k));
                k
            }
            // Sender gone or lagged: treat as an immediate stop.
            Err(_) => {
                self.kind = Some(ShutdownKind::Immediate);
                ShutdownKind::Immediate
            }
        }
    }
}

/// The sending side: the broadcast plus the completion channel.
#[derive(Debug)]
pub struct ShutdownController {
    notify: broadcast::Sender<ShutdownKind>,
    complete_tx: Option<mpsc::Sender<()>>,
    complete_rx: mpsc::Receiver<()>,
}

impl Default for ShutdownController {
    fn default() -> Self {
        Self::new()
    }
}

impl ShutdownController {
    /// A new controller.
    pub fn new() -> Self {
        let (notify, _) = broadcast::channel(4);
        let (tx, rx) = mpsc::channel(1);
        Self {
            notify,
            complete_tx: Some(tx),
            complete_rx: rx,
        }
    }

    /// A listener for a task, and the token the task drops when it is done.
    pub fn subscribe(&self) -> (Shutdown, mpsc::Sender<()>) {
        (
            Shutdown::new(self.notify.subscribe()),
            self.complete_tx.clone().expect("subscribe before wait"),
        )
    }

    /// A sender that can trigger shutdown (signals, fatal errors, tests).
    pub fn trigger(&self) -> broadcast::Sender<ShutdownKind> {
        self.notify.clone()
    }

    /// Wait until every subscribed task has dropped its completion token.
    pub async fn wait(mut self) {
        drop(self.complete_tx.take());
        let _ = self.complete_rx.recv().await;
    }
}

/// Forward SIGINT/SIGTERM: the first as graceful, later ones as immediate.
///
/// The handlers are installed before this returns (it must be called within
/// a tokio runtime), so a signal that comes at once is not lost to the
/// default action.
pub fn spawn_signal_listener(trigger: broadcast::Sender<ShutdownKind>) {
    use tokio::signal::unix::{signal, SignalKind};
    let streams = (signal(SignalKind::interrupt()), signal(SignalKind::terminate()));
    let (mut int, mut term) = match streams {
        (Ok(int), Ok(term)) => (int, term),
        (Err(e), _) | (_, Err(e)) => {
            tracing::error!(error = %e, "cannot listen for SIGINT/SIGTERM");
            return;
        }
    };
    tokio::spawn(async move {
        let mut count = 0u32;
        loop {
            tokio::select! {
                _ = int.recv() => {}
                _ = term.recv() => {}
            }
            count += 1;
            let kind = if count == 1 {
                tracing::warn!("signal received: stopping robots and shutting down (repeat to skip waiting)");
                ShutdownKind::Graceful
            } else {
                tracing::warn!("second signal: shutting down immediately");
                ShutdownKind::Immediate
            };
            let _ = trigger.send(kind);
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn broadcast_reaches_tasks_and_wait_returns_when_done() {
        let ctl = ShutdownController::new();
        let (mut sd, done) = ctl.subscribe();
        let trigger = ctl.trigger();
        let task = tokio::spawn(async move {
            let k = sd.recv().await;
            drop(done);
            k
        });
        trigger.send(ShutdownKind::Graceful).unwrap();
        ctl.wait().await;
        assert_eq!(task.await.unwrap(), ShutdownKind::Graceful);
    }
}
