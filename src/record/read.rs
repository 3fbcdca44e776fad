//! Reading a recording back as a stream: the recorded config, every
//! frame's tracks and every tick's commands, from a finished file or from
//! one a killed session left (read up to its last complete record).

use std::path::{Path, PathBuf};
use std::time::Duration;

use serde::Deserialize;

use super::{ConfigMsg, RecordError, TrackMsg, TracksMsg};
use crate::geometry::{Pose2, Vec2};
use crate::vision::Track;

/// One recorded command.
#[derive(Debug, Clone, Deserialize)]
pub struct RecordedCommand {
    /// Robot name.
    pub robot: String,
    /// `drive` or `stop`.
    pub kind: String,
    /// Stop reason.
    pub reason: Option<String>,
}

#[derive(Deserialize)]
struct CommandsIn {
    t: f64,
    commands: Vec<RecordedCommand>,
}

/// What a recording holds.
#[derive(Debug, Clone, Default)]
pub struct Recorded {
    /// The lab file's path and text, as recorded.
    pub config: Option<(PathBuf, String)>,
    /// Every frame: capture time and tracks.
    pub frames: Vec<(Duration, Vec<TrackMsg>)>,
    /// Every tick's commands.
    pub commands: Vec<(Duration, Vec<RecordedCommand>)>,
    /// Whether the file read to its end (false: a session that was killed).
    pub complete: bool,
}

/// The longest record read, bytes: a camera frame is well below it, and a
/// corrupt length field cannot make the reader allocate gigabytes.
pub const MAX_RECORD: usize = 64 << 20;

/// The most read from the file at once, bytes.
const READ_STEP: usize = 64 * 1024;

/// The latest time a recording may hold, seconds (about 115 days).
pub const MAX_TIME_S: f64 = 1e7;

/// One thing a recording holds, in file order.
#[derive(Debug, Clone)]
pub enum Item {
    /// The lab file's path and text.
    Config(PathBuf, String),
    /// One frame: capture time (session time) and tracks.
    Tracks(Duration, Vec<TrackMsg>),
    /// One tick: time and commands.
    Commands(Duration, Vec<RecordedCommand>),
}

/// A recording read as a stream, one [`Item`] at a time: the file is never
/// held whole (a chunk at most, and camera frames pass unread). Times must
/// be finite, within [0, [`MAX_TIME_S`]] and never go backwards on a
/// channel; a file cut short (a killed session) reads up to its last
/// complete record, then [`Reader::complete`] says so.
pub struct Reader<R> {
    file: R,
    path: PathBuf,
    reader: mcap::sans_io::linear_reader::LinearReader,
    topics: std::collections::HashMap<u16, String>,
    messages: usize,
    clock: Clock,
    complete: bool,
    /// A data-end or footer record was read: the writer finished the file.
    ended: bool,
    done: bool,
    bytes: u64,
}

