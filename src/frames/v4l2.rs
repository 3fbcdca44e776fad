//! V4L2 video devices, queried with the kernel's ioctls (the structures and
//! request numbers of linux/videodev2.h): what `camera list` shows (devices,
//! formats, sizes, rates, controls) and the controls a session sets.
//!
//! Only the ioctls that describe a device and get or set its controls are
//! used here; streaming stays with OpenCV's V4L2 backend, which opens the
//! same device. V4L2 lets controls be read and set from any open handle
//! while another streams.

use std::ffi::CStr;
use std::fs::{File, OpenOptions};
use std::os::fd::AsRawFd;
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};

use super::device::{ControlInfo, ControlKind, DeviceError};
use super::request::FourCc;

#[allow(non_camel_case_types, dead_code)]
mod sys {
    //! `struct`s of linux/videodev2.h, field for field.

    #[repr(C)]
    pub struct v4l2_capability {
        pub driver: [u8; 16],
        pub card: [u8; 32],
        pub bus_info: [u8; 32],
        pub version: u32,
        pub capabilities: u32,
        pub device_caps: u32,
        pub reserved: [u32; 3],
    }

    #[repr(C)]
    pub struct v4l2_fmtdesc {
        pub index: u32,
        pub type_: u32,
        pub flags: u32,
        pub description: [u8; 32],
        pub pixelformat: u32,
        pub mbus_code: u32,
        pub reserved: [u32; 3],
    }

    #[repr(C)]
    pub struct v4l2_frmsizeenum {
        pub index: u32,
        pub pixel_format: u32,
        pub type_: u32,
        /// discrete `{width, height}` or stepwise `{min_width, max_width,
        /// step_width, min_height, max_height, step_height}`.
        pub size: [u32; 6],
        pub reserved: [u32; 2],
    }

    #[repr(C)]
    pub struct v4l2_frmivalenum {
        pub index: u32,
        pub pixel_format: u32,
        pub width: u32,
        pub height: u32,
        pub type_: u32,
        /// discrete `{numerator, denominator}` or stepwise `{min, max, step}`
        /// as three fractions.
        pub interval: [u32; 6],
        pub reserved: [u32; 2],
    }

    #[repr(C)]
    pub struct v4l2_queryctrl {
        pub id: u32,
        pub type_: u32,
        pub name: [u8; 32],
        pub minimum: i32,
        pub maximum: i32,
        pub step: i32,
        pub default_value: i32,
        pub flags: u32,
        pub reserved: [u32; 2],
    }

    #[repr(C, packed)]
    pub struct v4l2_querymenu {
        pub id: u32,
        pub index: u32,
        /// `name[32]`, or an `s64 value` for integer menus.
        pub name: [u8; 32],
        pub reserved: u32,
    }

    #[repr(C)]
    pub struct v4l2_control {
        pub id: u32,
        pub value: i32,
    }

    pub const BUF_TYPE_VIDEO_CAPTURE: u32 = 1;
    pub const CAP_VIDEO_CAPTURE: u32 = 0x0000_0001;
    pub const CAP_DEVICE_CAPS: u32 = 0x8000_0000;
    pub const FRMSIZE_TYPE_DISCRETE: u32 = 1;
    pub const FRMIVAL_TYPE_DISCRETE: u32 = 1;
    pub const CTRL_FLAG_DISABLED: u32 = 0x0001;
    pub const CTRL_FLAG_READ_ONLY: u32 = 0x0004;
    pub const CTRL_FLAG_NEXT_CTRL: u32 = 0x8000_0000;
    pub const CTRL_TYPE_INTEGER: u32 = 1;
    pub const CTRL_TYPE_BOOLEAN: u32 = 2;
    pub const CTRL_TYPE_MENU: u32 = 3;
    pub const CTRL_TYPE_INTEGER_MENU: u32 = 9;

