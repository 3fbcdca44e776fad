//! An external controller: a program outside the server (the Python API,
//! `python/swarmrig`) that is shown each tick's world and answers with one
//! planar velocity per robot it drives.
//!
//! This module is the pure half: the `[controller.external]` settings, the
//! two messages ([`WorldMsg`] out, [`VelocitiesMsg`] back) and the [`Gate`]
//! that checks an answer before any of it reaches the drive. The transport
//! (zenoh) is the runtime's edge, `crate::bridge`. What the gate lets through
//! then passes every safety check a built-in controller's velocity passes
//! (arena barrier, separation, stops), so an external controller can do no
//! more than a built-in one.

use std::collections::{BTreeMap, HashMap};
use std::time::Duration;

use serde::{Deserialize, Serialize};

use super::grid::Grid;
use super::{clamp_norm, Goal, RobotState};
use crate::checks::Problems;
use crate::geometry::Vec2;
use crate::link::StopReason;

/// `[controller.external]` as written.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExternalSection {
    /// How long a tick waits for the answer, ms (default: half the tick period).
    pub deadline_ms: Option<u64>,
    /// With a built-in `kind`: the teams the external controller drives
    /// instead (by name). With `kind = "external"`: empty (it drives every team).
    pub teams: Vec<String>,
    /// Where the server listens for the controller: `local` (a private
    /// Unix socket on this computer) or `tls/HOST:PORT` (mutual TLS with
    /// the lab's keys, for a controller on another computer).
    pub endpoint: Option<String>,
    /// How long a session waits for the script to connect before its
    /// first frame, seconds (default 30).
    pub wait_s: Option<f64>,
}

/// Where the external controller reaches the server.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Endpoint {
    /// A Unix socket in a directory only this user can enter.
    Local,
    /// `tls/HOST:PORT`, mutual TLS with `network.keys`.
    Tls(String),
}

/// `[controller.external]`, validated (team names are resolved by `config`).
#[derive(Debug, Clone, PartialEq)]
pub struct ExternalSettings {
    /// How long a tick waits for the answer.
    pub deadline: Duration,
    /// The teams it drives, by name; empty: every team.
    pub team_names: Vec<String>,
    /// Where it connects.
    pub endpoint: Endpoint,
    /// How long a session waits for the script to connect.
    pub wait: Duration,
}

impl ExternalSection {
    /// Check the fields for a controller ticking every `period`; `all_teams`
    /// when `kind = "external"`.
    pub fn validate(&self, period: Duration, all_teams: bool, p: &mut Problems) -> ExternalSettings {
        let period_ms = period.as_secs_f64() * 1e3;
        let deadline = match self.deadline_ms {
            None => period.mul_f64(0.5),
            Some(ms) => {
                // The answer must come within the tick, or ticks would queue behind it.
                if ms == 0 || (ms as f64) >= period_ms {
                    p.add(
                        "external.deadline_ms",
                        format!("must be at least 1 and less than the tick period ({period_ms:.1} ms)"),
                    );
                }
                Duration::from_millis(ms.max(1))
            }
        };
        if all_teams && !self.teams.is_empty() {
            p.add(
                "external.teams",
                "with kind = \"external\" the external controller drives every team; `teams` is for running \
                 it beside a built-in controller (kind = \"vgvo\", …)",
            );
        }
        let endpoint = match self.endpoint.as_deref() {
            None | Some("local") => Endpoint::Local,
            Some(e) => match e.split_once('/') {
                Some(("tls", hp)) if host_port(hp).is_some() => Endpoint::Tls(e.to_string()),
                _ => {
                    p.add(
                        "external.endpoint",
                        format!("expected `local` or `tls/HOST:PORT` (a controller on another computer authenticates), got `{e}`"),
                    );
                    Endpoint::Local
                }
            },
        };
        let wait_s = self.wait_s.unwrap_or(30.0);
        p.in_range("external.wait_s", wait_s, 0.1, 3600.0);
        ExternalSettings {
            deadline,
            team_names: self.teams.clone(),
            endpoint,
            wait: Duration::from_secs_f64(if wait_s.is_finite() {
                wait_s.clamp(0.1, 3600.0)
            } else {
                30.0
            }),
        }
    }
}

