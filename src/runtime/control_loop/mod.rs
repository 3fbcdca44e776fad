//! The control tick: tracks in, one command per robot out, with the safety
//! checks applied first. Pure and synchronous; the runtime calls
//! [`ControlLoop::tick`] at the control rate.

use std::time::Duration;

use crate::config::Settings;
use crate::control::external::{self, Gate, Refusal, VelocitiesMsg, WorldMsg};
use crate::control::{self, Controller, Goal, RobotState, World};
use crate::drive::{Drive, DriveInput};
use crate::geometry::Vec2;
use crate::link::{Command, StopReason};
use crate::vision::Track;

/// One control tick's decision for every robot.
#[derive(Debug, Clone, PartialEq)]
pub struct TickOutput {
    /// Tick time.
    pub t: Duration,
    /// Command per robot, in configuration order.
    pub commands: Vec<Command>,
}

/// Largest speed towards a wall per metre left to the arena's margin (1/s).
pub const WALL_GAIN: f64 = 2.0;

/// Distance inside the margin at which the wall barrier already stops outward motion, metres.
pub const WALL_BUFFER: f64 = 0.01;

/// A tick decided up to the controller: who is stopped and why, what
/// every robot's state is. [`ControlLoop::finish`] completes it.
#[derive(Debug, Clone)]
pub struct Plan {
    t: Duration,
    dt: f64,
    stop: Vec<Option<StopReason>>,
    /// Per robot, the offsets to the robots closer than the safety separation.
    close: Vec<Vec<Vec2>>,
    states: Vec<RobotState>,
    seen: Vec<bool>,
    /// Per robot: whether it has a position at all (seen once).
    placed: Vec<bool>,
}

/// Controller, drive and safety, stepped once per tick.
pub struct ControlLoop {
    controller: Box<dyn Controller>,
    drive: Drive,
    goals: Vec<Goal>,
    teams: Vec<usize>,
    arena: crate::config::Arena,
    min_separation: f64,
    /// See [`crate::config::SafetySettings::stop_latency`].
    stop_latency: Duration,
    camera_stall: Duration,
    dt: f64,
    /// Time of the previous tick.
    last_tick: Option<Duration>,
    held: Option<StopReason>,
    /// Each robot's place in its team's formation at the goal.
    formations: control::formation::Formations,
    radii: Vec<f64>,
    /// Per robot, the velocity its last command asked for (zero after a stop).
    sent: Vec<Vec2>,
    /// With an external controller: its gate, and what its world message names.
    external: Option<(Gate, Names)>,
}

/// The names a world message carries.
struct Names {
    robots: Vec<String>,
    teams: Vec<String>,
    arena: [f64; 3],
    sensing_radius: f64,
}

impl ControlLoop {
    /// Build from settings.
    pub fn new(s: &Settings) -> Self {
        let models: Vec<_> = s.robots.iter().map(|r| r.model.geometry()).collect();
        // The controller keeps bodies further apart than the safety
        // separation (plus a margin), so the separation stop stays a backstop.
        let radii: Vec<f64> = models
            .iter()
            .map(|m| control::planning_radius(m.body_radius, s.safety.min_separation))
            .collect();
        let external = s.controller.external().map(|e| {
            let driven: Vec<bool> = s
                .teams
                .iter()
                .map(|t| e.team_names.is_empty() || e.team_names.contains(&t.name))
                .collect();
            let robots: Vec<String> = s.robots.iter().map(|r| r.name.clone()).collect();
            let teams: Vec<usize> = s.robots.iter().map(|r| r.team).collect();
            let gate = Gate::new(
                &robots,
                &teams,
                &driven,
                e.deadline,
                s.controller.max_speed,
                s.controller.max_accel,
            );
            let names = Names {
                robots,
                teams: s.teams.iter().map(|t| t.name.clone()).collect(),
                arena: [s.arena.width, s.arena.height, s.arena.margin],
                sensing_radius: s.controller.sensing_radius,
            };
            (gate, names)
        });
        Self {
            external,
            controller: control::build(&s.controller, &radii, 1),
            drive: Drive::new(s.drive, models),
            goals: s
                .teams
                .iter()
                .map(|t| Goal {
                    position: Vec2::new(t.goal[0], t.goal[1]),
                    radius: t.goal_radius,
                })
                .collect(),
            teams: s.robots.iter().map(|r| r.team).collect(),
            arena: s.arena,
            min_separation: s.safety.min_separation,
            stop_latency: s.safety.stop_latency,
            camera_stall: s.safety.camera_stall,
            dt: 1.0 / s.controller.rate_hz,
            last_tick: None,
            held: None,
            formations: control::formation::Formations::new(
                &s.robots.iter().map(|r| r.team).collect::<Vec<_>>(),
                s.teams.len(),
            ),
            sent: vec![Vec2::zeros(); s.robots.len()],
            radii,
        }
    }