    nix::ioctl_read!(querycap, b'V', 0, v4l2_capability);
    nix::ioctl_readwrite!(enum_fmt, b'V', 2, v4l2_fmtdesc);
    nix::ioctl_readwrite!(g_ctrl, b'V', 27, v4l2_control);
    nix::ioctl_readwrite!(s_ctrl, b'V', 28, v4l2_control);
    nix::ioctl_readwrite!(queryctrl, b'V', 36, v4l2_queryctrl);
    nix::ioctl_readwrite!(querymenu, b'V', 37, v4l2_querymenu);
    nix::ioctl_readwrite!(enum_framesizes, b'V', 74, v4l2_frmsizeenum);
    nix::ioctl_readwrite!(enum_frameintervals, b'V', 75, v4l2_frmivalenum);
}

/// An open V4L2 device node.
pub struct V4l2Device {
    path: PathBuf,
    file: File,
}

/// What a device node says it is.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Identity {
    /// Driver (`uvcvideo`).
    pub driver: String,
    /// Product (`HD Pro Webcam C920`).
    pub card: String,
    /// Where it is plugged in (`usb-0000:00:14.0-2`).
    pub bus: String,
    /// Whether the node captures video (UVC cameras also have metadata nodes).
    pub captures: bool,
}

/// One capture mode a device offers.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Offer {
    /// Pixel format.
    pub format: String,
    /// The driver's description of it.
    pub description: String,
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Frame rates at this size (discrete intervals; for stepwise ones, the fastest and slowest).
    pub fps: Vec<f64>,
}

fn text(bytes: &[u8]) -> String {
    CStr::from_bytes_until_nul(bytes)
        .map(|c| c.to_string_lossy().into_owned())
        .unwrap_or_else(|_| String::from_utf8_lossy(bytes).into_owned())
}

/// A control's name as `v4l2-ctl` writes it: lowercase letters and digits,
/// every run of other characters between them one `_` (v4l-utils
/// `utils/v4l2-ctl/v4l2-ctl-common.cpp`, `name2var`).
pub fn control_name(label: &str) -> String {
    let mut out = String::new();
    let mut gap = false;
    for c in label.chars() {
        if c.is_ascii_alphanumeric() {
            if gap && !out.is_empty() {
                out.push('_');
            }
            gap = false;
            out.push(c.to_ascii_lowercase());
        } else {
            gap = true;
        }
    }
    out
}

fn os(e: nix::Error) -> DeviceError {
    DeviceError(std::io::Error::from(e).to_string())
}

impl V4l2Device {
    /// Open a device node for queries and controls.
    pub fn open(path: &Path) -> Result<Self, DeviceError> {
        let file = OpenOptions::new()
            .read(true)
            .write(true)
            .custom_flags(libc::O_NONBLOCK | libc::O_CLOEXEC)
            .open(path)
            .map_err(|e| DeviceError(format!("{}: {e}", path.display())))?;
        Ok(Self {
            path: path.to_path_buf(),
            file,
        })
    }

    /// Its path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Driver, product, bus, and whether it captures video.
    pub fn identity(&self) -> Result<Identity, DeviceError> {
        // SAFETY: a zeroed v4l2_capability is valid; the kernel fills it.
        let mut cap: sys::v4l2_capability = unsafe { std::mem::zeroed() };
        // SAFETY: the fd is open and `cap` is the struct VIDIOC_QUERYCAP takes.
        unsafe { sys::querycap(self.file.as_raw_fd(), &mut cap) }.map_err(os)?;
        let caps = if cap.capabilities & sys::CAP_DEVICE_CAPS != 0 {
            cap.device_caps
        } else {
            cap.capabilities
        };
        Ok(Identity {
            driver: text(&cap.driver),
            card: text(&cap.card),
            bus: text(&cap.bus_info),
            captures: caps & sys::CAP_VIDEO_CAPTURE != 0,
        })
    }

