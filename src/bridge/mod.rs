//! The external controller's edge: the zenoh session through which the
//! server shows each tick's world to a controller outside it (the Python
//! API, `python/swarmrig`) and takes its answer.
//!
//! | key | what | who puts it |
//! |---|---|---|
//! | `swarmrig/<lab>/controller/world` | [`WorldMsg`] (JSON), every tick, and one with `ended` at the end | server |
//! | `swarmrig/<lab>/controller/velocities` | [`VelocitiesMsg`] (JSON), naming the world's session and tick | controller |
//!
//! A tick publishes its world and, when a robot the controller drives is
//! free to move, waits for the answer to *that* tick until the deadline
//! (`controller.external.deadline_ms`). Everything that arrives is bounded
//! and checked first: at most [`MAX_ANSWER`] bytes, valid JSON of the
//! answer's shape, this session and this tick; anything else is refused,
//! counted and logged once ([`crate::refusals`]). The answer's content is
//! then the control loop's to check (`control::external::Gate`).

mod endpoint;

pub use endpoint::{access_control, keys, socket_dir, socket_path};

use std::path::PathBuf;
use std::time::{Duration, Instant};

use tokio::sync::mpsc;

use crate::config::Settings;
use crate::control::external::{VelocitiesMsg, WorldMsg, MAX_ANSWER};
use crate::refusals::Refusals;

/// Why the bridge could not open.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    /// zenoh failed.
    #[error("external controller: zenoh: {what}: {message}")]
    Zenoh {
        /// What was being done.
        what: &'static str,
        /// zenoh's message.
        message: String,
    },
    /// The socket directory or the keys are not safe to use.
    #[error("external controller: {0}")]
    Unsafe(String),
    /// Another session of the lab is listening already.
    #[error(
        "external controller: another session of lab `{lab}` is running (it listens on {}); stop it first",
        path.display()
    )]
    Busy {
        /// Lab name.
        lab: String,
        /// Its socket.
        path: PathBuf,
    },
}

impl BridgeError {
    /// Whether the error is the user's to fix (exit code 2).
    pub fn is_bad_input(&self) -> bool {
        !matches!(self, BridgeError::Zenoh { .. })
    }
}

fn zerr(what: &'static str) -> impl FnOnce(zenoh::Error) -> BridgeError {
    move |e| BridgeError::Zenoh {
        what,
        message: e.to_string(),
    }
}

/// How many answers wait unread at most; more are refused (`controller-flood`).
const QUEUE: usize = 16;

/// The server's end of the external controller's link.
pub struct Bridge {
    session: zenoh::Session,
    worlds: zenoh::pubsub::Publisher<'static>,
    answers: mpsc::Receiver<Vec<u8>>,
    _subscriber: zenoh::pubsub::Subscriber<()>,

    refusals: Refusals,
    /// This session's number: answers from an earlier session are stale.
    id: u64,
    tick: u64,
    /// A tick whose wait a hold cut short: its answer is not refused as stale.
    withdrawn: Option<u64>,
    /// An answer to this tick is being waited for.
    waiting: bool,
    last: Option<WorldMsg>,
    /// What the exchanges did, for the summary.
    pub stats: ExchangeStats,
}

/// What the exchanges did.
#[derive(Debug, Default, Clone)]
pub struct ExchangeStats {
    /// Worlds published.
    pub worlds: u64,
    /// Worlds whose answer was waited for.
    pub asked: u64,
    /// Of those, answered before the deadline.
    pub answered: u64,
    /// Of those, no longer waited for: an e-stop or pause came first.
    pub withdrawn: u64,
    /// Round trips, publish to answer, ms.
    pub round_trips: Vec<f64>,
}

