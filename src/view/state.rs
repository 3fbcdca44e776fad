//! What the live view shows, as plain data: the [`Scene`] (fixed for a
//! session, sent once per connection) and the [`Snapshot`] (the state at one
//! instant, streamed). Building a snapshot is pure: the pipeline hands over
//! its tracks, goals, stops and link statuses, and gets back something to
//! serialise.

use std::time::Duration;

use serde::Serialize;

use crate::config::Settings;
use crate::geometry::Vec2;
use crate::link::manager::LinkStatus;
use crate::link::StopReason;
use crate::sim::metrics::{average_distances, hull_overlap};
use crate::vision::track::Track;

/// The arena, teams and robots of a session.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Scene {
    /// Lab name.
    pub lab: String,
    /// Arena width (floor x), metres.
    pub width: f64,
    /// Arena height (floor y), metres.
    pub height: f64,
    /// Safety margin along the edge, metres.
    pub margin: f64,
    /// The controller driving the robots.
    pub controller: String,
    /// Where the frames come from.
    pub source: String,
    /// Teams, in config order.
    pub teams: Vec<SceneTeam>,
    /// Robots, in config order.
    pub robots: Vec<SceneRobot>,
    /// Snapshots per second on the stream.
    pub rate_hz: f64,
    /// The page shows the live camera image (`/api/camera.jpg`).
    pub preview: bool,
}

/// A team as drawn.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct SceneTeam {
    /// Name.
    pub name: String,
    /// `#rrggbb`.
    pub colour: String,
    /// Radius of the goal region, metres.
    pub goal_radius: f64,
}

/// A robot as drawn.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct SceneRobot {
    /// Name.
    pub name: String,
    /// Tag id.
    pub tag: u32,
    /// Team index.
    pub team: usize,
    /// Body radius, metres.
    pub radius: f64,
    /// What the link is (`dry-run`, `sim`, `serial /dev/rfcomm0`, …).
    pub link: String,
}

impl Scene {
    /// The scene of a session over `settings`.
    pub fn new(settings: &Settings, controller: &str, source: &str, rate_hz: f64) -> Self {
        Self {
            lab: settings.lab.clone(),
            width: settings.arena.width,
            height: settings.arena.height,
            margin: settings.arena.margin,
            controller: controller.to_string(),
            source: source.to_string(),
            teams: settings
                .teams
                .iter()
                .map(|t| SceneTeam {
                    name: t.name.clone(),
                    colour: t.colour.clone(),
                    goal_radius: t.goal_radius,
                })
                .collect(),
            robots: settings
                .robots
                .iter()
                .enumerate()
                .map(|(i, r)| SceneRobot {
                    name: r.name.clone(),
                    tag: r.tag,
                    team: r.team,
                    radius: r.model.geometry().body_radius,
                    link: settings.effective_link(i).describe(),
                })
                .collect(),
            rate_hz,
            preview: false,
        }
    }
}

/// The session at one instant.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct Snapshot {
    /// Session time, seconds.
    pub t: f64,
    /// Frames processed so far.
    pub frames: u64,
    /// Paused by the operator.
    pub paused: bool,
    /// E-stop engaged.
    pub estop: bool,
    /// Held until the start-up checks pass.
    pub startup: bool,
    /// How the session ended, once it has.
    pub ended: Option<String>,
    /// Each team's current goal, metres.
    pub goals: Vec<[f64; 2]>,
    /// Per robot, in config order.
    pub robots: Vec<RobotView>,
    /// d_avg within (diagonal) and between teams (eq. 4.16), metres; `None`
    /// where a team has too few robots placed.
    pub d_avg: Vec<Vec<Option<f64>>>,
    /// M of eq. 3.15 (pairwise hull overlap area), m².
    pub m: f64,
    /// With several cameras: each camera's health.
    pub cameras: Vec<crate::nodes::CameraSummary>,
    /// What the command serving the view is doing, for the operator
    /// (`capture`: views kept, coverage, what to do next).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
}

