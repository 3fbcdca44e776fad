//! The live view's HTTP server (axum): the embedded page, the state stream
//! on `/ws`, and the controls.
//!
//! | route              | what                                                     |
//! |--------------------|----------------------------------------------------------|
//! | `GET /`            | the page (`index.html`, `app.js`, `style.css`, embedded) |
//! | `GET /ws`          | WebSocket: a `scene` message, then `state` at `rate_hz`; |
//! |                    | accepts control messages                                 |
//! | `GET /api/scene`   | the scene as JSON                                        |
//! | `GET /api/state`   | the latest snapshot as JSON                              |
//! | `POST /api/control`| one control message (JSON), for scripts                  |
//!
//! A control message is `{"op": "pause" | "resume" | "estop" | "release"}` or
//! `{"op": "goal", "team": 0, "x": 0.4, "y": 0.3}`.

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::State;
use axum::http::{header, StatusCode};
use axum::response::{Html, IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use serde::{Deserialize, Serialize};
use tokio::sync::{oneshot, watch};

use super::state::{History, HistoryEntry, Scene, Snapshot};
use crate::operator::{Controls, Operator};

const INDEX_HTML: &str = include_str!("assets/index.html");
const APP_JS: &str = include_str!("assets/app.js");
const STYLE_CSS: &str = include_str!("assets/style.css");

/// Why the live view could not start.
#[derive(Debug, thiserror::Error)]
#[error("live view: cannot listen on {addr}: {source}")]
pub struct BindError {
    /// The address asked for.
    pub addr: SocketAddr,
    /// The socket error.
    #[source]
    pub source: std::io::Error,
}

/// One control message from the page (or `POST /api/control`).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(tag = "op", rename_all = "kebab-case", deny_unknown_fields)]
pub enum ControlMsg {
    /// Stop every robot until resumed.
    Pause,
    /// Continue after a pause.
    Resume,
    /// E-stop: stop every robot and hold.
    Estop,
    /// Release the e-stop.
    Release,
    /// Move a team's goal.
    Goal {
        /// Team index.
        team: usize,
        /// Floor x, metres.
        x: f64,
        /// Floor y, metres.
        y: f64,
    },
}

/// What the server sends on the WebSocket.
#[derive(Serialize)]
#[serde(tag = "type", rename_all = "lowercase")]
enum Outgoing<'a> {
    Scene(&'a Scene),
    State(&'a Snapshot),
    History { entries: Vec<HistoryEntry> },
    Error { message: String },
}

#[derive(Clone)]
struct AppState {
    scene: Arc<Scene>,
    snapshots: watch::Receiver<Arc<Snapshot>>,
    controls: Controls,
    period: Duration,
    history: Arc<std::sync::Mutex<History>>,
}

/// Spacing and span of the history a page gets when it connects, seconds.
const HISTORY_SPACING_S: f64 = 0.1;
const HISTORY_SPAN_S: f64 = 180.0;

/// A running live view.
pub struct ViewServer {
    /// Where it listens (the actual port when port 0 was asked for).
    pub addr: SocketAddr,
    stop: Option<oneshot::Sender<()>>,
    task: tokio::task::JoinHandle<()>,
}

impl ViewServer {
    /// The page's address.
    pub fn url(&self) -> String {
        format!("http://{}/", self.addr)
    }

    /// Stop serving: open pages get the last state and a close, within a second.
    pub async fn stop(mut self) {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        if tokio::time::timeout(Duration::from_secs(1), &mut self.task)
            .await
            .is_err()
        {
            self.task.abort();
        }
    }
}

/// Bind `addr` and serve the live view of `scene`, streaming `snapshots`,
/// with `controls` behind the page's buttons.
pub async fn serve(
    addr: SocketAddr,
    scene: Scene,
    snapshots: watch::Receiver<Arc<Snapshot>>,
    controls: Controls,
) -> Result<ViewServer, BindError> {
    let listener = tokio::net::TcpListener::bind(addr)
        .await
        .map_err(|source| BindError { addr, source })?;
    let local = listener.local_addr().map_err(|source| BindError { addr, source })?;
    let period = Duration::from_secs_f64(1.0 / scene.rate_hz);
    let history = Arc::new(std::sync::Mutex::new(History::new(HISTORY_SPACING_S, HISTORY_SPAN_S)));
    tokio::spawn(keep_history(snapshots.clone(), history.clone()));
    let app = router(AppState {
        scene: Arc::new(scene),
        snapshots,
        controls,
        period,
        history,
    });
    let (stop_tx, stop_rx) = oneshot::channel::<()>();
    let task = tokio::spawn(async move {
        let server = axum::serve(listener, app).with_graceful_shutdown(async {
            let _ = stop_rx.await;
        });
        if let Err(e) = server.await {
            tracing::error!(error = %e, "live view server failed");
        }
    });
    tracing::info!(addr = %local, "live view serving");
    Ok(ViewServer {
        addr: local,
        stop: Some(stop_tx),
        task,
    })
}

/// Sample the snapshots into the history until the session ends.
async fn keep_history(mut snapshots: watch::Receiver<Arc<Snapshot>>, history: Arc<std::sync::Mutex<History>>) {
    while snapshots.changed().await.is_ok() {
        let s = snapshots.borrow_and_update().clone();
        if let Ok(mut h) = history.lock() {
            h.observe(&s);
        }
    }
}

fn router(state: AppState) -> Router {
    Router::new()
        .route("/", get(|| async { Html(INDEX_HTML) }))
        .route(
            "/app.js",
            get(|| async { asset("text/javascript; charset=utf-8", APP_JS) }),
        )
        .route(
            "/style.css",
            get(|| async { asset("text/css; charset=utf-8", STYLE_CSS) }),
        )
        .route("/api/scene", get(scene))
        .route("/api/state", get(current))
        .route("/api/control", post(control))
        .route("/ws", get(ws))
        .with_state(state)
}

fn asset(kind: &'static str, body: &'static str) -> Response {
    (
        [(header::CONTENT_TYPE, kind), (header::CACHE_CONTROL, "no-cache")],
        body,
    )
        .into_response()
}

async fn scene(State(s): State<AppState>) -> Json<Scene> {
    Json((*s.scene).clone())
}

async fn current(State(s): State<AppState>) -> Json<Snapshot> {
    Json((**s.snapshots.borrow()).clone())
}

async fn control(State(s): State<AppState>, Json(msg): Json<ControlMsg>) -> Response {
    match apply(&s.controls, msg, "http") {
        Ok(()) => Json(serde_json::json!({ "ok": true })).into_response(),
        Err(e) => (StatusCode::BAD_REQUEST, Json(serde_json::json!({ "error": e }))).into_response(),
    }
}

/// Apply a control message; `from` is where it came from, for the log.
pub fn apply(controls: &Controls, msg: ControlMsg, from: &str) -> Result<(), String> {
    match msg {
        ControlMsg::Pause => controls.apply(Operator::Pause, from),
        ControlMsg::Resume => controls.apply(Operator::Resume, from),
        ControlMsg::Estop => controls.apply(Operator::EStop, from),
        ControlMsg::Release => controls.apply(Operator::Release, from),
        ControlMsg::Goal { team, x, y } => return controls.set_goal(team, x, y, from),
    }
    Ok(())
}

async fn ws(upgrade: WebSocketUpgrade, State(s): State<AppState>) -> Response {
    upgrade.on_upgrade(move |socket| stream(socket, s))
}

fn text(msg: &Outgoing<'_>) -> Message {
    Message::Text(serde_json::to_string(msg).unwrap_or_default().into())
}

/// One page's connection: the scene, then the state at the view's rate,
/// while control messages come the other way. Ends when the page goes or
/// the session does (after sending its last state).
async fn stream(mut socket: WebSocket, mut s: AppState) {
    if socket.send(text(&Outgoing::Scene(&s.scene))).await.is_err() {
        return;
    }
    let entries = match s.history.lock() {
        Ok(h) => h.entries().cloned().collect(),
        Err(_) => Vec::new(),
    };
    if socket.send(text(&Outgoing::History { entries })).await.is_err() {
        return;
    }
    let mut every = tokio::time::interval(s.period);
    every.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    loop {
        tokio::select! {
            _ = every.tick() => {
                let snapshot = s.snapshots.borrow().clone();
                if socket.send(text(&Outgoing::State(&snapshot))).await.is_err() {
                    return;
                }
            }
            closed = s.snapshots.changed() => {
                if closed.is_err() {
                    // The session is over: its last state, then goodbye.
                    let snapshot = s.snapshots.borrow().clone();
                    let _ = socket.send(text(&Outgoing::State(&snapshot))).await;
                    let _ = socket.send(Message::Close(None)).await;
                    return;
                }
            }
            incoming = socket.recv() => {
                let reply = match incoming {
                    Some(Ok(Message::Text(t))) => match serde_json::from_str::<ControlMsg>(&t) {
                        Ok(msg) => apply(&s.controls, msg, "live view").err(),
                        Err(e) => Some(format!("not a control message: {e}")),
                    },
                    Some(Ok(Message::Close(_))) | None | Some(Err(_)) => return,
                    Some(Ok(_)) => None,
                };
                if let Some(message) = reply {
                    tracing::warn!(error = %message, "live view control refused");
                    if socket.send(text(&Outgoing::Error { message })).await.is_err() {
                        return;
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn control_messages_parse() {
        let m: ControlMsg = serde_json::from_str(r#"{"op":"goal","team":1,"x":0.4,"y":0.3}"#).unwrap();
        assert_eq!(
            m,
            ControlMsg::Goal {
                team: 1,
                x: 0.4,
                y: 0.3
            }
        );
        let m: ControlMsg = serde_json::from_str(r#"{"op":"estop"}"#).unwrap();
        assert_eq!(m, ControlMsg::Estop);
        assert!(serde_json::from_str::<ControlMsg>(r#"{"op":"fly"}"#).is_err());
    }
}
