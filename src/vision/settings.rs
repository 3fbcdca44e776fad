//! The vision stage's settings: the `[detector]` section of a lab file, and what
//! [`super::Vision`] needs to know about the robots' markers.

use std::time::Duration;

use serde::Deserialize;

use crate::checks::Problems;

/// `[detector]` as written: AprilTag settings, every field defaulted.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DetectorSection {
    /// Tag family name.
    pub family: String,
    /// AprilTag `quad_decimate`.
    pub quad_decimate: f64,
    /// AprilTag `quad_sigma`.
    pub quad_sigma: f64,
    /// AprilTag `refine_edges`.
    pub refine_edges: bool,
    /// Threads detection is split between.
    pub threads: u32,
    /// Bits the decoder may correct.
    pub bits_corrected: u32,
    /// Largest accepted Hamming distance.
    pub max_hamming: u32,
    /// Smallest accepted decision margin.
    pub min_decision_margin: f64,
    /// AprilTag `min_white_black_diff`, grey levels.
    pub min_white_black_diff: u32,
    /// Detect in windows around the predicted markers between full sweeps.
    pub roi_tracking: bool,
    /// Full-frame sweep every this many frames.
    pub full_sweep_every: u32,
    /// Run the sweeps on their own thread.
    pub sweep_in_background: bool,
    /// `quad_decimate` of the full-frame sweeps with ROI tracking.
    pub sweep_decimate: f64,
}

impl Default for DetectorSection {
    fn default() -> Self {
        let d = DetectorSettings::default();
        Self {
            family: d.family,
            quad_decimate: d.quad_decimate as f64,
            quad_sigma: d.quad_sigma as f64,
            refine_edges: d.refine_edges,
            threads: d.threads as u32,
            bits_corrected: d.bits_corrected as u32,
            max_hamming: d.max_hamming,
            min_decision_margin: d.min_decision_margin as f64,
            min_white_black_diff: u32::from(d.min_white_black_diff),
            roi_tracking: d.roi_tracking,
            full_sweep_every: d.full_sweep_every,
            sweep_in_background: d.sweep_in_background,
            sweep_decimate: d.sweep_decimate as f64,
        }
    }
}

impl DetectorSection {
    /// Check every field; the result is usable (clamped) even when problems were found.
    pub fn validate(&self, p: &mut Problems) -> DetectorSettings {
        if super::detect::family_size(&self.family).is_none() {
            p.add("family", format!("unknown tag family `{}`", self.family));
        }
        if !(self.quad_decimate.is_finite() && self.quad_decimate >= 1.0) {
            p.add("quad_decimate", "must be 1 or more");
        }
        if !(self.sweep_decimate.is_finite() && self.sweep_decimate >= 1.0) {
            p.add("sweep_decimate", "must be 1 or more");
        }
        p.non_negative("quad_sigma", self.quad_sigma);
        if self.threads == 0 || self.threads > 64 {
            p.add("threads", "must be between 1 and 64");
        }
        if self.bits_corrected > 3 {
            p.add("bits_corrected", "must be between 0 and 3");
        }
        if self.max_hamming > self.bits_corrected {
            p.add("max_hamming", "cannot exceed detector.bits_corrected");
        }
        p.non_negative("min_decision_margin", self.min_decision_margin);
        if self.min_white_black_diff > 255 {
            p.add("min_white_black_diff", "must be between 0 and 255 (grey levels)");
        }
        if self.full_sweep_every == 0 {
            p.add("full_sweep_every", "must be at least 1");
        }
        DetectorSettings {
            family: self.family.clone(),
            quad_decimate: self.quad_decimate as f32,
            quad_sigma: self.quad_sigma as f32,
            refine_edges: self.refine_edges,
            threads: self.threads.clamp(1, 64) as u8,
            bits_corrected: self.bits_corrected.min(3) as usize,
            max_hamming: self.max_hamming,
            min_decision_margin: self.min_decision_margin as f32,
            min_white_black_diff: self.min_white_black_diff.min(255) as u8,
            roi_tracking: self.roi_tracking,
            full_sweep_every: self.full_sweep_every.max(1),
            sweep_in_background: self.sweep_in_background,
            sweep_decimate: self.sweep_decimate as f32,
        }
    }
}

