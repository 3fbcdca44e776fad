//! Floor calibration: the camera's pose relative to the floor from reference
//! markers lying at known floor positions.
//!
//! Each reference marker gives four corners on the floor (z = 0) in
//! AprilTag's order (printed bottom-left, bottom-right, top-right, top-left,
//! the printed +x along floor +x). With known intrinsics, RANSAC on the
//! floor-to-image homography selects the inlier corners, the pose is solved
//! on them (IPPE, refined iteratively), and the floor homography follows. Residuals are the distances, in the floor plane, between each
//! marker's true centre and the centre seen through the estimated pose.
//!
//! Without intrinsics only the floor-to-pixel homography is estimated (RANSAC
//! over the raw corners); positions through it keep the lens distortion and
//! the parallax of markers above the floor, which the caller must say.

use opencv::core::{Mat, Point2d, Point3d, Vector};
use opencv::prelude::*;

use crate::camera::{apriltag_to_opencv, Calibration, CameraError, CameraPose, ReferenceMarker};

use super::detect::Detection;
use super::localize::Localizer;

/// Why a floor calibration was refused.
#[derive(Debug, thiserror::Error)]
pub enum FloorCalibError {
    /// Not enough reference markers were seen.
    #[error("only {found} of the reference markers were found ({ids}); at least 4 are needed")]
    TooFew {
        /// How many.
        found: usize,
        /// Which ids.
        ids: String,
    },
    /// The markers do not span the floor (collinear or clustered).
    #[error(
        "degenerate reference geometry: the markers found span only {spread_m:.3} m across; spread them over the floor"
    )]
    Degenerate {
        /// Smallest extent of their layout, metres.
        spread_m: f64,
    },
    /// PnP failed.
    #[error("the camera pose could not be estimated from the reference markers")]
    NoPose,
    /// The fit is too poor.
    #[error("RMS residual {rms_mm:.2} mm exceeds the limit of {limit_mm:.2} mm")]
    Rms {
        /// RMS, mm.
        rms_mm: f64,
        /// Limit, mm.
        limit_mm: f64,
    },
    /// Camera model failure.
    #[error(transparent)]
    Camera(#[from] CameraError),
    /// OpenCV failure.
    #[error("OpenCV: {0}")]
    OpenCv(#[from] opencv::Error),
}

/// A marker's residual.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Residual {
    /// Tag id.
    pub id: u32,
    /// Distance between true and observed centre, mm.
    pub mm: f64,
}

/// The outcome of a floor calibration.
#[derive(Debug, Clone)]
pub struct FloorCalibration {
    /// The calibration (intrinsics, pose, homography, references used).
    pub calibration: Calibration,
    /// Per-marker residuals.
    pub residuals: Vec<Residual>,
    /// RMS residual, mm.
    pub rms_mm: f64,
}

/// The four floor-plane corners of a reference marker, in AprilTag order.
pub fn marker_corners(m: &ReferenceMarker) -> [[f64; 3]; 4] {
    let h = m.size / 2.0;
    [
        [m.x - h, m.y - h, 0.0],
        [m.x + h, m.y - h, 0.0],
        [m.x + h, m.y + h, 0.0],
        [m.x - h, m.y + h, 0.0],
    ]
}

/// Every corner of the used markers: its floor point and its pixel (OpenCV convention).
fn corner_pairs(used: &[(&ReferenceMarker, &Detection)]) -> Vec<([f64; 3], [f64; 2])> {
    used.iter()
        .flat_map(|(m, d)| {
            marker_corners(m)
                .into_iter()
                .zip(d.corners)
                .map(|(o, c)| (o, apriltag_to_opencv(c)))
        })
        .collect()
}

