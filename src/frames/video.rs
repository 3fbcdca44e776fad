//! Recorded video, read in line or decoded ahead on a thread of its own.
//!
//! Decoding ahead ([`Ahead`]) overlaps decoding with whatever the caller does
//! with the previous frames (localisation, on the other core), in the file's
//! order: the frames, their indices and times are exactly those read in
//! line. It is for footage processed as fast as it can be (`localize`,
//! `replay --speed max`); at real time a frame is not decoded before it is
//! due, as a camera's could not be, so the session reads in line there.

use std::sync::mpsc::{sync_channel, Receiver};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use opencv::core::Mat;
use opencv::prelude::*;
use opencv::videoio::{self, VideoCapture};

use super::mjpg;

/// One read from a video.
pub(super) enum Read {
    /// A frame as decoded (empty when only gray was asked and saved work) and its gray copy.
    Frame { image: Mat, gray: Mat },
    /// A frame's gray image decoded only in some rows, and the JPEG packet it came from.
    Rows { gray: Mat, jpeg: Mat },
    /// A frame the decoder could not read.
    Unreadable,
    /// The end of the file.
    End,
}

/// A video file open for reading.
pub(super) struct Video {
    cap: VideoCapture,
    /// It hands out MJPG packets, decoded here ([`mjpg`]).
    packets: bool,
    path: std::path::PathBuf,
    /// Whether a frame has been decoded yet.
    decoded_any: bool,
}

impl Video {
    /// Read `cap` (opened from `path`), as packets when it is MJPG and the backend can.
    pub(super) fn new(mut cap: VideoCapture, path: &std::path::Path) -> Self {
        let packets = mjpg::packets_mode(&mut cap);
        Self {
            cap,
            packets,
            path: path.to_path_buf(),
            decoded_any: false,
        }
    }

    /// The first packet is not a JPEG libjpeg reads (an MJPG variant it
    /// does not know): read the file again from its start, decoded by OpenCV.
    fn without_packets(&mut self) -> Result<(), opencv::Error> {
        tracing::info!(
            video = %self.path.display(),
            "its MJPG packets are not JPEG images libjpeg reads; decoding with OpenCV instead"
        );
        self.cap = VideoCapture::from_file(self.path.as_os_str(), videoio::CAP_ANY)?;
        self.packets = false;
        Ok(())
    }

    /// Whether it is read as MJPG packets, decoded here.
    pub(super) fn reads_packets(&self) -> bool {
        self.packets
    }

    pub(super) fn capture(&self) -> &VideoCapture {
        &self.cap
    }

    /// How many frames the container says it holds.
    pub(super) fn frame_count(&self) -> Option<u64> {
        let n = self.cap.get(videoio::CAP_PROP_FRAME_COUNT).ok()?;
        (n.is_finite() && n >= 1.0).then_some(n as u64)
    }

    /// Read and decode the next frame.
    pub(super) fn read(&mut self, gray_only: bool) -> Result<Read, opencv::Error> {
        let mut image = Mat::default();
        let read = match self.cap.read(&mut image) {
            Ok(true) if self.packets => match mjpg::decode(&image, !gray_only)? {
                Some((image, gray)) => Ok(Read::Frame { image, gray }),
                None if !self.decoded_any => {
                    self.without_packets()?;
                    return self.read(gray_only);
                }
                None => Ok(Read::Unreadable),
            },
            Ok(true) if !image.empty() => {
                let gray = super::to_gray(&image)?;
                Ok(Read::Frame { image, gray })
            }
            Ok(_) => Ok(self.ended_or_unreadable()),
            Err(_) => Ok(Read::Unreadable),
        };
        self.decoded_any |= matches!(read, Ok(Read::Frame { .. }));
        read
    }
}

