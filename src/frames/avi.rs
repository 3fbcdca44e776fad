//! A Motion-JPEG AVI writer: each frame is encoded by libjpeg (OpenCV's
//! `imencode`) and stored as one `00dc` chunk of a RIFF AVI file with an
//! `idx1` index, as the AVI RIFF reference (Microsoft, "AVI RIFF File
//! Reference") lays it out. OpenCV's own MJPEG writer is not used: on some
//! frames its entropy-coded data ends early (libjpeg: "Corrupt JPEG data:
//! premature end of data segment"; the encoder's bug, opencv/opencv#24171),
//! so footage rendered by it is damaged in ways a camera's is not. Frames
//! carry a restart marker every MCU row ([`super::restart`]).

use std::fs::File;
use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use opencv::core::{Mat, Vector};
use opencv::imgcodecs;
use opencv::prelude::*;

/// AVI writing errors.
#[derive(Debug, thiserror::Error)]
pub enum AviError {
    /// The file could not be written.
    #[error("cannot write {path}: {source}")]
    Io {
        /// File.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// A frame could not be encoded.
    #[error("cannot encode frame {frame} as JPEG: {source}")]
    Encode {
        /// Frame index.
        frame: u64,
        /// Cause.
        source: opencv::Error,
    },
    /// The video outgrew what an AVI 1.0 index can address.
    #[error(
        "{path}: the video passed 4 GB, more than an AVI index can address; render fewer frames or a lower quality"
    )]
    TooLarge {
        /// File.
        path: PathBuf,
    },
    /// A frame's size is not the video's.
    #[error("frame {frame} is {got:?}, the video is {want:?}")]
    Size {
        /// Frame index.
        frame: u64,
        /// Its size.
        got: (u32, u32),
        /// The video's.
        want: (u32, u32),
    },
}

/// An MJPG AVI being written; [`MjpgWriter::finish`] completes it.
pub struct MjpgWriter {
    path: PathBuf,
    out: BufWriter<File>,
    size: (u32, u32),
    fps: f64,
    quality: i32,
    /// (offset from the `movi` fourcc, size) of every frame chunk.
    index: Vec<(u32, u32)>,
    /// Where the `movi` list's data starts (its fourcc).
    movi: u64,
    /// Bytes written so far.
    at: u64,
    largest: u32,
    jpeg: Vector<u8>,
}

/// A restart marker every MCU row: the MCUs in a row of a `width`-pixel
/// frame of `channels` channels, as libjpeg encodes it (colour as 4:2:0,
/// 16-pixel MCUs; gray, 8-pixel blocks). The markers cost two bytes and
/// some padding a row, and let a reader decode only the rows it needs, and
/// rows on several threads ([`super::restart`]).
fn restart_interval(width: i32, channels: i32) -> i32 {
    let mcu = if channels == 1 { 8 } else { 16 };
    (width + mcu - 1) / mcu
}

/// Header bytes before the `movi` list's fourcc: RIFF header (12), hdrl
/// list (12 + avih 8+56 + strl list 12 + strh 8+56 + strf 8+40), and the
/// movi list's header (8).
const HEADER: u64 = 12 + 12 + 64 + 12 + 64 + 48 + 8;

impl MjpgWriter {
    /// Start `path` for frames of `size` (width, height) at `fps`, JPEG `quality` 1–100.
    pub fn create(path: &Path, size: (u32, u32), fps: f64, quality: u8) -> Result<Self, AviError> {
        assert!(fps > 0.0, "a video's rate is positive (scenarios are checked)");
        let io = |source| AviError::Io {
            path: path.to_path_buf(),
            source,
        };
        let file = File::create(path).map_err(io)?;
        let mut w = Self {
            path: path.to_path_buf(),
            out: BufWriter::new(file),
            size,
            fps,
            quality: i32::from(quality.clamp(1, 100)),
            index: Vec::new(),
            movi: HEADER,
            at: 0,
            largest: 0,
            jpeg: Vector::new(),
        };
        // Placeholder headers, rewritten by `finish` with the counts.
        let header = w.headers(0, 0);
        w.put(&header)?;
        w.put(b"movi")?;
        Ok(w)
    }

    fn put(&mut self, bytes: &[u8]) -> Result<(), AviError> {
        self.at += bytes.len() as u64;
        self.out.write_all(bytes).map_err(|source| AviError::Io {
            path: self.path.clone(),
            source,
        })
    }

