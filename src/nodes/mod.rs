//! Camera nodes over zenoh: cameras on other computers (or other
//! processes) that capture, detect and localise, and publish the floor poses
//! they saw; the server subscribes to every configured camera and fuses
//! them ([`crate::vision::fuse`]) into the one set of tracks the control
//! loop runs on.
//!
//! Key expressions, per camera (`<lab>` is `lab.name`, `<name>` the camera's):
//!
//! | key | what | when |
//! |---|---|---|
//! | `swarmrig/<lab>/camera/<name>/poses` | [`msg::PosesMsg`] (JSON) | every frame, even with nothing seen |
//! | `swarmrig/<lab>/camera/<name>/health` | [`msg::HealthMsg`] (JSON) | every 100 ms |
//!
//! Capture times are nanoseconds on the lab's clock (UNIX time: the
//! computers' clocks must agree, as with NTP or PTP). The server notices a
//! camera that has published nothing for 500 ms and leaves it out; robots
//! only it saw then go lost.
//!
//! Networking is zenoh in peer mode over TLS with client certificates
//! (mutual TLS, [`crate::keys`]): the server listens on `network.endpoint`,
//! nodes connect to it (and listen nowhere), and scouting (multicast and
//! gossip) is off unless `network.multicast_scouting` turns it on. The
//! server's access control lets a node publish only on its own camera's
//! keys, and a camera's identity is the key it publishes on: a body naming
//! another camera is refused. Every message is checked before it is used
//! (size, the node's clock ([`clock`]), poses of configured robots only);
//! refusals are counted ([`crate::refusals`]) and logged once. What zenoh
//! refuses itself (TLS handshakes, access control) is counted from its log
//! ([`watch`]).

pub mod clock;
pub mod feed;
pub mod intake;
pub mod msg;
pub mod node;
pub mod watch;

pub use feed::CameraSummary;

use std::path::Path;

use crate::config::NetworkSettings;
use crate::keys::{Credentials, Identity};

