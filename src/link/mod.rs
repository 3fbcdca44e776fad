//! Links: getting wheel commands to the robots.
//!
//! A [`Link`] is chosen at run time from the configuration ([`LinkSpec`]);
//! the rest of the pipeline only sees the trait. This module holds the
//! description and settings types ([`LinkSpec`], [`LinkSettings`]), the trait itself and the
//! always-available implementations ([`dry_run::DryRunLink`]).

pub mod ble;
pub mod dry_run;
pub mod exchange;
pub mod guardian;
pub mod manager;
mod open;
pub mod protocol;
pub mod rfcomm;
pub mod serial;
mod settings;
pub mod sim;
mod spec;

pub use open::{open, InProcess, OpenError, Opened};
pub use settings::{LinkSection, LinkSettings, LinksSection, SimSection, MAX_LINKS_PER_ADAPTER};
pub use spec::{LinkKind, LinkSpec, MacAddress, Protocol, NUS_RX_CHARACTERISTIC};

use std::time::Duration;

use crate::drive::WheelCommand;

/// What a robot is told to do.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Command {
    /// Drive with these wheel speeds.
    Drive(WheelCommand),
    /// Stop both wheels now.
    Stop(StopReason),
}

/// Why a robot was stopped; reported in dry-run output and summaries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum StopReason {
    /// The robot reached its goal.
    AtGoal,
    /// The robot has not been seen for longer than the loss timeout.
    Lost,
    /// The camera stopped delivering frames.
    CameraStall,
    /// No frame yet: the session has not seen the robots.
    WaitingForCamera,
    /// The robot left the arena.
    OutOfArena,
    /// Two robots came too close.
    Separation,
    /// The input ended.
    EndOfInput,
    /// A shutdown signal arrived.
    Shutdown,
    /// A fatal error in the pipeline.
    Fatal,
    /// Emergency stop.
    EStop,
    /// After a reconnect the newest command was older than the staleness limit.
    Stale,
    /// Held until the start-up checks pass.
    Startup,
    /// Paused by the operator.
    Paused,
    /// The external controller did not answer before the tick's deadline.
    ControllerLate,
    /// The external controller's answer had no usable velocity for the robot.
    ControllerRefused,
}

impl StopReason {
    /// The kebab-case name used in output.
    pub fn as_str(self) -> &'static str {
        match self {
            StopReason::AtGoal => "at-goal",
            StopReason::Lost => "lost",
            StopReason::CameraStall => "camera-stall",
            StopReason::WaitingForCamera => "waiting-for-camera",
            StopReason::OutOfArena => "out-of-arena",
            StopReason::Separation => "separation",
            StopReason::EndOfInput => "end-of-input",
            StopReason::Shutdown => "shutdown",
            StopReason::Fatal => "fatal",
            StopReason::EStop => "e-stop",
            StopReason::Stale => "stale-command",
            StopReason::Startup => "start-up",
            StopReason::Paused => "paused",
            StopReason::ControllerLate => "controller-late",
            StopReason::ControllerRefused => "controller-refused",
        }
    }
}

/// A command with the control time it belongs to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Outgoing {
    /// Control time since the start of the session.
    pub t: Duration,
    /// The command.
    pub command: Command,
}

/// A link failure.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// Writing took longer than the write timeout.
    #[error("robot {robot}: write timed out after {timeout:?}")]
    Timeout {
        /// Robot name.
        robot: String,
        /// The timeout.
        timeout: Duration,
    },
    /// A command was not delivered (answered, or written where the protocol
    /// has no answers) within the link's deadline.
    #[error("robot {robot}: not delivered within {within:?}")]
    NotDelivered {
        /// Robot name.
        robot: String,
        /// The deadline.
        within: Duration,
    },
    /// An I/O error on the underlying transport.
    #[error("robot {robot}: {source}")]
    Io {
        /// Robot name.
        robot: String,
        /// The error.
        #[source]
        source: std::io::Error,
    },
}

/// One robot's connection.
#[async_trait::async_trait]
pub trait Link: Send {
    /// The robot this link talks to.
    fn robot(&self) -> &str;
    /// Send one command.
    async fn send(&mut self, out: Outgoing) -> Result<(), LinkError>;
    /// Flush anything buffered.
    async fn flush(&mut self) -> Result<(), LinkError>;
    /// The link's connection status, for links that have one (managed
    /// hardware links); dry-run links have none.
    fn status(&self) -> Option<manager::LinkStatus> {
        None
    }
}
