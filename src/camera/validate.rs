//! What a calibration must satisfy before anything is localised with it:
//! finite numbers, positive focal lengths, a principal point near the image,
//! a camera above the floor, and an invertible, well-conditioned homography
//! whose inverse maps every corner of the image to a finite floor point (no
//! horizon in the picture). A file from a colleague, or one a tool wrote
//! wrongly, is refused naming the field, not discovered as NaN poses.

use nalgebra::{Matrix3, Vector3};

use super::Calibration;

/// The largest image side accepted, pixels.
pub const MAX_IMAGE_SIDE: u32 = 16_384;

/// How far from the floor's origin an image corner's floor point may be,
/// metres: beyond it the corner is at the horizon for any lab.
const MAX_FLOOR_DISTANCE: f64 = 1_000.0;

/// One problem: the field, and what is wrong with it.
pub type Invalid = (String, String);

impl Calibration {
    /// Check every field; the first problem found, as `(field, message)`.
    pub fn validate(&self) -> Result<(), Invalid> {
        let bad = |field: &str, message: String| Err((field.to_string(), message));
        let (w, h) = (self.image_width, self.image_height);
        for (field, side) in [("image_width", w), ("image_height", h)] {
            if !(1..=MAX_IMAGE_SIDE).contains(&side) {
                return bad(field, format!("must be in [1, {MAX_IMAGE_SIDE}] pixels, got {side}"));
            }
        }
        if let Some(rms) = self.rms_px {
            if !(rms.is_finite() && rms >= 0.0) {
                return bad("rms_px", format!("must be zero or positive, got {rms}"));
            }
        }
        if let Some(k) = &self.intrinsics {
            for (field, f) in [("intrinsics.fx", k.fx), ("intrinsics.fy", k.fy)] {
                if !(f.is_finite() && f > 0.0) {
                    return bad(
                        field,
                        format!("a focal length must be a positive number of pixels, got {f}"),
                    );
                }
            }
            // The principal point is near the image's centre in any real
            // lens; half an image beyond the border is a wrong file.
            for (field, c, side) in [("intrinsics.cx", k.cx, w), ("intrinsics.cy", k.cy, h)] {
                let (lo, hi) = (-0.5 * f64::from(side), 1.5 * f64::from(side));
                if !(c.is_finite() && (lo..=hi).contains(&c)) {
                    return bad(
                        field,
                        format!("the principal point must lie near the image, in [{lo}, {hi}], got {c}"),
                    );
                }
            }
            if let Some(i) = k.dist.iter().position(|d| !d.is_finite()) {
                return bad(
                    &format!("intrinsics.dist[{i}]"),
                    format!("must be finite, got {}", k.dist[i]),
                );
            }
        }
        if let Some(pose) = &self.pose {
            for (field, v) in [("pose.rvec", pose.rvec), ("pose.tvec", pose.tvec)] {
                if v.iter().any(|x| !x.is_finite()) {
                    return bad(field, format!("must be finite, got {v:?}"));
                }
            }
            let c = pose.centre();
            if c.z.is_nan() || c.z <= 0.0 {
                return bad(
                    "pose",
                    format!(
                        "puts the camera at height {:.3} m: it must be above the floor (z > 0)",
                        c.z
                    ),
                );
            }
        }
        if let Some(hm) = &self.homography {
            check_homography(hm, w, h).or_else(|m| bad("homography", m))?;
        }
        for (i, r) in self.references.iter().enumerate() {
            let ok = r.x.is_finite() && r.y.is_finite() && r.size.is_finite() && r.size > 0.0;
            if !ok {
                return bad(
                    &format!("references[{i}]"),
                    format!(
                        "needs a finite position and a positive size, got ({}, {}) size {}",
                        r.x, r.y, r.size
                    ),
                );
            }
        }
        Ok(())
    }
}