    /// Encode and append one BGR (or gray) frame.
    pub fn write(&mut self, frame: &Mat) -> Result<(), AviError> {
        let n = self.index.len() as u64;
        let s = frame.size().map_err(|source| AviError::Encode { frame: n, source })?;
        let got = (s.width as u32, s.height as u32);
        if got != self.size {
            return Err(AviError::Size {
                frame: n,
                got,
                want: self.size,
            });
        }
        let params = Vector::from_slice(&[
            imgcodecs::IMWRITE_JPEG_QUALITY,
            self.quality,
            imgcodecs::IMWRITE_JPEG_RST_INTERVAL,
            restart_interval(s.width, frame.channels()),
        ]);
        imgcodecs::imencode(".jpg", frame, &mut self.jpeg, &params)
            .map_err(|source| AviError::Encode { frame: n, source })?;
        let data = self.jpeg.to_vec();
        self.write_jpeg(&data)
    }

    /// Append one frame already encoded as JPEG (of the video's size).
    pub fn write_jpeg(&mut self, data: &[u8]) -> Result<(), AviError> {
        let len = data.len() as u32;
        // The index (and RIFF sizes) are 32-bit.
        if self.at + data.len() as u64 + 16 * (self.index.len() as u64 + 1) + 16 >= u64::from(u32::MAX) {
            return Err(AviError::TooLarge {
                path: self.path.clone(),
            });
        }
        let offset = (self.at - self.movi) as u32;
        self.put(b"00dc")?;
        self.put(&len.to_le_bytes())?;
        self.put(data)?;
        if len % 2 == 1 {
            self.put(&[0])?;
        }
        self.index.push((offset, len));
        self.largest = self.largest.max(len);
        Ok(())
    }

    /// Write the index and the final headers; the file's size.
    pub fn finish(mut self) -> Result<u64, AviError> {
        let mut idx = Vec::with_capacity(8 + 16 * self.index.len());
        idx.extend_from_slice(b"idx1");
        idx.extend_from_slice(&(16 * self.index.len() as u32).to_le_bytes());
        for &(offset, len) in &self.index {
            idx.extend_from_slice(b"00dc");
            idx.extend_from_slice(&0x10u32.to_le_bytes()); // AVIIF_KEYFRAME
            idx.extend_from_slice(&offset.to_le_bytes());
            idx.extend_from_slice(&len.to_le_bytes());
        }
        let movi_size = (self.at - self.movi) as u32;
        self.put(&idx)?;
        let total = self.at;
        let header = self.headers(total, movi_size);
        let io = |source| AviError::Io {
            path: self.path.clone(),
            source,
        };
        self.out.seek(SeekFrom::Start(0)).map_err(io)?;
        self.out.write_all(&header).map_err(io)?;
        self.out.flush().map_err(io)?;
        Ok(total)
    }