    /// Every format, size and rate it offers for video capture.
    pub fn offers(&self) -> Result<Vec<Offer>, DeviceError> {
        let fd = self.file.as_raw_fd();
        let mut out = Vec::new();
        for index in 0..64 {
            // SAFETY: zeroed structs are valid inputs; the kernel fills them.
            let mut f: sys::v4l2_fmtdesc = unsafe { std::mem::zeroed() };
            f.index = index;
            f.type_ = sys::BUF_TYPE_VIDEO_CAPTURE;
            // SAFETY: as above; EINVAL ends the enumeration.
            if unsafe { sys::enum_fmt(fd, &mut f) }.is_err() {
                break;
            }
            let format = FourCc::from_code(f.pixelformat).to_string();
            for s in 0..256 {
                // SAFETY: as above.
                let mut size: sys::v4l2_frmsizeenum = unsafe { std::mem::zeroed() };
                size.index = s;
                size.pixel_format = f.pixelformat;
                // SAFETY: as above.
                if unsafe { sys::enum_framesizes(fd, &mut size) }.is_err() {
                    break;
                }
                // Stepwise sizes: the largest stands for the range.
                let (w, h) = if size.type_ == sys::FRMSIZE_TYPE_DISCRETE {
                    (size.size[0], size.size[1])
                } else {
                    (size.size[1], size.size[4])
                };
                out.push(Offer {
                    format: format.clone(),
                    description: text(&f.description),
                    width: w,
                    height: h,
                    fps: self.rates(f.pixelformat, w, h),
                });
                if size.type_ != sys::FRMSIZE_TYPE_DISCRETE {
                    break;
                }
            }
        }
        Ok(out)
    }

    fn rates(&self, pixel_format: u32, width: u32, height: u32) -> Vec<f64> {
        let fps = |num: u32, den: u32| if num == 0 { 0.0 } else { den as f64 / num as f64 };
        let mut out = Vec::new();
        for index in 0..64 {
            // SAFETY: a zeroed struct is a valid input; the kernel fills it.
            let mut i: sys::v4l2_frmivalenum = unsafe { std::mem::zeroed() };
            i.index = index;
            i.pixel_format = pixel_format;
            i.width = width;
            i.height = height;
            // SAFETY: as above; EINVAL ends the enumeration.
            if unsafe { sys::enum_frameintervals(self.file.as_raw_fd(), &mut i) }.is_err() {
                break;
            }
            if i.type_ == sys::FRMIVAL_TYPE_DISCRETE {
                out.push(fps(i.interval[0], i.interval[1]));
            } else {
                // min interval = fastest rate, max interval = slowest.
                out.push(fps(i.interval[0], i.interval[1]));
                out.push(fps(i.interval[2], i.interval[3]));
                break;
            }
        }
        out
    }

    /// Every control it has (disabled ones left out).
    pub fn controls(&self) -> Result<Vec<ControlInfo>, DeviceError> {
        let fd = self.file.as_raw_fd();
        let mut out = Vec::new();
        let mut id = sys::CTRL_FLAG_NEXT_CTRL;
        loop {
            // SAFETY: a zeroed struct is a valid input; the kernel fills it.
            let mut q: sys::v4l2_queryctrl = unsafe { std::mem::zeroed() };
            q.id = id;
            // SAFETY: as above; EINVAL ends the enumeration.
            if unsafe { sys::queryctrl(fd, &mut q) }.is_err() {
                break;
            }
            id = q.id | sys::CTRL_FLAG_NEXT_CTRL;
            if q.flags & sys::CTRL_FLAG_DISABLED != 0 {
                continue;
            }
            let kind = match q.type_ {
                sys::CTRL_TYPE_INTEGER => ControlKind::Integer,
                sys::CTRL_TYPE_BOOLEAN => ControlKind::Boolean,
                sys::CTRL_TYPE_MENU | sys::CTRL_TYPE_INTEGER_MENU => {
                    ControlKind::Menu(self.menu(q.id, q.minimum, q.maximum, q.type_ == sys::CTRL_TYPE_INTEGER_MENU))
                }
                _ => ControlKind::Other,
            };
            out.push(ControlInfo {
                id: q.id,
                name: control_name(&text(&q.name)),
                kind,
                min: q.minimum as i64,
                max: q.maximum as i64,
                step: q.step.max(0) as u64,
                default: q.default_value as i64,
                read_only: q.flags & sys::CTRL_FLAG_READ_ONLY != 0,
            });
        }
        Ok(out)
    }

