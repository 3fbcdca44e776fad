//! Ground truth of the virtual rig, judged as the dissertation's
//! experiments are: goals reached, eq. 4.16 (every team's average
//! within-team distance below its average distance to every other team),
//! collisions between bodies, and bodies leaving the arena. Pure: it sees
//! one frame of true poses at a time.

use std::fmt;
use std::time::Duration;

use serde::Serialize;

use crate::config::Settings;
use crate::geometry::{Pose2, Vec2};
use crate::sim::metrics::{average_distances, kumar_margin};

/// The verdict of the ground truth.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct RigReport {
    /// Frames judged.
    pub frames: u64,
    /// Length of the judged run, seconds.
    pub duration_s: f64,
    /// Robots that entered their team's goal region at some time.
    pub reached_goal: usize,
    /// Robots inside their team's goal region at the end.
    pub at_goal_at_end: usize,
    /// Robots in the rig.
    pub robots: usize,
    /// Robots that never reached their goal region.
    pub never_reached: Vec<String>,
    /// First time every robot was inside its goal region at once, seconds.
    pub all_at_goal_s: Option<f64>,
    /// Smallest centre-to-centre distance of any pair, metres.
    pub min_separation_m: f64,
    /// Frames in which two bodies overlapped (counted per pair).
    pub collisions: u64,
    /// Pairs that collided.
    pub collided: Vec<(String, String)>,
    /// Robot-frames with a body outside the arena.
    pub boundary_violations: u64,
    /// Robots that left the arena.
    pub left_arena: Vec<String>,
    /// Eq. 4.16 (two or more teams): whether it held in every frame.
    pub eq_4_16_held: Option<bool>,
    /// Smallest eq. 4.16 margin `d_kl − max(d_kk, d_ll)` over the run, metres.
    pub eq_4_16_min_margin_m: Option<f64>,
    /// Frames in which eq. 4.16 did not hold.
    pub eq_4_16_broken_frames: u64,
}

/// Judges true poses frame by frame (and optionally writes them out).
pub struct Judge {
    names: Vec<String>,
    teams: Vec<usize>,
    team_count: usize,
    goals: Vec<(Vec2, f64)>,
    radii: Vec<f64>,
    arena: (f64, f64),
    reached: Vec<bool>,
    left: Vec<bool>,
    collided: Vec<(usize, usize)>,
    last: Vec<Pose2>,
    /// Since when every robot has been inside its goal region, if it is now.
    all_inside_since: Option<Duration>,
    report: RigReport,
    csv: Option<csv::Writer<std::fs::File>>,
}

impl Judge {
    /// A judge for the configured robots, teams, goals and arena.
    pub fn new(settings: &Settings) -> Self {
        let n = settings.robots.len();
        Self {
            names: settings.robots.iter().map(|r| r.name.clone()).collect(),
            teams: settings.robots.iter().map(|r| r.team).collect(),
            team_count: settings.teams.len(),
            goals: settings
                .teams
                .iter()
                .map(|t| (Vec2::new(t.goal[0], t.goal[1]), t.goal_radius))
                .collect(),
            radii: settings.robots.iter().map(|r| r.model.geometry().body_radius).collect(),
            arena: (settings.arena.width, settings.arena.height),
            reached: vec![false; n],
            left: vec![false; n],
            collided: Vec::new(),
            last: Vec::new(),
            all_inside_since: None,
            report: RigReport {
                robots: n,
                min_separation_m: f64::INFINITY,
                ..Default::default()
            },
            csv: None,
        }
    }

    /// Also write every judged frame to `w` as `t,robot,x,y,theta_deg`.
    pub fn record_to(&mut self, mut w: csv::Writer<std::fs::File>) {
        let _ = w.write_record(["t", "robot", "x", "y", "theta_deg"]);
        self.csv = Some(w);
    }

    /// Flush the recording, if any.
    pub fn flush(&mut self) {
        if let Some(w) = &mut self.csv {
            if let Err(e) = w.flush() {
                tracing::error!(error = %e, "cannot write the ground truth");
            }
        }
    }