    /// Everything before the `movi` fourcc, for a file of `total` bytes
    /// whose movi list holds `movi_size` bytes (fourcc included).
    fn headers(&self, total: u64, movi_size: u32) -> Vec<u8> {
        let (w, h) = self.size;
        let frames = self.index.len() as u32;
        // The rate as a ratio: frames per `scale` seconds.
        let scale = 1000u32;
        let rate = (self.fps * f64::from(scale)).round() as u32;
        let mut b = Vec::with_capacity(HEADER as usize);
        let u32le = |b: &mut Vec<u8>, v: u32| b.extend_from_slice(&v.to_le_bytes());
        b.extend_from_slice(b"RIFF");
        u32le(&mut b, total.saturating_sub(8) as u32);
        b.extend_from_slice(b"AVI LIST");
        u32le(&mut b, 4 + 64 + 12 + 64 + 48);
        b.extend_from_slice(b"hdrlavih");
        u32le(&mut b, 56);
        u32le(&mut b, (1e6 / self.fps).round() as u32); // µs per frame
        u32le(&mut b, (f64::from(self.largest) * self.fps) as u32); // max bytes per second
        u32le(&mut b, 0); // padding granularity
        u32le(&mut b, 0x10); // AVIF_HASINDEX
        u32le(&mut b, frames);
        u32le(&mut b, 0); // initial frames
        u32le(&mut b, 1); // streams
        u32le(&mut b, self.largest);
        u32le(&mut b, w);
        u32le(&mut b, h);
        b.extend_from_slice(&[0; 16]);
        b.extend_from_slice(b"LIST");
        u32le(&mut b, 4 + 64 + 48);
        b.extend_from_slice(b"strlstrh");
        u32le(&mut b, 56);
        b.extend_from_slice(b"vidsMJPG");
        u32le(&mut b, 0); // flags
        u32le(&mut b, 0); // priority, language
        u32le(&mut b, 0); // initial frames
        u32le(&mut b, scale);
        u32le(&mut b, rate);
        u32le(&mut b, 0); // start
        u32le(&mut b, frames); // length
        u32le(&mut b, self.largest);
        u32le(&mut b, u32::MAX); // quality: default
        u32le(&mut b, 0); // sample size: varies
        b.extend_from_slice(&[0, 0, 0, 0]); // rcFrame left, top
        b.extend_from_slice(&(w as u16).to_le_bytes());
        b.extend_from_slice(&(h as u16).to_le_bytes());
        b.extend_from_slice(b"strf");
        u32le(&mut b, 40);
        u32le(&mut b, 40); // BITMAPINFOHEADER size
        u32le(&mut b, w);
        u32le(&mut b, h);
        b.extend_from_slice(&1u16.to_le_bytes()); // planes
        b.extend_from_slice(&24u16.to_le_bytes()); // bits per pixel
        b.extend_from_slice(b"MJPG");
        u32le(&mut b, w * h * 3);
        b.extend_from_slice(&[0; 16]); // resolution, palette
        b.extend_from_slice(b"LIST");
        u32le(&mut b, movi_size);
        debug_assert_eq!(b.len() as u64, HEADER);
        b
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use opencv::core::{Scalar, CV_8UC3};
    use opencv::videoio::{self, VideoCapture, VideoCaptureTraitConst};

    /// OpenCV (FFmpeg) reads what it writes back: frame count, rate, size,
    /// codec, and each frame's content.
    #[test]
    fn opencv_reads_the_video_back() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("v.avi");
        let mut w = MjpgWriter::create(&path, (64, 48), 30.0, 90).unwrap();
        for k in 0..5 {
            let img = Mat::new_rows_cols_with_default(48, 64, CV_8UC3, Scalar::all(f64::from(k * 50))).unwrap();
            w.write(&img).unwrap();
        }
        let wrong = Mat::new_rows_cols_with_default(10, 10, CV_8UC3, Scalar::all(0.0)).unwrap();
        assert!(matches!(w.write(&wrong), Err(AviError::Size { frame: 5, .. })));
        let bytes = w.finish().unwrap();
        assert_eq!(bytes, std::fs::metadata(&path).unwrap().len());
        let mut cap = VideoCapture::from_file(path.to_str().unwrap(), videoio::CAP_FFMPEG).unwrap();
        assert!(cap.is_opened().unwrap());
        assert_eq!(cap.get(videoio::CAP_PROP_FPS).unwrap(), 30.0);
        assert_eq!(cap.get(videoio::CAP_PROP_FRAME_COUNT).unwrap(), 5.0);
        assert_eq!(cap.get(videoio::CAP_PROP_FRAME_WIDTH).unwrap(), 64.0);
        let fourcc = cap.get(videoio::CAP_PROP_FOURCC).unwrap() as u32;
        assert_eq!(&fourcc.to_le_bytes(), b"MJPG");
        let mut img = Mat::default();
        for k in 0..5 {
            assert!(cap.read(&mut img).unwrap(), "frame {k}");
            let v = f64::from(*img.at_2d::<opencv::core::Vec3b>(20, 30).unwrap().0.first().unwrap());
            assert!((v - f64::from(k * 50)).abs() <= 2.0, "frame {k}: {v}");
        }
        assert!(!cap.read(&mut img).unwrap_or(false));
    }

    /// Every frame has a restart marker every MCU row, colour (4:2:0, 16
    /// rows) and gray (8 rows), also at widths that are not a whole number
    /// of MCUs.
    #[test]
    fn frames_have_a_restart_marker_every_mcu_row() {
        use opencv::core::CV_8UC1;
        let dir = tempfile::tempdir().unwrap();
        for (typ, rows) in [(CV_8UC3, 16), (CV_8UC1, 8)] {
            let mut w = MjpgWriter::create(&dir.path().join("v.avi"), (100, 40), 30.0, 90).unwrap();
            let img = Mat::new_rows_cols_with_default(40, 100, typ, Scalar::all(90.0)).unwrap();
            w.write(&img).unwrap();
            let layout = crate::frames::restart::Layout::parse(w.jpeg.as_slice()).expect("restart layout");
            assert_eq!((layout.width, layout.height), (100, 40));
            assert_eq!(
                (layout.band_rows, layout.bands()),
                (rows, 40usize.div_ceil(rows as usize))
            );
        }
    }
}