/// One robot at one instant.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct RobotView {
    /// Last known pose: x, y (metres), heading (radians); `None` if never seen.
    pub pose: Option<[f64; 3]>,
    /// Seen in the latest frame.
    pub seen: bool,
    /// Lost (unseen beyond the loss timeout, or never seen).
    pub lost: bool,
    /// Why it is stopped, if it is (`at-goal`, `lost`, `e-stop`, …).
    pub stopped: Option<&'static str>,
    /// Connected now (hardware links only).
    pub connected: Option<bool>,
    /// Battery as the firmware reports it.
    pub battery: Option<u32>,
    /// Round trip of the last acknowledged command, milliseconds.
    pub rtt_ms: Option<f64>,
}

/// What a snapshot is made from.
pub struct SnapshotInput<'a> {
    /// Session time.
    pub t: Duration,
    /// Frames processed.
    pub frames: u64,
    /// Latest tracks, one per robot.
    pub tracks: &'a [Track],
    /// Team of each robot.
    pub teams: &'a [usize],
    /// Number of teams.
    pub team_count: usize,
    /// Current goals.
    pub goals: Vec<Vec2>,
    /// Each robot's stop reason, if stopped.
    pub stopped: &'a [Option<StopReason>],
    /// Each robot's link status (hardware links).
    pub links: Vec<Option<LinkStatus>>,
    /// Operator flags.
    pub paused: bool,
    /// E-stop engaged.
    pub estop: bool,
    /// Start-up hold.
    pub startup: bool,
    /// With several cameras: each camera's health.
    pub cameras: Vec<crate::nodes::CameraSummary>,
}

impl Snapshot {
    /// Build a snapshot.
    pub fn build(input: SnapshotInput<'_>) -> Self {
        let k = input.team_count;
        let (mut q, mut teams) = (Vec::new(), Vec::new());
        let robots = input
            .tracks
            .iter()
            .enumerate()
            .map(|(i, tr)| {
                if let Some(p) = tr.pose {
                    q.push(Vec2::new(p.x, p.y));
                    teams.push(input.teams[i]);
                }
                let link = input.links.get(i).and_then(|l| l.as_ref());
                RobotView {
                    pose: tr.pose.map(|p| [p.x, p.y, p.theta]),
                    seen: tr.seen,
                    lost: tr.lost,
                    stopped: input.stopped.get(i).copied().flatten().map(StopReason::as_str),
                    connected: link.map(|l| l.connected),
                    battery: link.and_then(|l| l.battery),
                    rtt_ms: link.and_then(|l| l.rtt).map(|d| d.as_secs_f64() * 1e3),
                }
            })
            .collect();
        let d = average_distances(&q, &teams, k);
        let members = |team: usize| teams.iter().filter(|&&x| x == team).count();
        let d_avg = (0..k)
            .map(|a| {
                (0..k)
                    .map(|b| {
                        let pairs = if a == b {
                            members(a) >= 2
                        } else {
                            members(a) >= 1 && members(b) >= 1
                        };
                        pairs.then(|| d[a][b])
                    })
                    .collect()
            })
            .collect();
        Self {
            t: input.t.as_secs_f64(),
            frames: input.frames,
            paused: input.paused,
            estop: input.estop,
            startup: input.startup,
            ended: None,
            goals: input.goals.iter().map(|g| [g.x, g.y]).collect(),
            robots,
            d_avg,
            m: hull_overlap(&q, &teams, k),
            cameras: input.cameras,
            note: None,
        }
    }
}

/// One sample of the recent past, for a page that connects mid-session:
/// its plots and trails start full.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct HistoryEntry {
    /// Session time, seconds.
    pub t: f64,
    /// As in [`Snapshot::d_avg`].
    pub d_avg: Vec<Vec<Option<f64>>>,
    /// As in [`Snapshot::m`].
    pub m: f64,
    /// Each robot's position, when known and not lost.
    pub poses: Vec<Option<[f64; 2]>>,
}

/// The recent past at a fixed spacing in session time.
#[derive(Debug, Clone)]
pub struct History {
    entries: std::collections::VecDeque<HistoryEntry>,
    spacing: f64,
    span: f64,
}

impl History {
    /// Keep one entry per `spacing` seconds over the last `span` seconds.
    pub fn new(spacing: f64, span: f64) -> Self {
        Self {
            entries: Default::default(),
            spacing,
            span,
        }
    }

