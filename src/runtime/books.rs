//! The control task's bookkeeping: the summary's counts, who is stopped
//! and why, lost spells, latencies, and what goes to the recording.

use std::time::Duration;

use super::summary::{Latency, RobotSummary, Summary};
use crate::config::Settings;
use crate::link::{Command, Link, StopReason};
use crate::vision::VisionOutput;

/// Bookkeeping of the control task.
pub(super) struct Books {
    pub names: Vec<String>,
    pub summary: Summary,
    pub stopped: Vec<Option<StopReason>>,
    pub lost_since: Vec<Option<Duration>>,
    pub latencies: Vec<f64>,
    /// Per frame: decoding (recorded footage) and localisation, ms.
    pub decode_ms: Vec<f64>,
    pub localise_ms: Vec<f64>,
    pub recorder: Option<crate::record::Recorder>,
    /// Each link's status as last recorded.
    pub link_seen: Vec<Option<crate::link::manager::LinkStatus>>,
}

impl Books {
    pub(super) fn new(
        settings: &Settings,
        source: String,
        controller: &str,
        recorder: Option<crate::record::Recorder>,
    ) -> Self {
        let names: Vec<String> = settings.robots.iter().map(|r| r.name.clone()).collect();
        let summary = Summary {
            source,
            controller: controller.to_string(),
            robots: names.iter().map(|n| (n.clone(), RobotSummary::default())).collect(),
            ..Default::default()
        };
        let n = names.len();
        Self {
            names,
            summary,
            stopped: vec![None; n],
            lost_since: vec![None; n],
            latencies: Vec::new(),
            decode_ms: Vec::new(),
            localise_ms: Vec::new(),
            recorder,
            link_seen: vec![None; n],
        }
    }

    pub(super) fn record(&mut self, i: usize, t: Duration, command: &Command) {
        let r = self.summary.robots.get_mut(&self.names[i]).expect("robot");
        let state = match command {
            Command::Drive(_) => {
                r.commands += 1;
                None
            }
            Command::Stop(reason) => {
                r.stops += 1;
                if self.stopped[i] != Some(*reason) {
                    *self
                        .summary
                        .safety_stops
                        .entry(reason.as_str().to_string())
                        .or_default() += 1;
                }
                Some(*reason)
            }
        };
        if state != self.stopped[i] {
            if let Some(rec) = &self.recorder {
                rec.safety(t, i, state);
            }
        }
        self.stopped[i] = state;
    }

    /// Record the links whose status changed since last time.
    pub(super) fn record_links(&mut self, t: Duration, links: &[Box<dyn Link>]) {
        let Some(rec) = &self.recorder else { return };
        for (i, link) in links.iter().enumerate() {
            let Some(now) = link.status() else { continue };
            let changed = self.link_seen[i].as_ref().is_none_or(|s| {
                (
                    s.connected,
                    s.connects,
                    s.connect_failures,
                    s.timeouts,
                    s.io_errors,
                    s.malformed,
                ) != (
                    now.connected,
                    now.connects,
                    now.connect_failures,
                    now.timeouts,
                    now.io_errors,
                    now.malformed,
                ) || (s.stale_replaced, s.battery) != (now.stale_replaced, now.battery)
            });
            if changed {
                rec.link(t, &now);
                self.link_seen[i] = Some(now);
            }
        }
    }

    pub(super) fn observe(&mut self, out: &VisionOutput) {
        for tr in &out.tracks {
            let name = &self.names[tr.robot];
            let r = self.summary.robots.get_mut(name).expect("robot");
            if tr.seen {
                r.frames_seen += 1;
            }
            match (tr.lost, self.lost_since[tr.robot]) {
                (true, None) => {
                    r.lost_events += 1;
                    self.lost_since[tr.robot] = Some(out.t);
                }
                (false, Some(since)) => {
                    r.lost_seconds += (out.t - since).as_secs_f64();
                    self.lost_since[tr.robot] = None;
                }
                _ => {}
            }
        }
    }

    /// Count what a frame cost the feed.
    pub(super) fn frame_timing(&mut self, timing: &super::feed::FrameTiming) {
        if let Some(d) = timing.decode {
            self.decode_ms.push(d.as_secs_f64() * 1e3);
        }
        self.localise_ms.push(timing.localise.as_secs_f64() * 1e3);
    }

    pub(super) fn finish(mut self, end: Duration, ended_by: &str) -> Summary {
        for (i, since) in self.lost_since.iter().enumerate() {
            if let Some(since) = since {
                let r = self.summary.robots.get_mut(&self.names[i]).expect("robot");
                r.lost_seconds += end.saturating_sub(*since).as_secs_f64();
            }
        }
        self.summary.latency = Latency::from_samples(self.latencies);
        self.summary.decode = Latency::from_samples(self.decode_ms);
        self.summary.localisation = Latency::from_samples(self.localise_ms);
        self.summary.duration_s = end.as_secs_f64();
        self.summary.ended_by = ended_by.to_string();
        self.summary
    }
}