/// `HOST:PORT` split, when the host is an IP address (IPv6 in brackets) or
/// a host name and the port is not 0; nothing else (no `#` or `?`
/// settings: zenoh would read them as the link's own).
pub fn host_port(s: &str) -> Option<(&str, u16)> {
    let (host, port) = s.rsplit_once(':')?;
    let port = port.parse::<u16>().ok().filter(|p| *p > 0)?;
    let ip = match host.strip_prefix('[').and_then(|h| h.strip_suffix(']')) {
        Some(v6) => v6.parse::<std::net::Ipv6Addr>().is_ok(),
        None => host.parse::<std::net::Ipv4Addr>().is_ok(),
    };
    let labels_ok = host
        .split('.')
        .all(|l| !l.is_empty() && l.len() <= 63 && l.chars().all(|c| c.is_ascii_alphanumeric() || c == '-'));
    // All digits is an address, and not a valid one if it did not parse as one.
    let numeric = host.split('.').all(|l| l.chars().all(|c| c.is_ascii_digit()));
    let name = host.len() <= 253 && labels_ok && !numeric;
    (ip || name).then_some((host, port))
}

/// The largest answer the server parses, bytes (a hundred robots' velocities are about 5 kB).
pub const MAX_ANSWER: usize = 64 * 1024;

/// A team as the controller sees it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TeamMsg {
    /// Name.
    pub name: String,
    /// Goal, metres.
    pub goal: [f64; 2],
    /// Arrival radius, metres.
    pub goal_radius: f64,
    /// Whether the external controller drives this team.
    pub external: bool,
}

/// A robot as the controller sees it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RobotMsg {
    /// Name.
    pub name: String,
    /// Team name.
    pub team: String,
    /// Floor position, metres (the last seen position for a lost robot).
    pub x: f64,
    /// Floor position, metres.
    pub y: f64,
    /// Heading, radians.
    pub theta: f64,
    /// Estimated velocity, m/s.
    pub vx: f64,
    /// Estimated velocity, m/s.
    pub vy: f64,
    /// Seen in the newest frame.
    pub seen: bool,
    /// Takes part in this tick (not lost and not stopped by a hold).
    pub active: bool,
    /// Its place in its team's formation at the goal, metres.
    pub target: [f64; 2],
    /// The velocity the server passed on for it last tick, m/s, after every
    /// clamp and safety check (zero when it was stopped): where the next
    /// tick's acceleration limit starts from. Zero for robots the external
    /// controller does not drive.
    pub commanded: [f64; 2],
    /// The robots within the sensing radius (eq. 4.9), nearest first, as
    /// indices into `robots`.
    pub neighbours: Vec<usize>,
    /// Whether the external controller drives it (it answers for it).
    pub driven: bool,
}

/// One tick's world, published to the external controller.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WorldMsg {
    /// The server session it belongs to (answers name it).
    pub session: u64,
    /// Tick number within the session (answers name it).
    pub tick: u64,
    /// Tick time, seconds since the session's start.
    pub t: f64,
    /// Time since the previous tick, seconds.
    pub dt: f64,
    /// How long the server waits for the answer, seconds.
    pub deadline: f64,
    /// Virtual sensing radius, metres.
    pub sensing_radius: f64,
    /// Largest speed the server passes on, m/s.
    pub max_speed: f64,
    /// Largest acceleration the server passes on, m/s².
    pub max_accel: f64,
    /// Arena `[width, height, margin]`, metres.
    pub arena: [f64; 3],
    /// Teams, in configuration order.
    pub teams: Vec<TeamMsg>,
    /// Robots, in configuration order.
    pub robots: Vec<RobotMsg>,
    /// Whether the server waits for an answer this tick: it does not when
    /// no robot the controller drives is free to move (all held or lost).
    pub wait: bool,
    /// The session has ended; no further worlds come.
    pub ended: bool,
}

/// The controller's answer to one world.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VelocitiesMsg {
    /// The world's session.
    pub session: u64,
    /// The world's tick.
    pub tick: u64,
    /// Planar velocity `[vx, vy]` per robot name, m/s; a non-finite
    /// component is sent as `null`.
    pub velocities: BTreeMap<String, [Option<f64>; 2]>,
}

/// What the world message is built from, besides the robots' states.
pub struct Roster<'a> {
    /// Robot names, configuration order.
    pub names: &'a [String],
    /// Team names, configuration order.
    pub team_names: &'a [String],
    /// Arena `[width, height, margin]`.
    pub arena: [f64; 3],
    /// Virtual sensing radius.
    pub sensing_radius: f64,
}

/// Every robot in one tick, configuration order.
#[derive(Debug, Clone, Copy)]
pub struct Robots<'a> {
    /// As the controller sees it.
    pub states: &'a [RobotState],
    /// Seen in the newest frame.
    pub seen: &'a [bool],
    /// Has a position at all (seen once).
    pub placed: &'a [bool],
}