/// Open `path` to read as a stream.
pub fn open(path: &Path) -> Result<Reader<std::io::BufReader<std::fs::File>>, RecordError> {
    let file = std::fs::File::open(path).map_err(|source| RecordError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    Ok(Reader::new(std::io::BufReader::new(file), path))
}

/// Read a whole recording into memory (tests and small files; the
/// commands stream with [`open`]).
pub fn read(path: &Path) -> Result<Recorded, RecordError> {
    collect(open(path)?)
}

/// [`read`] from any reader; `path` names it in errors.
pub fn read_from(file: impl std::io::Read, path: &Path) -> Result<Recorded, RecordError> {
    collect(Reader::new(file, path))
}

fn collect<R: std::io::Read>(mut reader: Reader<R>) -> Result<Recorded, RecordError> {
    let mut out = Recorded::default();
    for item in reader.by_ref() {
        match item? {
            Item::Config(path, toml) => out.config = Some((path, toml)),
            Item::Tracks(t, tracks) => out.frames.push((t, tracks)),
            Item::Commands(t, commands) => out.commands.push((t, commands)),
        }
    }
    out.complete = reader.complete();
    Ok(out)
}

impl<R: std::io::Read> Reader<R> {
    /// Read `file`; `path` names it in errors.
    pub fn new(file: R, path: &Path) -> Self {
        use mcap::sans_io::linear_reader::{LinearReader, LinearReaderOptions};
        Self {
            file,
            path: path.to_path_buf(),
            reader: LinearReader::new_with_options(
                LinearReaderOptions::default()
                    .with_skip_end_magic(true)
                    .with_record_length_limit(MAX_RECORD),
            ),
            topics: Default::default(),
            messages: 0,
            clock: Clock::default(),
            complete: false,
            ended: false,
            done: false,
            bytes: 0,
        }
    }

    /// Whether the file read to its end (false: cut short, or not yet read).
    pub fn complete(&self) -> bool {
        self.complete
    }

    /// Bytes read from the file so far (for progress).
    pub fn bytes_read(&self) -> u64 {
        self.bytes
    }

    fn bad(&self, message: String) -> RecordError {
        RecordError::Mcap {
            path: self.path.clone(),
            message,
        }
    }

    /// The next item, `None` at the end (or where a cut-short file stops).
    fn next_item(&mut self) -> Result<Option<Item>, RecordError> {
        use mcap::sans_io::linear_reader::LinearReadEvent;
        loop {
            let event = match self.reader.next_event() {
                None => {
                    // The end of the bytes: of the file only if the writer
                    // finished it (a killed session's file can also end
                    // between two records).
                    self.complete = self.ended;
                    if !self.ended {
                        tracing::warn!(file = %self.path.display(), message = self.messages, "recording ends before its data end (the session was killed); read up to here");
                    }
                    return Ok(None);
                }
                Some(Err(e)) if self.messages == 0 && self.topics.is_empty() => {
                    return Err(self.bad(format!("not an MCAP file ({e})")));
                }
                Some(Err(e)) => {
                    // Cut in its summary, a file still holds all its data.
                    self.complete = self.ended;
                    tracing::warn!(file = %self.path.display(), message = self.messages, error = %e, "recording ends abruptly; read up to here");
                    return Ok(None);
                }
                Some(Ok(event)) => event,
            };
            let (opcode, data) = match event {
                LinearReadEvent::ReadRequest(need) => {
                    // The request is the reader's guess from a length field: a
                    // corrupt one asks for gigabytes (fuzz/fuzz_targets/mcap_read.rs).
                    // Read in bounded steps; it asks again while it needs more.
                    let buf = self.reader.insert(need.min(READ_STEP));
                    let n = self.file.read(buf).map_err(|source| RecordError::Read {
                        path: self.path.clone(),
                        source,
                    })?;
                    self.reader.notify_read(n);
                    self.bytes += n as u64;
                    continue;
                }
                LinearReadEvent::Record { opcode, data } => (opcode, data),
            };
            // Only channels and messages are read, by hand: the mcap crate's
            // record parser reserves whatever a string's length field says
            // before reading it (a 600 MB reservation from a 60-byte schema
            // record, found by fuzz/fuzz_targets/mcap_read.rs). Chunks are
            // opened by the linear reader, which yields the records inside.
            let (channel, body) = match parse(opcode, data) {
                Ok(Parsed::Channel { id, topic }) => {
                    self.topics.insert(id, topic);
                    continue;
                }
                Ok(Parsed::Message { channel, data }) => (channel, data),
                Ok(Parsed::End) => {
                    self.ended = true;
                    continue;
                }
                Ok(Parsed::Other) => continue,
                Err(e) => {
                    tracing::warn!(file = %self.path.display(), message = self.messages, opcode, error = %e, "corrupt record; read up to here");
                    return Ok(None);
                }
            };
            let n = self.messages;
            self.messages += 1;
            let Some(topic) = self.topics.get(&channel) else {
                return Err(self.bad(format!("message {n} is on channel {channel}, which was never declared")));
            };
            let at = |m: &dyn std::fmt::Display| RecordError::Mcap {
                path: self.path.clone(),
                message: format!("message {n} on {topic}: {m}"),
            };
            match topic.as_str() {
                "/config" => {
                    let c: ConfigMsg = serde_json::from_slice(body).map_err(|e| at(&e))?;
                    return Ok(Some(Item::Config(PathBuf::from(c.path), c.toml)));
                }
                "/tracks" => {
                    let f: TracksMsg = serde_json::from_slice(body).map_err(|e| at(&e))?;
                    let t = self.clock.tracks.advance(f.t).map_err(|m| at(&m))?;
                    return Ok(Some(Item::Tracks(t, f.tracks)));
                }
                "/commands" => {
                    let c: CommandsIn = serde_json::from_slice(body).map_err(|e| at(&e))?;
                    let t = self.clock.commands.advance(c.t).map_err(|m| at(&m))?;
                    return Ok(Some(Item::Commands(t, c.commands)));
                }
                _ => {}
            }
        }
    }
}

impl<R: std::io::Read> Iterator for Reader<R> {
    type Item = Result<Item, RecordError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        let item = self.next_item().transpose();
        self.done = !matches!(item, Some(Ok(_)));
        item
    }
}