impl Bridge {
    /// Listen for the external controller of `settings` (which must configure one).
    pub async fn open(settings: &Settings, refusals: Refusals) -> Result<Self, BridgeError> {
        let ext = settings
            .controller
            .external()
            .ok_or_else(|| BridgeError::Unsafe("no [controller.external] configured".into()))?;
        let (config, socket) = endpoint::server_config(&ext.endpoint, &settings.lab, settings.network.keys.as_deref())?;
        let session = zenoh::open(config).await.map_err(zerr("open session"))?;
        let (world_key, answer_key) = keys(&settings.lab);
        let worlds = session
            .declare_publisher(world_key)
            .await
            .map_err(zerr("declare publisher"))?;
        let (tx, answers) = mpsc::channel(QUEUE);
        let seen = refusals.clone();
        let subscriber = session
            .declare_subscriber(answer_key)
            .callback(move |sample| {
                let size = sample.payload().len();
                if size > MAX_ANSWER {
                    seen.refuse(
                        "controller-oversize",
                        "controller",
                        &format!("{size} bytes (at most {MAX_ANSWER})"),
                    );
                } else if tx.try_send(sample.payload().to_bytes().into_owned()).is_err() {
                    seen.refuse(
                        "controller-flood",
                        "controller",
                        &format!("more than {QUEUE} answers unread"),
                    );
                }
            })
            .await
            .map_err(zerr("declare subscriber"))?;
        let where_ = match &socket {
            Some(p) => format!("unixsock-stream/{}", p.display()),
            None => format!("{:?}", ext.endpoint),
        };
        tracing::info!(endpoint = %where_, deadline_ms = ext.deadline.as_secs_f64() * 1e3, "listening for the external controller");
        Ok(Self {
            session,
            worlds,
            answers,
            _subscriber: subscriber,
            refusals,
            id: rand::random::<u64>() >> 11,
            tick: 0,
            withdrawn: None,
            waiting: false,
            last: None,
            stats: ExchangeStats::default(),
        })
    }

    /// Publish `world` as the next tick's and, if it waits, return the
    /// controller's answer to it, or `None` once `deadline` has passed.
    pub async fn exchange(&mut self, mut world: WorldMsg, deadline: Duration) -> Option<VelocitiesMsg> {
        self.tick += 1;
        world.session = self.id;
        world.tick = self.tick;
        // Answers to earlier ticks that came too late.
        while let Ok(late) = self.answers.try_recv() {
            self.check(&late);
        }
        let started = Instant::now();
        let due = tokio::time::Instant::now() + deadline;
        self.publish(&world).await;
        let wait = world.wait;
        self.last = Some(world);
        if !wait {
            return None;
        }
        self.stats.asked += 1;
        self.waiting = true;
        let answer = loop {
            let bytes = match tokio::time::timeout_at(due, self.answers.recv()).await {
                Ok(Some(b)) => b,
                Ok(None) | Err(_) => break None,
            };
            if let Some(answer) = self.check(&bytes) {
                self.stats.answered += 1;
                self.stats.round_trips.push(started.elapsed().as_secs_f64() * 1e3);
                break Some(answer);
            }
        };
        self.waiting = false;
        answer
    }

    /// The wait for this tick's answer was given up (an e-stop or pause):
    /// not late, and an answer that still comes is dropped quietly.
    pub fn withdraw(&mut self) {
        if std::mem::take(&mut self.waiting) {
            self.stats.withdrawn += 1;
        }
        self.withdrawn = Some(self.tick);
    }

    /// An answer to this tick, or `None` (refused and counted).
    fn check(&self, bytes: &[u8]) -> Option<VelocitiesMsg> {
        let msg: VelocitiesMsg = match serde_json::from_slice(bytes) {
            Ok(m) => m,
            Err(e) => {
                self.refusals.refuse("controller-malformed", "controller", &e);
                return None;
            }
        };
        if msg.session == self.id && Some(msg.tick) == self.withdrawn {
            return None;
        }
        if msg.session != self.id || msg.tick != self.tick {
            self.refusals.refuse(
                "controller-stale",
                "controller",
                &format!(
                    "answer to tick {} of session {} while tick {} of session {} was waiting",
                    msg.tick, msg.session, self.tick, self.id
                ),
            );
            return None;
        }
        Some(msg)
    }

    async fn publish(&mut self, world: &WorldMsg) {
        let body = match serde_json::to_vec(world) {
            Ok(b) => b,
            Err(e) => {
                tracing::error!(error = %e, "world message not serialisable");
                return;
            }
        };
        if let Err(e) = self.worlds.put(body).await {
            tracing::warn!(error = %e, "world not published");
        }
        self.stats.worlds += 1;
    }

    /// Whether a controller is subscribed to the worlds.
    pub async fn connected(&self) -> bool {
        self.worlds.matching_status().await.is_ok_and(|m| m.matching())
    }

    /// Wait up to `limit` for a controller to subscribe; whether one did.
    pub async fn wait_for_controller(&self, limit: Duration) -> bool {
        let due = tokio::time::Instant::now() + limit;
        while tokio::time::Instant::now() < due {
            if self.connected().await {
                return true;
            }
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        self.connected().await
    }

    /// Tell the controller the session has ended, and close.
    pub async fn end(mut self) {
        if let Some(mut last) = self.last.take() {
            last.ended = true;
            last.wait = false;
            last.tick = self.tick + 1;
            self.publish(&last).await;
        }
        // Let the last message leave before the session closes.
        tokio::time::sleep(Duration::from_millis(20)).await;
        // zenoh removes its socket file as it closes the listener.
        let _ = self.session.close().await;
    }
}
