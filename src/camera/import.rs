//! Intrinsics that users already have: our calibration TOML, a ROS
//! `camera_info` YAML (as written by `camera_calibration` and
//! `camera_info_manager`), or an OpenCV FileStorage file (YAML or XML, as
//! written by OpenCV's calibration samples).
//!
//! Both YAML flavours are read through OpenCV's `FileStorage` parser; ROS
//! files lack the `%YAML:1.0` header it wants, so one is prepended in memory.

use std::path::Path;

use opencv::core::{FileNode, FileStorage, FileStorage_FORMAT_AUTO, FileStorage_MEMORY, FileStorage_READ};
use opencv::prelude::*;

use super::{Calibration, CameraError, Intrinsics};

/// The format a file of intrinsics was read as.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum IntrinsicsFormat {
    /// A swarmrig calibration TOML.
    Swarmrig,
    /// A ROS `camera_info` YAML.
    RosCameraInfo,
    /// An OpenCV FileStorage YAML or XML.
    OpenCv,
}

impl std::fmt::Display for IntrinsicsFormat {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Swarmrig => "swarmrig calibration TOML",
            Self::RosCameraInfo => "ROS camera_info YAML",
            Self::OpenCv => "OpenCV FileStorage",
        })
    }
}

fn parse_err(path: &Path, message: impl Into<String>) -> CameraError {
    CameraError::Parse {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

/// Read intrinsics from any supported format, telling which it was. A
/// swarmrig file keeps its pose and references; the others give intrinsics
/// and image size only.
pub fn load_intrinsics(path: &Path) -> Result<(Calibration, IntrinsicsFormat), CameraError> {
    let text = std::fs::read_to_string(path).map_err(|source| CameraError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    intrinsics_from_text(path, &text)
}

/// [`load_intrinsics`] on the text of `path`.
pub fn intrinsics_from_text(path: &Path, text: &str) -> Result<(Calibration, IntrinsicsFormat), CameraError> {
    let trimmed = text.trim_start();
    if trimmed.starts_with("%YAML") || trimmed.starts_with("<?xml") || trimmed.starts_with("<opencv_storage") {
        return Ok((
            read_storage(path, text, IntrinsicsFormat::OpenCv)?,
            IntrinsicsFormat::OpenCv,
        ));
    }
    let is_ros = text.lines().any(|l| {
        let l = l.trim_start();
        l.starts_with("camera_matrix:") || l.starts_with("distortion_model:")
    });
    if is_ros {
        let with_header = format!("%YAML:1.0\n---\n{text}");
        let c = read_storage(path, &with_header, IntrinsicsFormat::RosCameraInfo)?;
        return Ok((c, IntrinsicsFormat::RosCameraInfo));
    }
    let c = Calibration::from_toml(path, text)?;
    if c.intrinsics.is_none() {
        return Err(parse_err(
            path,
            "has no [intrinsics]; run `swarmrig calibrate intrinsics` or give a ROS or OpenCV file",
        ));
    }
    Ok((c, IntrinsicsFormat::Swarmrig))
}

/// The first of `names` present in the file.
fn node(fs: &FileStorage, names: &[&str]) -> Result<Option<FileNode>, CameraError> {
    for n in names {
        let node = fs.get(n)?;
        if !node.is_none()? {
            return Ok(Some(node));
        }
    }
    Ok(None)
}

/// Numbers of a matrix node: an `!!opencv-matrix` / XML matrix, a ROS
/// `{rows, cols, data}` map, or a plain sequence.
fn numbers(path: &Path, name: &str, n: &FileNode) -> Result<Vec<f64>, CameraError> {
    if n.is_map()? {
        let data = n.get("data")?;
        if data.is_seq()? {
            return seq(path, name, &data);
        }
    }
    if n.is_seq()? {
        return seq(path, name, n);
    }
    let m = n
        .mat()
        .map_err(|e| parse_err(path, format!("{name}: not a matrix ({e})")))?;
    let mut f = Mat::default();
    m.convert_to_def(&mut f, opencv::core::CV_64F)?;
    let f = if f.is_continuous() { f } else { f.try_clone()? };
    Ok(f.data_typed::<f64>()?.to_vec())
}

fn seq(path: &Path, name: &str, n: &FileNode) -> Result<Vec<f64>, CameraError> {
    (0..n.size()? as i32)
        .map(|i| {
            let v = n.at(i)?;
            if v.is_real()? || v.is_int()? {
                Ok(v.to_f64()?)
            } else {
                Err(parse_err(path, format!("{name}[{i}] is not a number")))
            }
        })
        .collect()
}

fn integer(fs: &FileStorage, names: &[&str]) -> Result<Option<u32>, CameraError> {
    Ok(match node(fs, names)? {
        Some(n) if n.is_int()? || n.is_real()? => Some(n.to_f64()?.round() as u32),
        _ => None,
    })
}

/// Whether `text` is well-formed XML. OpenCV 4.6's FileStorage XML parser
/// crashes (a null dereference) on some malformed documents, found by
/// fuzz/fuzz_targets/calibration.rs on `<?xmlY\r=:\nW=\r\r5:Y`: an XML file
/// reaches OpenCV only once a parser written in Rust has read it whole.
fn well_formed_xml(text: &str) -> Result<(), String> {
    let mut reader = xml::EventReader::new(text.as_bytes());
    loop {
        match reader.next() {
            Ok(xml::reader::XmlEvent::EndDocument) => return Ok(()),
            Ok(_) => {}
            Err(e) => return Err(format!("not well-formed XML: {e}")),
        }
    }
}

fn read_storage(path: &Path, text: &str, format: IntrinsicsFormat) -> Result<Calibration, CameraError> {
    if text.trim_start().starts_with('<') {
        well_formed_xml(text).map_err(|m| parse_err(path, m))?;
    }
    let fs = FileStorage::new(
        text,
        FileStorage_READ | FileStorage_MEMORY | FileStorage_FORMAT_AUTO,
        "",
    )
    .map_err(|e| parse_err(path, format!("not a readable {format}: {}", e.message)))?;
    if !fs.is_opened()? {
        return Err(parse_err(path, format!("not a readable {format}")));
    }
    let k_node = node(&fs, &["camera_matrix", "cameraMatrix", "K", "intrinsic_matrix"])?
        .ok_or_else(|| parse_err(path, "no camera_matrix"))?;
    let k = numbers(path, "camera_matrix", &k_node)?;
    if k.len() != 9 {
        return Err(parse_err(
            path,
            format!("camera_matrix has {} numbers, expected 9", k.len()),
        ));
    }
    let dist = match node(&fs, &["distortion_coefficients", "dist_coeffs", "distCoeffs", "D"])? {
        Some(n) => numbers(path, "distortion_coefficients", &n)?,
        None => Vec::new(),
    };
    if let Some(model) = node(&fs, &["distortion_model"])? {
        let model = model.to_string()?;
        if !matches!(model.as_str(), "plumb_bob" | "rational_polynomial") {
            return Err(parse_err(
                path,
                format!("distortion_model `{model}` is not supported (plumb_bob or rational_polynomial)"),
            ));
        }
    }
    if dist.len() > 5 && dist[5..].iter().any(|v| v.abs() > 1e-12) {
        return Err(parse_err(
            path,
            format!(
                "distortion_coefficients has {} terms with k4..k6 or thin-prism terms set; only k1 k2 p1 p2 k3 are supported",
                dist.len()
            ),
        ));
    }
    let mut d = [0.0; 5];
    for (a, b) in d.iter_mut().zip(&dist) {
        *a = *b;
    }
    let (mut w, mut h) = (integer(&fs, &["image_width"])?, integer(&fs, &["image_height"])?);
    if let (None, None) = (w, h) {
        if let Some(n) = node(&fs, &["image_size", "imageSize"])? {
            let v = numbers(path, "image_size", &n)?;
            if v.len() == 2 {
                (w, h) = (Some(v[0] as u32), Some(v[1] as u32));
            }
        }
    }
    let (Some(image_width), Some(image_height)) = (w, h) else {
        return Err(parse_err(path, "no image_width / image_height"));
    };
    let rms_px = node(&fs, &["avg_reprojection_error", "rms"])?
        .map(|n| n.to_f64())
        .transpose()?;
    let intrinsics = Intrinsics {
        fx: k[0],
        fy: k[4],
        cx: k[2],
        cy: k[5],
        dist: d,
    };
    if !(intrinsics.fx > 0.0 && intrinsics.fy > 0.0) {
        return Err(parse_err(path, "camera_matrix has a non-positive focal length"));
    }
    Calibration {
        image_width,
        image_height,
        rms_px,
        intrinsics: Some(intrinsics),
        pose: None,
        homography: None,
        references: Vec::new(),
    }
    .checked(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    const ROS: &str = "image_width: 1280
image_height: 720
camera_name: overhead
camera_matrix:
  rows: 3
  cols: 3
  data: [820.5, 0, 642.25, 0, 819.75, 357.5, 0, 0, 1]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.08, 0.02, 0.0005, -0.0003, 0]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]
projection_matrix:
  rows: 3
  cols: 4
  data: [800, 0, 640, 0, 0, 800, 360, 0, 0, 0, 1, 0]
";

    const OPENCV: &str = "%YAML:1.0
---
calibration_time: \"Sun 13 Dec 2026\"
image_width: 1280
image_height: 720
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 820.5, 0., 642.25, 0., 819.75, 357.5, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 5
   cols: 1
   dt: d
   data: [ -0.08, 0.02, 5.0e-04, -3.0e-04, 0. ]
avg_reprojection_error: 0.21
";

    fn write(text: &str, name: &str) -> (tempfile::TempDir, std::path::PathBuf) {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        (dir, p)
    }

    fn check(c: &Calibration) {
        let i = c.intrinsics.unwrap();
        assert_eq!((c.image_width, c.image_height), (1280, 720));
        assert_eq!([i.fx, i.fy, i.cx, i.cy], [820.5, 819.75, 642.25, 357.5]);
        assert_eq!(i.dist, [-0.08, 0.02, 0.0005, -0.0003, 0.0]);
    }

    /// Found by the fuzzer: OpenCV's XML parser dereferenced null on it.
    #[test]
    fn malformed_xml_is_refused_before_opencv_sees_it() {
        let e = intrinsics_from_text(Path::new("c.xml"), "<?xmlY\r=:\nW=\r\r5:Y").unwrap_err();
        assert!(e.to_string().contains("not well-formed XML"), "{e}");
    }

    #[test]
    fn reads_ros_camera_info() {
        let (_d, p) = write(ROS, "overhead.yaml");
        let (c, f) = load_intrinsics(&p).unwrap();
        assert_eq!(f, IntrinsicsFormat::RosCameraInfo);
        check(&c);
    }

    #[test]
    fn reads_opencv_filestorage_yaml_and_xml() {
        let (_d, p) = write(OPENCV, "camera.yml");
        let (c, f) = load_intrinsics(&p).unwrap();
        assert_eq!(f, IntrinsicsFormat::OpenCv);
        check(&c);
        assert_eq!(c.rms_px, Some(0.21));
        let xml = "<?xml version=\"1.0\"?>\n<opencv_storage>\n<image_width>1280</image_width>\n\
            <image_height>720</image_height>\n<camera_matrix type_id=\"opencv-matrix\"><rows>3</rows><cols>3</cols><dt>d</dt>\n\
            <data>820.5 0. 642.25 0. 819.75 357.5 0. 0. 1.</data></camera_matrix>\n\
            <distortion_coefficients type_id=\"opencv-matrix\"><rows>5</rows><cols>1</cols><dt>d</dt>\n\
            <data>-0.08 0.02 5.0e-04 -3.0e-04 0.</data></distortion_coefficients>\n</opencv_storage>\n";
        let (_d, p) = write(xml, "camera.xml");
        check(&load_intrinsics(&p).unwrap().0);
    }

    #[test]
    fn unsupported_models_and_missing_fields_are_named() {
        let (_d, p) = write(&ROS.replace("plumb_bob", "equidistant"), "fisheye.yaml");
        let e = load_intrinsics(&p).unwrap_err().to_string();
        assert!(e.contains("fisheye.yaml") && e.contains("equidistant"), "{e}");
        let (_d, p) = write(&OPENCV.replace("image_width: 1280\n", ""), "nosize.yml");
        let e = load_intrinsics(&p).unwrap_err().to_string();
        assert!(e.contains("image_width"), "{e}");
        let (_d, p) = write(&OPENCV.replace("[ 820.5, 0.,", "[ 0.,"), "short.yml");
        let e = load_intrinsics(&p).unwrap_err().to_string();
        assert!(e.contains("camera_matrix"), "{e}");
    }
}
