//! Tracks: one per configured robot, fed with the markers seen in each frame.
//!
//! Identity comes from the tag id. A robot that is not seen keeps its last
//! pose (never extrapolated) and reports how long ago it was seen; after the
//! loss timeout it is reported lost. Tags that belong to no robot are ignored
//! and logged once; a tag seen twice in one frame is flagged and not used.

use std::collections::{HashMap, HashSet};
use std::time::Duration;

use crate::geometry::{wrap_angle, Pose2, Vec2};

use super::localize::MarkerPose;

/// What the tracker knows about one robot after a frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Track {
    /// Index of the robot in the configuration.
    pub robot: usize,
    /// Last known pose (robot heading, offset applied); `None` if never seen.
    pub pose: Option<Pose2>,
    /// Seen in this frame.
    pub seen: bool,
    /// Time since last seen (zero if seen now); `None` if never seen.
    pub age: Option<Duration>,
    /// Unseen for longer than the loss timeout (or never seen).
    pub lost: bool,
    /// Velocity estimate from the last two sightings, m/s.
    pub velocity: Vec2,
}

/// Per-frame anomalies worth reporting.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TrackEvents {
    /// Tag ids seen for the first time that belong to no robot.
    pub unknown_tags: Vec<u32>,
    /// Tag ids seen more than once in this frame.
    pub duplicate_tags: Vec<u32>,
}

#[derive(Debug, Clone, Copy)]
struct State {
    pose: Pose2,
    seen_at: Duration,
    velocity: Vec2,
}

/// The tracking stage.
#[derive(Debug, Clone)]
pub struct Tracker {
    by_tag: HashMap<u32, usize>,
    heading_offsets: Vec<f64>,
    ignored: HashSet<u32>,
    loss_timeout: Duration,
    states: Vec<Option<State>>,
    /// Start a track for every new tag instead of ignoring it.
    discover: bool,
    tags: Vec<u32>,
}

impl Tracker {
    /// A tracker for robots carrying `tags` (index = robot), with heading offsets
    /// in radians and tags to ignore silently (reference markers).
    pub fn new(tags: &[u32], heading_offsets: &[f64], reference_tags: &[u32], loss_timeout: Duration) -> Self {
        Self {
            by_tag: tags.iter().enumerate().map(|(i, &t)| (t, i)).collect(),
            heading_offsets: heading_offsets.to_vec(),
            ignored: reference_tags.iter().copied().collect(),
            loss_timeout,
            states: vec![None; tags.len()],
            discover: false,
            tags: tags.to_vec(),
        }
    }

    /// A tracker with no configured robots that starts a track for every tag
    /// it sees (except `reference_tags`), in order of first sighting.
    pub fn discovering(reference_tags: &[u32], loss_timeout: Duration) -> Self {
        Self {
            discover: true,
            ..Self::new(&[], &[], reference_tags, loss_timeout)
        }
    }

    /// Tag id of each track, by track index.
    pub fn tags(&self) -> &[u32] {
        &self.tags
    }

    /// Take the markers seen in the frame captured at `t`.
    pub fn step(&mut self, t: Duration, markers: &[MarkerPose]) -> (Vec<Track>, TrackEvents) {
        let mut events = TrackEvents::default();
        let mut count: HashMap<u32, usize> = HashMap::new();
        for m in markers {
            *count.entry(m.tag).or_default() += 1;
        }
        let mut seen_now = vec![false; self.states.len()];
        for m in markers {
            if count[&m.tag] > 1 {
                if !events.duplicate_tags.contains(&m.tag) {
                    tracing::warn!(
                        tag = m.tag,
                        copies = count[&m.tag],
                        "tag seen more than once in one frame; ignored"
                    );
                    events.duplicate_tags.push(m.tag);
                }
                continue;
            }
            if self.discover && !self.by_tag.contains_key(&m.tag) && !self.ignored.contains(&m.tag) {
                self.by_tag.insert(m.tag, self.states.len());
                self.tags.push(m.tag);
                self.states.push(None);
                self.heading_offsets.push(0.0);
                seen_now.push(false);
            }
            let Some(&robot) = self.by_tag.get(&m.tag) else {
                if self.ignored.insert(m.tag) {
                    tracing::info!(tag = m.tag, "tag belongs to no robot; ignoring it from now on");
                    events.unknown_tags.push(m.tag);
                }
                continue;
            };
            let pose = Pose2::new(
                m.pose.x,
                m.pose.y,
                wrap_angle(m.pose.theta + self.heading_offsets[robot]),
            );
            let velocity = match self.states[robot] {
                Some(prev) if t > prev.seen_at => {
                    (pose.position() - prev.pose.position()) / (t - prev.seen_at).as_secs_f64()
                }
                Some(prev) => prev.velocity,
                None => Vec2::zeros(),
            };
            self.states[robot] = Some(State {
                pose,
                seen_at: t,
                velocity,
            });
            seen_now[robot] = true;
        }
        let tracks = self
            .states
            .iter()
            .enumerate()
            .map(|(robot, s)| match s {
                None => Track {
                    robot,
                    pose: None,
                    seen: false,
                    age: None,
                    lost: true,
                    velocity: Vec2::zeros(),
                },
                Some(s) => {
                    let age = t.saturating_sub(s.seen_at);
                    Track {
                        robot,
                        pose: Some(s.pose),
                        seen: seen_now[robot],
                        age: Some(age),
                        lost: age > self.loss_timeout,
                        velocity: if seen_now[robot] { s.velocity } else { Vec2::zeros() },
                    }
                }
            })
            .collect();
        (tracks, events)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn marker(tag: u32, x: f64) -> MarkerPose {
        MarkerPose {
            tag,
            pose: Pose2::new(x, 0.5, 0.0),
            decision_margin: 50.0,
            side: 0.05,
        }
    }

    #[test]
    fn loses_robots_after_timeout_and_keeps_last_pose() {
        let mut tr = Tracker::new(&[3, 4], &[0.0, 0.1], &[20], Duration::from_millis(250));
        let (t, _) = tr.step(Duration::ZERO, &[marker(3, 1.0), marker(4, 2.0)]);
        assert!(t.iter().all(|t| t.seen && !t.lost));
        assert!((t[1].pose.unwrap().theta - 0.1).abs() < 1e-12, "heading offset applied");
        let (t, _) = tr.step(Duration::from_millis(200), &[marker(3, 1.01)]);
        assert!(!t[1].seen && !t[1].lost);
        assert_eq!(t[1].age, Some(Duration::from_millis(200)));
        assert!((t[0].velocity.x - 0.05).abs() < 1e-9);
        let (t, _) = tr.step(Duration::from_millis(300), &[marker(3, 1.02)]);
        assert!(t[1].lost);
        assert_eq!(t[1].pose.unwrap().x, 2.0, "not extrapolated");
    }

    #[test]
    fn flags_duplicates_and_unknown_tags_once() {
        let mut tr = Tracker::new(&[3], &[0.0], &[20], Duration::from_millis(250));
        let (t, ev) = tr.step(
            Duration::ZERO,
            &[marker(3, 1.0), marker(3, 1.5), marker(9, 0.1), marker(20, 0.2)],
        );
        assert_eq!(ev.duplicate_tags, vec![3]);
        assert_eq!(ev.unknown_tags, vec![9]);
        assert!(!t[0].seen);
        let (_, ev) = tr.step(Duration::from_millis(10), &[marker(9, 0.1)]);
        assert!(ev.unknown_tags.is_empty());
    }
}