/// The records a reading needs.
enum Parsed<'a> {
    Channel {
        id: u16,
        topic: String,
    },
    Message {
        channel: u16,
        data: &'a [u8],
    },
    /// Data end (0x0F) or footer (0x02): the writer finished the file.
    End,
    Other,
}

/// Parse a channel (opcode 0x04) or message (0x05) record as the MCAP
/// specification lays them out (little-endian; strings are a u32 length and
/// UTF-8 bytes); every length is checked against the record's own.
fn parse(opcode: u8, data: &[u8]) -> Result<Parsed<'_>, String> {
    let short = || format!("record 0x{opcode:02x} too short ({} bytes)", data.len());
    let bytes = |at: usize, n: usize| at.checked_add(n).and_then(|end| data.get(at..end)).ok_or_else(short);
    let u16_at = |at| bytes(at, 2).map(|b| u16::from_le_bytes([b[0], b[1]]));
    match opcode {
        0x04 => {
            // id (u16), schema id (u16), topic.
            let id = u16_at(0)?;
            let len = bytes(4, 4).map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))?;
            let topic = bytes(8, len as usize)?;
            let topic = std::str::from_utf8(topic).map_err(|e| format!("channel {id}: topic: {e}"))?;
            Ok(Parsed::Channel {
                id,
                topic: topic.to_string(),
            })
        }
        0x05 => {
            // channel id (u16), sequence (u32), log time and publish time (u64), data.
            let channel = u16_at(0)?;
            let data = data.get(22..).ok_or_else(short)?;
            Ok(Parsed::Message { channel, data })
        }
        0x0F | 0x02 => Ok(Parsed::End),
        _ => Ok(Parsed::Other),
    }
}

/// The last time seen on each channel whose times must not go back.
#[derive(Default)]
struct Clock {
    tracks: Monotonic,
    commands: Monotonic,
}

#[derive(Default)]
struct Monotonic(Option<f64>);

impl Monotonic {
    /// Accept `t` (seconds) if it is a sane time no earlier than the last.
    fn advance(&mut self, t: f64) -> Result<Duration, String> {
        if !(t.is_finite() && (0.0..=MAX_TIME_S).contains(&t)) {
            return Err(format!("time {t} s is not in [0, {MAX_TIME_S}] s"));
        }
        if let Some(prev) = self.0.filter(|&p| t < p) {
            return Err(format!(
                "time {t} s is before the previous message's {prev} s: a recording's times never go backwards"
            ));
        }
        self.0 = Some(t);
        Ok(Duration::from_secs_f64(t))
    }
}