    fn at_goal(&self, i: usize, p: Vec2) -> bool {
        let (g, r) = self.goals[self.teams[i]];
        (p - g).norm() <= r
    }

    /// Judge one frame: the true pose of every configured robot at `t`.
    pub fn observe(&mut self, t: Duration, poses: &[Pose2]) {
        let q: Vec<Vec2> = poses.iter().map(|p| p.position()).collect();
        let r = &mut self.report;
        r.frames += 1;
        r.duration_s = t.as_secs_f64();
        let mut all = true;
        for (i, p) in q.iter().enumerate() {
            let inside = self.at_goal(i, *p);
            self.reached[i] |= inside;
            all &= inside;
            let rad = self.radii[i];
            let out = p.x < rad || p.y < rad || p.x > self.arena.0 - rad || p.y > self.arena.1 - rad;
            if out {
                self.report.boundary_violations += 1;
                self.left[i] = true;
            }
        }
        self.all_inside_since = if all { self.all_inside_since.or(Some(t)) } else { None };
        let r = &mut self.report;
        if all && r.all_at_goal_s.is_none() {
            r.all_at_goal_s = Some(t.as_secs_f64());
        }
        for i in 0..q.len() {
            for j in i + 1..q.len() {
                let d = (q[i] - q[j]).norm();
                r.min_separation_m = r.min_separation_m.min(d);
                if d < self.radii[i] + self.radii[j] {
                    r.collisions += 1;
                    if !self.collided.contains(&(i, j)) {
                        self.collided.push((i, j));
                    }
                }
            }
        }
        if self.team_count >= 2 {
            let margin = kumar_margin(&average_distances(&q, &self.teams, self.team_count));
            let m = r.eq_4_16_min_margin_m.map_or(margin, |m| m.min(margin));
            r.eq_4_16_min_margin_m = Some(m);
            if margin <= 0.0 {
                r.eq_4_16_broken_frames += 1;
            }
        }
        if let Some(w) = &mut self.csv {
            for (name, p) in self.names.iter().zip(poses) {
                let row = [
                    format!("{:.4}", t.as_secs_f64()),
                    name.clone(),
                    format!("{:.5}", p.x),
                    format!("{:.5}", p.y),
                    format!("{:.3}", p.theta.to_degrees()),
                ];
                if let Err(e) = w.write_record(&row) {
                    tracing::error!(error = %e, "cannot write the ground truth; recording stopped");
                    self.csv = None;
                    break;
                }
            }
        }
        self.last = poses.to_vec();
    }

    /// How long every robot has been inside its goal region, as of `t`
    /// (zero when one is outside).
    pub fn settled_for(&self, t: Duration) -> Duration {
        self.all_inside_since.map_or(Duration::ZERO, |s| t.saturating_sub(s))
    }

    /// The verdict so far.
    pub fn report(&self) -> RigReport {
        let mut r = self.report.clone();
        r.reached_goal = self.reached.iter().filter(|&&b| b).count();
        r.never_reached = (0..self.names.len())
            .filter(|&i| !self.reached[i])
            .map(|i| self.names[i].clone())
            .collect();
        r.at_goal_at_end = (0..self.last.len())
            .filter(|&i| self.at_goal(i, self.last[i].position()))
            .count();
        r.collided = self
            .collided
            .iter()
            .map(|&(i, j)| (self.names[i].clone(), self.names[j].clone()))
            .collect();
        r.left_arena = (0..self.names.len())
            .filter(|&i| self.left[i])
            .map(|i| self.names[i].clone())
            .collect();
        if self.team_count >= 2 && r.frames > 0 {
            r.eq_4_16_held = Some(r.eq_4_16_broken_frames == 0);
        }
        if r.frames == 0 {
            r.min_separation_m = 0.0;
        }
        r
    }
}