/// The world message of one tick (session and tick numbers are the transport's to fill).
pub fn world_msg(
    roster: &Roster<'_>,
    gate: &Gate,
    robots: Robots<'_>,
    goals: &[Goal],
    t: Duration,
    dt: f64,
) -> WorldMsg {
    let Robots { states, seen, placed } = robots;
    // A robot never seen has no position: it is nobody's neighbour.
    let far = Vec2::new(f64::MAX, f64::MAX);
    let points: Vec<Vec2> = states
        .iter()
        .zip(placed)
        .map(|(s, &p)| if p { s.pose.position() } else { far })
        .collect();
    let grid = Grid::new(&points, roster.sensing_radius);
    let mut near = Vec::new();
    let robots = states
        .iter()
        .enumerate()
        .map(|(i, s)| {
            near.clear();
            if placed.get(i).copied().unwrap_or(false) {
                grid.neighbours(&points, i, roster.sensing_radius, None, &mut near);
                near.retain(|&(_, j)| placed[j]);
            }
            RobotMsg {
                name: roster.names[i].clone(),
                team: roster.team_names[s.team].clone(),
                x: s.pose.x,
                y: s.pose.y,
                theta: s.pose.theta,
                vx: s.velocity.x,
                vy: s.velocity.y,
                seen: seen.get(i).copied().unwrap_or(false),
                active: s.active,
                target: [s.target.x, s.target.y],
                commanded: [gate.last[i].x, gate.last[i].y],
                neighbours: near.iter().map(|&(_, j)| j).collect(),
                driven: gate.driven[i],
            }
        })
        .collect();
    WorldMsg {
        session: 0,
        tick: 0,
        t: t.as_secs_f64(),
        dt,
        deadline: gate.deadline.as_secs_f64(),
        sensing_radius: roster.sensing_radius,
        max_speed: gate.max_speed,
        max_accel: gate.max_accel,
        arena: roster.arena,
        teams: goals
            .iter()
            .enumerate()
            .map(|(k, g)| TeamMsg {
                name: roster.team_names[k].clone(),
                goal: [g.position.x, g.position.y],
                goal_radius: g.radius,
                external: gate.teams[k],
            })
            .collect(),
        robots,
        wait: gate.needs_answer(states),
        ended: false,
    }
}

/// One thing wrong with an answer: counted, and logged once per reason.
#[derive(Debug, Clone, PartialEq)]
pub struct Refusal {
    /// Short kebab-case reason (`controller-non-finite`, …).
    pub reason: &'static str,
    /// The robot name it concerns, as the controller wrote it.
    pub robot: String,
    /// What was wrong.
    pub detail: String,
}

/// Checks each answer against the roster and the limits, and keeps what the
/// drive needs from it (each driven robot's last velocity, for the
/// acceleration limit and the feed-forward).
#[derive(Debug, Clone)]
pub struct Gate {
    index: HashMap<String, usize>,
    names: Vec<String>,
    /// Per robot: driven by the external controller.
    driven: Vec<bool>,
    /// Per team: driven by the external controller.
    teams: Vec<bool>,
    deadline: Duration,
    max_speed: f64,
    max_accel: f64,
    /// Each driven robot's velocity as finally sent last tick.
    last: Vec<Vec2>,
    /// Each driven robot's acceleration from `last` to this tick's velocity.
    accel: Vec<Vec2>,
    /// This tick's step.
    dt: f64,
}

impl Gate {
    /// A gate for robots `names` on `robot_teams`, of which the teams
    /// `driven_teams` are driven externally, with the controller's limits.
    pub fn new(
        names: &[String],
        robot_teams: &[usize],
        driven_teams: &[bool],
        deadline: Duration,
        max_speed: f64,
        max_accel: f64,
    ) -> Self {
        Self {
            index: names.iter().enumerate().map(|(i, n)| (n.clone(), i)).collect(),
            names: names.to_vec(),
            driven: robot_teams
                .iter()
                .map(|&t| driven_teams.get(t).copied().unwrap_or(false))
                .collect(),
            teams: driven_teams.to_vec(),
            deadline,
            max_speed,
            max_accel,
            last: vec![Vec2::zeros(); names.len()],
            accel: vec![Vec2::zeros(); names.len()],
            dt: 0.0,
        }
    }

    /// Whether robot `i` is driven externally.
    pub fn drives(&self, i: usize) -> bool {
        self.driven.get(i).copied().unwrap_or(false)
    }

    /// How long a tick waits for the answer.
    pub fn deadline(&self) -> Duration {
        self.deadline
    }

    /// Whether any externally driven robot is free to move this tick.
    pub fn needs_answer(&self, states: &[RobotState]) -> bool {
        states.iter().enumerate().any(|(i, s)| self.drives(i) && s.active)
    }

