//! The report of a recorded session (`swarmrig report`): per-frame team
//! metrics from the recorded tracks — d_avg within and between teams (eq.
//! 4.16, the dissertation's Fig. 4.5) and the hulls' overlap M (eq. 3.15) —
//! and a summary of what the session did. Pure: a [`Recorded`] in, numbers out.

use std::collections::BTreeMap;

use serde::Serialize;

use std::time::Duration;

use super::msgs::TrackMsg;
use super::read::{Recorded, RecordedCommand};
use crate::geometry::Vec2;
use crate::sim::metrics::{average_distances, hull_overlap, kumar_margin};

/// Robots and teams, as the recorded config names them.
#[derive(Debug, Clone, PartialEq)]
pub struct Roster {
    /// Team names, in config order.
    pub teams: Vec<String>,
    /// Robot name → team index.
    pub robots: BTreeMap<String, usize>,
}

impl Roster {
    /// The roster of `teams` (in config order) and `(robot, team name)` pairs.
    pub fn new(teams: Vec<String>, robots: &[(String, String)]) -> Result<Self, String> {
        let mut by_name = BTreeMap::new();
        for (name, team) in robots {
            let k = teams
                .iter()
                .position(|t| t == team)
                .ok_or_else(|| format!("robot {name}: team {team} is not among the teams"))?;
            by_name.insert(name.clone(), k);
        }
        Ok(Self { teams, robots: by_name })
    }
}

/// Team metrics of one frame.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct FrameMetrics {
    /// Capture time, seconds.
    pub t: f64,
    /// d_avg between teams k and l (k ≤ l), metres.
    pub d_avg: Vec<Vec<f64>>,
    /// M, square metres.
    pub m: f64,
    /// Eq. 4.16's smallest margin, metres (two or more teams).
    pub margin: Option<f64>,
    /// Smallest centre distance of any two robots, metres.
    pub min_separation: f64,
}

/// Per-robot figures.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct RobotReport {
    /// Frames in which it was seen.
    pub frames_seen: usize,
    /// Frames in which it was lost.
    pub frames_lost: usize,
    /// Distance travelled along its tracked positions, metres.
    pub distance_m: f64,
    /// Drive commands.
    pub drives: usize,
    /// Stop commands by reason.
    pub stops: BTreeMap<String, usize>,
}

/// The report.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Report {
    /// Frames recorded.
    pub frames: usize,
    /// Ticks recorded.
    pub ticks: usize,
    /// Recorded time span, seconds.
    pub duration_s: f64,
    /// Whether the recording was finished (false: the session was killed).
    pub complete: bool,
    /// Team names.
    pub teams: Vec<String>,
    /// Frames in which eq. 4.16 held, of those with every team seen.
    pub eq_4_16_held_frames: usize,
    /// Frames where eq. 4.16 could be evaluated.
    pub eq_4_16_frames: usize,
    /// Smallest eq. 4.16 margin, metres.
    pub eq_4_16_min_margin_m: Option<f64>,
    /// Smallest separation of any two robots, metres.
    pub min_separation_m: Option<f64>,
    /// Per robot.
    pub robots: BTreeMap<String, RobotReport>,
    /// Per frame.
    #[serde(skip)]
    pub series: Vec<FrameMetrics>,
}

/// Compute the report of a recording held in memory.
pub fn report(rec: &Recorded, roster: &Roster) -> Report {
    let mut b = ReportBuilder::new(roster);
    for (t, tracks) in &rec.frames {
        b.frame(*t, tracks);
    }
    for (_, commands) in &rec.commands {
        b.commands(commands);
    }
    b.finish(rec.complete)
}

/// The report, computed as a recording streams past: one frame or tick at
/// a time, holding only the per-frame figures.
#[derive(Debug)]
pub struct ReportBuilder {
    roster: Roster,
    robots: BTreeMap<String, RobotReport>,
    last: BTreeMap<String, Vec2>,
    series: Vec<FrameMetrics>,
    ticks: usize,
    span: Option<(Duration, Duration)>,
}

impl ReportBuilder {
    /// A report over the robots and teams of `roster`.
    pub fn new(roster: &Roster) -> Self {
        Self {
            roster: roster.clone(),
            robots: BTreeMap::new(),
            last: BTreeMap::new(),
            series: Vec::new(),
            ticks: 0,
            span: None,
        }
    }

    /// One frame's tracks at capture time `t`.
    pub fn frame(&mut self, t: Duration, tracks: &[TrackMsg]) {
        let k = self.roster.teams.len();
        let (mut q, mut teams) = (Vec::new(), Vec::new());
        // One track per roster robot counts (a file from elsewhere may
        // repeat one a million times: the pair loops below are quadratic).
        let mut counted = std::collections::HashSet::new();
        for tr in tracks {
            if !self.roster.robots.contains_key(&tr.robot) || !counted.insert(tr.robot.as_str()) {
                continue;
            }
            let r = self.robots.entry(tr.robot.clone()).or_default();
            r.frames_seen += usize::from(tr.seen);
            r.frames_lost += usize::from(tr.lost);
            let (Some(x), Some(y)) = (tr.x, tr.y) else { continue };
            if !(x.is_finite() && y.is_finite()) {
                continue;
            }
            let p = Vec2::new(x, y);
            if let Some(prev) = self.last.insert(tr.robot.clone(), p) {
                r.distance_m += (p - prev).norm();
            }
            q.push(p);
            teams.push(self.roster.robots[&tr.robot]);
        }
        let all_teams = (0..k).all(|team| teams.iter().filter(|&&x| x == team).count() >= 2);
        let d = average_distances(&q, &teams, k);
        let mut min_sep = f64::INFINITY;
        for i in 0..q.len() {
            for j in i + 1..q.len() {
                min_sep = min_sep.min((q[i] - q[j]).norm());
            }
        }
        self.series.push(FrameMetrics {
            t: t.as_secs_f64(),
            m: hull_overlap(&q, &teams, k),
            margin: (k >= 2 && all_teams).then(|| kumar_margin(&d)),
            d_avg: d,
            min_separation: min_sep,
        });
        self.span = Some(match self.span {
            Some((first, _)) => (first, t),
            None => (t, t),
        });
    }