/// Reference markers paired with their detections, checked for count and spread.
fn pair<'a>(
    references: &'a [ReferenceMarker],
    detections: &'a [Detection],
) -> Result<Vec<(&'a ReferenceMarker, &'a Detection)>, FloorCalibError> {
    let used: Vec<(&ReferenceMarker, &Detection)> = references
        .iter()
        .filter_map(|m| detections.iter().find(|d| d.id == m.id).map(|d| (m, d)))
        .collect();
    if used.len() < 4 {
        return Err(FloorCalibError::TooFew {
            found: used.len(),
            ids: used
                .iter()
                .map(|(m, _)| m.id.to_string())
                .collect::<Vec<_>>()
                .join(", "),
        });
    }
    // Degeneracy: the smaller principal extent of the marker centres.
    let n = used.len() as f64;
    let (mx, my) = (
        used.iter().map(|(m, _)| m.x).sum::<f64>() / n,
        used.iter().map(|(m, _)| m.y).sum::<f64>() / n,
    );
    let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
    for (m, _) in &used {
        sxx += (m.x - mx).powi(2);
        syy += (m.y - my).powi(2);
        sxy += (m.x - mx) * (m.y - my);
    }
    let tr = (sxx + syy) / n;
    let det = (sxx * syy - sxy * sxy) / (n * n);
    let small = (tr / 2.0 - ((tr * tr / 4.0) - det).max(0.0).sqrt()).max(0.0).sqrt();
    if small < 0.05 {
        return Err(FloorCalibError::Degenerate { spread_m: 2.0 * small });
    }
    Ok(used)
}

/// Estimate the floor pose from detections of reference markers. `camera`
/// gives the image size and, if it has them, the intrinsics; without them
/// the result is a homography-only calibration.
pub fn calibrate_floor(
    camera: &Calibration,
    references: &[ReferenceMarker],
    detections: &[Detection],
    max_rms_mm: f64,
) -> Result<FloorCalibration, FloorCalibError> {
    let used = pair(references, detections)?;
    let Some(intrinsics) = camera.intrinsics else {
        return homography_only(camera, &used, max_rms_mm);
    };
    let intrinsics_from = camera;
    let pairs = corner_pairs(&used);
    let obj: Vector<Point3d> = pairs.iter().map(|(o, _)| Point3d::new(o[0], o[1], o[2])).collect();
    let img: Vector<Point2d> = pairs.iter().map(|(_, p)| Point2d::new(p[0], p[1])).collect();
    let k = intrinsics_from.camera_matrix()?;
    let dist = intrinsics_from.dist_coeffs()?;
    // RANSAC on the floor → (undistorted, normalised) image homography picks
    // the inlier corners; the pose is then solved on them (IPPE, the planar
    // solver) and refined iteratively.
    let px: Vec<[f64; 2]> = img.iter().map(|p| [p.x, p.y]).collect();
    let norm = intrinsics_from.undistort(&px)?;
    let src: Vector<Point2d> = obj.iter().map(|p| Point2d::new(p.x, p.y)).collect();
    let dst: Vector<Point2d> = norm.iter().map(|n| Point2d::new(n[0], n[1])).collect();
    let mut mask = Mat::default();
    let thresh = 3.0 / intrinsics.fx.max(1.0);
    let h = opencv::calib3d::find_homography(&src, &dst, &mut mask, opencv::calib3d::RANSAC, thresh)?;
    if h.empty() {
        return Err(FloorCalibError::NoPose);
    }
    let mut obj_in: Vector<Point3d> = Vector::new();
    let mut img_in: Vector<Point2d> = Vector::new();
    for i in 0..obj.len() {
        if *mask.at::<u8>(i as i32)? != 0 {
            obj_in.push(obj.get(i)?);
            img_in.push(img.get(i)?);
        }
    }
    if obj_in.len() < 8 {
        return Err(FloorCalibError::NoPose);
    }
    let mut rvec = Mat::default();
    let mut tvec = Mat::default();
    if !opencv::calib3d::solve_pnp(
        &obj_in,
        &img_in,
        &k,
        &dist,
        &mut rvec,
        &mut tvec,
        false,
        opencv::calib3d::SOLVEPNP_IPPE,
    )? {
        return Err(FloorCalibError::NoPose);
    }
    opencv::calib3d::solve_pnp(
        &obj_in,
        &img_in,
        &k,
        &dist,
        &mut rvec,
        &mut tvec,
        true,
        opencv::calib3d::SOLVEPNP_ITERATIVE,
    )?;
    let pose = CameraPose {
        rvec: [*rvec.at::<f64>(0)?, *rvec.at::<f64>(1)?, *rvec.at::<f64>(2)?],
        tvec: [*tvec.at::<f64>(0)?, *tvec.at::<f64>(1)?, *tvec.at::<f64>(2)?],
    };
    // Homography floor (z = 0) → undistorted pixels: K [r1 r2 t].
    let r = pose.rotation();
    let i = &intrinsics;
    let kk = nalgebra::Matrix3::new(i.fx, 0.0, i.cx, 0.0, i.fy, i.cy, 0.0, 0.0, 1.0);
    let m = nalgebra::Matrix3::from_columns(&[
        r.column(0).into_owned(),
        r.column(1).into_owned(),
        nalgebra::Vector3::from(pose.tvec),
    ]);
    let h = kk * m;
    let h = h / h[(2, 2)];
    let homography = [
        h[(0, 0)],
        h[(0, 1)],
        h[(0, 2)],
        h[(1, 0)],
        h[(1, 1)],
        h[(1, 2)],
        h[(2, 0)],
        h[(2, 1)],
        h[(2, 2)],
    ];
    let mut calibration = intrinsics_from.clone();
    calibration.pose = Some(pose);
    calibration.homography = Some(homography);
    calibration.references = used.iter().map(|(m, _)| **m).collect();
    finish(calibration, &used, max_rms_mm)
}