/// Invertible, and its inverse takes every image corner to a finite floor
/// point on the same side of the horizon.
fn check_homography(hm: &[f64; 9], w: u32, h: u32) -> Result<(), String> {
    if let Some(i) = hm.iter().position(|x| !x.is_finite()) {
        return Err(format!("entry {i} is {}: every entry must be finite", hm[i]));
    }
    let m = Matrix3::from_row_slice(hm);
    let norm = m.norm();
    if norm == 0.0 {
        return Err("is all zeros".into());
    }
    let unit = m / norm;
    if unit.determinant().abs() < 1e-12 {
        return Err("is singular: it maps the floor onto a line".into());
    }
    let inverse = unit.try_inverse().ok_or("is not invertible")?;
    let mut side = None;
    for (u, v) in [
        (0.0, 0.0),
        (f64::from(w), 0.0),
        (0.0, f64::from(h)),
        (f64::from(w), f64::from(h)),
    ] {
        let p = inverse * Vector3::new(u, v, 1.0);
        let (x, y) = (p.x / p.z, p.y / p.z);
        let sign = p.z.signum();
        let far = !(x.is_finite() && y.is_finite()) || x.hypot(y) > MAX_FLOOR_DISTANCE;
        if far || side.is_some_and(|s| s != sign) {
            return Err(format!(
                "is ill-conditioned: the image corner ({u}, {v}) maps to no floor point within {MAX_FLOOR_DISTANCE} m \
                 (the horizon would be in the picture)"
            ));
        }
        side = Some(sign);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::{CameraPose, Intrinsics};

    fn good() -> Calibration {
        let k = Intrinsics {
            fx: 900.0,
            fy: 900.0,
            cx: 640.0,
            cy: 360.0,
            dist: [0.0; 5],
        };
        let pose = CameraPose::look_at([1.0, 0.75, 2.0], [1.0, 0.75, 0.0], 0.0);
        // Floor → pixel: K [r1 r2 t].
        let r = pose.rotation();
        let t = Vector3::from(pose.tvec);
        let km = Matrix3::new(k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0);
        let hm = km * Matrix3::from_columns(&[r.column(0).into(), r.column(1).into(), t]);
        let mut homography = [0.0; 9];
        for (i, v) in homography.iter_mut().enumerate() {
            *v = hm[(i / 3, i % 3)];
        }
        Calibration {
            image_width: 1280,
            image_height: 720,
            rms_px: Some(0.3),
            intrinsics: Some(k),
            pose: Some(pose),
            homography: Some(homography),
            references: Vec::new(),
        }
    }

    fn field(c: &Calibration) -> String {
        c.validate().expect_err("invalid").0
    }

    #[test]
    fn a_real_calibration_passes() {
        good().validate().unwrap();
    }

    #[test]
    fn bad_numbers_are_refused_by_field() {
        let mut c = good();
        c.intrinsics.as_mut().unwrap().fx = f64::NAN;
        assert_eq!(field(&c), "intrinsics.fx");
        let mut c = good();
        c.intrinsics.as_mut().unwrap().fy = 0.0;
        assert_eq!(field(&c), "intrinsics.fy");
        let mut c = good();
        c.intrinsics.as_mut().unwrap().dist[3] = f64::INFINITY;
        assert_eq!(field(&c), "intrinsics.dist[3]");
        let mut c = good();
        c.image_width = 0;
        assert_eq!(field(&c), "image_width");
        let mut c = good();
        c.pose.as_mut().unwrap().tvec[0] = f64::NAN;
        assert_eq!(field(&c), "pose.tvec");
    }

    #[test]
    fn the_camera_must_be_above_the_floor() {
        let mut c = good();
        c.pose = Some(CameraPose::look_at([1.0, 0.75, -2.0], [1.0, 0.75, 0.0], 0.0));
        assert_eq!(field(&c), "pose");
    }

    #[test]
    fn degenerate_homographies_are_refused() {
        let mut c = good();
        c.homography.as_mut().unwrap()[4] = f64::NAN;
        assert_eq!(field(&c), "homography");
        let mut c = good();
        c.homography = Some([1.0, 2.0, 3.0, 2.0, 4.0, 6.0, 0.0, 0.0, 1.0]);
        assert!(c.validate().unwrap_err().1.contains("singular"));
        // A camera looking at the horizon: the top of the image sees no floor.
        let mut c = good();
        let tilted = CameraPose::look_at([1.0, -5.0, 0.3], [1.0, 0.0, 0.25], 0.0);
        let r = tilted.rotation();
        let km = Matrix3::new(900.0, 0.0, 640.0, 0.0, 900.0, 360.0, 0.0, 0.0, 1.0);
        let hm = km * Matrix3::from_columns(&[r.column(0).into(), r.column(1).into(), Vector3::from(tilted.tvec)]);
        let mut h = [0.0; 9];
        for (i, v) in h.iter_mut().enumerate() {
            *v = hm[(i / 3, i % 3)];
        }
        c.homography = Some(h);
        c.pose = Some(tilted);
        assert!(c.validate().unwrap_err().1.contains("ill-conditioned"));
    }

    use proptest::prelude::*;

    fn number() -> impl Strategy<Value = f64> {
        prop_oneof![
            Just(f64::NAN),
            Just(f64::INFINITY),
            Just(f64::NEG_INFINITY),
            Just(0.0),
            Just(-1.0),
            Just(1e300),
            -2000.0..2000.0f64,
        ]
    }

    proptest! {
        /// Any numbers in any field: validated or refused by field, never a
        /// panic; what passes has finite, positive focal lengths and a
        /// camera above the floor.
        #[test]
        fn any_calibration_is_validated_without_panic(
            k in proptest::collection::vec(number(), 9),
            pose in proptest::collection::vec(number(), 6),
            h in proptest::collection::vec(number(), 9),
            size in (0u32..20_000, 0u32..20_000),
        ) {
            let c = Calibration {
                image_width: size.0,
                image_height: size.1,
                rms_px: Some(k[8]),
                intrinsics: Some(Intrinsics { fx: k[0], fy: k[1], cx: k[2], cy: k[3], dist: [k[4], k[5], k[6], k[7], 0.0] }),
                pose: Some(CameraPose { rvec: [pose[0], pose[1], pose[2]], tvec: [pose[3], pose[4], pose[5]] }),
                homography: Some(h.clone().try_into().unwrap()),
                references: Vec::new(),
            };
            if c.validate().is_ok() {
                let k = c.intrinsics.unwrap();
                prop_assert!(k.fx > 0.0 && k.fy > 0.0 && k.fx.is_finite());
                prop_assert!(c.pose.unwrap().centre().z > 0.0);
            }
        }

        /// Text that is almost a calibration file, in each format the
        /// project reads (its own TOML, ROS camera_info YAML, OpenCV
        /// FileStorage): read or refused, never a panic.
        #[test]
        fn any_calibration_text_is_read_or_refused(
            format in 0usize..3,
            fx in number(),
            width in 0i64..5000,
            junk in "\\PC{0,40}",
        ) {
            let text = match format {
                0 => format!("image_width = {width}\nimage_height = 720\n[intrinsics]\nfx = {fx:?}\nfy = 900.0\ncx = 640.0\ncy = 360.0\ndist = [0.0, 0.0, 0.0, 0.0, 0.0]\n{junk}"),
                1 => format!("image_width: {width}\nimage_height: 720\ncamera_matrix:\n  rows: 3\n  cols: 3\n  data: [{fx:?}, 0, 640, 0, 900, 360, 0, 0, 1]\ndistortion_model: plumb_bob\ndistortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [0, 0, 0, 0, 0]\n{junk}"),
                _ => format!("%YAML:1.0\n---\nimage_width: {width}\nimage_height: 720\ncamera_matrix: !!opencv-matrix\n  rows: 3\n  cols: 3\n  dt: d\n  data: [{fx:?}, 0., 640., 0., 900., 360., 0., 0., 1.]\n{junk}"),
            };
            let dir = tempfile::tempdir().unwrap();
            let path = dir.path().join(if format == 0 { "c.toml" } else { "c.yaml" });
            std::fs::write(&path, text).unwrap();
            if let Ok((c, _)) = crate::camera::import::load_intrinsics(&path) {
                prop_assert!(c.validate().is_ok());
            }
        }
    }
}
