//! The end-of-session summary printed by `run` and `replay`.

use std::collections::BTreeMap;
use std::fmt;

use serde::Serialize;

/// The `q` quantile of `v` by nearest rank (sorts `v`; `v` must not be empty).
pub fn percentile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1]
}

/// Latency percentiles in milliseconds.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct Latency {
    /// Samples.
    pub count: usize,
    /// Median, ms.
    pub p50_ms: f64,
    /// 99th percentile, ms.
    pub p99_ms: f64,
    /// Maximum, ms.
    pub max_ms: f64,
}

impl Latency {
    /// Percentiles of a set of samples in milliseconds (nearest rank).
    pub fn from_samples(mut ms: Vec<f64>) -> Self {
        if ms.is_empty() {
            return Self::default();
        }
        Self {
            count: ms.len(),
            p50_ms: percentile(&mut ms, 0.5),
            p99_ms: percentile(&mut ms, 0.99),
            max_ms: *ms.last().expect("non-empty"),
        }
    }
}

/// What the external controller did (`controller.external`).
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct ExternalSummary {
    /// Worlds published.
    pub worlds: u64,
    /// Ticks that waited for an answer (some robot it drives free to move).
    pub asked: u64,
    /// Of those, answered before the deadline.
    pub answered: u64,
    /// Of those, not answered in time: its robots were held (`controller-late`).
    pub late: u64,
    /// Of those, no longer waited for because an e-stop or pause came first.
    pub withdrawn: u64,
    /// Publish-to-answer round trip of the answered ticks.
    pub round_trip: Latency,
}

impl ExternalSummary {
    /// From the bridge's counts.
    pub fn of(s: &crate::bridge::ExchangeStats) -> Self {
        Self {
            worlds: s.worlds,
            asked: s.asked,
            answered: s.answered,
            late: s.asked - s.answered - s.withdrawn,
            withdrawn: s.withdrawn,
            round_trip: Latency::from_samples(s.round_trips.clone()),
        }
    }
}

/// Per-robot figures.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct RobotSummary {
    /// Drive commands sent.
    pub commands: u64,
    /// Stop commands sent.
    pub stops: u64,
    /// Times the robot went lost.
    pub lost_events: u64,
    /// Total time spent lost, seconds.
    pub lost_seconds: f64,
    /// Frames in which the robot was seen.
    pub frames_seen: u64,
    /// The link's status at the end (managed hardware links only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub link: Option<crate::link::manager::LinkStatus>,
    /// How the final stop went (managed hardware links only): `acknowledged`,
    /// `written` (a protocol without answers), or `not delivered`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub final_stop: Option<String>,
}

/// What a session did.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct Summary {
    /// Frame source.
    pub source: String,
    /// Controller name.
    pub controller: String,
    /// Frames processed.
    pub frames: u64,
    /// Frames dropped because processing fell behind.
    pub frames_dropped: u64,
    /// Of the dropped frames, those a live source delivered that a newer
    /// frame replaced before they were read (the newest frame wins).
    pub frames_stale: u64,
    /// Frames skipped because they could not be decoded.
    pub frames_corrupt: u64,
    /// Frames refused because their capture time was in the future (beyond
    /// one control period): the control loop does not wait for them.
    pub frames_future: u64,
    /// Control ticks.
    pub ticks: u64,
    /// Session length in control time, seconds.
    pub duration_s: f64,
    /// Safety stops by reason (transitions into the stopped state).
    pub safety_stops: BTreeMap<String, u64>,
    /// Per robot.
    pub robots: BTreeMap<String, RobotSummary>,
    /// Frame-to-command latency: reading a frame (with recorded footage,
    /// decoding it), localising it, and the control tick that first uses
    /// it, up to the hand-off to the links; a live camera's frame is decoded
    /// on its capture thread, before this starts (see `frame_age`).
    pub latency: Latency,
    /// Decoding each frame, when the feed decodes (recorded footage).
    pub decode: Latency,
    /// Localising and tracking each frame.
    pub localisation: Latency,
    /// A live frame's age when its localisation began: from its capture
    /// (a V4L2 camera's driver timestamp; for a stream, when OpenCV returned
    /// it) through decoding and waiting for the vision thread. Capture to
    /// command is this plus `latency`. Empty for recorded footage.
    pub frame_age: Latency,
    /// How the session ended (`end-of-input`, `shutdown`, `fatal`).
    pub ended_by: String,
    /// Input refused at the server's edges (camera-node messages, live-view
    /// requests), by reason ([`crate::refusals`]).
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub refused: BTreeMap<String, u64>,
    /// With several cameras (`[[cameras]]`): each camera's health.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub cameras: Vec<crate::nodes::CameraSummary>,
    /// The virtual rig's verdict from the ground truth, on the virtual rig.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rig: Option<crate::rig::RigReport>,
    /// With an external controller: its exchanges.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub external: Option<ExternalSummary>,
}