    /// One tick's commands.
    pub fn commands(&mut self, commands: &[RecordedCommand]) {
        self.ticks += 1;
        for c in commands {
            let r = self.robots.entry(c.robot.clone()).or_default();
            if c.kind == "drive" {
                r.drives += 1;
            } else {
                *r.stops.entry(c.reason.clone().unwrap_or_default()).or_default() += 1;
            }
        }
    }

    /// Frames seen so far.
    pub fn frames(&self) -> usize {
        self.series.len()
    }

    /// The report; `complete` says whether the recording read to its end.
    pub fn finish(self, complete: bool) -> Report {
        let margins: Vec<f64> = self.series.iter().filter_map(|s| s.margin).collect();
        let seps: Vec<f64> = self
            .series
            .iter()
            .map(|s| s.min_separation)
            .filter(|s| s.is_finite())
            .collect();
        Report {
            frames: self.series.len(),
            ticks: self.ticks,
            duration_s: self.span.map_or(0.0, |(a, b)| b.saturating_sub(a).as_secs_f64()),
            complete,
            teams: self.roster.teams.clone(),
            eq_4_16_held_frames: margins.iter().filter(|&&m| m > 0.0).count(),
            eq_4_16_frames: margins.len(),
            eq_4_16_min_margin_m: margins.iter().copied().reduce(f64::min),
            min_separation_m: seps.iter().copied().reduce(f64::min),
            robots: self.robots,
            series: self.series,
        }
    }
}

impl std::fmt::Display for Report {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "recording: {} frames, {} ticks over {:.2} s{}",
            self.frames,
            self.ticks,
            self.duration_s,
            if self.complete {
                ""
            } else {
                " (ends abruptly: the session was killed)"
            }
        )?;
        if let Some(m) = self.eq_4_16_min_margin_m {
            writeln!(
                f,
                "  eq. 4.16 held in {} of {} frames; smallest margin {m:.3} m",
                self.eq_4_16_held_frames, self.eq_4_16_frames
            )?;
        }
        if let Some(s) = self.min_separation_m {
            writeln!(f, "  smallest separation {s:.3} m")?;
        }
        writeln!(
            f,
            "  {:<12} {:>6} {:>6} {:>9} {:>7}  stops",
            "robot", "seen", "lost", "travel m", "drives"
        )?;
        for (name, r) in &self.robots {
            let stops: Vec<String> = r.stops.iter().map(|(k, v)| format!("{k} {v}")).collect();
            writeln!(
                f,
                "  {name:<12} {:>6} {:>6} {:>9.3} {:>7}  {}",
                r.frames_seen,
                r.frames_lost,
                r.distance_m,
                r.drives,
                stops.join(", ")
            )?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn track(robot: &str, x: f64, y: f64) -> TrackMsg {
        TrackMsg {
            robot: robot.into(),
            x: Some(x),
            y: Some(y),
            theta: Some(0.0),
            seen: true,
            lost: false,
            vx: 0.0,
            vy: 0.0,
        }
    }

    #[test]
    fn metrics_per_frame_and_per_robot() {
        let pairs: Vec<(String, String)> = [("a1", "A"), ("a2", "A"), ("b1", "B"), ("b2", "B")]
            .iter()
            .map(|(r, t)| (r.to_string(), t.to_string()))
            .collect();
        let roster = Roster::new(vec!["A".into(), "B".into()], &pairs).expect("roster");
        assert!(Roster::new(vec!["A".into()], &pairs).is_err());
        assert_eq!(roster.robots["b2"], 1);
        let frame = |dx: f64| {
            vec![
                track("a1", 0.0, 0.0),
                track("a2", 0.0, 0.2),
                track("b1", dx, 0.0),
                track("b2", dx, 0.2),
            ]
        };
        let rec = Recorded {
            config: None,
            frames: vec![(Duration::ZERO, frame(1.0)), (Duration::from_millis(100), frame(0.05))],
            commands: vec![(
                Duration::ZERO,
                vec![RecordedCommand {
                    robot: "a1".into(),
                    kind: "stop".into(),
                    reason: Some("lost".into()),
                }],
            )],
            complete: true,
        };
        let r = report(&rec, &roster);
        assert_eq!(
            (r.frames, r.ticks, r.eq_4_16_frames, r.eq_4_16_held_frames),
            (2, 1, 2, 1)
        );
        assert!((r.series[0].d_avg[0][0] - 0.2).abs() < 1e-12);
        assert!(r.series[1].margin.expect("two teams") < 0.0);
        assert!((r.robots["b1"].distance_m - 0.95).abs() < 1e-12);
        assert_eq!(r.robots["a1"].stops["lost"], 1);
        assert!((r.min_separation_m.expect("pairs") - 0.05).abs() < 1e-12);
        assert!(r.to_string().contains("eq. 4.16 held in 1 of 2 frames"));
    }
}
