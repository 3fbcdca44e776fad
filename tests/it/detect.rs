//! `swarmrig detect` over the bundled footage: the library's reference
//! settings (decimate 1, edges unrefined, its contrast threshold), on one
//! thread and split into bands on two.

use crate::common::{path, stderr, stdout, swarmrig};

/// Every frame's tags, `(frame, id, corners)`, from `swarmrig detect --format json`.
fn detect(extra: &[&str]) -> Vec<(u64, u64, Vec<f64>)> {
    let video = path("fixtures/default/video.avi");
    let mut args = vec!["detect", "--format", "json", video.to_str().expect("path")];
    args.extend_from_slice(extra);
    let out = swarmrig(&args);
    assert!(out.status.success(), "{}", stderr(&out));
    let mut tags = Vec::new();
    for line in stdout(&out).lines() {
        let entry: serde_json::Value = serde_json::from_str(line).expect("a JSON entry per frame");
        let frame = entry["frame"].as_u64().expect("frame");
        for d in entry["detections"].as_array().expect("detections") {
            let corners = d["corners"]
                .as_array()
                .expect("corners")
                .iter()
                .flat_map(|c| {
                    c.as_array()
                        .expect("corner")
                        .iter()
                        .map(|v| v.as_f64().expect("coordinate"))
                })
                .collect();
            tags.push((frame, d["id"].as_u64().expect("id"), corners));
        }
    }
    tags
}

/// Two threads cut each frame into two bands of rows: the same tags, at the
/// same corners but for float rounding (a band starts on the whole frame's
/// threshold tiles, `vision::detect::grid`; started off them, corners
/// moved by up to 0.1 px).
#[test]
fn two_threads_detect_the_same_tags_in_bands() {
    let one = detect(&[]);
    let two = detect(&["--threads", "2"]);
    // 16 markers in view, less those hidden in some frames.
    assert!(one.len() > 36 * 15, "{} tags in 36 frames", one.len());
    assert_eq!(one.len(), two.len());
    for (a, b) in one.iter().zip(&two) {
        assert_eq!((a.0, a.1), (b.0, b.1));
        let off = a.2.iter().zip(&b.2).map(|(p, q)| (p - q).abs()).fold(0.0, f64::max);
        assert!(off < 1e-3, "frame {} tag {}: corners {off} px apart", a.0, a.1);
    }
}

/// A contrast threshold above the tags' contrast finds nothing: the flag
/// reaches the library.
#[test]
fn the_contrast_threshold_reaches_the_library() {
    assert!(detect(&["--min-white-black-diff", "255"]).is_empty());
    assert_eq!(detect(&["--min-white-black-diff", "20"]), detect(&[]));
}
