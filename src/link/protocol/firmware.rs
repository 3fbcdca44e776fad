//! A simulated e-puck firmware: the robot's side of the protocols, for the
//! simulated rig, the link tests and `fuzz/`. It is modelled on the published
//! firmware sources, line by line where it matters, and each behaviour below
//! names the source it comes from:
//!
//! - **e-puck2** and the e-puck1 code it shares: GCtronic `e-puck2_main-processor`,
//!   `src/epuck1x/Asercom2.c` (advanced sercom v2), `src/motors.c`, `src/battery_level.c`;
//! - **e-puck1**: York Robotics Lab `e-puck_mplabx_master`,
//!   `program/YorkRoboticsLabEPUCK/Asercom.c`, `library/motor_led/advance_one_timer/e_motors.c`,
//!   `library/utility/utility.c`.
//!
//! ASCII (both firmwares): a line ends at `\r` or `\n`, leading CR/LF are skipped, the command
//! letter is upper-cased except `b` and `g`; `D,l,r` → `d\r\n` (a field that does not parse keeps
//! its old value: `sscanf`), `S` → `s\r\n` (the motors stop, the stored speeds stay), `E` →
//! `e,l,r\r\n` (the stored, unclamped speeds), `b` → `b,<raw> (<pct>%)\r\n` on e-puck2 and e-puck1
//! rev 1.3 (percentage unclamped) or `b,<flag>\r\n` on older e-puck1, `B,x` (body LED) → `b\r\n`,
//! anything else → `z,Command not found\r\n`.
//!
//! Binary (a first byte with the high bit set, until `0x00`): −'D' takes four bytes and answers
//! nothing, −'E' answers the stored speeds (4 bytes, little-endian), −'b' the raw battery
//! reading (2 bytes, LE; older e-puck1: the flag, then 0); unknown bytes are ignored; the
//! answers of a chain leave in one write after its `0x00`.
//!
//! Neither firmware has a command watchdog: the motors keep their speed until told otherwise.
//! The NUS line protocol is swarmrig's own (for BLE robots); its robots must apply the
//! command timeout announced with `W,<ms>` (docs/lab-guide.md), which this model does.

use std::time::Duration;

use super::binary::{parse_chain, BinaryCommand};
use super::Wire;
use crate::link::Protocol;

/// The e-puck2 main processor's line buffer (`memory.h`: 52·39·2 + 3 + 80 bytes). The
/// firmware does not check it (a longer line overruns it); the model drops such a line.
pub const MAX_LINE: usize = 4139;

/// Which board, for the replies that differ between them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Board {
    /// e-puck1 hardware revision 1.3 (detected at run time by its accelerometer).
    Epuck1Rev13,
    /// e-puck1 before revision 1.3: the battery is a low-battery flag.
    Epuck1Old,
    /// e-puck2.
    Epuck2,
}

impl Board {
    /// Wheel speed limit of the board's motor driver (steps/s).
    pub fn speed_limit(self) -> i32 {
        match self {
            Board::Epuck2 => 1100,
            _ => 1000,
        }
    }

    /// The battery percentage the firmware prints for `raw`, truncated and unclamped.
    pub fn battery_percent(self, raw: u16) -> i32 {
        match self {
            // battery_level.c: V = raw / 819.2; (V − 3.4)·100 / (4.2 − 3.4).
            Board::Epuck2 => ((f64::from(raw) / 819.2 - 3.4) * 100.0 / 0.8) as i32,
            // utility.c: 100·(raw − 2070) / 490 (2070 ≈ 3.4 V, 2560 ≈ 4.2 V).
            _ => (100.0 * (f64::from(raw) - 2070.0) / 490.0) as i32,
        }
    }
}

/// The robot side of one link.
#[derive(Debug, Clone)]
pub struct Firmware {
    protocol: Protocol,
    board: Board,
    buf: Vec<u8>,
    /// Inside a line too long for the buffer: dropping it up to its end.
    overlong: bool,
    /// The stored speeds (`speedl`, `speedr`): what −'E' and `E` report.
    pub stored: (i32, i32),
    /// Left wheel speed now, steps/s (clamped to the board's limit).
    pub left: i16,
    /// Right wheel speed now, steps/s.
    pub right: i16,
    /// Raw battery reading (ADC counts).
    pub battery_raw: u16,
    /// The low-battery flag of older e-puck1 boards (`true`: above 3.4 V).
    pub battery_ok: bool,
    /// Every command applied, in order.
    pub applied: Vec<Wire>,
    /// Command lines or bytes that were not understood.
    pub rejected: u64,
    /// NUS robots: the command timeout announced by the server.
    pub command_timeout: Option<Duration>,
    /// NUS robots: times the command timeout stopped the wheels.
    pub timeouts: u64,
    now: Duration,
    last_command: Duration,
}

