//! The camera model: intrinsics, lens distortion and the camera's pose above
//! the floor, stored in a calibration file.
//!
//! Conventions:
//! - Floor frame: right-handed, metres, z up, origin at an arena corner.
//! - Camera pose: `X_cam = R · X_floor + t` with `R` from the Rodrigues
//!   vector `rvec` (OpenCV's convention).
//! - Pixels: OpenCV's convention, the centre of the top-left pixel is (0, 0).
//!   AprilTag reports (0.5, 0.5) for that point; use [`apriltag_to_opencv`].
//! - Distortion: OpenCV's `k1, k2, p1, p2, k3`.
//!
//! Projection and undistortion go through OpenCV (`projectPoints`,
//! `undistortPointsIter`), so the renderer and the localiser share OpenCV's
//! camera model rather than one written here.

use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use opencv::core::{Mat, Point2d, Point3d, TermCriteria, TermCriteria_Type, Vector};
use opencv::prelude::*;
use serde::{Deserialize, Serialize};

pub mod chessboard;
pub mod import;
mod references;
pub use references::ReferenceError;
pub mod validate;
pub mod views;

/// Camera errors.
#[derive(Debug, thiserror::Error)]
pub enum CameraError {
    /// The calibration file could not be read.
    #[error("cannot read calibration file {path}")]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The calibration file is not valid.
    #[error("invalid calibration file {path}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// Why.
        message: String,
    },
    /// The calibration parses but cannot be right.
    #[error("invalid calibration file {path}: {field}: {message}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// The field.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// The calibration has no floor pose.
    #[error("calibration {0} has no camera pose; run `swarmrig calibrate floor` first")]
    NoPose(PathBuf),
    /// The calibration has a homography but no intrinsics.
    #[error("the calibration has no intrinsics (a homography-only floor calibration)")]
    NoIntrinsics,
    /// OpenCV failed.
    #[error("OpenCV: {0}")]
    OpenCv(#[from] opencv::Error),
}

/// Pinhole intrinsics with OpenCV's five distortion coefficients.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Intrinsics {
    /// Focal length x, pixels.
    pub fx: f64,
    /// Focal length y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// `k1, k2, p1, p2, k3`.
    pub dist: [f64; 5],
}

/// The camera's pose relative to the floor.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraPose {
    /// Rodrigues rotation floor → camera.
    pub rvec: [f64; 3],
    /// Translation floor → camera, metres.
    pub tvec: [f64; 3],
}

impl CameraPose {
    /// A camera at `position` (floor frame) looking at `target`, with image +x
    /// as close as possible to floor +x, then rolled by `roll` radians.
    pub fn look_at(position: [f64; 3], target: [f64; 3], roll: f64) -> Self {
        let c = Vector3::from(position);
        let z = (Vector3::from(target) - c).normalize();
        let hint = Vector3::x();
        let x0 = (hint - z * hint.dot(&z)).normalize();
        let y0 = z.cross(&x0);
        let (s, co) = roll.sin_cos();
        let x = x0 * co + y0 * s;
        let y = z.cross(&x);
        let r = Matrix3::from_rows(&[x.transpose(), y.transpose(), z.transpose()]);
        // Through a quaternion: Rotation3::scaled_axis loses the axis at exactly π,
        // which is what a camera looking straight down is.
        let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
        let t = -(r * c);
        Self {
            rvec: rot.scaled_axis().into(),
            tvec: t.into(),
        }
    }

    /// Rotation floor → camera.
    pub fn rotation(&self) -> Matrix3<f64> {
        *Rotation3::new(Vector3::from(self.rvec)).matrix()
    }

    /// Camera centre in the floor frame.
    pub fn centre(&self) -> Vector3<f64> {
        -(self.rotation().transpose() * Vector3::from(self.tvec))
    }
}

/// A reference marker used for the floor calibration.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReferenceMarker {
    /// Tag id.
    pub id: u32,
    /// Centre x on the floor, metres.
    pub x: f64,
    /// Centre y on the floor, metres.
    pub y: f64,
    /// Side of the black square, metres.
    pub size: f64,
}

/// Contents of a calibration file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Calibration {
    /// Image width the calibration belongs to, pixels.
    pub image_width: u32,
    /// Image height, pixels.
    pub image_height: u32,
    /// RMS reprojection error of the intrinsics, pixels (if estimated).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rms_px: Option<f64>,
    /// Lens intrinsics; absent in a homography-only floor calibration.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub intrinsics: Option<Intrinsics>,
    /// Floor pose, absent until `calibrate floor` has run.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pose: Option<CameraPose>,
    /// Floor (z = 0) → pixel homography, row-major (OpenCV pixel convention):
    /// to undistorted pixels when the calibration has intrinsics, to the raw
    /// image's pixels when it has none (a homography-only calibration).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub homography: Option<[f64; 9]>,
    /// The reference markers used for the floor pose.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub references: Vec<ReferenceMarker>,
}