/// Camera-node errors.
#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    /// zenoh failed (configuration, session, publisher or subscriber).
    #[error("zenoh: {what}: {message}")]
    Zenoh {
        /// What was being done.
        what: &'static str,
        /// zenoh's message.
        message: String,
    },
    /// A camera's thread could not be started.
    #[error("could not start a camera thread: {0}")]
    Thread(#[source] std::io::Error),
    /// The config has no camera of that name.
    #[error("no camera `{name}` in [[cameras]] (configured: {known})")]
    UnknownCamera {
        /// Asked for.
        name: String,
        /// Those configured.
        known: String,
    },
    /// The camera is embedded: the server runs it.
    #[error("camera `{name}` is embedded (the server runs it): set `remote = true` in its [[cameras]] entry to run it as a camera node")]
    NotRemote {
        /// Asked for.
        name: String,
    },
    /// The calibration does not belong to this camera.
    #[error("camera `{camera}`: {mismatch}")]
    SizeMismatch {
        /// Camera name.
        camera: String,
        /// What does not match.
        mismatch: crate::camera::SizeMismatch,
    },
    /// Frames, calibration or vision failed.
    #[error(transparent)]
    Vision(#[from] crate::vision::VisionError),
    /// The frame source failed.
    #[error(transparent)]
    Frames(#[from] crate::frames::FrameError),
    /// The calibration could not be read.
    #[error(transparent)]
    Camera(#[from] crate::camera::CameraError),
    /// The lab's credentials are missing or unsafe.
    #[error("camera-node credentials: {0}")]
    Credentials(#[source] crate::keys::KeyError),
}

impl NodeError {
    /// Whether the error is about bad input (exit code 2) rather than a failure.
    pub fn is_bad_input(&self) -> bool {
        match self {
            NodeError::Frames(e) => e.is_bad_input(),
            e => matches!(
                e,
                NodeError::UnknownCamera { .. }
                    | NodeError::NotRemote { .. }
                    | NodeError::SizeMismatch { .. }
                    | NodeError::Camera(_)
                    | NodeError::Credentials(_)
            ),
        }
    }
}

/// Wrap a zenoh error with what was being done.
pub(crate) fn zerr(what: &'static str) -> impl FnOnce(zenoh::Error) -> NodeError {
    move |e| NodeError::Zenoh {
        what,
        message: e.to_string(),
    }
}

/// Which end of the link a process is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Role {
    /// The server: listens on the endpoint, and lets each of the lab's
    /// remote `cameras` publish on its own keys only.
    Server {
        /// `lab.name`.
        lab: String,
        /// The remote cameras' names.
        cameras: Vec<String>,
    },
    /// The camera node of `camera`: connects to the server.
    Node {
        /// Its camera's name.
        camera: String,
    },
    /// A server whose cameras are all embedded: no network at all.
    Local,
}

/// The largest message zenoh reassembles, bytes (its default is 1 GiB);
/// the server parses none over [`msg::MAX_MESSAGE`].
pub const ZENOH_MAX_MESSAGE: usize = 1 << 20;

/// The zenoh configuration of one end: peer mode; TLS with client
/// certificates (mutual TLS) from `network.keys` on the configured
/// endpoint; on the server, access control that denies everything but each
/// node's own camera keys; multicast scouting only when asked for. A local
/// server opens no socket.
pub fn zenoh_config(net: &NetworkSettings, role: &Role) -> Result<zenoh::Config, NodeError> {
    let mut c = zenoh::Config::default();
    let endpoint = serde_json::to_string(&[&net.endpoint]).unwrap_or_default();
    let set = |c: &mut zenoh::Config, key: &str, value: &str| c.insert_json5(key, value).map_err(zerr("config"));
    let text = |s: &Path| serde_json::to_string(&s.to_string_lossy()).unwrap_or_default();
    set(&mut c, "mode", "\"peer\"")?;
    let multicast = net.multicast_scouting && *role != Role::Local;
    set(
        &mut c,
        "scouting/multicast/enabled",
        if multicast { "true" } else { "false" },
    )?;
    // Without scouting every connection is the configured one: nodes do not
    // try to reach each other at addresses learnt from the server.
    set(
        &mut c,
        "scouting/gossip/enabled",
        if multicast { "true" } else { "false" },
    )?;
    set(
        &mut c,
        "transport/link/rx/max_message_size",
        &ZENOH_MAX_MESSAGE.to_string(),
    )?;
    let identity = match role {
        Role::Local => {
            set(&mut c, "listen/endpoints", "[]")?;
            set(&mut c, "connect/endpoints", "[]")?;
            return Ok(c);
        }
        Role::Server { .. } => {
            set(&mut c, "listen/endpoints", &endpoint)?;
            set(&mut c, "connect/endpoints", "[]")?;
            Identity::Server
        }
        Role::Node { camera } => {
            set(&mut c, "connect/endpoints", &endpoint)?;
            set(&mut c, "listen/endpoints", "[]")?;
            Identity::Camera(camera.clone())
        }
    };
    if !net.endpoint.starts_with("tls/") {
        // Config validation allows no other endpoint with remote cameras:
        // never open one without authentication.
        return Err(NodeError::Credentials(crate::keys::KeyError::Unsafe(format!(
            "`{}` is not a tls/ endpoint: camera nodes and the server speak mutual TLS only",
            net.endpoint
        ))));
    }
    let dir = net
        .keys
        .as_deref()
        .ok_or(NodeError::Credentials(crate::keys::KeyError::Unsafe(
            "network.keys is not set: camera nodes need the lab's keys (`swarmrig keys`)".into(),
        )))?;
    let files = Credentials::of(dir, &identity);
    files.check().map_err(NodeError::Credentials)?;
    set(&mut c, "transport/link/protocols", "[\"tls\"]")?;
    set(&mut c, "transport/link/tls/root_ca_certificate", &text(&files.ca))?;
    set(&mut c, "transport/link/tls/enable_mtls", "true")?;
    match role {
        Role::Server { lab, cameras } => {
            set(&mut c, "transport/link/tls/listen_certificate", &text(&files.cert))?;
            set(&mut c, "transport/link/tls/listen_private_key", &text(&files.key))?;
            set(&mut c, "access_control", &access_control(lab, cameras).to_string())?;
        }
        _ => {
            set(&mut c, "transport/link/tls/connect_certificate", &text(&files.cert))?;
            set(&mut c, "transport/link/tls/connect_private_key", &text(&files.key))?;
            set(&mut c, "transport/link/tls/verify_name_on_connect", "true")?;
        }
    }
    Ok(c)
}

/// The server's access control: everything denied, but for each remote
/// camera's node (its certificate's common name, over TLS) publishing its
/// own camera's poses and health, and learning of the server's subscriber
/// on them.
pub fn access_control(lab: &str, cameras: &[String]) -> serde_json::Value {
    let mut rules = Vec::new();
    let mut subjects = Vec::new();
    let mut policies = Vec::new();
    for name in cameras {
        let key = format!("swarmrig/{lab}/camera/{name}");
        rules.push(serde_json::json!({
            "id": format!("publish-{name}"),
            "messages": ["put"],
            "flows": ["ingress"],
            "permission": "allow",
            "key_exprs": [format!("{key}/poses"), format!("{key}/health")],
        }));
        rules.push(serde_json::json!({
            "id": format!("subscribed-{name}"),
            "messages": ["declare_subscriber"],
            "flows": ["egress"],
            "permission": "allow",
            "key_exprs": [format!("{key}/**"), format!("swarmrig/{lab}/camera/*/*")],
        }));
        subjects.push(serde_json::json!({
            "id": format!("node-{name}"),
            "cert_common_names": [Identity::Camera(name.clone()).common_name()],
            "link_protocols": ["tls"],
        }));
        policies.push(serde_json::json!({
            "id": format!("camera-{name}"),
            "rules": [format!("publish-{name}"), format!("subscribed-{name}")],
            "subjects": [format!("node-{name}")],
        }));
    }
    serde_json::json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    })
}

/// A multi-camera session's source, for people: `cameras left (embedded),
/// right (node via tcp/…)`.
pub fn describe(settings: &crate::config::Settings) -> String {
    let each: Vec<String> = settings
        .cameras
        .iter()
        .map(|c| match c.remote {
            true => format!("{} (node via {})", c.name, settings.network.endpoint),
            false => format!("{} (embedded)", c.name),
        })
        .collect();
    format!("cameras {}", each.join(", "))
}

/// The monotonic instant of a moment on the lab clock (UNIX ns), past or future.
pub fn instant_at(unix_ns: u64) -> std::time::Instant {
    let (now_ns, now) = (unix_ns_now(), std::time::Instant::now());
    match unix_ns.checked_sub(now_ns) {
        Some(ahead) => now + std::time::Duration::from_nanos(ahead),
        None => now
            .checked_sub(std::time::Duration::from_nanos(now_ns - unix_ns))
            .unwrap_or(now),
    }
}

/// Nanoseconds since the UNIX epoch, now.
pub fn unix_ns_now() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}
