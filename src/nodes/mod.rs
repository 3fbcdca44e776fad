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
//! Networking is zenoh in peer mode over TCP only: the server listens on
//! `network.endpoint`, nodes connect to it (and listen nowhere), and
//! scouting (multicast and gossip) is off unless `network.multicast_scouting`
//! turns it on.

pub mod feed;
pub mod msg;
pub mod node;

pub use feed::CameraSummary;

use crate::config::NetworkSettings;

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
}

impl NodeError {
    /// Whether the error is about bad input (exit code 2) rather than a failure.
    pub fn is_bad_input(&self) -> bool {
        matches!(
            self,
            NodeError::UnknownCamera { .. }
                | NodeError::NotRemote { .. }
                | NodeError::SizeMismatch { .. }
                | NodeError::Camera(_)
                | NodeError::Frames(crate::frames::FrameError::Open { .. })
        )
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
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// The server: listens on the endpoint.
    Server,
    /// A camera node: connects to it.
    Node,
    /// A server whose cameras are all embedded: no network at all.
    Local,
}

/// The zenoh configuration of one end: peer mode, TCP, the configured
/// endpoint, multicast scouting only when asked for.
pub fn zenoh_config(net: &NetworkSettings, role: Role) -> Result<zenoh::Config, NodeError> {
    let mut c = zenoh::Config::default();
    let endpoint = serde_json::to_string(&[&net.endpoint]).unwrap_or_default();
    let set = |c: &mut zenoh::Config, key: &str, value: &str| c.insert_json5(key, value).map_err(zerr("config"));
    set(&mut c, "mode", "\"peer\"")?;
    match role {
        Role::Server => set(&mut c, "listen/endpoints", &endpoint)?,
        Role::Node => {
            set(&mut c, "connect/endpoints", &endpoint)?;
            set(&mut c, "listen/endpoints", "[]")?;
        }
        Role::Local => {
            set(&mut c, "listen/endpoints", "[]")?;
            set(&mut c, "connect/endpoints", "[]")?;
        }
    }
    let multicast = if net.multicast_scouting && role != Role::Local {
        "true"
    } else {
        "false"
    };
    set(&mut c, "scouting/multicast/enabled", multicast)?;
    // Without scouting every connection is the configured one: nodes do not
    // try to reach each other at addresses learnt from the server.
    set(&mut c, "scouting/gossip/enabled", multicast)?;
    Ok(c)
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