impl Video {
    /// Read the next frame and decode its luma only in the rows of `spans`
    /// (the others flat, [`super::jpeg::UNDECODED`]), kept with its packet.
    /// A video that is not read as MJPG packets, and
    /// the first frame (which finds out whether libjpeg reads them), are
    /// decoded whole, as [`Video::read`] with gray only.
    pub(super) fn read_rows(&mut self, spans: &[std::ops::Range<i32>]) -> Result<Read, opencv::Error> {
        if !(self.packets && self.decoded_any) {
            return self.read(true);
        }
        let mut packet = Mat::default();
        Ok(match self.cap.read(&mut packet) {
            Ok(true) => match mjpg::decode_rows(&packet, spans)? {
                Some(gray) => Read::Rows { gray, jpeg: packet },
                // Not for the row decoder: whole, by OpenCV.
                None => match mjpg::decode_with_opencv(&packet, false)? {
                    Some((image, gray)) => Read::Frame { image, gray },
                    None => Read::Unreadable,
                },
            },
            Ok(false) => self.ended_or_unreadable(),
            Err(_) => Read::Unreadable,
        })
    }

    /// After a read that gave no frame: the end of the file, or a frame the
    /// decoder could not read.
    fn ended_or_unreadable(&self) -> Read {
        let pos = self.cap.get(videoio::CAP_PROP_POS_FRAMES).unwrap_or(0.0);
        let count = self.cap.get(videoio::CAP_PROP_FRAME_COUNT).unwrap_or(0.0);
        if pos + 1.0 >= count {
            Read::End
        } else {
            Read::Unreadable
        }
    }
}

/// A read and how long it took to decode.
type Decoded = Result<(Read, Duration), opencv::Error>;

/// A video decoded ahead by a `decode` thread, at most `depth` frames ahead.
pub(super) struct Ahead {
    rx: Option<Receiver<Decoded>>,
    thread: Option<JoinHandle<()>>,
    count: Option<u64>,
}

impl Ahead {
    /// Start decoding `video` ahead.
    pub(super) fn start(mut video: Video, gray_only: bool, depth: usize) -> std::io::Result<Self> {
        let count = video.frame_count();
        let (tx, rx) = sync_channel::<Decoded>(depth.max(1));
        let thread = std::thread::Builder::new().name("decode".into()).spawn(move || loop {
            let t0 = Instant::now();
            let read = video.read(gray_only);
            let last = !matches!(read, Ok(Read::Frame { .. } | Read::Unreadable));
            // The reader hung up: stop.
            if tx.send(read.map(|r| (r, t0.elapsed()))).is_err() || last {
                return;
            }
        })?;
        Ok(Self {
            rx: Some(rx),
            thread: Some(thread),
            count,
        })
    }

    /// The next read, in the file's order; the end once the thread has stopped.
    pub(super) fn next(&mut self) -> Decoded {
        match self.rx.as_ref().map(|rx| rx.recv()) {
            Some(Ok(read)) => read,
            _ => Ok((Read::End, Duration::ZERO)),
        }
    }

    pub(super) fn frame_count(&self) -> Option<u64> {
        self.count
    }
}

impl Drop for Ahead {
    fn drop(&mut self) {
        // Hanging up ends the thread at its next frame.
        drop(self.rx.take());
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use std::path::PathBuf;

    use opencv::core::{Scalar, CV_8UC3};

    use super::super::FrameSource;
    use super::*;

    /// An MJPG video of `n` flat frames, frame k of value 20·k.
    fn video(n: u32) -> (tempfile::TempDir, PathBuf) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("v.avi");
        let mut w = super::super::avi::MjpgWriter::create(&path, (64, 48), 10.0, 95).unwrap();
        for k in 0..n {
            let img = Mat::new_rows_cols_with_default(48, 64, CV_8UC3, Scalar::all(f64::from(20 * k))).unwrap();
            w.write(&img).unwrap();
        }
        w.finish().unwrap();
        (dir, path)
    }

    /// (index, time, a gray pixel, whether the colour image is empty) of every frame.
    fn frames(path: &std::path::Path, gray_only: bool, ahead: bool) -> Vec<(u64, Duration, u8, bool)> {
        let mut s = FrameSource::open_video(path).unwrap();
        s.set_gray_only(gray_only);
        if ahead {
            s.decode_ahead(2).unwrap();
        }
        let mut out = Vec::new();
        while let Some(f) = s.next_frame().unwrap() {
            assert!(s.last_decode().is_some());
            out.push((f.index, f.t, *f.gray.at_2d::<u8>(5, 5).unwrap(), f.image.empty()));
        }
        out
    }

