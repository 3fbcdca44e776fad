//! The dry-run link: prints each command as one line instead of transmitting.
//!
//! Text lines (documented in the README):
//!
//! ```text
//! t=0.150 robot=epuck-05 v=0.060 w=-0.005 left=465 right=463
//! t=4.000 robot=epuck-01 stop reason=end-of-input
//! ```
//!
//! or JSON lines (`--format json`), one object per command:
//!
//! ```text
//! {"t":0.15,"robot":"epuck-05","kind":"drive","v":0.0601,"w":-0.0049,"left":465,"right":463}
//! {"t":4.0,"robot":"epuck-01","kind":"stop","reason":"end-of-input"}
//! ```

use std::io::Write;
use std::sync::{Arc, Mutex};

use super::{Command, Link, LinkError, Outgoing};

/// How dry-run lines are written.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LineFormat {
    /// `t=… robot=… v=…` (for people).
    #[default]
    Text,
    /// One JSON object per line (for scripts).
    Json,
}

/// Where dry-run lines go, and in which format; shared by all robots so
/// lines never interleave.
#[derive(Clone)]
pub struct Sink {
    out: Arc<Mutex<Box<dyn Write + Send>>>,
    format: LineFormat,
}

impl Sink {
    /// A sink writing lines of `format` to `out`.
    pub fn new(out: Box<dyn Write + Send>, format: LineFormat) -> Self {
        Self {
            out: Arc::new(Mutex::new(out)),
            format,
        }
    }
}

/// A sink writing to standard output.
pub fn stdout_sink(format: LineFormat) -> Sink {
    Sink::new(Box::new(std::io::stdout()), format)
}

/// A dry-run command as JSON: `t` and `robot` first, then what it is.
#[derive(serde::Serialize)]
struct JsonLine<'a> {
    t: f64,
    robot: &'a str,
    kind: &'static str,
    #[serde(skip_serializing_if = "Option::is_none")]
    v: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    w: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    left: Option<i32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    right: Option<i32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    reason: Option<&'static str>,
}

/// One command as a JSON line (without newline).
pub fn json_line(robot: &str, out: &Outgoing) -> String {
    let t = out.t.as_secs_f64();
    let line = match out.command {
        Command::Drive(c) => JsonLine {
            t,
            robot,
            kind: "drive",
            v: Some(c.v),
            w: Some(c.w),
            left: Some(c.left),
            right: Some(c.right),
            reason: None,
        },
        Command::Stop(reason) => JsonLine {
            t,
            robot,
            kind: "stop",
            v: None,
            w: None,
            left: None,
            right: None,
            reason: Some(reason.as_str()),
        },
    };
    serde_json::to_string(&line).expect("a command serialises")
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
        let line = match self.sink.format {
            LineFormat::Text => format_line(&self.robot, &out),
            LineFormat::Json => json_line(&self.robot, &out),
        };
        let mut sink = self.sink.out.lock().unwrap_or_else(|p| p.into_inner());
        writeln!(sink, "{line}").map_err(|e| self.io(e))
    }

    async fn flush(&mut self) -> Result<(), LinkError> {
        let mut sink = self.sink.out.lock().unwrap_or_else(|p| p.into_inner());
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
        assert!(json_line("epuck-05", &out).starts_with(r#"{"t":0.15,"robot":"epuck-05","kind":"drive","#));
        let json: serde_json::Value = serde_json::from_str(&json_line("epuck-05", &out)).unwrap();
        assert_eq!(
            (json["kind"].as_str(), json["left"].as_i64()),
            (Some("drive"), Some(465))
        );
        assert!((json["t"].as_f64().unwrap() - 0.15).abs() < 1e-12);
        let json: serde_json::Value = serde_json::from_str(&json_line("epuck-02", &stop)).unwrap();
        assert_eq!(json["reason"], "end-of-input");
    }
}
