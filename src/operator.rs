//! The operator's controls over a running session, shared by the terminal
//! and the live view: e-stop and release, pause and resume, and each team's
//! goal.
//!
//! They are state, not events: [`Controls`] holds one `watch` channel per
//! control, and the control task reacts to each change ([`OperatorInputs`]).
//! In the terminal `e` (or `estop`, `stop`) stops every robot and holds them
//! stopped, `r` (or `release`, `go`) releases the hold, `p` pauses and `c`
//! (or `resume`) continues.

use tokio::io::{AsyncBufReadExt, BufReader};
use tokio::sync::watch;

use crate::config::Settings;

/// What one input line asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Operator {
    /// Stop everything and hold.
    EStop,
    /// Release the hold.
    Release,
    /// Stop every robot until resumed (the camera and tracking go on).
    Pause,
    /// Continue after a pause.
    Resume,
}

/// Parse one line; `None` for anything else.
pub fn parse(line: &str) -> Option<Operator> {
    match line.trim().to_ascii_lowercase().as_str() {
        "e" | "estop" | "e-stop" | "stop" => Some(Operator::EStop),
        "r" | "release" | "go" => Some(Operator::Release),
        "p" | "pause" => Some(Operator::Pause),
        "c" | "resume" | "continue" => Some(Operator::Resume),
        _ => None,
    }
}

/// The controls, held by whoever operates the session (cheap to clone).
#[derive(Debug, Clone)]
pub struct Controls {
    estop: watch::Sender<bool>,
    paused: watch::Sender<bool>,
    goals: watch::Sender<Vec<[f64; 2]>>,
    arena: crate::config::Arena,
}

/// The control task's side of [`Controls`].
#[derive(Debug, Clone)]
pub struct OperatorInputs {
    /// `true`: stop everything and hold.
    pub estop: watch::Receiver<bool>,
    /// `true`: paused.
    pub paused: watch::Receiver<bool>,
    /// Each team's goal as the operator set it.
    pub goals: watch::Receiver<Vec<[f64; 2]>>,
}

impl Controls {
    /// Controls for a session over `settings`: released, running, the
    /// configured goals.
    pub fn new(settings: &Settings) -> Self {
        Self {
            estop: watch::Sender::new(false),
            paused: watch::Sender::new(false),
            goals: watch::Sender::new(settings.teams.iter().map(|t| t.goal).collect()),
            arena: settings.arena,
        }
    }

    /// What the control task listens to.
    pub fn inputs(&self) -> OperatorInputs {
        OperatorInputs {
            estop: self.estop.subscribe(),
            paused: self.paused.subscribe(),
            goals: self.goals.subscribe(),
        }
    }

    /// Apply one operator command; `from` names where it came from, for the log.
    pub fn apply(&self, op: Operator, from: &str) {
        let (flag, value, what) = match op {
            Operator::EStop => (&self.estop, true, "e-stop engaged"),
            Operator::Release => (&self.estop, false, "e-stop released"),
            Operator::Pause => (&self.paused, true, "paused"),
            Operator::Resume => (&self.paused, false, "resumed"),
        };
        if flag.send_replace(value) != value {
            tracing::warn!(from, control = what, "operator");
        }
    }

    /// Set team `team`'s goal to `(x, y)`, which must lie inside the arena's
    /// margin.
    pub fn set_goal(&self, team: usize, x: f64, y: f64, from: &str) -> Result<(), String> {
        let teams = self.goals.borrow().len();
        if team >= teams {
            return Err(format!("no team {team}: the session has {teams}"));
        }
        if !(x.is_finite() && y.is_finite() && self.arena.contains_with_margin(x, y)) {
            return Err(format!(
                "goal ({x:.3}, {y:.3}) is outside the arena's margin ({} × {} m, margin {} m)",
                self.arena.width, self.arena.height, self.arena.margin
            ));
        }
        self.goals.send_modify(|g| g[team] = [x, y]);
        tracing::info!(from, team, x, y, "team goal set");
        Ok(())
    }

    /// Whether the e-stop is engaged.
    pub fn estop_engaged(&self) -> bool {
        *self.estop.borrow()
    }
}

/// Read operator commands from stdin into `controls`.
pub fn spawn_stdin(controls: Controls) {
    tokio::spawn(async move {
        let mut lines = BufReader::new(tokio::io::stdin()).lines();
        while let Ok(Some(line)) = lines.next_line().await {
            match parse(&line) {
                Some(op) => controls.apply(op, "terminal"),
                None if line.trim().is_empty() => {}
                None => eprintln!(
                    "unknown command `{}`: `e` e-stop, `r` release, `p` pause, `c` continue",
                    line.trim()
                ),
            }
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_parse() {
        assert_eq!(parse("e\n"), Some(Operator::EStop));
        assert_eq!(parse(" E-STOP "), Some(Operator::EStop));
        assert_eq!(parse("release"), Some(Operator::Release));
        assert_eq!(parse("p"), Some(Operator::Pause));
        assert_eq!(parse("resume"), Some(Operator::Resume));
        assert_eq!(parse("fly"), None);
    }

    #[test]
    fn goals_are_checked_against_the_arena_and_teams() {
        let settings = crate::config::load(
            &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/demo.toml"),
            &Default::default(),
        )
        .unwrap();
        let c = Controls::new(&settings);
        let inputs = c.inputs();
        assert!(c.set_goal(0, 0.5, 0.5, "test").is_ok());
        assert_eq!(inputs.goals.borrow()[0], [0.5, 0.5]);
        let e = c.set_goal(0, -1.0, 0.5, "test").unwrap_err();
        assert!(e.contains("outside"), "{e}");
        assert!(c.set_goal(9, 0.5, 0.5, "test").unwrap_err().contains("no team 9"));
        c.apply(Operator::EStop, "test");
        assert!(*inputs.estop.borrow() && c.estop_engaged());
        c.apply(Operator::Pause, "test");
        assert!(*inputs.paused.borrow());
    }
}