    /// A recorded source's clock starts when asked, not when it was opened:
    /// its frames keep their times, and fall due from the new start.
    #[test]
    fn a_recorded_source_starts_its_clock_when_asked() {
        let (_dir, path) = video(2);
        let mut s = FrameSource::open_video(&path).unwrap();
        let opened = s.epoch();
        std::thread::sleep(Duration::from_millis(20));
        s.start_clock();
        assert!(s.epoch() >= opened + Duration::from_millis(20));
        let f = s.next_frame().unwrap().unwrap();
        assert_eq!((f.index, f.t), (0, Duration::ZERO));
    }

    #[test]
    fn decoding_ahead_gives_the_frames_read_in_line() {
        let (_dir, path) = video(12);
        let inline = frames(&path, true, false);
        assert_eq!(inline.len(), 12);
        assert_eq!(frames(&path, true, true), inline);
        for (k, f) in inline.iter().enumerate() {
            assert_eq!(f.0, k as u64);
            assert_eq!(f.1, Duration::from_millis(100 * k as u64));
            assert!((i32::from(f.2) - 20 * k as i32).abs() <= 2, "frame {k}: {}", f.2);
            assert!(f.3, "gray only: no colour image");
        }
        // In colour, the same frames, the image decoded.
        let colour = frames(&path, false, true);
        assert!(colour.iter().all(|f| !f.3));
        let strip = |v: &[(u64, Duration, u8, bool)]| v.iter().map(|f| (f.0, f.2)).collect::<Vec<_>>();
        assert_eq!(strip(&colour), strip(&inline));
        // A source dropped mid-stream stops its decode thread (the drop joins it).
        let mut s = FrameSource::open_video(&path).unwrap();
        s.decode_ahead(1).unwrap();
        assert!(s.next_frame().unwrap().is_some());
        drop(s);
    }
}

#[cfg(test)]
mod variants {
    use opencv::core::{Scalar, Vector, CV_8UC3};
    use opencv::imgcodecs;

    use super::super::FrameSource;
    use super::*;

    /// `jpeg` without its Huffman tables (DHT segments), as many webcams'
    /// MJPG frames are (the decoder is to use the standard tables of
    /// ITU-T T.81 Annex K.3).
    fn without_dht(jpeg: &[u8]) -> Vec<u8> {
        let mut out = jpeg[..2].to_vec();
        let mut i = 2;
        while i + 4 <= jpeg.len() && jpeg[i] == 0xFF && jpeg[i + 1] != 0xDA {
            let len = usize::from(u16::from_be_bytes([jpeg[i + 2], jpeg[i + 3]]));
            if jpeg[i + 1] != 0xC4 {
                out.extend_from_slice(&jpeg[i..i + 2 + len]);
            }
            i += 2 + len;
        }
        out.extend_from_slice(&jpeg[i..]);
        out
    }

    /// Frames libjpeg may not read as they are still come out, all of them:
    /// by libjpeg or, failing the first frame, by OpenCV reading the file again.
    #[test]
    fn an_mjpg_video_without_huffman_tables_reads_every_frame() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("v.avi");
        let mut w = super::super::avi::MjpgWriter::create(&path, (64, 48), 10.0, 90).unwrap();
        let params = Vector::from_slice(&[imgcodecs::IMWRITE_JPEG_QUALITY, 90]);
        for k in 0..6 {
            let img = Mat::new_rows_cols_with_default(48, 64, CV_8UC3, Scalar::all(f64::from(40 * k))).unwrap();
            let mut jpeg = Vector::<u8>::new();
            imgcodecs::imencode(".jpg", &img, &mut jpeg, &params).unwrap();
            let stripped = without_dht(&jpeg.to_vec());
            assert!(stripped.len() < jpeg.len(), "DHT removed");
            w.write_jpeg(&stripped).unwrap();
        }
        w.finish().unwrap();
        let mut s = FrameSource::open_video(&path).unwrap();
        s.set_gray_only(true);
        let mut values = Vec::new();
        while let Some(f) = s.next_frame().unwrap() {
            values.push(i32::from(*f.gray.at_2d::<u8>(10, 10).unwrap()));
        }
        assert_eq!(s.skipped(), 0);
        assert_eq!(values.len(), 6);
        for (k, v) in values.iter().enumerate() {
            assert!((v - 40 * k as i32).abs() <= 3, "frame {k}: {v}");
        }
    }
}
