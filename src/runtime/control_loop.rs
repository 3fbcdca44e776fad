//! The control tick: tracks in, one command per robot out, with the safety
//! checks applied first. Pure and synchronous; the runtime calls
//! [`ControlLoop::tick`] at the control rate.

use std::time::Duration;

use crate::config::Settings;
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

/// Controller, drive and safety, stepped once per tick.
pub struct ControlLoop {
    controller: Box<dyn Controller>,
    drive: Drive,
    goals: Vec<Goal>,
    teams: Vec<usize>,
    arena: crate::config::Arena,
    min_separation: f64,
    camera_stall: Duration,
    dt: f64,
    /// Time of the previous tick.
    last_tick: Option<Duration>,
    held: Option<StopReason>,
}

impl ControlLoop {
    /// Build from settings.
    pub fn new(s: &Settings) -> Self {
        let models: Vec<_> = s.robots.iter().map(|r| r.model.geometry()).collect();
        let radii: Vec<f64> = models.iter().map(|m| m.body_radius).collect();
        Self {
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
            camera_stall: s.safety.camera_stall,
            dt: 1.0 / s.controller.rate_hz,
            last_tick: None,
            held: None,
        }
    }

    /// The controller's name.
    pub fn controller_name(&self) -> &'static str {
        self.controller.name()
    }

    /// Change a team's goal.
    pub fn set_goal(&mut self, team: usize, position: Vec2) {
        if let Some(g) = self.goals.get_mut(team) {
            g.position = position;
        }
    }

    /// Hold every robot stopped (e-stop) until [`ControlLoop::release`].
    pub fn hold(&mut self, reason: StopReason) {
        self.held = Some(reason);
    }

    /// Release a hold.
    pub fn release(&mut self) {
        self.held = None;
    }

    /// Decide every robot's command at tick time `t`, given the latest tracks
    /// and the capture time of the newest frame.
    pub fn tick(&mut self, t: Duration, tracks: &[Track], last_frame: Option<Duration>) -> TickOutput {
        // The controller and drive integrate over the time since the last
        // tick (ticks follow frames, so it varies), within [½, 2] periods.
        let dt = match self.last_tick {
            Some(prev) if t > prev => (t - prev).as_secs_f64().clamp(0.5 * self.dt, 2.0 * self.dt),
            _ => self.dt,
        };
        self.last_tick = Some(t);
        let n = self.teams.len();
        let mut stop: Vec<Option<StopReason>> = vec![None; n];
        let stalled = match last_frame {
            None => true,
            Some(f) => t.saturating_sub(f) > self.camera_stall,
        };
        for (i, tr) in tracks.iter().enumerate() {
            stop[i] = if let Some(r) = self.held {
                Some(r)
            } else if stalled {
                Some(StopReason::CameraStall)
            } else if tr.lost || tr.pose.is_none() {
                Some(StopReason::Lost)
            } else {
                let p = tr.pose.expect("checked");
                (!self.arena.contains_with_margin(p.x, p.y)).then_some(StopReason::OutOfArena)
            };
        }
        // Separation: stop both robots of any pair that is too close.
        for i in 0..n {
            for j in i + 1..n {
                if let (Some(a), Some(b)) = (tracks[i].pose, tracks[j].pose) {
                    if tracks[i].lost || tracks[j].lost {
                        continue;
                    }
                    if (a.position() - b.position()).norm() < self.min_separation {
                        stop[i] = stop[i].or(Some(StopReason::Separation));
                        stop[j] = stop[j].or(Some(StopReason::Separation));
                    }
                }
            }
        }
        let states: Vec<RobotState> = tracks
            .iter()
            .enumerate()
            .map(|(i, tr)| RobotState {
                pose: tr.pose.unwrap_or_default(),
                velocity: tr.velocity,
                team: self.teams[i],
                active: stop[i].is_none(),
            })
            .collect();
        let world = World {
            robots: &states,
            goals: &self.goals,
        };
        let velocities = self.controller.step(&world, dt);
        let commands = (0..n)
            .map(|i| {
                if let Some(reason) = stop[i] {
                    self.drive.reset(i);
                    return Command::Stop(reason);
                }
                let s = &states[i];
                let goal = self.goals[s.team];
                if (goal.position - s.pose.position()).norm() <= goal.radius && velocities[i].norm() < 1e-9 {
                    self.drive.reset(i);
                    return Command::Stop(StopReason::AtGoal);
                }
                Command::Drive(self.drive.step(
                    i,
                    DriveInput {
                        pose: s.pose,
                        velocity: velocities[i],
                    },
                    dt,
                ))
            })
            .collect();
        TickOutput { t, commands }
    }
}
