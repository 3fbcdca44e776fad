//! The control task's view of the operator (e-stop, pause, goals) and its
//! feed to the live view.

use std::sync::Arc;
use std::time::Duration;

use tokio::sync::watch;

use super::books::Books;
use super::control_loop::ControlLoop;
use crate::link::{Link, StopReason};
use crate::operator::OperatorInputs;
use crate::view::state::{Snapshot, SnapshotInput};
use crate::vision::Track;

/// The operator's holds as the control task sees them.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(super) struct Holds {
    pub estop: bool,
    pub paused: bool,
    pub startup: bool,
}

impl Holds {
    /// The strongest hold in force: e-stop, then start-up, then pause.
    pub fn reason(self) -> Option<StopReason> {
        if self.estop {
            Some(StopReason::EStop)
        } else if self.startup {
            Some(StopReason::Startup)
        } else if self.paused {
            Some(StopReason::Paused)
        } else {
            None
        }
    }

    pub fn apply(self, control: &mut ControlLoop) {
        match self.reason() {
            Some(reason) => control.hold(reason),
            None => control.release(),
        }
    }
}

/// A change the operator made.
pub(super) enum Change {
    Holds { estop: bool, paused: bool },
    Goals(Vec<[f64; 2]>),
}

/// The next change of the operator's controls; never, without them (or
/// once they are gone).
pub(super) async fn operator_change(inputs: Option<&mut OperatorInputs>) -> Option<Change> {
    let Some(i) = inputs else {
        return std::future::pending().await;
    };
    let goals = tokio::select! {
        r = i.estop.changed() => { r.ok()?; false }
        r = i.paused.changed() => { r.ok()?; false }
        r = i.goals.changed() => { r.ok()?; true }
    };
    Some(if goals {
        Change::Goals(i.goals.borrow_and_update().clone())
    } else {
        Change::Holds {
            estop: *i.estop.borrow_and_update(),
            paused: *i.paused.borrow_and_update(),
        }
    })
}

/// The live view's feed, when there is one.
pub(super) struct View<'a> {
    pub tx: Option<&'a watch::Sender<Arc<Snapshot>>>,
    pub teams: Vec<usize>,
    pub team_count: usize,
    /// With several cameras: their health.
    pub cameras: Option<crate::nodes::feed::CameraHealth>,
}

impl View<'_> {
    /// Publish the state at `t`.
    pub fn publish(
        &self,
        control: &ControlLoop,
        books: &Books,
        t: Duration,
        tracks: &[Track],
        links: &[Box<dyn Link>],
        holds: Holds,
    ) {
        let Some(tx) = self.tx else { return };
        let snapshot = Snapshot::build(SnapshotInput {
            t,
            frames: books.summary.frames,
            tracks,
            teams: &self.teams,
            team_count: self.team_count,
            goals: control.goals(),
            stopped: &books.stopped,
            links: links.iter().map(|l| l.status()).collect(),
            paused: holds.paused,
            estop: holds.estop,
            startup: holds.startup,
            cameras: self.cameras.as_ref().map(|c| c.snapshot()).unwrap_or_default(),
        });
        tx.send_replace(Arc::new(snapshot));
    }

    /// Mark the last snapshot as the session's end.
    pub fn end(&self, reason: StopReason) {
        if let Some(tx) = self.tx {
            tx.send_modify(|s| Arc::make_mut(s).ended = Some(reason.as_str().to_string()));
        }
    }
}
