//! Floor poses: a detected marker's corners become a pose on the floor.
//!
//! Markers ride at a known height above the floor, so each corner's viewing
//! ray (undistorted with OpenCV) is intersected with the plane z = marker
//! height. Applying the floor homography instead would put a marker 5 cm up
//! several millimetres off towards the image edge (parallax).
//!
//! A calibration without intrinsics (a homography-only floor calibration)
//! has only the floor homography: corners are mapped through its inverse,
//! so lens distortion and the markers' parallax stay uncorrected.
//!
//! The centre is the intersection of the diagonals of the four floor-plane
//! corners (exact under perspective). The heading is the direction of the
//! marker's +x axis (printed left edge → right edge), counter-clockwise from
//! floor +x.

use crate::camera::{apriltag_to_opencv, Calibration, CameraError, RayCaster};
use crate::geometry::{wrap_angle, Pose2};

use super::detect::Detection;

/// A marker located on the floor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MarkerPose {
    /// Tag id.
    pub tag: u32,
    /// Marker centre and +x heading in the floor frame.
    pub pose: Pose2,
    /// Decoder decision margin (a quality measure).
    pub decision_margin: f32,
    /// Mean side length in the floor plane, metres (a sanity check).
    pub side: f64,
}

/// How pixels become floor points.
#[derive(Debug, Clone)]
enum Mapping {
    /// Viewing rays intersected with the marker's plane.
    Rays(RayCaster),
    /// The inverse floor homography (pixels → floor at z = 0).
    Homography(nalgebra::Matrix3<f64>),
}

/// Turns detections into floor poses for one calibrated camera.
#[derive(Debug, Clone)]
pub struct Localizer {
    calib: Calibration,
    mapping: Mapping,
}

impl Localizer {
    /// A localiser for a calibration with intrinsics and a floor pose, or
    /// failing those with a floor homography; `path` names the file in errors.
    pub fn new(calib: Calibration, path: &std::path::Path) -> Result<Self, CameraError> {
        let mapping = match (calib.intrinsics, calib.pose, calib.homography) {
            (Some(_), Some(pose), _) => Mapping::Rays(RayCaster::new(&pose)),
            (None, _, Some(h)) => {
                let h = nalgebra::Matrix3::from_row_slice(&h);
                let inv = h.try_inverse().ok_or_else(|| CameraError::Parse {
                    path: path.to_path_buf(),
                    message: "the floor homography is singular".into(),
                })?;
                Mapping::Homography(inv)
            }
            _ => return Err(CameraError::NoPose(path.to_path_buf())),
        };
        Ok(Self { calib, mapping })
    }

    /// Whether positions come from the floor homography alone (no
    /// distortion or parallax correction).
    pub fn homography_only(&self) -> bool {
        matches!(self.mapping, Mapping::Homography(_))
    }

    /// The calibration.
    pub fn calibration(&self) -> &Calibration {
        &self.calib
    }

    /// Locate one detection whose marker is `height` metres above the floor.
    pub fn locate(&self, det: &Detection, height: f64) -> Result<Option<MarkerPose>, CameraError> {
        let px: Vec<[f64; 2]> = det.corners.iter().map(|&c| apriltag_to_opencv(c)).collect();
        let mut floor = [[0.0; 2]; 4];
        match &self.mapping {
            Mapping::Rays(caster) => {
                let normalised = self.calib.undistort(&px)?;
                for (f, n) in floor.iter_mut().zip(&normalised) {
                    match caster.hit_plane(*n, height) {
                        Some((p, _)) => *f = p,
                        None => return Ok(None),
                    }
                }
            }
            Mapping::Homography(inv) => {
                for (f, p) in floor.iter_mut().zip(&px) {
                    let q = inv * nalgebra::Vector3::new(p[0], p[1], 1.0);
                    if q.z.abs() < 1e-12 {
                        return Ok(None);
                    }
                    *f = [q.x / q.z, q.y / q.z];
                }
            }
        }
        let Some(centre) = diagonal_intersection(&floor) else {
            return Ok(None);
        };
        // Corners: 0 bottom-left, 1 bottom-right, 2 top-right, 3 top-left (as printed).
        let ex = [
            (floor[1][0] - floor[0][0]) + (floor[2][0] - floor[3][0]),
            (floor[1][1] - floor[0][1]) + (floor[2][1] - floor[3][1]),
        ];
        let theta = wrap_angle(ex[1].atan2(ex[0]));
        let side = (0..4)
            .map(|i| {
                let (a, b) = (floor[i], floor[(i + 1) % 4]);
                ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
            })
            .sum::<f64>()
            / 4.0;
        Ok(Some(MarkerPose {
            tag: det.id,
            pose: Pose2::new(centre[0], centre[1], theta),
            decision_margin: det.decision_margin,
            side,
        }))
    }
}

/// Intersection of the diagonals 0–2 and 1–3 of a quadrilateral.
pub fn diagonal_intersection(q: &[[f64; 2]; 4]) -> Option<[f64; 2]> {
    let (p, r) = (q[0], [q[2][0] - q[0][0], q[2][1] - q[0][1]]);
    let (s0, s) = (q[1], [q[3][0] - q[1][0], q[3][1] - q[1][1]]);
    let denom = r[0] * s[1] - r[1] * s[0];
    if denom.abs() < 1e-15 {
        return None;
    }
    let t = ((s0[0] - p[0]) * s[1] - (s0[1] - p[1]) * s[0]) / denom;
    Some([p[0] + t * r[0], p[1] + t * r[1]])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn diagonals_of_a_square_meet_in_the_middle() {
        let q = [[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]];
        assert_eq!(diagonal_intersection(&q), Some([1.0, 1.0]));
        let degenerate = [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0]];
        assert_eq!(diagonal_intersection(&degenerate), None);
    }
}
