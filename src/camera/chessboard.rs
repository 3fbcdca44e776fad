//! Intrinsic calibration from chessboard views: corners found with OpenCV's
//! `findChessboardCornersSB`, refined with `cornerSubPix`, then
//! `calibrateCamera` (k1 k2 p1 p2 k3). Each view's reprojection error is
//! reported so a user can drop a bad one.

use std::path::PathBuf;

use opencv::core::{Mat, Point2f, Point3f, Size, TermCriteria, TermCriteria_Type, Vector};
use opencv::prelude::*;

use super::{Calibration, CameraError, Intrinsics};

/// A chessboard: inner corners per row and column, and the square's side.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Board {
    /// Inner corners along a row.
    pub cols: u32,
    /// Inner corners along a column.
    pub rows: u32,
    /// Side of a square, metres.
    pub square: f64,
}

impl Board {
    /// Parse `COLSxROWS` (inner corners).
    pub fn parse(spec: &str, square: f64) -> Result<Self, String> {
        let (c, r) = spec
            .split_once(['x', 'X'])
            .ok_or_else(|| format!("`{spec}` is not COLSxROWS (inner corners, e.g. 9x6)"))?;
        let parse = |v: &str| {
            v.trim()
                .parse::<u32>()
                .ok()
                .filter(|n| *n >= 2)
                .ok_or_else(|| format!("`{spec}`: `{v}` is not a corner count of 2 or more"))
        };
        if !(square.is_finite() && square > 0.0) {
            return Err(format!("square side {square} must be positive (metres)"));
        }
        Ok(Self {
            cols: parse(c)?,
            rows: parse(r)?,
            square,
        })
    }

    /// The inner corners on the board plane (z = 0), row by row, as OpenCV
    /// orders the corners it finds.
    pub fn object_points(&self) -> Vector<Point3f> {
        (0..self.rows)
            .flat_map(|r| {
                (0..self.cols).map(move |c| {
                    Point3f::new(
                        (f64::from(c) * self.square) as f32,
                        (f64::from(r) * self.square) as f32,
                        0.0,
                    )
                })
            })
            .collect()
    }
}

/// Limits for accepting a calibration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Fewest usable views.
    pub min_views: usize,
    /// Highest acceptable RMS reprojection error, pixels.
    pub max_rms_px: f64,
}