    /// Take `s` in if it is at least `spacing` after the newest entry (a
    /// session time going back by more than a second, as when a replay
    /// restarts, starts afresh).
    pub fn observe(&mut self, s: &Snapshot) {
        if let Some(last) = self.entries.back() {
            if s.t < last.t - 1.0 {
                self.entries.clear();
            } else if s.t - last.t < self.spacing {
                return;
            }
        }
        self.entries.push_back(HistoryEntry {
            t: s.t,
            d_avg: s.d_avg.clone(),
            m: s.m,
            poses: s
                .robots
                .iter()
                .map(|r| r.pose.filter(|_| !r.lost).map(|p| [p[0], p[1]]))
                .collect(),
        });
        while self.entries.front().is_some_and(|e| s.t - e.t > self.span) {
            self.entries.pop_front();
        }
    }

    /// The entries, oldest first.
    pub fn entries(&self) -> impl Iterator<Item = &HistoryEntry> {
        self.entries.iter()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Pose2;

    fn track(robot: usize, x: f64, y: f64) -> Track {
        Track {
            robot,
            pose: Some(Pose2 { x, y, theta: 0.5 }),
            seen: true,
            age: Some(Duration::ZERO),
            lost: false,
            velocity: Vec2::zeros(),
        }
    }

    #[test]
    fn history_keeps_a_spaced_window_and_restarts_when_time_goes_back() {
        let mut h = History::new(0.1, 1.0);
        for i in 0..40 {
            let s = Snapshot {
                t: i as f64 * 0.04,
                robots: vec![RobotView {
                    pose: Some([i as f64, 0.0, 0.0]),
                    lost: i % 2 == 1,
                    ..Default::default()
                }],
                ..Default::default()
            };
            h.observe(&s);
        }
        let ts: Vec<f64> = h.entries().map(|e| e.t).collect();
        assert!(ts.windows(2).all(|w| w[1] - w[0] >= 0.1 - 1e-9), "{ts:?}");
        assert!(ts[ts.len() - 1] - ts[0] <= 1.0 && *ts.last().unwrap() > 1.4, "{ts:?}");
        // Lost robots leave no trail.
        assert!(h
            .entries()
            .all(|e| e.poses[0].is_none() == ((e.t / 0.04).round() as i64 % 2 == 1)));
        h.observe(&Snapshot {
            t: 1.5,
            ..Default::default()
        });
        assert!(h.entries().count() > 1, "a small step back is ignored");
        h.observe(&Snapshot::default());
        assert_eq!(h.entries().count(), 1);
    }

    #[test]
    fn snapshot_carries_poses_stops_and_team_distances() {
        let mut tracks = vec![track(0, 0.0, 0.0), track(1, 1.0, 0.0), track(2, 0.0, 2.0)];
        tracks.push(Track {
            robot: 3,
            pose: None,
            seen: false,
            age: None,
            lost: true,
            velocity: Vec2::zeros(),
        });
        let stopped = [None, Some(StopReason::EStop), None, Some(StopReason::Lost)];
        let s = Snapshot::build(SnapshotInput {
            t: Duration::from_millis(1500),
            frames: 45,
            tracks: &tracks,
            teams: &[0, 0, 1, 1],
            team_count: 2,
            goals: vec![Vec2::new(0.2, 0.3), Vec2::new(1.0, 1.0)],
            stopped: &stopped,
            links: vec![None; 4],
            paused: false,
            estop: true,
            startup: false,
            cameras: Vec::new(),
        });
        assert_eq!(s.t, 1.5);
        assert_eq!(s.robots[0].pose, Some([0.0, 0.0, 0.5]));
        assert_eq!(s.robots[1].stopped, Some("e-stop"));
        assert!(s.robots[3].lost && s.robots[3].pose.is_none());
        // Team 0: one pair 1 m apart; team 1 has one robot placed.
        assert_eq!(s.d_avg[0][0], Some(1.0));
        assert_eq!(s.d_avg[1][1], None);
        let between = s.d_avg[0][1].unwrap();
        assert!((between - (2.0 + 5f64.sqrt()) / 2.0).abs() < 1e-12, "{between}");
        assert_eq!(s.goals, vec![[0.2, 0.3], [1.0, 1.0]]);
        let json = serde_json::to_value(&s).unwrap();
        assert_eq!(json["robots"][1]["stopped"], "e-stop");
        assert!(json["d_avg"][1][1].is_null());
    }
}