impl Firmware {
    /// A robot at rest speaking `protocol`, on the board that speaks it by
    /// default (e-puck2 for `epuck2`, e-puck1 rev 1.3 otherwise).
    pub fn new(protocol: Protocol) -> Self {
        let board = match protocol {
            Protocol::Epuck2 => Board::Epuck2,
            _ => Board::Epuck1Rev13,
        };
        Self {
            protocol,
            board,
            buf: Vec::new(),
            overlong: false,
            stored: (0, 0),
            left: 0,
            right: 0,
            battery_raw: match board {
                Board::Epuck2 => 3130,
                _ => 2400,
            },
            battery_ok: true,
            applied: Vec::new(),
            rejected: 0,
            command_timeout: None,
            timeouts: 0,
            now: Duration::ZERO,
            last_command: Duration::ZERO,
        }
    }

    /// The same robot on another board.
    pub fn with_board(mut self, board: Board) -> Self {
        self.board = board;
        self
    }

    fn set_motors(&mut self, left: i32, right: i32) {
        let limit = self.board.speed_limit();
        self.left = left.clamp(-limit, limit) as i16;
        self.right = right.clamp(-limit, limit) as i16;
    }

    /// The time is now `now` (for the NUS command timeout).
    pub fn advance(&mut self, now: Duration) {
        self.now = self.now.max(now);
        if let Some(limit) = self.command_timeout {
            let moving = self.left != 0 || self.right != 0;
            if moving && self.now.saturating_sub(self.last_command) > limit {
                self.set_motors(0, 0);
                self.timeouts += 1;
            }
        }
    }

    /// Receive bytes at time `now`; returns the firmware's answer bytes.
    pub fn feed_at(&mut self, now: Duration, bytes: &[u8]) -> Vec<u8> {
        self.advance(now);
        self.feed(bytes)
    }

    /// Receive bytes; returns the firmware's answer bytes.
    pub fn feed(&mut self, bytes: &[u8]) -> Vec<u8> {
        match self.protocol {
            Protocol::Epuck1Ascii | Protocol::NusLine => self.feed_lines(bytes),
            Protocol::Epuck1Binary | Protocol::Epuck2 => {
                self.buf.extend_from_slice(bytes);
                self.feed_binary()
            }
        }
    }

    fn feed_lines(&mut self, bytes: &[u8]) -> Vec<u8> {
        let mut out = Vec::new();
        for &b in bytes {
            if b == b'\r' || b == b'\n' {
                if !self.overlong && !self.buf.is_empty() {
                    let line = std::mem::take(&mut self.buf);
                    out.extend(self.line(&line));
                }
                self.buf.clear();
                self.overlong = false;
            } else if self.buf.len() >= MAX_LINE {
                if !self.overlong {
                    self.rejected += 1;
                }
                self.overlong = true;
            } else if !self.overlong {
                self.buf.push(b);
            }
        }
        out
    }

    /// One command line (without its end); the answer bytes.
    fn line(&mut self, line: &[u8]) -> Vec<u8> {
        let text = String::from_utf8_lossy(line);
        let mut chars = text.chars();
        let Some(first) = chars.next() else { return Vec::new() };
        // Asercom2.c: upper-case the command letter unless it is `b` or `g`.
        let letter = if first == 'b' || first == 'g' {
            first
        } else {
            first.to_ascii_uppercase()
        };
        let rest = chars.as_str();
        if self.protocol == Protocol::NusLine {
            return self.nus_line(letter, rest);
        }
        match letter {
            'D' => {
                // sscanf("D,%d,%d"): fields that do not parse keep their value.
                let mut fields = rest.strip_prefix(',').unwrap_or("").splitn(2, ',');
                let l = fields.next().and_then(leading_int).unwrap_or(self.stored.0);
                let r = fields.next().and_then(leading_int).unwrap_or(self.stored.1);
                self.stored = (l, r);
                self.set_motors(l, r);
                self.applied.push(Wire::Speeds {
                    left: l as i16,
                    right: r as i16,
                });
                b"d\r\n".to_vec()
            }
            'S' => {
                // Stops the motors; the stored speeds stay.
                self.set_motors(0, 0);
                self.applied.push(Wire::Stop);
                b"s\r\n".to_vec()
            }
            'E' => format!("e,{},{}\r\n", self.stored.0, self.stored.1).into_bytes(),
            'b' => {
                self.applied.push(Wire::Battery);
                match self.board {
                    Board::Epuck1Old => format!("b,{}\r\n", u8::from(self.battery_ok)),
                    board => format!(
                        "b,{} ({}%)\r\n",
                        self.battery_raw,
                        board.battery_percent(self.battery_raw)
                    ),
                }
                .into_bytes()
            }
            'B' => b"b\r\n".to_vec(),
            _ => {
                self.rejected += 1;
                b"z,Command not found\r\n".to_vec()
            }
        }
    }