/// `[detector]`, validated.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectorSettings {
    /// Tag family name, e.g. `tag36h11`.
    pub family: String,
    /// AprilTag `quad_decimate`.
    pub quad_decimate: f32,
    /// AprilTag `quad_sigma`.
    pub quad_sigma: f32,
    /// AprilTag `refine_edges`.
    pub refine_edges: bool,
    /// Threads detection is split between: a whole frame's bands of rows,
    /// a crowd's windows (`split`). The library's own worker pool is not
    /// used (`TagDetector::with_library_pool`).
    pub threads: u8,
    /// Bits the decoder may correct.
    pub bits_corrected: usize,
    /// Largest accepted Hamming distance.
    pub max_hamming: u32,
    /// Smallest accepted decision margin.
    pub min_decision_margin: f32,
    /// AprilTag `min_white_black_diff`: image regions whose local contrast
    /// (brightest minus darkest grey level around them) is below this are
    /// not segmented into quad candidates. The library's default is 5
    /// ([`LIBRARY_MIN_WHITE_BLACK_DIFF`]); ours is 20. A tag's decision
    /// margin comes out under its black-to-white contrast (about 0.9 of it
    /// with the library's decode sharpening, `detect`'s tests), so with
    /// `min_decision_margin` 20 a tag this drops would be rejected anyway.
    /// The tags kept are the same, with the same corners (every tag of the
    /// 4K crowd's first frame at decimate 1, 2 and 3, and every localised
    /// pose of the crowd's and lab-exit's footage), while a smooth floor's
    /// texture and the camera's noise no longer make thousands of
    /// candidates: one thread took 11 ms instead of 32 on a whole 4K crowd
    /// frame at decimate 3, and 2.2 ms instead of 11 on a 720p frame at
    /// decimate 2 (docs/results.md). Lower it only with a lower margin.
    pub min_white_black_diff: u8,
    /// Detect in windows around the predicted markers between full sweeps.
    pub roi_tracking: bool,
    /// Full-frame sweep every this many frames; after a robot goes missing,
    /// also 1, 3, 7, … frames after the loss (doubling gaps up to this one).
    pub full_sweep_every: u32,
    /// Run the sweeps on their own thread, off the frames' critical path
    /// (a sweep's tags join the next frame's windows, or at real time the
    /// first frame after the sweep is done: see [`super::sweep`]).
    pub sweep_in_background: bool,
    /// With ROI tracking, the `quad_decimate` of the full-frame sweeps,
    /// which only find markers (windows around them measure them): never
    /// finer than `quad_decimate` ([`DetectorSettings::sweep_decimation`]).
    /// A sweep costs less the coarser it is, but must still find every
    /// tag: in the 4K crowd (tags about 45 px wide) all were found at 3,
    /// and 4 % of them missed at 4 (docs/results.md). At `quad_decimate`
    /// a sweep detects with the windows' settings, and a frame swept in
    /// line (the first) is measured by it, with no window pass after it.
    pub sweep_decimate: f32,
}

/// The AprilTag library's own `min_white_black_diff` (`apriltag.c`,
/// `apriltag_detector_create`): the benchmarks' baseline detects with it.
pub const LIBRARY_MIN_WHITE_BLACK_DIFF: u8 = 5;

impl DetectorSettings {
    /// The decimation sweeps run at: `sweep_decimate`, or `quad_decimate`
    /// if that is coarser (a sweep finer than the windows would find tags
    /// they cannot measure).
    pub fn sweep_decimation(&self) -> f32 {
        self.sweep_decimate.max(self.quad_decimate)
    }
}

impl Default for DetectorSettings {
    fn default() -> Self {
        Self {
            family: "tag36h11".into(),
            quad_decimate: 1.0,
            quad_sigma: 0.0,
            refine_edges: false,
            threads: 2,
            bits_corrected: 2,
            max_hamming: 1,
            min_decision_margin: 20.0,
            min_white_black_diff: 20,
            roi_tracking: true,
            full_sweep_every: 15,
            sweep_in_background: true,
            sweep_decimate: 2.0,
        }
    }
}

/// One robot's marker, as the vision stage localises and tracks it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotMarker {
    /// Tag id.
    pub tag: u32,
    /// Height of the marker above the floor, metres.
    pub height: f64,
    /// Robot heading minus marker +x direction, radians.
    pub heading_offset: f64,
}

/// Everything [`super::Vision::new`] is built from, besides the calibration.
#[derive(Debug, Clone, PartialEq)]
pub struct VisionSettings {
    /// The detector.
    pub detector: DetectorSettings,
    /// The robots' markers, in configuration order (one track each).
    pub markers: Vec<RobotMarker>,
    /// A robot unseen for longer is lost.
    pub loss_timeout: Duration,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_validate_to_the_default_settings() {
        let mut p = Problems::new();
        assert_eq!(DetectorSection::default().validate(&mut p), DetectorSettings::default());
        assert!(p.is_empty());
    }

    #[test]
    fn sweeps_are_never_finer_than_the_windows() {
        let d = |quad_decimate, sweep_decimate| DetectorSettings {
            quad_decimate,
            sweep_decimate,
            ..Default::default()
        };
        assert_eq!(DetectorSettings::default().sweep_decimation(), 2.0);
        assert_eq!(d(2.0, 3.0).sweep_decimation(), 3.0);
        assert_eq!(d(3.0, 2.0).sweep_decimation(), 3.0);
        assert_eq!(d(1.0, 1.0).sweep_decimation(), 1.0);
    }

    #[test]
    fn each_bad_field_is_named() {
        let section = DetectorSection {
            family: "tag99".into(),
            quad_decimate: f64::NAN,
            sweep_decimate: 0.5,
            threads: 0,
            max_hamming: 3,
            full_sweep_every: 0,
            ..Default::default()
        };
        let mut p = Problems::new();
        p.scoped("detector", |p| section.validate(p));
        let fields: Vec<_> = p.into_vec().into_iter().map(|f| f.field).collect();
        assert_eq!(
            fields,
            [
                "detector.family",
                "detector.quad_decimate",
                "detector.sweep_decimate",
                "detector.threads",
                "detector.max_hamming",
                "detector.full_sweep_every"
            ]
        );
    }
}