impl fmt::Display for RigReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "virtual rig, by the ground truth ({} frames, {:.1} s):",
            self.frames, self.duration_s
        )?;
        write!(
            f,
            "  goals: {}/{} robots reached their team's goal region, {} inside it at the end",
            self.reached_goal, self.robots, self.at_goal_at_end
        )?;
        match self.all_at_goal_s {
            Some(t) => writeln!(f, "; all inside at {t:.1} s")?,
            None => writeln!(f)?,
        }
        if !self.never_reached.is_empty() {
            writeln!(f, "  never reached: {}", self.never_reached.join(", "))?;
        }
        if let (Some(held), Some(m)) = (self.eq_4_16_held, self.eq_4_16_min_margin_m) {
            writeln!(
                f,
                "  eq. 4.16: {} (smallest margin {:.3} m, {} frames broken)",
                if held { "held throughout" } else { "broken" },
                m,
                self.eq_4_16_broken_frames
            )?;
        }
        writeln!(
            f,
            "  collisions: {} robot-pair frames{}; smallest separation {:.3} m",
            self.collisions,
            if self.collided.is_empty() {
                String::new()
            } else {
                let pairs: Vec<String> = self.collided.iter().map(|(a, b)| format!("{a}/{b}")).collect();
                format!(" ({})", pairs.join(", "))
            },
            self.min_separation_m
        )?;
        writeln!(
            f,
            "  boundary: {} robot-frames outside the arena{}",
            self.boundary_violations,
            if self.left_arena.is_empty() {
                String::new()
            } else {
                format!(" ({})", self.left_arena.join(", "))
            }
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn settings() -> Settings {
        let text = r#"
[arena]
width = 2.0
height = 1.0
[camera]
source = "x.avi"
[[teams]]
name = "A"
goal = [1.5, 0.5]
goal_radius = 0.2
[[teams]]
name = "B"
goal = [0.5, 0.5]
goal_radius = 0.2
[[robots]]
name = "a1"
tag = 0
team = "A"
[[robots]]
name = "a2"
tag = 1
team = "A"
[[robots]]
name = "b1"
tag = 2
team = "B"
[[robots]]
name = "b2"
tag = 3
team = "B"
"#;
        crate::config::parse(text, std::path::Path::new("t.toml"), &Default::default()).expect("valid")
    }

    fn at(points: &[(f64, f64)]) -> Vec<Pose2> {
        points.iter().map(|&(x, y)| Pose2::new(x, y, 0.0)).collect()
    }

    #[test]
    fn goals_segregation_collisions_and_boundary() {
        let mut j = Judge::new(&settings());
        let ms = Duration::from_millis;
        // Start: segregated, each team on its own side.
        j.observe(ms(0), &at(&[(0.4, 0.4), (0.4, 0.6), (1.6, 0.4), (1.6, 0.6)]));
        let r = j.report();
        assert_eq!((r.reached_goal, r.eq_4_16_held, r.collisions), (0, Some(true), 0));
        // Mixed and touching: eq. 4.16 breaks, a1/b1 collide; b2 off the floor.
        j.observe(ms(50), &at(&[(1.0, 0.5), (0.4, 0.6), (1.05, 0.5), (1.98, 0.6)]));
        // Everyone home.
        j.observe(ms(100), &at(&[(1.5, 0.4), (1.5, 0.6), (0.5, 0.4), (0.5, 0.6)]));
        let r = j.report();
        assert_eq!(r.frames, 3);
        assert_eq!((r.reached_goal, r.at_goal_at_end, r.all_at_goal_s), (4, 4, Some(0.1)));
        assert_eq!(j.settled_for(ms(400)), ms(300));
        assert_eq!(r.eq_4_16_held, Some(false));
        assert_eq!(r.eq_4_16_broken_frames, 1);
        assert!(r.eq_4_16_min_margin_m.expect("two teams") < 0.0);
        assert_eq!(r.collided, vec![("a1".to_string(), "b1".to_string())]);
        assert!((r.min_separation_m - 0.05).abs() < 1e-9);
        assert_eq!(
            (r.boundary_violations, r.left_arena.clone()),
            (1, vec!["b2".to_string()])
        );
        let text = r.to_string();
        assert!(text.contains("eq. 4.16: broken") && text.contains("a1/b1"), "{text}");
    }
}
