//! The simulated world's feed (`run --sim`): the virtual rig's robots
//! without its camera. Every control period the world is advanced and its
//! true poses go to the control task as perfectly tracked robots, so a
//! controller can be tried faster than real time. At `--speed max` the feed
//! is in lock step with the control loop: the world of period k+1 is made
//! only once every robot has been commanded after the world of period k was
//! handed over (or [`LOCKSTEP_WAIT`] of wall time has passed, when a tick
//! does not follow a frame): longer than a tick waits for its external
//! controller, so a tick that gives up still acts before the world moves on.

use std::sync::Arc;
use std::time::{Duration, Instant};

use tokio::sync::mpsc;

use super::feed::{send_tracks, sleep_until_due, Started, VisionMsg};
use super::pipeline::Speed;
use super::RuntimeError;
use crate::rig::VirtualRig;
use crate::vision::Track;

/// How long, at most, a lock-stepped feed waits for the control loop.
pub const LOCKSTEP_WAIT: Duration = Duration::from_secs(2);

/// Feed the rig's true poses every `period`, paced at `speed`.
pub(super) fn start_sim(
    rig: Arc<VirtualRig>,
    period: Duration,
    speed: Speed,
) -> Result<(Started, mpsc::Receiver<VisionMsg>), RuntimeError> {
    let (tx, rx) = mpsc::channel(1);
    let epoch = tokio::time::Instant::now();
    let thread = std::thread::Builder::new()
        .name("sim".into())
        .spawn(move || {
            let mut k: u32 = 0;
            // Each robot's commands when the last world was handed over.
            let mut handed: Vec<u64> = Vec::new();
            loop {
                let t = period * k;
                match speed {
                    Speed::Realtime(rate) => sleep_until_due(epoch, t, rate),
                    Speed::Max if k > 0 => {
                        let acted = |now: &[u64]| now.iter().zip(&handed).all(|(n, h)| n > h);
                        let since = Instant::now();
                        while !acted(&rig.command_counts()) && since.elapsed() < LOCKSTEP_WAIT {
                            if tx.is_closed() {
                                return;
                            }
                            std::thread::sleep(Duration::from_micros(50));
                        }
                    }
                    Speed::Max => {}
                }
                let Some(truth) = rig.truth_at(t) else { break };
                handed = rig.command_counts();
                let tracks = truth
                    .into_iter()
                    .enumerate()
                    .map(|(robot, (pose, velocity))| Track {
                        robot,
                        pose: Some(pose),
                        seen: true,
                        age: Some(Duration::ZERO),
                        lost: false,
                        velocity,
                    })
                    .collect();
                if !send_tracks(&tx, t, tracks) {
                    return;
                }
                k += 1;
            }
            let _ = tx.blocking_send(VisionMsg::Done { corrupt: 0 });
        })
        .map_err(RuntimeError::Thread)?;
    Ok((
        Started {
            source: "simulation (the virtual rig's world, no camera)".into(),
            epoch,
            thread,
            cameras: None,
        },
        rx,
    ))
}
