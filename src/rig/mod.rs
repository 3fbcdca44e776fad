//! The closed-loop virtual rig: the `sim` link's simulated robots filmed by
//! a virtual camera that renders their true poses through a scenario's
//! camera model (the fixture renderer). `swarmrig run` on a config whose
//! `camera.source` is `virtual:SCENARIO` runs the whole loop — rendering,
//! localisation, tracking, control, drive, safety, links — with no hardware.
//!
//! The rig owns the ground truth: every rendered frame's true poses go to a
//! [`truth::Judge`], which reports whether every robot reached its goal,
//! whether eq. 4.16 held throughout, and whether any robots collided or
//! left the arena.

pub mod camera;
pub mod truth;

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use crate::config::Settings;
use crate::fixture::scenario::{Scenario, ScenarioError};
use crate::fixture::RenderError;
use crate::frames::CameraSource;
use crate::geometry::Pose2;
use crate::link::sim::{SharedWorld, SimWorld};
use crate::link::LinkSpec;

pub use camera::VirtualCamera;
pub use truth::{Judge, RigReport};

/// Why the virtual rig cannot be set up.
#[derive(Debug, thiserror::Error)]
pub enum RigError {
    /// The scenario could not be read.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// A configured robot is not in the scenario.
    #[error("robot {robot}: no robot with tag {tag} in the virtual rig's scenario {}", scenario.display())]
    MissingRobot {
        /// Robot.
        robot: String,
        /// Its tag.
        tag: u32,
        /// Scenario file.
        scenario: PathBuf,
    },
    /// A robot on a hardware link: the virtual camera would film robots that never move.
    #[error(
        "robot {robot}: a virtual camera films simulated robots, but this robot's link is {kind}; \
         set links.force = \"sim\" (or run with --dry-run)"
    )]
    HardwareLink {
        /// Robot.
        robot: String,
        /// Its link kind.
        kind: String,
    },
    /// A simulation (`run --sim`) without a scenario to start the robots from.
    #[error("a simulation starts the robots where a virtual rig's scenario places them: set camera.source = \"virtual:SCENARIO\"")]
    NoScenario,
    /// The renderer could not be set up.
    #[error(transparent)]
    Render(#[from] RenderError),
    /// The ground-truth file could not be written.
    #[error("cannot write the ground truth to {}", path.display())]
    Truth {
        /// File.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
}

/// The simulated world, its scenario and its ground truth.
pub struct VirtualRig {
    scenario: Scenario,
    path: PathBuf,
    world: SharedWorld,
    /// For each scenario robot, the configured robot it is (by tag).
    configured: Vec<Option<usize>>,
    judge: Arc<Mutex<Judge>>,
}

impl std::fmt::Debug for VirtualRig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("VirtualRig")
            .field("scenario", &self.path)
            .finish_non_exhaustive()
    }
}

impl VirtualRig {
    /// The rig of a config whose camera is virtual; `None` for any other camera.
    /// Robots start where the scenario places them at time zero.
    pub fn from_settings(settings: &Settings) -> Result<Option<Self>, RigError> {
        let CameraSource::Virtual(path) = &settings.camera.source else {
            return Ok(None);
        };
        let scenario = Scenario::load(path)?;
        Self::new(settings, scenario, path).map(Some)
    }

    /// The rig of `scenario` (read from `path`) for the configured robots.
    pub fn new(settings: &Settings, scenario: Scenario, path: &Path) -> Result<Self, RigError> {
        let mut poses = Vec::with_capacity(settings.robots.len());
        let mut configured = vec![None; scenario.robots.len()];
        for (i, robot) in settings.robots.iter().enumerate() {
            let j = scenario
                .robots
                .iter()
                .position(|s| s.tag == robot.tag)
                .ok_or_else(|| RigError::MissingRobot {
                    robot: robot.name.clone(),
                    tag: robot.tag,
                    scenario: path.to_path_buf(),
                })?;
            match settings.effective_link(i) {
                LinkSpec::Sim | LinkSpec::DryRun => {}
                other => {
                    return Err(RigError::HardwareLink {
                        robot: robot.name.clone(),
                        kind: other.kind().as_str().to_string(),
                    })
                }
            }
            configured[j] = Some(i);
            poses.push(scenario.robots[j].motion.pose_at(0.0));
        }
        let models: Vec<_> = settings.robots.iter().map(|r| r.model.geometry()).collect();
        let world = SimWorld::new(&models, &poses, settings.sim).shared();
        Ok(Self {
            judge: Arc::new(Mutex::new(Judge::new(settings))),
            scenario,
            path: path.to_path_buf(),
            world,
            configured,
        })
    }

    /// The simulated world the `sim` links drive.
    pub fn world(&self) -> SharedWorld {
        self.world.clone()
    }

    /// Record the ground truth of every frame to a CSV file (`t,robot,x,y,theta`).
    pub fn record_truth(&self, path: &Path) -> Result<(), RigError> {
        let file = std::fs::File::create(path).map_err(|source| RigError::Truth {
            path: path.to_path_buf(),
            source,
        })?;
        self.judge
            .lock()
            .expect("judge poisoned")
            .record_to(csv::Writer::from_writer(file));
        Ok(())
    }

    /// A camera filming the world, pacing its frames at `speed` × real time.
    pub fn camera(&self, speed: f64) -> Result<VirtualCamera, RigError> {
        let statics: Vec<Pose2> = self.scenario.robots.iter().map(|r| r.motion.pose_at(0.0)).collect();
        VirtualCamera::new(
            &self.scenario,
            self.world.clone(),
            self.configured.clone(),
            statics,
            self.judge.clone(),
            speed,
        )
    }

    /// The world without a camera (`run --sim`): advance it to `t`, let the
    /// judge see it, and return every configured robot's true pose and
    /// velocity; `None` once the run is over (the scenario's duration, or
    /// [`camera::SETTLED`] after every robot reached its goal region).
    pub fn truth_at(&self, t: std::time::Duration) -> Option<Vec<(Pose2, crate::geometry::Vec2)>> {
        if t.as_secs_f64() > self.scenario.duration {
            return None;
        }
        let truth: Vec<(Pose2, crate::geometry::Vec2)> = {
            let mut w = self.world.lock().expect("sim world poisoned");
            w.advance_to(t);
            w.robots().iter().map(|r| (r.pose, r.velocity())).collect()
        };
        let mut judge = self.judge.lock().expect("judge poisoned");
        judge.observe(t, &truth.iter().map(|(p, _)| *p).collect::<Vec<_>>());
        if judge.settled_for(t) >= camera::SETTLED {
            tracing::info!(
                t = t.as_secs_f64(),
                "simulation: every robot in its goal region; ending"
            );
            return None;
        }
        Some(truth)
    }

    /// How many commands each robot has been handed so far: once every
    /// count has grown, the control loop has acted on the world it last saw.
    pub fn command_counts(&self) -> Vec<u64> {
        let w = self.world.lock().expect("sim world poisoned");
        w.robots().iter().map(|r| r.commands).collect()
    }

    /// What the ground truth says about the run so far.
    pub fn report(&self) -> RigReport {
        let mut judge = self.judge.lock().expect("judge poisoned");
        judge.flush();
        judge.report()
    }
}
