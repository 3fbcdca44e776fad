//! `swarmrig camera list` and a V4L2 camera set as the config asks. The
//! machine's own `/dev/video*` are listed (none on a CI machine); opening a
//! real camera needs one, so that test is ignored elsewhere.

use std::path::PathBuf;

use opencv::prelude::*;
use swarmrig::frames::request::FourCc;
use swarmrig::frames::{CameraSettings, CameraSource, FrameSource};

use crate::common::{stderr, stdout, swarmrig};

fn video_nodes() -> usize {
    std::fs::read_dir("/dev")
        .map(|d| {
            d.filter_map(|e| e.ok())
                .filter(|e| {
                    let name = e.file_name().to_string_lossy().into_owned();
                    name.strip_prefix("video").is_some_and(|n| n.parse::<u32>().is_ok())
                })
                .count()
        })
        .unwrap_or(0)
}

#[test]
fn camera_list_names_every_video_device_and_refuses_what_is_not_one() {
    let o = swarmrig(&["camera", "list", "--format", "json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let listed: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(listed.as_array().unwrap().len(), video_nodes(), "{listed}");
    if video_nodes() == 0 {
        let o = swarmrig(&["camera", "list"]);
        assert!(stdout(&o).contains("no video devices"), "{}", stdout(&o));
    }
    let o = swarmrig(&["camera", "list", "--device", "/dev/null"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("/dev/null: not a V4L2 device"), "{}", stderr(&o));
}

#[test]
#[ignore = "needs a V4L2 camera at /dev/video0 (a UVC webcam)"]
fn a_real_camera_is_set_to_a_mode_it_lists_and_reads_it_back() {
    let o = swarmrig(&["camera", "list", "--device", "/dev/video0", "--format", "json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let listed: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    let mode = &listed[0]["modes"][0];
    let (w, h) = (
        mode["width"].as_u64().unwrap() as u32,
        mode["height"].as_u64().unwrap() as u32,
    );
    let fps = mode["fps"][0].as_f64().unwrap();
    let format = FourCc::parse(mode["format"].as_str().unwrap()).unwrap();
    let mut settings = CameraSettings::of(CameraSource::V4l2(PathBuf::from("/dev/video0")));
    // A mode no camera has is refused, naming what it gives instead (first:
    // a refused camera is released at once, an open one streams on).
    settings.size = Some((123, 45));
    let e = FrameSource::open_camera(&settings).err().expect("refused").to_string();
    assert!(e.contains("asked 123x45, the camera gives"), "{e}");
    settings.size = Some((w, h));
    settings.fps = Some(fps);
    settings.format = Some(format);
    let mut source = FrameSource::open_camera(&settings).unwrap();
    let applied = source.applied().unwrap().mode;
    assert_eq!((applied.width, applied.height, applied.format), (w, h, format));
    let frame = source.next_frame().unwrap().unwrap();
    assert_eq!((frame.gray.cols() as u32, frame.gray.rows() as u32), (w, h));
}