/// Recorded tracks as the tracker's, in the order of `robots` (names); an
/// error names a configured robot the recording does not have.
pub fn tracks_for(recorded: &[TrackMsg], robots: &[String]) -> Result<Vec<Track>, String> {
    robots
        .iter()
        .enumerate()
        .map(|(i, name)| {
            let r = recorded
                .iter()
                .find(|r| &r.robot == name)
                .ok_or_else(|| format!("robot {name} is not in the recording"))?;
            // A pose that is not finite is no pose: the robot is lost.
            let pose = match (r.x, r.y, r.theta) {
                (Some(x), Some(y), Some(th)) if x.is_finite() && y.is_finite() && th.is_finite() => {
                    Some(Pose2::new(x, y, th))
                }
                _ => None,
            };
            Ok(Track {
                robot: i,
                pose,
                seen: r.seen && pose.is_some(),
                age: None,
                lost: r.lost || pose.is_none(),
                velocity: match (r.vx.is_finite(), r.vy.is_finite()) {
                    (true, true) => Vec2::new(r.vx, r.vy),
                    _ => Vec2::zeros(),
                },
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// A recording as the recorder writes it (unchunked): the config, then
    /// frames and commands at `times`.
    fn recording(times: &[f64]) -> Vec<u8> {
        recording_with(times, mcap::WriteOptions::new().use_chunks(false))
    }

    /// [`recording`] with the writer's `options` (chunks, compression).
    fn recording_with(times: &[f64], options: mcap::WriteOptions) -> Vec<u8> {
        let mut out = std::io::Cursor::new(Vec::new());
        {
            let mut w = options.create(&mut out).unwrap();
            let channel =
                |w: &mut mcap::Writer<_>, topic: &str| w.add_channel(0, topic, "json", &Default::default()).unwrap();
            let (config, tracks, commands) = (
                channel(&mut w, "/config"),
                channel(&mut w, "/tracks"),
                channel(&mut w, "/commands"),
            );
            let put = |w: &mut mcap::Writer<_>, ch: u16, seq: u32, body: String| {
                let header = mcap::records::MessageHeader {
                    channel_id: ch,
                    sequence: seq,
                    log_time: 0,
                    publish_time: 0,
                };
                w.write_to_known_channel(&header, body.as_bytes()).unwrap();
            };
            put(&mut w, config, 0, r#"{"path":"lab.toml","toml":"[lab]"}"#.into());
            for (i, t) in times.iter().enumerate() {
                let track = r#"{"robot":"a","x":0.5,"y":0.5,"theta":0.0,"seen":true,"lost":false,"vx":0.0,"vy":0.0}"#;
                put(&mut w, tracks, i as u32, format!(r#"{{"t":{t:e},"tracks":[{track}]}}"#));
                put(
                    &mut w,
                    commands,
                    i as u32,
                    format!(r#"{{"t":{t:e},"commands":[{{"robot":"a","kind":"stop","reason":"lost"}}]}}"#),
                );
            }
            w.finish().unwrap();
        }
        out.into_inner()
    }

    fn read_bytes(bytes: &[u8]) -> Result<Recorded, RecordError> {
        read_from(bytes, Path::new("test.mcap"))
    }

    #[test]
    fn a_recording_reads_back_and_times_must_not_go_backwards() {
        let r = read_bytes(&recording(&[0.0, 0.05, 0.1])).unwrap();
        assert!(r.complete);
        assert_eq!((r.frames.len(), r.commands.len()), (3, 3));
        let e = read_bytes(&recording(&[0.0, 0.1, 0.05])).unwrap_err().to_string();
        assert!(e.contains("before the previous") && e.contains("/tracks"), "{e}");
        let e = read_bytes(&recording(&[0.0, 1e300])).unwrap_err().to_string();
        assert!(e.contains("not in [0"), "{e}");
    }

    /// Chunked and zstd-compressed, as the recorder writes: read through the
    /// chunks; cut inside the last chunk, everything before it reads back.
    #[test]
    fn chunked_recordings_read_back_and_cut_ones_up_to_their_last_chunk() {
        let times: Vec<f64> = (0..200).map(|i| i as f64 * 0.05).collect();
        let options = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .chunk_size(Some(2_000));
        let bytes = recording_with(&times, options);
        let r = read_bytes(&bytes).unwrap();
        assert!(r.complete);
        assert_eq!((r.frames.len(), r.commands.len()), (200, 200));
        assert_eq!(r.frames[199].0, Duration::from_secs_f64(199.0 * 0.05));
        let cut = read_bytes(&bytes[..bytes.len() * 2 / 3]).unwrap();
        assert!(!cut.complete);
        assert!((50..200).contains(&cut.frames.len()), "{}", cut.frames.len());
        assert_eq!(cut.frames[..], r.frames[..cut.frames.len()]);
    }

    /// A killed session's file can end exactly between two chunks: it
    /// reads to there, and is not complete (no data end).
    #[test]
    fn a_file_cut_between_chunks_is_not_complete() {
        /// A file in memory that says how much of it has been written.
        struct Tracked(std::io::Cursor<Vec<u8>>, std::rc::Rc<std::cell::Cell<u64>>);
        impl std::io::Write for Tracked {
            fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
                let n = self.0.write(buf)?;
                self.1.set(self.1.get().max(self.0.position()));
                Ok(n)
            }
            fn flush(&mut self) -> std::io::Result<()> {
                Ok(())
            }
        }
        impl std::io::Seek for Tracked {
            fn seek(&mut self, pos: std::io::SeekFrom) -> std::io::Result<u64> {
                self.0.seek(pos)
            }
        }
        let written = std::rc::Rc::new(std::cell::Cell::new(0));
        let mut out = Tracked(std::io::Cursor::new(Vec::new()), written.clone());
        let boundary;
        {
            let mut w = mcap::WriteOptions::new()
                .compression(Some(mcap::Compression::Zstd))
                .create(&mut out)
                .unwrap();
            let tracks = w.add_channel(0, "/tracks", "json", &Default::default()).unwrap();
            let track = r#"{"robot":"a","x":0.5,"y":0.5,"theta":0.0,"seen":true,"lost":false,"vx":0.0,"vy":0.0}"#;
            let put = |w: &mut mcap::Writer<_>, i: u32| {
                let header = mcap::records::MessageHeader {
                    channel_id: tracks,
                    sequence: i,
                    log_time: 0,
                    publish_time: 0,
                };
                let body = format!(r#"{{"t":{},"tracks":[{track}]}}"#, f64::from(i) * 0.1);
                w.write_to_known_channel(&header, body.as_bytes()).unwrap();
            };
            for i in 0..5 {
                put(&mut w, i);
            }
            // Close the chunk (as the recorder does once a second): the cut goes here.
            w.flush().unwrap();
            boundary = written.get() as usize;
            for i in 5..10 {
                put(&mut w, i);
            }
            w.finish().unwrap();
        }
        let bytes = out.0.into_inner();
        let whole = read_bytes(&bytes).unwrap();
        assert!(whole.complete && whole.frames.len() == 10);
        let cut = read_bytes(&bytes[..boundary]).unwrap();
        assert_eq!(cut.frames.len(), 5);
        assert!(!cut.complete, "no data end: the session was killed");
    }

    /// An input the fuzzer found: a 60-byte schema record whose name claims
    /// 600 MB (the mcap crate's parser reserved it before reading).
    #[test]
    fn a_string_length_that_lies_is_no_huge_allocation() {
        let hex = "894d434150300d0a3e0100000000000000000308000000000000000000000000240000000000000000000000000000";
        let bytes: Vec<u8> = (0..hex.len())
            .step_by(2)
            .map(|i| u8::from_str_radix(&hex[i..i + 2], 16).unwrap())
            .collect();
        assert!(read_bytes(&bytes).map_or(true, |r| r.frames.is_empty()));
    }

    /// An input the fuzzer found (`fuzz/fuzz_targets/mcap_read.rs`): a record
    /// length of 2⁶⁴ − 1 made the reader ask for gigabytes at once.
    #[test]
    fn a_huge_length_field_is_no_huge_allocation() {
        let mut bytes = b"\x89MCAP0\r\n\x06\x89MC\x06\xa6\x06\x89M".to_vec();
        bytes.extend([0xff; 43]);
        bytes.extend(b"P\x06");
        assert!(read_bytes(&bytes).map_or(true, |r| !r.complete));
    }

    proptest! {
        /// A recording cut anywhere (a killed session) reads up to its last
        /// complete message; with any byte changed, it reads or is refused:
        /// never a panic.
        #[test]
        fn truncated_or_corrupt_recordings_never_panic(
            cut in 0usize..2000,
            flip in proptest::option::of((0usize..2000, any::<u8>())),
            times in proptest::collection::vec(-1.0..1e4f64, 0..6),
        ) {
            let mut bytes = recording(&times);
            if let Some((at, b)) = flip {
                let n = bytes.len();
                bytes[at % n] ^= b;
            }
            let cut = cut.min(bytes.len());
            if let Ok(r) = read_bytes(&bytes[..cut]) {
                prop_assert!(r.frames.windows(2).all(|w| w[0].0 <= w[1].0));
            }
        }

        /// Arbitrary bytes: never a panic.
        #[test]
        fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
            let _ = read_bytes(&bytes);
        }
    }
}
