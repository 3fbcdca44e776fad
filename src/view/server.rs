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

use axum::extract::ws::{Message, Utf8Bytes, WebSocket, WebSocketUpgrade};
use axum::extract::{ConnectInfo, Request, State};
use axum::http::{header, HeaderValue, StatusCode};
use axum::middleware::{self, Next};
use axum::response::{Html, IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use serde::{Deserialize, Serialize};
use tokio::sync::{oneshot, watch};

use super::guard::Guard;
use super::state::{History, HistoryEntry, Scene, Snapshot};
use crate::operator::{Controls, Operator};
use crate::refusals::Refusals;

const INDEX_HTML: &str = include_str!("assets/index.html");
const APP_JS: &str = include_str!("assets/app.js");
const STYLE_CSS: &str = include_str!("assets/style.css");

/// The page runs only its own script and style, connects only back to the
/// view, and may not be framed.
const CSP: &str = "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' data:; \
                   connect-src 'self'; base-uri 'none'; form-action 'none'; frame-ancestors 'none'";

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

/// How one live view is served.
#[derive(Debug, Clone)]
pub struct ServeOptions {
    /// Address and port to listen on (port 0: any free port).
    pub addr: SocketAddr,
    /// State messages per second to each page.
    pub rate_hz: f64,
    /// The token `/ws` and `/api/*` require, if any.
    pub token: Option<String>,
    /// Further host names the `Host` header may carry.
    pub allowed_hosts: Vec<String>,
    /// WebSocket connections at once.
    pub max_connections: usize,
    /// Where refused requests are counted.
    pub refusals: Refusals,
    /// The live camera image (JPEG) the page shows, when there is one
    /// (`capture` serves the camera with what it found drawn).
    pub preview: Option<Preview>,
}

/// The latest camera image as JPEG, `None` until the first.
pub type Preview = watch::Receiver<Option<Arc<Vec<u8>>>>;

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
    /// The state, serialised once per view period for every page.
    encoded: watch::Receiver<Utf8Bytes>,
    snapshots: watch::Receiver<Arc<Snapshot>>,
    controls: Controls,
    history: Arc<std::sync::Mutex<History>>,
    guard: Guard,
    preview: Option<Preview>,
}

/// Spacing and span of the history a page gets when it connects, seconds.
const HISTORY_SPACING_S: f64 = 0.1;
const HISTORY_SPAN_S: f64 = 180.0;