    fn menu(&self, id: u32, min: i32, max: i32, integer: bool) -> Vec<(i64, String)> {
        let mut items = Vec::new();
        for index in min.max(0)..=max.min(min.max(0) + 255) {
            // SAFETY: a zeroed struct is a valid input; the kernel fills it.
            let mut m: sys::v4l2_querymenu = unsafe { std::mem::zeroed() };
            m.id = id;
            m.index = index as u32;
            // SAFETY: as above; menus may skip indices (EINVAL for those).
            if unsafe { sys::querymenu(self.file.as_raw_fd(), &mut m) }.is_err() {
                continue;
            }
            let name = if integer {
                let b = m.name;
                i64::from_ne_bytes(b[..8].try_into().expect("8 bytes")).to_string()
            } else {
                let b = m.name;
                text(&b)
            };
            items.push((index as i64, name));
        }
        items
    }

    /// A control's current value.
    pub fn get(&self, id: u32) -> Result<i64, DeviceError> {
        let mut c = sys::v4l2_control { id, value: 0 };
        // SAFETY: the fd is open and `c` is the struct VIDIOC_G_CTRL takes.
        unsafe { sys::g_ctrl(self.file.as_raw_fd(), &mut c) }.map_err(os)?;
        Ok(c.value as i64)
    }

    /// Set a control.
    pub fn set(&self, id: u32, value: i64) -> Result<(), DeviceError> {
        let value = i32::try_from(value).map_err(|_| DeviceError(format!("{value} does not fit a 32-bit control")))?;
        let mut c = sys::v4l2_control { id, value };
        // SAFETY: the fd is open and `c` is the struct VIDIOC_S_CTRL takes.
        unsafe { sys::s_ctrl(self.file.as_raw_fd(), &mut c) }.map_err(os)?;
        Ok(())
    }
}

/// The video device nodes (`/dev/video*`), in number order.
pub fn device_nodes() -> Vec<PathBuf> {
    let mut nodes: Vec<(u32, PathBuf)> = std::fs::read_dir("/dev")
        .into_iter()
        .flatten()
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            let name = e.file_name().into_string().ok()?;
            let n: u32 = name.strip_prefix("video")?.parse().ok()?;
            Some((n, e.path()))
        })
        .collect();
    nodes.sort();
    nodes.into_iter().map(|(_, p)| p).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn structures_and_request_numbers_match_videodev2() {
        // Sizes from linux/videodev2.h; request numbers as v4l2-ctl's strace shows them.
        assert_eq!(std::mem::size_of::<sys::v4l2_capability>(), 104);
        assert_eq!(std::mem::size_of::<sys::v4l2_fmtdesc>(), 64);
        assert_eq!(std::mem::size_of::<sys::v4l2_frmsizeenum>(), 44);
        assert_eq!(std::mem::size_of::<sys::v4l2_frmivalenum>(), 52);
        assert_eq!(std::mem::size_of::<sys::v4l2_queryctrl>(), 68);
        assert_eq!(std::mem::size_of::<sys::v4l2_querymenu>(), 44);
        assert_eq!(nix::request_code_read!(b'V', 0, 104), 0x8068_5600);
        assert_eq!(nix::request_code_readwrite!(b'V', 2, 64), 0xc040_5602);
        assert_eq!(nix::request_code_readwrite!(b'V', 28, 8), 0xc008_561c);
        assert_eq!(nix::request_code_readwrite!(b'V', 36, 68), 0xc044_5624);
        assert_eq!(nix::request_code_readwrite!(b'V', 74, 44), 0xc02c_564a);
    }

    #[test]
    fn control_names_follow_v4l2_ctl() {
        assert_eq!(control_name("Exposure Time, Absolute"), "exposure_time_absolute");
        assert_eq!(control_name("White Balance, Automatic"), "white_balance_automatic");
        assert_eq!(control_name("Power Line Frequency"), "power_line_frequency");
        assert_eq!(control_name(" Focus (absolute) "), "focus_absolute");
        assert_eq!(control_name("LED1 Mode"), "led1_mode");
    }
}