    /// Robot `i`'s acceleration this tick, from its velocity last tick to
    /// the one [`Gate::settle`]d (the drive's feed-forward).
    pub fn acceleration(&self, i: usize) -> Option<Vec2> {
        self.accel.get(i).copied()
    }

    /// Every driven robot was stopped at once (a hold): each ramps up from rest.
    pub fn rest(&mut self) {
        self.last.iter_mut().for_each(|v| *v = Vec2::zeros());
        self.accel.iter_mut().for_each(|a| *a = Vec2::zeros());
    }

    /// Robot `i` is finally sent velocity `v` this tick, after every check
    /// (zero when it is stopped): its acceleration is taken to it, and the
    /// next tick's acceleration limit starts from it.
    pub fn settle(&mut self, i: usize, v: Vec2) {
        if let (Some(last), Some(accel)) = (self.last.get_mut(i), self.accel.get_mut(i)) {
            *accel = if self.dt > 0.0 {
                (v - *last) / self.dt
            } else {
                Vec2::zeros()
            };
            *last = v;
        }
    }

    /// Each robot's velocity from `answer` (`None`: none came in time):
    /// `Ok(v)` for a driven, active robot with a usable velocity (clamped to
    /// the speed and acceleration limits), `Err(reason)` for a driven robot
    /// that must be held, and `Ok(zero)` for robots not driven externally
    /// (whose velocity comes from elsewhere). Everything wrong is returned
    /// as refusals.
    pub fn apply(
        &mut self,
        answer: Option<&VelocitiesMsg>,
        states: &[RobotState],
        dt: f64,
    ) -> (Vec<Result<Vec2, StopReason>>, Vec<Refusal>) {
        let n = states.len();
        self.dt = dt;
        let mut refused = Vec::new();
        let mut given: Vec<Option<Vec2>> = vec![None; n];
        let mut bad: Vec<bool> = vec![false; n];
        if let Some(a) = answer {
            for (name, v) in &a.velocities {
                let Some(&i) = self.index.get(name) else {
                    refused.push(Refusal {
                        reason: "controller-unknown-robot",
                        robot: name.clone(),
                        detail: "no robot of that name in the lab".into(),
                    });
                    continue;
                };
                if !self.driven[i] {
                    refused.push(Refusal {
                        reason: "controller-not-its-robot",
                        robot: name.clone(),
                        detail: "its team is driven by the built-in controller".into(),
                    });
                    continue;
                }
                match v {
                    [Some(x), Some(y)] if x.is_finite() && y.is_finite() => given[i] = Some(Vec2::new(*x, *y)),
                    _ => {
                        bad[i] = true;
                        refused.push(Refusal {
                            reason: "controller-non-finite",
                            robot: name.clone(),
                            detail: format!("velocity {v:?} is not finite: robot held"),
                        });
                    }
                }
            }
        }
        let mut out = Vec::with_capacity(n);
        for i in 0..n {
            if !self.driven[i] {
                out.push(Ok(Vec2::zeros()));
                continue;
            }
            // A robot held here is stopped, and settled at rest, by the control loop.
            if !states[i].active {
                out.push(Err(StopReason::Lost));
                continue;
            }
            let Some(wanted) = given[i] else {
                let reason = if answer.is_none() {
                    StopReason::ControllerLate
                } else {
                    if !bad[i] {
                        refused.push(Refusal {
                            reason: "controller-missing-robot",
                            robot: self.name(i),
                            detail: "the answer has no velocity for it: robot held".into(),
                        });
                    }
                    StopReason::ControllerRefused
                };
                out.push(Err(reason));
                continue;
            };
            let mut v = wanted;
            // Rounding of a velocity scaled to the limit is not excess.
            if v.norm() > self.max_speed * (1.0 + 1e-9) {
                refused.push(Refusal {
                    reason: "controller-over-speed",
                    robot: self.name(i),
                    detail: format!("{:.3} m/s clamped to {:.3} m/s", v.norm(), self.max_speed),
                });
                v = clamp_norm(v, self.max_speed);
            }
            let step = v - self.last[i];
            let room = self.max_accel * dt;
            if step.norm() > room * (1.0 + 1e-9) {
                refused.push(Refusal {
                    reason: "controller-over-accel",
                    robot: self.name(i),
                    detail: format!(
                        "{:.3} m/s² clamped to {:.3} m/s²",
                        step.norm() / dt.max(1e-9),
                        self.max_accel
                    ),
                });
                v = self.last[i] + clamp_norm(step, room);
            }
            out.push(Ok(v));
        }
        (out, refused)
    }

    fn name(&self, i: usize) -> String {
        self.names[i].clone()
    }
}

#[cfg(test)]
mod tests;
