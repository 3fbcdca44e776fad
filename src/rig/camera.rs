//! The virtual rig's camera: a live frame source that, when each frame is
//! due, advances the simulated world to the frame's time, hands the true
//! poses to the judge and renders them through the scenario's camera.
//! Its input ends at the scenario's duration, or [`SETTLED`] after every
//! robot is inside its team's goal region.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use opencv::core::Mat;

use super::{Judge, RigError};
use crate::fixture::scenario::Scenario;
use crate::fixture::Renderer;
use crate::frames::{FrameError, Producer};
use crate::geometry::Pose2;
use crate::link::sim::SharedWorld;

/// The run ends once every robot has been inside its team's goal region this long.
pub const SETTLED: Duration = Duration::from_secs(3);

/// Renders the simulated world, paced like a camera. Its footage ends at the
/// scenario's duration, or once every robot has settled in its goal region.
pub struct VirtualCamera {
    renderer: Renderer,
    world: SharedWorld,
    configured: Vec<Option<usize>>,
    statics: Vec<Pose2>,
    judge: Arc<Mutex<Judge>>,
    size: (u32, u32),
    fps: f64,
    frames: u64,
    next: u64,
    epoch: Instant,
    speed: f64,
}

impl VirtualCamera {
    /// A camera over `world`; scenario robot `j` is configured robot
    /// `configured[j]` (or stands at `statics[j]`). Frames are paced at
    /// `speed` × real time from now and end at the scenario's duration.
    pub(super) fn new(
        scenario: &Scenario,
        world: SharedWorld,
        configured: Vec<Option<usize>>,
        statics: Vec<Pose2>,
        judge: Arc<Mutex<Judge>>,
        speed: f64,
    ) -> Result<Self, RigError> {
        let renderer = Renderer::new(scenario)?;
        Ok(Self {
            renderer,
            world,
            configured,
            statics,
            judge,
            size: (scenario.camera.width, scenario.camera.height),
            fps: scenario.fps,
            frames: scenario.frame_count(),
            next: 0,
            epoch: Instant::now(),
            speed: speed.max(1e-3),
        })
    }
}

impl Producer for VirtualCamera {
    fn size(&self) -> (u32, u32) {
        self.size
    }

    fn fps(&self) -> f64 {
        self.fps
    }

    fn epoch(&self) -> Instant {
        self.epoch
    }

    fn next(&mut self) -> Result<Option<(u64, Duration, Mat)>, FrameError> {
        // Exposures that passed while the reader was busy are lost, as with a camera.
        let current = (self.epoch.elapsed().as_secs_f64() * self.speed * self.fps).floor() as u64;
        let index = self.next.max(current);
        if index >= self.frames {
            return Ok(None);
        }
        let t = Duration::from_secs_f64(index as f64 / self.fps);
        self.next = index + 1;
        // Exposure: wait for the frame's time, like a camera.
        let due = self.epoch + t.div_f64(self.speed);
        if let Some(wait) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        let truth: Vec<Pose2> = {
            let mut w = self.world.lock().expect("sim world poisoned");
            w.advance_to(t);
            w.robots().iter().map(|r| r.pose).collect()
        };
        {
            let mut judge = self.judge.lock().expect("judge poisoned");
            judge.observe(t, &truth);
            if judge.settled_for(t) >= SETTLED {
                tracing::info!(
                    t = t.as_secs_f64(),
                    "virtual rig: every robot in its goal region; ending"
                );
                return Ok(None);
            }
        }
        let poses: Vec<Pose2> = self
            .configured
            .iter()
            .zip(&self.statics)
            .map(|(c, s)| c.map_or(*s, |i| truth[i]))
            .collect();
        let image = self
            .renderer
            .render_live(t.as_secs_f64(), &poses)
            .map_err(|e| FrameError::Produce {
                source_desc: "virtual camera".into(),
                reason: e.to_string(),
            })?;
        Ok(Some((index, t, image)))
    }
}
