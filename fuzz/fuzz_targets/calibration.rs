//! A calibration file in any of the formats read (swarmrig TOML, ROS
//! camera_info YAML, OpenCV FileStorage): read and validated, or refused;
//! never a panic.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let path = std::path::Path::new("calibration.yaml");
    if let Ok((c, _)) = swarmrig::camera::import::intrinsics_from_text(path, text) {
        assert!(c.validate().is_ok());
    }
    if let Ok(c) = swarmrig::camera::Calibration::from_toml(path, text) {
        assert!(c.validate().is_ok());
    }
});