    /// The controller's name.
    pub fn controller_name(&self) -> &'static str {
        self.controller.name()
    }

    /// Each team's current goal.
    pub fn goals(&self) -> Vec<Vec2> {
        self.goals.iter().map(|g| g.position).collect()
    }

    /// Change a team's goal; the team keeps its current formation.
    pub fn set_goal(&mut self, team: usize, position: Vec2) {
        if let Some(g) = self.goals.get_mut(team) {
            g.position = position;
            self.formations.reset(team);
        }
    }

    /// The arena as a barrier on the desired velocity: the speed towards a
    /// wall is at most [`WALL_GAIN`] × the distance left to the margin, so
    /// robots slow down and slide along the walls instead of leaving.
    fn keep_inside(&self, p: Vec2, v: Vec2) -> Vec2 {
        let a = &self.arena;
        let room = |d: f64| WALL_GAIN * (d - WALL_BUFFER).max(0.0);
        Vec2::new(
            v.x.clamp(-room(p.x - a.margin), room(a.width - a.margin - p.x)),
            v.y.clamp(-room(p.y - a.margin), room(a.height - a.margin - p.y)),
        )
    }

    /// Whether `v` takes a robot at `p` (outside the margin) back in.
    fn inward(&self, p: Vec2, v: Vec2) -> bool {
        let a = &self.arena;
        let centre = Vec2::new(0.5 * a.width, 0.5 * a.height);
        v.norm() > 0.0 && v.dot(&(centre - p)) > 0.0
    }

    /// Hold every robot stopped (e-stop) until [`ControlLoop::release`].
    pub fn hold(&mut self, reason: StopReason) {
        self.held = Some(reason);
        // The hold stops them at once: an external controller's next
        // velocities ramp up from rest.
        if let Some((gate, _)) = &mut self.external {
            gate.rest();
        }
    }

    /// The hold in force, if any.
    pub fn held(&self) -> Option<StopReason> {
        self.held
    }

    /// Release a hold.
    pub fn release(&mut self) {
        self.held = None;
    }

    /// Decide every robot's command at tick time `t`, given the latest tracks
    /// and the capture time of the newest frame (with an external
    /// controller configured: as if it had not answered).
    pub fn tick(&mut self, t: Duration, tracks: &[Track], last_frame: Option<Duration>) -> TickOutput {
        let plan = self.plan(t, tracks, last_frame);
        self.finish(plan, None).0
    }

    /// The external controller's deadline, when one is configured.
    pub fn deadline(&self) -> Option<Duration> {
        self.external.as_ref().map(|(g, _)| g.deadline())
    }

    /// The world message of a planned tick, for the external controller.
    pub fn world_msg(&self, plan: &Plan) -> Option<WorldMsg> {
        let (gate, names) = self.external.as_ref()?;
        let roster = external::Roster {
            names: &names.robots,
            team_names: &names.teams,
            arena: names.arena,
            sensing_radius: names.sensing_radius,
        };
        Some(external::world_msg(
            &roster,
            gate,
            external::Robots {
                states: &plan.states,
                seen: &plan.seen,
                placed: &plan.placed,
            },
            &self.goals,
            plan.t,
            plan.dt,
        ))
    }

    /// The first half of a tick at `t`: the holds, safety stops and robot
    /// states before any controller runs.
    pub fn plan(&mut self, t: Duration, tracks: &[Track], last_frame: Option<Duration>) -> Plan {
        // A track whose pose is not finite (a corrupt recording, a broken
        // calibration) is lost: it must reach neither the controller nor
        // the separation check as a position.
        let sane: Vec<Track>;
        let tracks = if tracks.iter().all(finite) {
            tracks
        } else {
            sane = tracks.iter().cloned().map(sanitised).collect();
            &sane
        };
        // The controller and drive integrate over the time since the last
        // tick (ticks follow frames, so it varies), within [½, 2] periods.
        let dt = match self.last_tick {
            Some(prev) if t > prev => (t - prev).as_secs_f64().clamp(0.5 * self.dt, 2.0 * self.dt),
            _ => self.dt,
        };
        self.last_tick = Some(t);
        let n = self.teams.len();
        let mut stop: Vec<Option<StopReason>> = vec![None; n];
        let camera = match last_frame {
            None => Some(StopReason::WaitingForCamera),
            Some(f) if t.saturating_sub(f) > self.camera_stall => Some(StopReason::CameraStall),
            Some(_) => None,
        };
        for (i, tr) in tracks.iter().enumerate() {
            stop[i] = if let Some(r) = self.held {
                Some(r)
            } else if let Some(r) = camera {
                Some(r)
            } else if tr.lost || tr.pose.is_none() {
                Some(StopReason::Lost)
            } else {
                None
            };
        }
        // Separation: pairs closer than the minimum, or that come closer
        // before a stop decided now can take effect, moving as last seen or
        // as last told, whichever closes in more (lost robots count where last
        // seen, at rest). Such a robot is stopped unless the controller moves
        // it away from every robot it is too close to, so pairs can part.
        let horizon = (last_frame.map_or(Duration::ZERO, |f| t.saturating_sub(f)) + self.stop_latency).as_secs_f64();
        let seen_moving = |k: usize| {
            if tracks[k].lost {
                Vec2::zeros()
            } else {
                tracks[k].velocity
            }
        };
        let mut close: Vec<Vec<Vec2>> = vec![Vec::new(); n];
        for i in 0..n {
            for j in i + 1..n {
                if let (Some(a), Some(b)) = (tracks[i].pose, tracks[j].pose) {
                    let d = a.position() - b.position();
                    let seen = closest_approach(d, seen_moving(i) - seen_moving(j), horizon);
                    let told = closest_approach(d, self.sent[i] - self.sent[j], horizon);
                    if seen.min(told) < self.min_separation {
                        close[i].push(d);
                        close[j].push(-d);
                    }
                }
            }
        }
        let positions: Vec<Option<Vec2>> = tracks.iter().map(|t| t.pose.map(|p| p.position())).collect();
        let place = Place {
            goals: &self.goals,
            teams: &self.teams,
            arena: &self.arena,
            radii: &self.radii,
        };
        self.formations.update(&positions, |i, o| place.at(i, o));
        let states: Vec<RobotState> = tracks
            .iter()
            .enumerate()
            .map(|(i, tr)| RobotState {
                pose: tr.pose.unwrap_or_default(),
                velocity: tr.velocity,
                team: self.teams[i],
                active: stop[i].is_none(),
                target: place.at(i, self.formations.offset(i)),
            })
            .collect();
        Plan {
            t,
            dt,
            stop,
            close,
            seen: tracks.iter().map(|t| t.seen).collect(),
            placed: tracks.iter().map(|t| t.pose.is_some()).collect(),
            states,
        }
    }

    /// The second half of a tick: the controllers' velocities (the external
    /// controller's `answer`, `None` when it did not come), through the
    /// safety checks, into commands; and what was wrong with the answer.
    pub fn finish(&mut self, plan: Plan, answer: Option<&VelocitiesMsg>) -> (TickOutput, Vec<Refusal>) {
        let Plan {
            t,
            dt,
            mut stop,
            close,
            states,
            ..
        } = plan;
        let n = states.len();
        // A hold that came while the external controller was awaited wins.
        if let Some(reason) = self.held {
            stop.iter_mut().for_each(|s| *s = Some(reason));
        }
        let world = World {
            robots: &states,
            goals: &self.goals,
        };
        let mut velocities = self.controller.step(&world, dt);
        let mut refused = Vec::new();
        if let Some((gate, _)) = &mut self.external {
            let (given, wrong) = gate.apply(answer, &states, dt);
            refused = wrong;
            for (i, g) in given.into_iter().enumerate() {
                if !gate.drives(i) || stop[i].is_some() {
                    continue;
                }
                match g {
                    Ok(v) => velocities[i] = v,
                    Err(reason) => stop[i] = Some(reason),
                }
            }
        }
        for i in 0..n {
            if stop[i].is_some() {
                continue;
            }
            let p = states[i].pose.position();
            velocities[i] = self.keep_inside(p, velocities[i]);
            // Outside the arena (less its margin): stopped unless heading back in.
            if !self.arena.contains_with_margin(p.x, p.y) && !self.inward(p, velocities[i]) {
                stop[i] = Some(StopReason::OutOfArena);
            }
            let parting = close[i].iter().all(|away| velocities[i].dot(away) >= 0.0);
            if !parting {
                stop[i] = Some(StopReason::Separation);
            }
        }
        let commands = (0..n)
            .map(|i| {
                let external = self.external.as_mut().map(|(g, _)| g).filter(|g| g.drives(i));
                let s = &states[i];
                let at_goal = control::arrived(s, &self.goals[s.team]) && velocities[i].norm() < 1e-9;
                if let Some(reason) = stop[i].or(at_goal.then_some(StopReason::AtGoal)) {
                    self.drive.reset(i);
                    self.sent[i] = Vec2::zeros();
                    if let Some(g) = external {
                        g.settle(i, Vec2::zeros());
                    }
                    return Command::Stop(reason);
                }
                let acceleration = match external {
                    Some(g) => {
                        g.settle(i, velocities[i]);
                        g.acceleration(i)
                    }
                    None => self.controller.acceleration(i),
                };
                self.sent[i] = velocities[i];
                Command::Drive(self.drive.step(
                    i,
                    DriveInput {
                        pose: s.pose,
                        velocity: velocities[i],
                        acceleration,
                    },
                    dt,
                ))
            })
            .collect();
        (TickOutput { t, commands }, refused)
    }
}

