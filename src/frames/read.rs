//! Reading frames: the next frame from whichever backend the source has
//! (a video read in line or decoded ahead, an image folder, a live
//! source's capture thread, a producer), decoded whole or, where a caller
//! asks and the source can, only in some rows.

use std::ops::Range;
use std::time::{Duration, Instant};

use opencv::core::Mat;
use opencv::imgcodecs;
use opencv::prelude::*;

use super::{latest, to_gray, video, Backend, Frame, FrameError, FrameSource, Polled, MAX_CONSECUTIVE_FAILURES};

impl FrameSource {
    fn time_of(&self, index: u64) -> Duration {
        if self.is_live() {
            self.started.elapsed()
        } else {
            Duration::from_secs_f64(index as f64 / self.fps)
        }
    }

    fn skip(&mut self, index: u64) {
        self.skipped += 1;
        self.skipped_indices.push(index);
        tracing::warn!(source = %self.desc, frame = index, "frame could not be decoded; skipped");
    }

    /// The next frame as [`FrameSource::next_frame`] gives it, but waiting
    /// for a live source at most `wait`: [`Polled::Waiting`] when none came
    /// (a stalled camera), so that the caller can look up.
    pub fn poll_frame(&mut self, wait: Duration) -> Result<Polled, FrameError> {
        let Backend::Latest(latest) = &self.backend else {
            return Ok(match self.next_frame()? {
                Some(f) => Polled::Frame(f),
                None => Polled::Ended,
            });
        };
        let taken = latest.take(Some(wait));
        for i in latest.unreadable() {
            self.skip(i);
        }
        Ok(match taken? {
            Some(kept) => Polled::Frame(self.live_frame(kept)?),
            None => Polled::Waiting,
        })
    }

    /// A frame the capture thread kept, numbered and timed on this source.
    fn live_frame(&mut self, kept: latest::Kept) -> Result<Frame, FrameError> {
        self.index = kept.index + 1;
        if self.size.is_none() {
            let s = kept.gray.size()?;
            self.size = Some((s.width as u32, s.height as u32));
        }
        Ok(Frame {
            index: kept.index,
            t: kept.at.saturating_duration_since(self.started),
            image: kept.image,
            gray: kept.gray,
            jpeg: None,
        })
    }

    /// The next frame, `Ok(None)` at the end of recorded input.
    pub fn next_frame(&mut self) -> Result<Option<Frame>, FrameError> {
        self.read_next(None)
    }

    /// Whether [`FrameSource::next_frame_rows`] decodes only the rows asked
    /// (an MJPG video read in line, gray only): for a caller that would
    /// otherwise not plan before reading.
    pub fn decodes_rows(&self) -> bool {
        matches!(&self.backend, Backend::Capture(video) if video.reads_packets()) && self.gray_only
    }

    /// The next frame as [`FrameSource::next_frame`] gives it, but where it
    /// saves work only its rows in `spans` (ascending, disjoint, half-open)
    /// are decoded: an MJPG video read in line with gray only (see
    /// [`FrameSource::set_gray_only`]). Its other rows are then flat
    /// mid-gray, its colour image empty, and [`Frame::jpeg`] holds the
    /// image for whatever needs it whole. Other sources decode the whole
    /// frame. For a stage that reads only parts of the frame, such as
    /// detection in windows.
    pub fn next_frame_rows(&mut self, spans: &[Range<i32>]) -> Result<Option<Frame>, FrameError> {
        self.read_next(Some(spans))
    }

    fn read_next(&mut self, spans: Option<&[Range<i32>]>) -> Result<Option<Frame>, FrameError> {
        let mut failures = 0;
        loop {
            let index = self.index;
            let reading = Instant::now();
            let read = match &mut self.backend {
                Backend::Latest(latest) => {
                    let taken = latest.take(None);
                    for i in latest.unreadable() {
                        self.skip(i);
                    }
                    let Some(kept) = taken? else { continue };
                    return self.live_frame(kept).map(Some);
                }
                Backend::Producer(p) => {
                    let Some((index, t, image)) = p.next()? else {
                        return Ok(None);
                    };
                    self.index = index + 1;
                    let gray = to_gray(&image)?;
                    return Ok(Some(Frame {
                        index,
                        t,
                        image,
                        gray,
                        jpeg: None,
                    }));
                }
                Backend::Images { files, next } => {
                    let Some(path) = files.get(*next).cloned() else {
                        return Ok(None);
                    };
                    *next += 1;
                    if !path.exists() {
                        return Err(FrameError::Vanished {
                            source_desc: self.desc.clone(),
                            path,
                        });
                    }
                    let image = imgcodecs::imread(path.as_os_str(), imgcodecs::IMREAD_COLOR)?;
                    if image.empty() {
                        video::Read::Unreadable
                    } else {
                        let gray = to_gray(&image)?;
                        video::Read::Frame { image, gray }
                    }
                }
                Backend::Capture(video) => match spans {
                    Some(spans) if self.gray_only => video.read_rows(spans)?,
                    _ => video.read(self.gray_only)?,
                },
                Backend::Ahead(ahead) => {
                    let (read, took) = ahead.next()?;
                    self.last_decode = Some(took);
                    read
                }
            };
            if !matches!(self.backend, Backend::Ahead(_)) {
                self.last_decode = Some(reading.elapsed());
            }
            let (image, gray, jpeg) = match read {
                video::Read::End => return Ok(None),
                video::Read::Frame { image, gray } => (image, gray, None),
                video::Read::Rows { gray, jpeg } => (Mat::default(), gray, Some(jpeg)),
                video::Read::Unreadable => (Mat::default(), Mat::default(), None),
            };
            self.index += 1;
            if !gray.empty() {
                // Decoded (a decoded frame is never empty).
                if self.size.is_none() {
                    let s = gray.size()?;
                    self.size = Some((s.width as u32, s.height as u32));
                }
                return Ok(Some(Frame {
                    index,
                    t: self.time_of(index),
                    image,
                    gray,
                    jpeg,
                }));
            }
            self.skip(index);
            failures += 1;
            if failures >= MAX_CONSECUTIVE_FAILURES {
                return Err(FrameError::Lost {
                    source_desc: self.desc.clone(),
                    count: failures,
                });
            }
        }
    }
}