/// Why an intrinsic calibration was refused or failed.
#[derive(Debug, thiserror::Error)]
pub enum IntrinsicsError {
    /// Not enough views showed the whole board.
    #[error("the board was found in only {found} of {total} views; at least {needed} are needed")]
    TooFewViews {
        /// Views with the board.
        found: usize,
        /// Views given.
        total: usize,
        /// Views needed.
        needed: usize,
    },
    /// The views have different sizes.
    #[error("{path}: {width}×{height} differs from the first view's {first_width}×{first_height}")]
    SizeMismatch {
        /// The odd view.
        path: PathBuf,
        /// Its width.
        width: i32,
        /// Its height.
        height: i32,
        /// First view's width.
        first_width: i32,
        /// First view's height.
        first_height: i32,
    },
    /// The fit is too poor.
    #[error("RMS reprojection error {rms_px:.3} px exceeds the limit of {limit_px:.3} px (worst view: {worst})")]
    Rms {
        /// RMS, pixels.
        rms_px: f64,
        /// Limit, pixels.
        limit_px: f64,
        /// The worst view and its error.
        worst: String,
    },
    /// OpenCV failure.
    #[error("OpenCV: {0}")]
    OpenCv(#[from] opencv::Error),
    /// Camera model failure.
    #[error(transparent)]
    Camera(#[from] CameraError),
}

/// One view's outcome.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ViewResult {
    /// The image.
    pub path: PathBuf,
    /// Whether the whole board was found.
    pub found: bool,
    /// RMS reprojection error of this view, pixels (if used).
    pub rms_px: Option<f64>,
}

/// The outcome of an intrinsic calibration.
#[derive(Debug, Clone)]
pub struct IntrinsicsCalibration {
    /// Intrinsics, image size and RMS (no pose).
    pub calibration: Calibration,
    /// Per-view results, in input order.
    pub views: Vec<ViewResult>,
    /// Overall RMS reprojection error, pixels.
    pub rms_px: f64,
}

/// Find the board's inner corners in one grayscale view, refined to sub-pixel.
pub fn find_corners(gray: &Mat, board: &Board) -> Result<Option<Vector<Point2f>>, opencv::Error> {
    let mut corners: Vector<Point2f> = Vector::new();
    let size = Size::new(board.cols as i32, board.rows as i32);
    // The sector-based detector: as accurate, and it gives up on a view that
    // lacks the board (or a wrong COLSxROWS) in a fraction of a second where
    // the classic one searches for many seconds.
    let flags = opencv::calib3d::CALIB_CB_NORMALIZE_IMAGE;
    if !opencv::calib3d::find_chessboard_corners_sb(gray, size, &mut corners, flags)? {
        return Ok(None);
    }
    let criteria = TermCriteria::new(
        TermCriteria_Type::COUNT as i32 + TermCriteria_Type::EPS as i32,
        50,
        1e-4,
    )?;
    opencv::imgproc::corner_sub_pix(gray, &mut corners, Size::new(5, 5), Size::new(-1, -1), criteria)?;
    Ok(Some(corners))
}

/// Calibrate from grayscale views `(path, image)`, all of one size.
pub fn calibrate_intrinsics(
    views: &[(PathBuf, Mat)],
    board: &Board,
    limits: &Limits,
) -> Result<IntrinsicsCalibration, IntrinsicsError> {
    calibrate_intrinsics_with(views, board, limits, &|_| {})
}

/// [`calibrate_intrinsics`], calling `progress` with the number of views
/// searched for the board so far.
pub fn calibrate_intrinsics_with(
    views: &[(PathBuf, Mat)],
    board: &Board,
    limits: &Limits,
    progress: &dyn Fn(usize),
) -> Result<IntrinsicsCalibration, IntrinsicsError> {
    let mut size: Option<Size> = None;
    let mut results = Vec::with_capacity(views.len());
    let mut object: Vector<Vector<Point3f>> = Vector::new();
    let mut image: Vector<Vector<Point2f>> = Vector::new();
    let mut used = Vec::new();
    for (i, (path, gray)) in views.iter().enumerate() {
        let s = gray.size()?;
        match size {
            None => size = Some(s),
            Some(f) if f != s => {
                return Err(IntrinsicsError::SizeMismatch {
                    path: path.clone(),
                    width: s.width,
                    height: s.height,
                    first_width: f.width,
                    first_height: f.height,
                })
            }
            _ => {}
        }
        let corners = find_corners(gray, board)?;
        progress(i + 1);
        results.push(ViewResult {
            path: path.clone(),
            found: corners.is_some(),
            rms_px: None,
        });
        if let Some(c) = corners {
            object.push(board.object_points());
            image.push(c);
            used.push(i);
        }
    }
    let needed = limits.min_views.max(3);
    if used.len() < needed {
        return Err(IntrinsicsError::TooFewViews {
            found: used.len(),
            total: views.len(),
            needed,
        });
    }
    let size = size.expect("at least one view");
    let mut k = Mat::default();
    let mut dist = Mat::default();
    let mut rvecs: Vector<Mat> = Vector::new();
    let mut tvecs: Vector<Mat> = Vector::new();
    let criteria = TermCriteria::new(
        TermCriteria_Type::COUNT as i32 + TermCriteria_Type::EPS as i32,
        100,
        1e-12,
    )?;
    let rms_px = opencv::calib3d::calibrate_camera(
        &object, &image, size, &mut k, &mut dist, &mut rvecs, &mut tvecs, 0, criteria,
    )?;
    for (j, &i) in used.iter().enumerate() {
        let mut projected: Vector<Point2f> = Vector::new();
        opencv::calib3d::project_points(
            &object.get(j)?,
            &rvecs.get(j)?,
            &tvecs.get(j)?,
            &k,
            &dist,
            &mut projected,
            &mut opencv::core::no_array(),
            0.0,
        )?;
        let seen = image.get(j)?;
        let sq: f64 = projected
            .iter()
            .zip(seen.iter())
            .map(|(a, b)| f64::from((a.x - b.x).powi(2) + (a.y - b.y).powi(2)))
            .sum();
        results[i].rms_px = Some((sq / projected.len().max(1) as f64).sqrt());
    }
    let at = |r: i32, c: i32| k.at_2d::<f64>(r, c).copied();
    let d: Vec<f64> = (0..5).map(|i| dist.at::<f64>(i).copied()).collect::<Result<_, _>>()?;
    let intrinsics = Intrinsics {
        fx: at(0, 0)?,
        fy: at(1, 1)?,
        cx: at(0, 2)?,
        cy: at(1, 2)?,
        dist: [d[0], d[1], d[2], d[3], d[4]],
    };
    if !(rms_px.is_finite() && rms_px <= limits.max_rms_px) {
        let worst = results
            .iter()
            .filter_map(|v| v.rms_px.map(|e| (e, &v.path)))
            .max_by(|a, b| a.0.total_cmp(&b.0))
            .map(|(e, p)| format!("{} at {e:.3} px", p.display()))
            .unwrap_or_default();
        return Err(IntrinsicsError::Rms {
            rms_px,
            limit_px: limits.max_rms_px,
            worst,
        });
    }
    Ok(IntrinsicsCalibration {
        calibration: Calibration {
            image_width: size.width as u32,
            image_height: size.height as u32,
            rms_px: Some(rms_px),
            intrinsics: Some(intrinsics),
            pose: None,
            homography: None,
            references: Vec::new(),
        },
        views: results,
        rms_px,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn board_specs_parse_or_say_why() {
        let b = Board::parse("9x6", 0.025).unwrap();
        assert_eq!((b.cols, b.rows), (9, 6));
        assert_eq!(b.object_points().len(), 54);
        assert_eq!(b.object_points().get(10).unwrap(), Point3f::new(0.025, 0.025, 0.0));
        assert!(Board::parse("9by6", 0.025).unwrap_err().contains("COLSxROWS"));
        assert!(Board::parse("1x6", 0.025).is_err());
        assert!(Board::parse("9x6", 0.0).unwrap_err().contains("positive"));
    }
}