    /// The NUS line protocol: `W,<ms>`, `D,l,r`, `S`, `B`; nothing is answered
    /// (the server writes without response).
    fn nus_line(&mut self, letter: char, rest: &str) -> Vec<u8> {
        let number = |s: &str| s.trim().parse::<i32>().ok();
        match (letter, rest.strip_prefix(',')) {
            ('W', Some(ms)) if number(ms).is_some_and(|m| m > 0) => {
                self.command_timeout = number(ms).map(|m| Duration::from_millis(m as u64));
            }
            ('D', Some(args)) => match args.split_once(',').map(|(l, r)| (number(l), number(r))) {
                Some((Some(l), Some(r))) => {
                    self.last_command = self.now;
                    self.stored = (l, r);
                    self.set_motors(l, r);
                    self.applied.push(Wire::Speeds {
                        left: l as i16,
                        right: r as i16,
                    });
                }
                _ => self.rejected += 1,
            },
            ('S', None) => {
                self.last_command = self.now;
                self.set_motors(0, 0);
                self.applied.push(Wire::Stop);
            }
            ('B', None) => self.applied.push(Wire::Battery),
            _ => self.rejected += 1,
        }
        Vec::new()
    }

    fn feed_binary(&mut self) -> Vec<u8> {
        let (chains, used) = parse_chain(&self.buf);
        self.buf.drain(..used);
        let mut out = Vec::new();
        for c in chains {
            match c {
                Ok(BinaryCommand::SetSpeed { left, right }) => {
                    self.stored = (left.into(), right.into());
                    self.set_motors(left.into(), right.into());
                    self.applied.push(if (left, right) == (0, 0) {
                        Wire::Stop
                    } else {
                        Wire::Speeds { left, right }
                    });
                }
                Ok(BinaryCommand::GetSpeed) => {
                    out.extend_from_slice(&(self.stored.0 as i16).to_le_bytes());
                    out.extend_from_slice(&(self.stored.1 as i16).to_le_bytes());
                }
                Ok(BinaryCommand::GetBattery) => {
                    self.applied.push(Wire::Battery);
                    match self.board {
                        Board::Epuck1Old => out.extend_from_slice(&[u8::from(self.battery_ok), 0]),
                        _ => out.extend_from_slice(&self.battery_raw.to_le_bytes()),
                    }
                }
                // "silently ignored"
                Err(_) => self.rejected += 1,
            }
        }
        if self.buf.len() > MAX_LINE {
            self.buf.clear();
            self.rejected += 1;
        }
        out
    }
}

/// The leading integer of `s`, as `sscanf("%d")` reads it.
fn leading_int(s: &str) -> Option<i32> {
    let s = s.trim_start();
    let end = s
        .char_indices()
        .find(|&(i, c)| !(c.is_ascii_digit() || (i == 0 && (c == '-' || c == '+'))))
        .map_or(s.len(), |(i, _)| i);
    s[..end].parse().ok()
}

