//! The messages camera nodes publish (JSON). Their JSON schemas are in
//! `docs/camera-nodes.md`. The server refuses a message larger than
//! [`MAX_MESSAGE`] before parsing it.

/// The largest message the server parses, bytes: a poses message of a
/// hundred robots is about 20 kB.
pub const MAX_MESSAGE: usize = 64 * 1024;

use serde::{Deserialize, Serialize};

/// What every node message carries: whose it is and when it was sent.
pub trait Stamped: serde::de::DeserializeOwned {
    /// The camera the message says it is from.
    fn camera(&self) -> &str;
    /// The node's clock when it sent the message, UNIX ns.
    fn sent_ns(&self) -> u64;
}

impl Stamped for PosesMsg {
    fn camera(&self) -> &str {
        &self.camera
    }
    fn sent_ns(&self) -> u64 {
        self.sent_ns
    }
}

impl Stamped for HealthMsg {
    fn camera(&self) -> &str {
        &self.camera
    }
    fn sent_ns(&self) -> u64 {
        self.sent_ns
    }
}

/// What one camera saw in one frame (`…/poses`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PosesMsg {
    /// Camera name.
    pub camera: String,
    /// Frame index at the node.
    pub frame: u64,
    /// Capture time, nanoseconds since the UNIX epoch (the lab's clock).
    pub capture_ns: u64,
    /// The node's clock when it sent the message, UNIX ns (the server
    /// estimates the node's clock offset from it: [`super::clock`]).
    pub sent_ns: u64,
    /// The markers of configured robots seen in this frame.
    pub poses: Vec<PoseMsg>,
}

/// One marker seen.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseMsg {
    /// Tag id.
    pub tag: u32,
    /// The robot it belongs to.
    pub robot: String,
    /// Floor x, metres.
    pub x: f64,
    /// Floor y, metres.
    pub y: f64,
    /// Marker heading, radians.
    pub theta: f64,
    /// AprilTag decision margin (quality).
    pub decision_margin: f32,
    /// Marker side on the floor, metres (a sanity check).
    pub side: f64,
    /// Distance of the tag's centre from the principal point relative to
    /// the image's half-diagonal (quality: 0 in the middle, 1 in a corner).
    pub edge: f64,
}

/// A node's health (`…/health`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HealthMsg {
    /// Camera name.
    pub camera: String,
    /// Frames published so far.
    pub frames: u64,
    /// Frames dropped (behind real time).
    pub dropped: u64,
    /// Frames per second over the last second.
    pub fps: f64,
    /// Capture time of the last frame published, if any.
    pub last_capture_ns: Option<u64>,
    /// The node's clock when it sent the message, UNIX ns.
    pub sent_ns: u64,
}