/// A frame source whose images are not the size its calibration was made for.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "calibration {} is for {}×{} but {source_desc} delivers {}×{}; recalibrate or pick the matching file",
    calibration.display(), calib_size.0, calib_size.1, source_size.0, source_size.1
)]
pub struct SizeMismatch {
    /// Calibration file.
    pub calibration: std::path::PathBuf,
    /// Its image size.
    pub calib_size: (u32, u32),
    /// The frame source.
    pub source_desc: String,
    /// Its frame size.
    pub source_size: (u32, u32),
}

/// Convert an AprilTag pixel coordinate to OpenCV's convention.
pub fn apriltag_to_opencv(p: [f64; 2]) -> [f64; 2] {
    [p[0] - 0.5, p[1] - 0.5]
}

impl Calibration {
    /// Read a calibration file.
    pub fn load(path: &Path) -> Result<Self, CameraError> {
        let text = std::fs::read_to_string(path).map_err(|source| CameraError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml(path, &text)
    }

    /// A calibration from the text of `path`, validated.
    pub fn from_toml(path: &Path, text: &str) -> Result<Self, CameraError> {
        let calibration: Self = toml::from_str(text).map_err(|e| CameraError::Parse {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        calibration.checked(path)
    }

    /// The calibration, if it passes [`Calibration::validate`]; else the
    /// error naming `path` and the field.
    pub fn checked(self, path: &Path) -> Result<Self, CameraError> {
        match self.validate() {
            Ok(()) => Ok(self),
            Err((field, message)) => Err(CameraError::Invalid {
                path: path.to_path_buf(),
                field,
                message,
            }),
        }
    }

    /// Write the calibration as TOML.
    pub fn save(&self, path: &Path) -> std::io::Result<()> {
        let text = toml::to_string_pretty(self).map_err(std::io::Error::other)?;
        std::fs::write(
            path,
            format!("# swarmrig camera calibration (see docs/configuration.md)\n{text}"),
        )
    }

    /// Check that frames of `size` from `source_desc` are what this calibration
    /// (read from `path`) was made for.
    pub fn check_size(&self, path: &Path, source_desc: &str, size: (u32, u32)) -> Result<(), SizeMismatch> {
        let calib_size = (self.image_width, self.image_height);
        if size == calib_size {
            return Ok(());
        }
        Err(SizeMismatch {
            calibration: path.to_path_buf(),
            calib_size,
            source_desc: source_desc.to_string(),
            source_size: size,
        })
    }

    /// The pose, or an error naming the file.
    pub fn require_pose(&self, path: &Path) -> Result<CameraPose, CameraError> {
        self.pose.ok_or_else(|| CameraError::NoPose(path.to_path_buf()))
    }

    /// The intrinsics, or [`CameraError::NoIntrinsics`].
    pub fn intrinsics(&self) -> Result<&Intrinsics, CameraError> {
        self.intrinsics.as_ref().ok_or(CameraError::NoIntrinsics)
    }

    /// OpenCV camera matrix.
    pub fn camera_matrix(&self) -> Result<Mat, CameraError> {
        let i = self.intrinsics()?;
        Ok(Mat::from_slice_2d(&[
            [i.fx, 0.0, i.cx],
            [0.0, i.fy, i.cy],
            [0.0, 0.0, 1.0],
        ])?)
    }

    /// OpenCV distortion vector.
    pub fn dist_coeffs(&self) -> Result<Mat, CameraError> {
        Ok(Mat::from_slice(&self.intrinsics()?.dist)?.try_clone()?)
    }

    /// Project floor-frame points to pixels (OpenCV convention) with OpenCV.
    pub fn project(&self, pose: &CameraPose, points: &[[f64; 3]]) -> Result<Vec<[f64; 2]>, CameraError> {
        if points.is_empty() {
            return Ok(Vec::new());
        }
        let obj: Vector<Point3d> = points.iter().map(|p| Point3d::new(p[0], p[1], p[2])).collect();
        let rvec = Mat::from_slice(&pose.rvec)?.try_clone()?;
        let tvec = Mat::from_slice(&pose.tvec)?.try_clone()?;
        let mut img: Vector<Point2d> = Vector::new();
        opencv::calib3d::project_points_def(
            &obj,
            &rvec,
            &tvec,
            &self.camera_matrix()?,
            &self.dist_coeffs()?,
            &mut img,
        )?;
        Ok(img.iter().map(|p| [p.x, p.y]).collect())
    }

    /// Undistort pixels (OpenCV convention) to normalised image coordinates.
    pub fn undistort(&self, pixels: &[[f64; 2]]) -> Result<Vec<[f64; 2]>, CameraError> {
        if pixels.is_empty() {
            return Ok(Vec::new());
        }
        let src: Vector<Point2d> = pixels.iter().map(|p| Point2d::new(p[0], p[1])).collect();
        let mut dst: Vector<Point2d> = Vector::new();
        let criteria = TermCriteria::new(
            TermCriteria_Type::COUNT as i32 + TermCriteria_Type::EPS as i32,
            100,
            1e-12,
        )?;
        opencv::calib3d::undistort_points_iter(
            &src,
            &mut dst,
            &self.camera_matrix()?,
            &self.dist_coeffs()?,
            &opencv::core::no_array(),
            &opencv::core::no_array(),
            criteria,
        )?;
        Ok(dst.iter().map(|p| [p.x, p.y]).collect())
    }
}

/// Intersect viewing rays with horizontal planes: the geometric core of
/// localisation, cheap enough for per-pixel use.
#[derive(Debug, Clone, Copy)]
pub struct RayCaster {
    /// Rotation camera → floor.
    r_cf: Matrix3<f64>,
    /// Camera centre, floor frame.
    centre: Vector3<f64>,
}

impl RayCaster {
    /// A ray caster for a camera pose.
    pub fn new(pose: &CameraPose) -> Self {
        Self {
            r_cf: pose.rotation().transpose(),
            centre: pose.centre(),
        }
    }

    /// Camera centre in the floor frame.
    pub fn centre(&self) -> Vector3<f64> {
        self.centre
    }

    /// Direction (floor frame, not normalised) of the ray through a normalised image point.
    pub fn direction(&self, n: [f64; 2]) -> Vector3<f64> {
        self.r_cf * Vector3::new(n[0], n[1], 1.0)
    }

    /// Where the ray through normalised point `n` meets the plane z = `h`,
    /// with the ray parameter; `None` if the plane is behind the camera.
    pub fn hit_plane(&self, n: [f64; 2], h: f64) -> Option<([f64; 2], f64)> {
        let d = self.direction(n);
        if d.z.abs() < 1e-12 {
            return None;
        }
        let s = (h - self.centre.z) / d.z;
        if s <= 0.0 {
            return None;
        }
        let p = self.centre + d * s;
        Some(([p.x, p.y], s))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn calib() -> Calibration {
        Calibration {
            image_width: 1280,
            image_height: 720,
            rms_px: None,
            intrinsics: Some(Intrinsics {
                fx: 820.0,
                fy: 820.0,
                cx: 640.0,
                cy: 360.0,
                dist: [-0.08, 0.02, 0.0005, -0.0003, 0.0],
            }),
            pose: Some(CameraPose::look_at([1.02, 0.62, 1.6], [1.1, 0.6, 0.0], 0.01)),
            homography: None,
            references: vec![],
        }
    }

    #[test]
    fn project_then_cast_returns_the_point() {
        let c = calib();
        let pose = c.pose.unwrap();
        let pts = [[0.3, 0.2, 0.05], [1.9, 1.0, 0.05], [1.1, 0.6, 0.05]];
        let px = c.project(&pose, &pts).unwrap();
        let n = c.undistort(&px).unwrap();
        let caster = RayCaster::new(&pose);
        for (p, n) in pts.iter().zip(n) {
            let (q, _) = caster.hit_plane(n, 0.05).unwrap();
            assert!(
                (q[0] - p[0]).abs() < 1e-7 && (q[1] - p[1]).abs() < 1e-7,
                "{q:?} vs {p:?}"
            );
        }
    }

    #[test]
    fn look_at_keeps_image_x_along_floor_x() {
        let pose = CameraPose::look_at([1.0, 0.5, 1.6], [1.0, 0.5, 0.0], 0.0);
        let r = pose.rotation();
        assert!((r[(0, 0)] - 1.0).abs() < 1e-12);
        assert!((r[(2, 2)] + 1.0).abs() < 1e-12);
        assert!((pose.centre() - Vector3::new(1.0, 0.5, 1.6)).norm() < 1e-12);
    }

    #[test]
    fn calibration_round_trips_through_toml() {
        let c = calib();
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.toml");
        c.save(&p).unwrap();
        assert_eq!(Calibration::load(&p).unwrap(), c);
    }
}