#[cfg(test)]
mod tests {
    use super::super::{codec, Battery, Reply};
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
            let replies = c.decode(&answer, &[w]);
            if c.expects_reply(&w) {
                assert!(replies.iter().any(|r| r.acknowledges(&w)), "{p:?}: {replies:?}");
            }
            let answer = fw.feed(&c.encode(&Wire::Stop));
            assert_eq!((fw.left, fw.right), (0, 0));
            if c.expects_reply(&Wire::Stop) {
                assert!(c.decode(&answer, &[Wire::Stop])[0].acknowledges(&Wire::Stop), "{p:?}");
            }
        }
    }

    /// Asercom2.c (e-puck2 and e-puck1 rev 1.3): `"b,%d (%d%%)\r\n"`, raw then
    /// the unclamped percentage; Asercom.c (older e-puck1): `"b,%d\r\n"` with
    /// the low-battery pin.
    #[test]
    fn ascii_battery_answers_as_each_board_does() {
        let mut fw = Firmware::new(Protocol::Epuck1Ascii);
        assert_eq!(fw.feed(b"b\r"), b"b,2400 (67%)\r\n");
        let mut fw = Firmware::new(Protocol::Epuck1Ascii).with_board(Board::Epuck2);
        fw.battery_raw = 3812;
        assert_eq!(fw.feed(b"b\r"), b"b,3812 (156%)\r\n", "unclamped");
        let mut fw = Firmware::new(Protocol::Epuck1Ascii).with_board(Board::Epuck1Old);
        assert_eq!(fw.feed(b"b\r"), b"b,1\r\n");
        fw.battery_ok = false;
        assert_eq!(fw.feed(b"b\n"), b"b,0\r\n");
        // The codec reads all three.
        let mut c = codec(Protocol::Epuck1Ascii);
        let r = c.decode(b"b,3812 (156%)\r\nb,1\r\nb,2000 (-14%)\r\n", &[]);
        assert_eq!(
            r,
            [
                Reply::Battery(Battery::Reading {
                    raw: 3812,
                    percent: Some(156)
                }),
                Reply::Battery(Battery::Flag { ok: true }),
                Reply::Battery(Battery::Reading {
                    raw: 2000,
                    percent: Some(-14)
                }),
            ]
        );
    }

    /// Asercom2.c: `d`, `s`, `e,%d,%d` (stored speeds, kept by `S`), `B` is the
    /// body LED (`b`), unknown letters `z,Command not found`; either `\r` or
    /// `\n` ends a line, leading CR/LF are skipped, the letter is upper-cased.
    #[test]
    fn ascii_lines_answer_as_the_firmware_does() {
        let mut fw = Firmware::new(Protocol::Epuck1Ascii);
        assert_eq!(fw.feed(b"D,2000,-300\r\n"), b"d\r\n");
        assert_eq!((fw.left, fw.right), (1000, -300), "clamped to the e-puck1 limit");
        assert_eq!(fw.feed(b"s\r"), b"s\r\n");
        assert_eq!((fw.left, fw.right), (0, 0));
        assert_eq!(fw.feed(b"E\r"), b"e,2000,-300\r\n", "S keeps the stored speeds");
        assert_eq!(fw.feed(b"D,5,x\n"), b"d\r\n");
        assert_eq!(fw.stored, (5, -300), "sscanf keeps a field it cannot read");
        assert_eq!(fw.feed(b"B,1\r"), b"b\r\n");
        assert_eq!(fw.feed(b"X,1\r"), b"z,Command not found\r\n");
        assert_eq!(fw.rejected, 1);
        // Split anywhere, any line end, blank lines skipped.
        let mut out = Vec::new();
        for b in b"\r\n\nD,1,2\rS\n" {
            out.extend(fw.feed(&[*b]));
        }
        assert_eq!(out, b"d\r\ns\r\n");
        // A line longer than the buffer is dropped, and the next one works.
        let mut long = vec![b'D'; MAX_LINE + 10];
        long.push(b'\r');
        assert!(fw.feed(&long).is_empty());
        assert_eq!(fw.feed(b"S\r"), b"s\r\n");
    }

    /// Asercom2.c binary mode: −'D' answers nothing, −'E' the stored speeds,
    /// −'b' the raw reading (older e-puck1: flag, 0), unknown bytes ignored,
    /// answers leave after the chain's 0x00.
    #[test]
    fn binary_chains_answer_as_the_firmware_does() {
        let mut fw = Firmware::new(Protocol::Epuck2);
        assert!(
            fw.feed(&[0xBC, 0xE8, 0x03, 0x18, 0xFC]).is_empty(),
            "no answer before 0x00"
        );
        assert_eq!(fw.feed(&[0x00]), b"", "−'D' answers nothing");
        assert_eq!((fw.left, fw.right), (1000, -1000));
        assert_eq!(fw.feed(&[0xBB, 0x42, 0x9E, 0x00]), [0xE8, 0x03, 0x18, 0xFC, 0x3A, 0x0C]);
        assert_eq!(fw.rejected, 1, "the stray 0x42 is ignored");
        let mut old = Firmware::new(Protocol::Epuck1Binary).with_board(Board::Epuck1Old);
        assert_eq!(old.feed(&[0x9E, 0x00]), [1, 0]);
        // e-puck2 runs up to 1100 steps/s, e-puck1 up to 1000.
        fw.feed(&[0xBC, 0xB0, 0x04, 0xB0, 0x04, 0x00]);
        assert_eq!((fw.left, fw.right), (1100, 1100));
    }

    #[test]
    fn a_nus_robot_applies_the_announced_command_timeout() {
        let mut fw = Firmware::new(Protocol::NusLine);
        let ms = Duration::from_millis;
        fw.feed_at(ms(0), b"W,300\nD,100,100\n");
        assert_eq!((fw.left, fw.right), (100, 100));
        fw.advance(ms(250));
        assert_eq!(fw.left, 100, "within the timeout");
        fw.feed_at(ms(280), b"D,120,120\n");
        fw.advance(ms(560));
        assert_eq!(fw.left, 120, "the command at 280 ms renewed it");
        fw.advance(ms(590));
        assert_eq!(
            (fw.left, fw.right, fw.timeouts),
            (0, 0, 1),
            "no command for 310 ms: stopped"
        );
        // Without an announced timeout the wheels keep turning (like the e-puck firmware).
        let mut stock = Firmware::new(Protocol::NusLine);
        stock.feed_at(ms(0), b"D,100,100\n");
        stock.advance(ms(60_000));
        assert_eq!(stock.left, 100);
    }
}