/// Residuals through the estimated calibration: each marker located on the
/// floor (z = 0) exactly as robots' markers are, against its surveyed centre.
fn finish(
    calibration: Calibration,
    used: &[(&ReferenceMarker, &Detection)],
    max_rms_mm: f64,
) -> Result<FloorCalibration, FloorCalibError> {
    let localizer = Localizer::new(calibration.clone(), std::path::Path::new("(estimated)"))?;
    let mut residuals = Vec::with_capacity(used.len());
    for (m, d) in used {
        let c = localizer
            .locate(d, 0.0)?
            .map_or([f64::NAN; 2], |p| [p.pose.x, p.pose.y]);
        residuals.push(Residual {
            id: m.id,
            mm: ((c[0] - m.x).powi(2) + (c[1] - m.y).powi(2)).sqrt() * 1000.0,
        });
    }
    let rms_mm = (residuals.iter().map(|r| r.mm * r.mm).sum::<f64>() / residuals.len() as f64).sqrt();
    if rms_mm.is_nan() || rms_mm > max_rms_mm {
        return Err(FloorCalibError::Rms {
            rms_mm,
            limit_mm: max_rms_mm,
        });
    }
    Ok(FloorCalibration {
        calibration,
        residuals,
        rms_mm,
    })
}

/// The floor → raw-pixel homography alone, by RANSAC over the corners.
fn homography_only(
    camera: &Calibration,
    used: &[(&ReferenceMarker, &Detection)],
    max_rms_mm: f64,
) -> Result<FloorCalibration, FloorCalibError> {
    let pairs = corner_pairs(used);
    let src: Vector<Point2d> = pairs.iter().map(|(o, _)| Point2d::new(o[0], o[1])).collect();
    let dst: Vector<Point2d> = pairs.iter().map(|(_, p)| Point2d::new(p[0], p[1])).collect();
    let mut mask = Mat::default();
    let h = opencv::calib3d::find_homography(&src, &dst, &mut mask, opencv::calib3d::RANSAC, 3.0)?;
    if h.empty() {
        return Err(FloorCalibError::NoPose);
    }
    let mut homography = [0.0; 9];
    for (k, v) in homography.iter_mut().enumerate() {
        *v = *h.at_2d::<f64>(k as i32 / 3, k as i32 % 3)?;
    }
    let s = homography[8];
    homography.iter_mut().for_each(|v| *v /= s);
    let calibration = Calibration {
        intrinsics: None,
        pose: None,
        homography: Some(homography),
        references: used.iter().map(|(m, _)| **m).collect(),
        ..camera.clone()
    };
    finish(calibration, used, max_rms_mm)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vision::DetectorSettings;

    #[test]
    fn recovers_the_true_pose_of_the_default_fixture() {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
        let truth = Calibration::load(&root.join("fixtures/default/camera.toml")).unwrap();
        let mut src = crate::frames::FrameSource::open_video(&root.join("fixtures/default/video.avi")).unwrap();
        let frame = src.next_frame().unwrap().unwrap();
        let dets = super::super::TagDetector::new(&DetectorSettings::default())
            .unwrap()
            .detect(&frame.gray)
            .unwrap();
        let mut no_pose = truth.clone();
        no_pose.pose = None;
        let r = calibrate_floor(&no_pose, &truth.references, &dets, 5.0).unwrap();
        let (p, t) = (r.calibration.pose.unwrap(), truth.pose.unwrap());
        let dc = (p.centre() - t.centre()).norm();
        assert!(dc < 0.005, "camera centre off by {dc} m");
        assert!(r.rms_mm < 1.0, "rms {}", r.rms_mm);
        assert_eq!(r.residuals.len(), 4);
    }
}