impl fmt::Display for Summary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "session summary ({}, controller {})", self.source, self.controller)?;
        writeln!(
            f,
            "  frames: {} processed, {} dropped ({} stale), {} corrupt; {} ticks over {:.2} s; ended by {}",
            self.frames,
            self.frames_dropped,
            self.frames_stale,
            self.frames_corrupt,
            self.ticks,
            self.duration_s,
            self.ended_by
        )?;
        if self.frame_age.count > 0 {
            writeln!(
                f,
                "  frame age capture→localisation: p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms",
                self.frame_age.p50_ms, self.frame_age.p99_ms, self.frame_age.max_ms
            )?;
        }
        let from = if self.decode.count > 0 {
            "decode included"
        } else {
            "from localisation"
        };
        writeln!(
            f,
            "  latency frame→command ({from}): p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms ({} samples)",
            self.latency.p50_ms, self.latency.p99_ms, self.latency.max_ms, self.latency.count
        )?;
        if self.decode.count > 0 {
            writeln!(
                f,
                "  per frame: decode p50 {:.2} ms, p99 {:.2} ms; localisation p50 {:.2} ms, p99 {:.2} ms",
                self.decode.p50_ms, self.decode.p99_ms, self.localisation.p50_ms, self.localisation.p99_ms
            )?;
        }
        if self.frames_future > 0 {
            writeln!(
                f,
                "  frames refused as from the future: {} (a camera clock ahead of the server's)",
                self.frames_future
            )?;
        }
        if let Some(e) = &self.external {
            writeln!(
                f,
                "  external controller: {} worlds, {} waited for, {} answered, {} late{}; round trip p50 {:.2} ms, p99 {:.2} ms",
                e.worlds,
                e.asked,
                e.answered,
                e.late,
                match e.withdrawn {
                    0 => String::new(),
                    n => format!(", {n} cut short by e-stop or pause"),
                },
                e.round_trip.p50_ms,
                e.round_trip.p99_ms
            )?;
        }
        if !self.refused.is_empty() {
            let parts: Vec<_> = self.refused.iter().map(|(k, v)| format!("{k} {v}")).collect();
            writeln!(f, "  input refused: {}", parts.join(", "))?;
        }
        if self.safety_stops.is_empty() {
            writeln!(f, "  safety stops: none")?;
        } else {
            let parts: Vec<_> = self.safety_stops.iter().map(|(k, v)| format!("{k} {v}")).collect();
            writeln!(f, "  safety stops: {}", parts.join(", "))?;
        }
        writeln!(
            f,
            "  {:<12} {:>8} {:>6} {:>6} {:>8} {:>6}",
            "robot", "commands", "stops", "lost", "lost s", "seen"
        )?;
        for (name, r) in &self.robots {
            writeln!(
                f,
                "  {:<12} {:>8} {:>6} {:>6} {:>8.2} {:>6}",
                name, r.commands, r.stops, r.lost_events, r.lost_seconds, r.frames_seen
            )?;
        }
        for (name, r) in &self.robots {
            if let Some(l) = &r.link {
                writeln!(
                    f,
                    "  link {name}: {} {}, {} written, {} acked, {} timeouts, {} errors, {} malformed, {} reconnects{}{}; final stop {}",
                    l.target,
                    if l.connected { "connected" } else { "not connected" },
                    l.written,
                    l.acked,
                    l.timeouts,
                    l.io_errors,
                    l.malformed,
                    l.connects.saturating_sub(1),
                    l.rtt.map_or(String::new(), |r| format!(", rtt {:.1} ms", r.as_secs_f64() * 1e3)),
                    match (l.battery, l.battery_percent, l.battery_low) {
                        (Some(b), Some(p), _) => format!(", battery {b} ({p}%)"),
                        (Some(b), None, _) => format!(", battery {b}"),
                        (None, _, Some(true)) => ", battery LOW".to_string(),
                        (None, _, Some(false)) => ", battery ok".to_string(),
                        _ => String::new(),
                    },
                    r.final_stop.as_deref().unwrap_or("not sent"),
                )?;
            }
        }
        for c in &self.cameras {
            writeln!(
                f,
                "  camera {} ({}): {} frames, {} dropped, {:.1} fps; {}{}",
                c.name,
                if c.remote { "node" } else { "embedded" },
                c.frames,
                c.dropped,
                c.fps,
                if c.up { "up" } else { "down" },
                match c.silences {
                    0 => String::new(),
                    n => format!(", went silent {n}×"),
                }
            )?;
        }
        if let Some(rig) = &self.rig {
            write!(f, "{rig}")?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_by_nearest_rank() {
        let l = Latency::from_samples((1..=100).map(f64::from).collect());
        assert_eq!((l.p50_ms, l.p99_ms, l.max_ms, l.count), (50.0, 99.0, 100.0, 100));
        assert_eq!(Latency::from_samples(vec![]), Latency::default());
    }
}
