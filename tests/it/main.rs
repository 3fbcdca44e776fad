//! The integration tests: one test binary, one module per area, helpers in
//! [`common`]. Each module drives the real binary or the real pipeline over
//! fixtures; unit tests stay beside the code in `src/`.

mod common;
mod mjpeg;
mod pty_robot;

mod architecture;
mod ble_link;
mod calibrate;
mod calibrate_intrinsics;
mod camera_device;
mod camera_nodes;
mod capture;
mod closed_loop;
mod config_errors;
mod detect;
mod external;
mod external_rig;
mod fixtures;
mod guardian;
mod lab_guide;
mod live_stream;
mod live_view;
mod localize;
mod localize_truth;
mod network_security;
mod record;
mod replay;
mod rfcomm_link;
mod serial_link;
mod shell;
mod shutdown;
mod simulate;
mod startup;
mod tags;
mod two_cameras;
mod view_guard;
mod virtual_rig;
