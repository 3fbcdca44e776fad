//! Reading a recording back: the recorded config, every frame's tracks and
//! every tick's commands, from a finished file or from one a killed session
//! left (read up to its last complete message).

use std::path::{Path, PathBuf};
use std::time::Duration;

use serde::Deserialize;

use super::{ConfigMsg, RecordError, TrackMsg, TracksMsg};
use crate::geometry::{Pose2, Vec2};
use crate::vision::Track;

/// One recorded command.
#[derive(Debug, Clone, Deserialize)]
pub struct RecordedCommand {
    /// Robot name.
    pub robot: String,
    /// `drive` or `stop`.
    pub kind: String,
    /// Stop reason.
    pub reason: Option<String>,
}

#[derive(Deserialize)]
struct CommandsIn {
    t: f64,
    commands: Vec<RecordedCommand>,
}

/// What a recording holds.
#[derive(Debug, Clone, Default)]
pub struct Recorded {
    /// The lab file's path and text, as recorded.
    pub config: Option<(PathBuf, String)>,
    /// Every frame: capture time and tracks.
    pub frames: Vec<(Duration, Vec<TrackMsg>)>,
    /// Every tick's commands.
    pub commands: Vec<(Duration, Vec<RecordedCommand>)>,
    /// Whether the file read to its end (false: a session that was killed).
    pub complete: bool,
}

/// Read a recording.
pub fn read(path: &Path) -> Result<Recorded, RecordError> {
    let bad = |message: String| RecordError::Mcap {
        path: path.to_path_buf(),
        message,
    };
    let bytes = std::fs::read(path).map_err(|source| RecordError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    let stream = mcap::MessageStream::new_with_options(&bytes, mcap::read::Options::IgnoreEndMagic.into())
        .map_err(|e| bad(format!("not an MCAP file ({e})")))?;
    let mut out = Recorded {
        complete: true,
        ..Default::default()
    };
    for (n, m) in stream.enumerate() {
        let m = match m {
            Ok(m) => m,
            Err(e) => {
                tracing::warn!(file = %path.display(), message = n, error = %e, "recording ends abruptly; read up to here");
                out.complete = false;
                break;
            }
        };
        let json = |e: serde_json::Error| bad(format!("message {n} on {}: {e}", m.channel.topic));
        match m.channel.topic.as_str() {
            "/config" => {
                let c: ConfigMsg = serde_json::from_slice(&m.data).map_err(json)?;
                out.config = Some((PathBuf::from(c.path), c.toml));
            }
            "/tracks" => {
                let f: TracksMsg = serde_json::from_slice(&m.data).map_err(json)?;
                out.frames.push((Duration::from_secs_f64(f.t.max(0.0)), f.tracks));
            }
            "/commands" => {
                let c: CommandsIn = serde_json::from_slice(&m.data).map_err(json)?;
                out.commands.push((Duration::from_secs_f64(c.t.max(0.0)), c.commands));
            }
            _ => {}
        }
    }
    Ok(out)
}

/// Recorded tracks as the tracker's, in the order of `robots` (names); an
/// error names a configured robot the recording does not have.
pub fn tracks_for(recorded: &[TrackMsg], robots: &[String]) -> Result<Vec<Track>, String> {
    robots
        .iter()
        .enumerate()
        .map(|(i, name)| {
            let r = recorded
                .iter()
                .find(|r| &r.robot == name)
                .ok_or_else(|| format!("robot {name} is not in the recording"))?;
            let pose = match (r.x, r.y, r.theta) {
                (Some(x), Some(y), Some(th)) => Some(Pose2::new(x, y, th)),
                _ => None,
            };
            Ok(Track {
                robot: i,
                pose,
                seen: r.seen,
                age: None,
                lost: r.lost,
                velocity: Vec2::new(r.vx, r.vy),
            })
        })
        .collect()
}