/// A running live view: its own thread and runtime, so that serving pages
/// never takes time from the control task.
pub struct ViewServer {
    /// Where it listens (the actual port when port 0 was asked for).
    pub addr: SocketAddr,
    url: String,
    stop: Option<oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl ViewServer {
    /// The page's address (with its token, when it needs one).
    pub fn url(&self) -> String {
        self.url.clone()
    }

    /// Stop serving: open pages get the last state and a close, within a second.
    pub async fn stop(mut self) {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        let Some(thread) = self.thread.take() else { return };
        let joined = tokio::task::spawn_blocking(move || thread.join());
        if tokio::time::timeout(Duration::from_secs(1), joined).await.is_err() {
            tracing::warn!("live view still closing pages at exit");
        }
    }
}

/// Bind `opts.addr` and serve the live view of `scene`, streaming
/// `snapshots`, with `controls` behind the page's buttons, on a thread of
/// its own.
pub async fn serve(
    opts: ServeOptions,
    scene: Scene,
    snapshots: watch::Receiver<Arc<Snapshot>>,
    controls: Controls,
) -> Result<ViewServer, BindError> {
    let addr = opts.addr;
    let bind_err = |source| BindError { addr, source };
    let listener = std::net::TcpListener::bind(addr).map_err(bind_err)?;
    listener.set_nonblocking(true).map_err(bind_err)?;
    let local = listener.local_addr().map_err(bind_err)?;
    let guard = Guard::new(
        local,
        opts.token.clone(),
        &opts.allowed_hosts,
        opts.max_connections,
        opts.refusals.clone(),
    );
    let url = guard.page_url();
    let period = Duration::from_secs_f64(1.0 / opts.rate_hz);
    let (stop_tx, stop_rx) = oneshot::channel::<()>();
    let thread = std::thread::Builder::new()
        .name("live-view".into())
        .spawn(move || {
            let rt = match tokio::runtime::Builder::new_current_thread().enable_all().build() {
                Ok(rt) => rt,
                Err(e) => {
                    tracing::error!(error = %e, "live view: no runtime");
                    return;
                }
            };
            let served = Served {
                scene,
                snapshots,
                controls,
                guard,
                period,
                preview: opts.preview,
            };
            rt.block_on(run(listener, served, stop_rx));
        })
        .map_err(bind_err)?;
    tracing::info!(addr = %local, token = opts.token.is_some(), "live view serving");
    Ok(ViewServer {
        addr: local,
        url,
        stop: Some(stop_tx),
        thread: Some(thread),
    })
}

/// What one view serves.
struct Served {
    scene: Scene,
    snapshots: watch::Receiver<Arc<Snapshot>>,
    controls: Controls,
    guard: Guard,
    period: Duration,
    preview: Option<Preview>,
}

/// The view's runtime: the encoder, the history and the HTTP server.
async fn run(listener: std::net::TcpListener, served: Served, stop: oneshot::Receiver<()>) {
    let Served {
        scene,
        snapshots,
        controls,
        guard,
        period,
        preview,
    } = served;
    let listener = match tokio::net::TcpListener::from_std(listener) {
        Ok(l) => l,
        Err(e) => {
            tracing::error!(error = %e, "live view: cannot listen");
            return;
        }
    };
    let history = Arc::new(std::sync::Mutex::new(History::new(HISTORY_SPACING_S, HISTORY_SPAN_S)));
    tokio::spawn(keep_history(snapshots.clone(), history.clone()));
    let (encoded_tx, encoded) = watch::channel(encode(&Outgoing::State(&snapshots.borrow().clone())));
    tokio::spawn(encode_states(snapshots.clone(), encoded_tx, period));
    let state = AppState {
        scene: Arc::new(scene),
        encoded,
        snapshots,
        controls,
        history,
        guard: guard.clone(),
        preview,
    };
    let app = router(state).into_make_service_with_connect_info::<SocketAddr>();
    let server = axum::serve(listener, app).with_graceful_shutdown(async {
        let _ = stop.await;
    });
    if let Err(e) = server.await {
        tracing::error!(error = %e, "live view server failed");
    }
    // The pages' streams run on this runtime: let them send the session's
    // last state and their close before it goes.
    let _ = tokio::time::timeout(Duration::from_millis(900), guard.drained()).await;
}

/// Serialise the state once per period for every page; ends (closing the
/// pages' streams) after the session's last state.
async fn encode_states(
    mut snapshots: watch::Receiver<Arc<Snapshot>>,
    encoded: watch::Sender<Utf8Bytes>,
    period: Duration,
) {
    let mut every = tokio::time::interval(period);
    every.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut dirty = true;
    loop {
        tokio::select! {
            _ = every.tick() => {
                // Unchanged state is sent again (the page shows the rate), not re-serialised.
                if dirty {
                    let s = snapshots.borrow_and_update().clone();
                    encoded.send_replace(encode(&Outgoing::State(&s)));
                    dirty = false;
                } else {
                    encoded.send_modify(|_| {});
                }
            }
            closed = snapshots.changed() => match closed {
                Ok(()) => dirty = true,
                Err(_) => {
                    let s = snapshots.borrow().clone();
                    encoded.send_replace(encode(&Outgoing::State(&s)));
                    return;
                }
            },
        }
    }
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
        .route("/api/camera.jpg", get(camera_image))
        .route("/ws", get(ws))
        .layer(middleware::from_fn_with_state(state.clone(), guarded))
        .with_state(state)
}

/// The latest camera image: 404 when the view has none, 503 before the first.
async fn camera_image(State(app): State<AppState>) -> Response {
    let Some(preview) = &app.preview else {
        return (StatusCode::NOT_FOUND, "this view has no camera image").into_response();
    };
    let latest = preview.borrow().clone();
    match latest {
        Some(jpeg) => (
            [
                (header::CONTENT_TYPE, "image/jpeg"),
                (header::CACHE_CONTROL, "no-store"),
            ],
            jpeg.as_ref().clone(),
        )
            .into_response(),
        None => (StatusCode::SERVICE_UNAVAILABLE, "no camera image yet").into_response(),
    }
}

/// Every request: the guard's checks first, the security headers on every answer.
async fn guarded(
    State(s): State<AppState>,
    ConnectInfo(peer): ConnectInfo<SocketAddr>,
    request: Request,
    next: Next,
) -> Response {
    let mut response = match s.guard.check(peer, request.uri(), request.headers()) {
        Ok(()) => next.run(request).await,
        Err(refused) => (refused.status, format!("refused: {}\n", refused.reason)).into_response(),
    };
    let h = response.headers_mut();
    h.insert(header::CONTENT_SECURITY_POLICY, HeaderValue::from_static(CSP));
    h.insert(header::X_CONTENT_TYPE_OPTIONS, HeaderValue::from_static("nosniff"));
    h.insert(header::X_FRAME_OPTIONS, HeaderValue::from_static("DENY"));
    // The page's URL may carry the token: never send it elsewhere.
    h.insert(header::REFERRER_POLICY, HeaderValue::from_static("no-referrer"));
    response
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

async fn control(
    State(s): State<AppState>,
    ConnectInfo(peer): ConnectInfo<SocketAddr>,
    msg: Result<Json<ControlMsg>, axum::extract::rejection::JsonRejection>,
) -> Response {
    let result = match msg {
        Ok(Json(msg)) => apply(&s.controls, msg, "http"),
        Err(e) => Err(format!("not a control message: {}", e.body_text())),
    };
    match result {
        Ok(()) => Json(serde_json::json!({ "ok": true })).into_response(),
        Err(e) => {
            s.guard.refuse_control(peer, &e);
            (StatusCode::BAD_REQUEST, Json(serde_json::json!({ "error": e }))).into_response()
        }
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

async fn ws(
    upgrade: WebSocketUpgrade,
    ConnectInfo(peer): ConnectInfo<SocketAddr>,
    State(s): State<AppState>,
) -> Response {
    let permit = match s.guard.connection(peer) {
        Ok(p) => p,
        Err(refused) => return (refused.status, "refused: too many live-view connections\n").into_response(),
    };
    upgrade
        .max_message_size(MAX_CONTROL_MESSAGE)
        .max_frame_size(MAX_CONTROL_MESSAGE)
        .on_upgrade(move |socket| async move {
            stream(socket, s, peer).await;
            drop(permit);
        })
}

/// The largest message a page may send (a control message is ~60 bytes).
const MAX_CONTROL_MESSAGE: usize = 4096;

/// A page that takes longer than this to take one message is dropped, so
/// that pages that never read cannot hold every connection.
const SEND_TIMEOUT: Duration = Duration::from_secs(2);

/// Send one message; false when the page is gone or too slow.
async fn send(socket: &mut WebSocket, msg: Message) -> bool {
    matches!(tokio::time::timeout(SEND_TIMEOUT, socket.send(msg)).await, Ok(Ok(())))
}

fn encode(msg: &Outgoing<'_>) -> Utf8Bytes {
    serde_json::to_string(msg).unwrap_or_default().into()
}

/// One page's connection: the scene, then the state at the view's rate,
/// while control messages come the other way. Ends when the page goes or
/// the session does (after sending its last state).
async fn stream(mut socket: WebSocket, mut s: AppState, peer: SocketAddr) {
    if !send(&mut socket, Message::Text(encode(&Outgoing::Scene(&s.scene)))).await {
        return;
    }
    let entries = match s.history.lock() {
        Ok(h) => h.entries().cloned().collect(),
        Err(_) => Vec::new(),
    };
    if !send(&mut socket, Message::Text(encode(&Outgoing::History { entries }))).await {
        return;
    }
    loop {
        tokio::select! {
            changed = s.encoded.changed() => {
                let state = s.encoded.borrow_and_update().clone();
                if !send(&mut socket, Message::Text(state)).await {
                    return;
                }
                if changed.is_err() {
                    // The session is over: that was its last state.
                    let _ = send(&mut socket, Message::Close(None)).await;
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
                    s.guard.refuse_control(peer, &message);
                    if !send(&mut socket, Message::Text(encode(&Outgoing::Error { message }))).await {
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

    fn controls() -> Controls {
        let text = "[arena]\nwidth = 2.0\nheight = 1.0\n[camera]\nsource = \"x.avi\"\n\
                    [[teams]]\nname = \"A\"\ngoal = [1.0, 0.5]\n\
                    [[robots]]\nname = \"a\"\ntag = 0\nteam = \"A\"\n";
        let s = crate::config::parse(text, std::path::Path::new("t.toml"), &Default::default()).unwrap();
        Controls::new(&s)
    }

    use proptest::prelude::*;

    fn page_text() -> impl Strategy<Value = String> {
        prop_oneof![
            "\\PC{0,80}".prop_map(String::from),
            (0usize..4, proptest::num::f64::ANY, proptest::num::f64::ANY)
                .prop_map(|(team, x, y)| format!("{{\"op\":\"goal\",\"team\":{team},\"x\":{x:e},\"y\":{y:e}}}")),
            Just("{\"op\":\"goal\",\"team\":0,\"x\":1e400,\"y\":0.5}".to_string()),
        ]
    }

    proptest::proptest! {
        /// Whatever a page sends: parsed or refused, never a panic; a goal
        /// only ever lands inside the arena.
        #[test]
        fn any_control_message_is_parsed_or_refused(
            text in page_text()
        ) {
            let c = controls();
            if let Ok(msg) = serde_json::from_str::<ControlMsg>(&text) {
                let _ = apply(&c, msg, "test");
            }
            let goals = c.inputs().goals.borrow().clone();
            for g in goals {
                proptest::prop_assert!((0.0..=2.0).contains(&g[0]) && (0.0..=1.0).contains(&g[1]), "{g:?}");
            }
        }
    }
}