/// The least distance over the next `horizon` seconds between two robots
/// `d` apart whose relative velocity is `w`, both moving straight on.
fn closest_approach(d: Vec2, w: Vec2, horizon: f64) -> f64 {
    let speed2 = w.norm_squared();
    let s = if speed2 > 0.0 {
        (-d.dot(&w) / speed2).clamp(0.0, horizon)
    } else {
        0.0
    };
    (d + w * s).norm()
}

/// Whether a track's pose and velocity are finite numbers.
fn finite(t: &Track) -> bool {
    let pose = t
        .pose
        .is_none_or(|p| p.x.is_finite() && p.y.is_finite() && p.theta.is_finite());
    pose && t.velocity.iter().all(|v| v.is_finite())
}

/// The track with a non-finite pose dropped (lost) and a non-finite velocity zeroed.
fn sanitised(mut t: Track) -> Track {
    if !t.velocity.iter().all(|v| v.is_finite()) {
        t.velocity = Vec2::zeros();
    }
    if !finite(&t) {
        t.pose = None;
        t.lost = true;
        t.seen = false;
    }
    t
}

/// Where a robot goes for an offset from its team goal, kept inside the arena.
struct Place<'a> {
    goals: &'a [Goal],
    teams: &'a [usize],
    arena: &'a crate::config::Arena,
    radii: &'a [f64],
}

impl Place<'_> {
    fn at(&self, i: usize, offset: Vec2) -> Vec2 {
        let t = self.goals[self.teams[i]].position + offset;
        let m = self.arena.margin + self.radii[i];
        Vec2::new(
            t.x.clamp(m, (self.arena.width - m).max(m)),
            t.y.clamp(m, (self.arena.height - m).max(m)),
        )
    }
}

#[cfg(test)]
mod tests;
