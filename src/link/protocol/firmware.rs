//! A simulated e-puck firmware: the robot's side of the protocols, for the
//! simulated rig and for link tests. It parses commands exactly as the
//! advanced sercom firmware does, applies them, and answers the same way.

use super::ascii::{parse_command, LineEnding};
use super::binary::parse_chain;
use super::Wire;
use crate::link::Protocol;

/// Longest command line the firmware buffers.
const MAX_COMMAND: usize = 64;

/// The robot side of one link.
#[derive(Debug, Clone)]
pub struct Firmware {
    protocol: Protocol,
    buf: Vec<u8>,
    /// Left wheel speed now, steps/s.
    pub left: i16,
    /// Right wheel speed now, steps/s.
    pub right: i16,
    /// Raw battery reading reported to `b`.
    pub battery_raw: u32,
    /// Every command applied, in order.
    pub applied: Vec<Wire>,
    /// Commands that could not be parsed.
    pub rejected: u64,
}

impl Firmware {
    /// A robot at rest speaking `protocol`.
    pub fn new(protocol: Protocol) -> Self {
        Self {
            protocol,
            buf: Vec::new(),
            left: 0,
            right: 0,
            battery_raw: 3812,
            applied: Vec::new(),
            rejected: 0,
        }
    }

    fn apply(&mut self, w: Wire) {
        match w {
            Wire::Speeds { left, right } => (self.left, self.right) = (left, right),
            Wire::Stop => (self.left, self.right) = (0, 0),
            Wire::Battery => {}
        }
        self.applied.push(w);
    }

    /// Receive bytes; returns the firmware's answer bytes.
    pub fn feed(&mut self, bytes: &[u8]) -> Vec<u8> {
        self.buf.extend_from_slice(bytes);
        match self.protocol {
            Protocol::Epuck1Ascii | Protocol::NusLine => self.feed_lines(),
            Protocol::Epuck1Binary | Protocol::Epuck2 => self.feed_binary(),
        }
    }

    fn feed_lines(&mut self) -> Vec<u8> {
        let end = if self.protocol == Protocol::NusLine {
            LineEnding::Lf
        } else {
            LineEnding::Cr
        };
        let mut out = Vec::new();
        while let Some(pos) = self.buf.iter().position(|&b| b == b'\r' || b == b'\n') {
            let line: Vec<u8> = self.buf.drain(..=pos).collect();
            let text = String::from_utf8_lossy(&line[..line.len() - 1]).into_owned();
            if text.is_empty() {
                continue;
            }
            match parse_command(&text) {
                Some(w) => {
                    self.apply(w);
                    if end == LineEnding::Cr {
                        out.extend_from_slice(match w {
                            Wire::Speeds { .. } => b"d\r\n".as_slice(),
                            Wire::Stop => b"s\r\n".as_slice(),
                            Wire::Battery => b"".as_slice(),
                        });
                        if w == Wire::Battery {
                            out.extend_from_slice(format!("b,{}\r\n", self.battery_raw).as_bytes());
                        }
                    }
                }
                None => {
                    self.rejected += 1;
                    if end == LineEnding::Cr {
                        out.extend_from_slice(b"z,Command not found\r\n");
                    }
                }
            }
        }
        if self.buf.len() > MAX_COMMAND {
            self.buf.clear();
            self.rejected += 1;
        }
        out
    }

    fn feed_binary(&mut self) -> Vec<u8> {
        let (cmds, used) = parse_chain(&self.buf);
        self.buf.drain(..used);
        let mut out = Vec::new();
        for c in cmds {
            match c {
                Ok(Wire::Battery) => {
                    // −'E' read speeds.
                    out.extend_from_slice(&self.left.to_le_bytes());
                    out.extend_from_slice(&self.right.to_le_bytes());
                }
                Ok(w) => self.apply(w),
                Err(_) => self.rejected += 1,
            }
        }
        if self.buf.len() > MAX_COMMAND {
            self.buf.clear();
            self.rejected += 1;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::super::{codec, Reply};
    use super::*;

    #[test]
    fn every_protocol_round_trips_through_the_firmware() {
        for p in [
            Protocol::Epuck1Ascii,
            Protocol::Epuck1Binary,
            Protocol::Epuck2,
            Protocol::NusLine,
        ] {
            let mut fw = Firmware::new(p);
            let mut c = codec(p);
            let w = Wire::Speeds { left: 465, right: -463 };
            let answer = fw.feed(&c.encode(&w));
            assert_eq!((fw.left, fw.right), (465, -463), "{p:?}");
            let replies = c.decode(&answer);
            if c.expects_reply(&w) {
                assert!(replies.iter().any(|r| r.acknowledges(&w)), "{p:?}: {replies:?}");
            }
            fw.feed(&c.encode(&Wire::Stop));
            assert_eq!((fw.left, fw.right), (0, 0));
        }
        let mut fw = Firmware::new(Protocol::Epuck1Ascii);
        let mut c = codec(Protocol::Epuck1Ascii);
        assert_eq!(c.decode(&fw.feed(b"b\r")), vec![Reply::Battery(3812)]);
        assert!(matches!(c.decode(&fw.feed(b"X,1\r"))[..], [Reply::Malformed(_)]));
        assert_eq!(fw.rejected, 1);
    }
}
