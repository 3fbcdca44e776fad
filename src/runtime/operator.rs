//! Operator commands typed into a running session's terminal: `e` (or
//! `estop`, `stop`) stops every robot and holds them stopped; `r` (or
//! `release`, `go`) releases the hold. The live view will use the same
//! channel.

use tokio::io::{AsyncBufReadExt, BufReader};
use tokio::sync::watch;

/// What one input line asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Operator {
    /// Stop everything and hold.
    EStop,
    /// Release the hold.
    Release,
}

/// Parse one line; `None` for anything else.
pub fn parse(line: &str) -> Option<Operator> {
    match line.trim().to_ascii_lowercase().as_str() {
        "e" | "estop" | "e-stop" | "stop" => Some(Operator::EStop),
        "r" | "release" | "go" => Some(Operator::Release),
        _ => None,
    }
}

/// Read operator commands from stdin into an e-stop flag (`true` = held).
pub fn spawn_stdin() -> watch::Receiver<bool> {
    let (tx, rx) = watch::channel(false);
    tokio::spawn(async move {
        let mut lines = BufReader::new(tokio::io::stdin()).lines();
        while let Ok(Some(line)) = lines.next_line().await {
            match parse(&line) {
                Some(Operator::EStop) => {
                    tracing::warn!("e-stop engaged from the terminal");
                    tx.send_replace(true);
                }
                Some(Operator::Release) => {
                    tracing::warn!("e-stop released from the terminal");
                    tx.send_replace(false);
                }
                None if line.trim().is_empty() => {}
                None => eprintln!("unknown command `{}`: `e` e-stop, `r` release", line.trim()),
            }
        }
    });
    rx
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_parse() {
        assert_eq!(parse("e\n"), Some(Operator::EStop));
        assert_eq!(parse(" E-STOP "), Some(Operator::EStop));
        assert_eq!(parse("release"), Some(Operator::Release));
        assert_eq!(parse("fly"), None);
    }
}
