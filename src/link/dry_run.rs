//! The dry-run link: prints each command as one line instead of transmitting.
//!
//! Line format (documented in the README):
//!
//! ```text
//! t=0.150 robot=epuck-05 v=0.060 w=-0.005 left=465 right=463
//! t=4.000 robot=epuck-01 stop reason=end-of-input
//! ```

use std::io::Write;
use std::sync::{Arc, Mutex};

use super::{Command, Link, LinkError, Outgoing};

/// Where dry-run lines go; shared by all robots so lines never interleave.
pub type Sink = Arc<Mutex<Box<dyn Write + Send>>>;

/// A sink writing to standard output.
pub fn stdout_sink() -> Sink {
    Arc::new(Mutex::new(Box::new(std::io::stdout())))
}

/// Format one command as a dry-run line (without newline).
pub fn format_line(robot: &str, out: &Outgoing) -> String {
    let t = out.t.as_secs_f64();
    match out.command {
        Command::Drive(c) => format!(
            "t={t:.3} robot={robot} v={:.3} w={:.3} left={} right={}",
            c.v, c.w, c.left, c.right
        ),
        Command::Stop(reason) => {
            format!("t={t:.3} robot={robot} stop reason={}", reason.as_str())
        }
    }
}

/// Prints commands for one robot.
pub struct DryRunLink {
    robot: String,
    sink: Sink,
}

impl DryRunLink {
    /// A dry-run link for `robot` writing to `sink`.
    pub fn new(robot: impl Into<String>, sink: Sink) -> Self {
        Self {
            robot: robot.into(),
            sink,
        }
    }

    fn io(&self, source: std::io::Error) -> LinkError {
        LinkError::Io {
            robot: self.robot.clone(),
            source,
        }
    }
}

#[async_trait::async_trait]
impl Link for DryRunLink {
    fn robot(&self) -> &str {
        &self.robot
    }

    async fn send(&mut self, out: Outgoing) -> Result<(), LinkError> {
        let line = format_line(&self.robot, &out);
        let mut sink = self.sink.lock().unwrap_or_else(|p| p.into_inner());
        writeln!(sink, "{line}").map_err(|e| self.io(e))
    }

    async fn flush(&mut self) -> Result<(), LinkError> {
        let mut sink = self.sink.lock().unwrap_or_else(|p| p.into_inner());
        sink.flush().map_err(|e| self.io(e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::drive::WheelCommand;
    use crate::link::StopReason;
    use std::time::Duration;

    #[test]
    fn formats_drive_and_stop_lines() {
        let out = Outgoing {
            t: Duration::from_millis(150),
            command: Command::Drive(WheelCommand {
                v: 0.0601,
                w: -0.0049,
                left: 465,
                right: 463,
            }),
        };
        assert_eq!(
            format_line("epuck-05", &out),
            "t=0.150 robot=epuck-05 v=0.060 w=-0.005 left=465 right=463"
        );
        let stop = Outgoing {
            t: Duration::from_secs(4),
            command: Command::Stop(StopReason::EndOfInput),
        };
        assert_eq!(
            format_line("epuck-02", &stop),
            "t=4.000 robot=epuck-02 stop reason=end-of-input"
        );
    }
}
