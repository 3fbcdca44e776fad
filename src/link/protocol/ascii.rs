//! Line protocols: e-puck1 advanced sercom ASCII (`\r`-terminated
//! commands) and the NUS line protocol for BLE robots (`\n`).
//!
//! Replies are lines; every form the published firmware sends is understood
//! (`d`, `s`, and the three battery forms: `b,3812 (75%)` from e-puck1 rev 1.3
//! and e-puck2, `b,1` / `b,0` from older e-puck1 boards, `b,<mV>` from NUS
//! robots). A line that is none of them is reported malformed, and the link
//! goes on.

use super::{Battery, Codec, Reply, Wire};

/// Longest reply line accepted; longer input is reported malformed and dropped.
pub const MAX_LINE: usize = 64;

/// How commands end.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LineEnding {
    /// `\r` (e-puck1 advanced sercom).
    Cr,
    /// `\n` (NUS line protocol).
    Lf,
}

/// ASCII command lines out, reply lines in.
#[derive(Debug, Clone)]
pub struct AsciiCodec {
    ending: LineEnding,
    /// NUS robots: the command timeout announced on connecting (`W,<ms>`).
    command_timeout_ms: Option<u32>,
    line: Vec<u8>,
    /// Inside an over-long line: drop bytes until its end.
    skipping: bool,
}

impl AsciiCodec {
    /// A codec whose commands end with `ending`.
    pub fn new(ending: LineEnding) -> Self {
        Self {
            ending,
            command_timeout_ms: None,
            line: Vec::with_capacity(MAX_LINE),
            skipping: false,
        }
    }

    /// Announce a command timeout of `ms` on every connection (`W,<ms>`, the
    /// NUS line protocol's; the robot stops when no command came for that long).
    pub fn with_command_timeout(mut self, ms: u32) -> Self {
        self.command_timeout_ms = Some(ms);
        self
    }

    fn parse(line: &[u8]) -> Reply {
        let Ok(text) = std::str::from_utf8(line) else {
            return Reply::Malformed(format!("not text: {line:02x?}"));
        };
        let text = text.trim();
        match text {
            "d" | "D" => Reply::SpeedsAck,
            "s" | "S" => Reply::StopAck,
            _ => match text.split_once(',') {
                Some(("b" | "B", v)) => parse_battery(v.trim())
                    .map(Reply::Battery)
                    .unwrap_or_else(|| Reply::Malformed(format!("bad battery reply `{}`", text.escape_debug()))),
                _ => Reply::Malformed(format!("unknown reply `{}`", text.escape_debug())),
            },
        }
    }
}

impl Codec for AsciiCodec {
    fn encode(&self, wire: &Wire) -> Vec<u8> {
        let end = match self.ending {
            LineEnding::Cr => '\r',
            LineEnding::Lf => '\n',
        };
        match (wire, self.ending) {
            (Wire::Speeds { left, right }, _) => format!("D,{left},{right}{end}"),
            (Wire::Stop, _) => format!("S{end}"),
            (Wire::Battery, LineEnding::Cr) => format!("b{end}"),
            (Wire::Battery, LineEnding::Lf) => format!("B{end}"),
        }
        .into_bytes()
    }

    fn expects_reply(&self, _wire: &Wire) -> bool {
        // The e-puck answers every line; a BLE robot written without
        // response need not.
        self.ending == LineEnding::Cr
    }

    fn resync(&mut self) {
        self.line.clear();
        self.skipping = false;
    }

    fn greeting(&self) -> Option<Vec<u8>> {
        let ms = self.command_timeout_ms?;
        (self.ending == LineEnding::Lf).then(|| format!("W,{ms}\n").into_bytes())
    }

    fn decode(&mut self, bytes: &[u8], _expected: &[Wire]) -> Vec<Reply> {
        let mut out = Vec::new();
        for &b in bytes {
            if b == b'\r' || b == b'\n' {
                if self.skipping {
                    self.skipping = false;
                } else if !self.line.is_empty() {
                    out.push(Self::parse(&self.line));
                }
                self.line.clear();
                continue;
            }
            if self.skipping {
                continue;
            }
            if self.line.len() == MAX_LINE {
                out.push(Reply::Malformed(format!("reply line longer than {MAX_LINE} bytes")));
                self.line.clear();
                self.skipping = true;
                continue;
            }
            self.line.push(b);
        }
        out
    }
}

/// The value of a battery line after `b,`: `3812 (75%)`, `3812`, `0` or `1`.
///
/// `0` and `1` are the older e-puck1 boards' low-battery flag; the readings
/// of boards that report one are hundreds or thousands (ADC counts, mV).
fn parse_battery(v: &str) -> Option<Battery> {
    let (raw, percent) = match v.split_once('(') {
        Some((raw, rest)) => {
            let pct = rest.trim().strip_suffix(')')?.trim().strip_suffix('%')?.trim();
            // The firmware does not clamp it: above 100 when charging, below 0 when flat.
            (raw.trim(), Some(pct.parse::<i16>().ok()?))
        }
        None => (v, None),
    };
    let raw: u32 = raw.parse().ok()?;
    Some(match (raw, percent) {
        (0 | 1, None) => Battery::Flag { ok: raw == 1 },
        _ => Battery::Reading { raw, percent },
    })
}

/// Firmware side (for simulated robots and tests): parse one command line.
pub fn parse_command(line: &str) -> Option<Wire> {
    let line = line.trim_end_matches(['\r', '\n']);
    match line {
        "S" | "s" => return Some(Wire::Stop),
        "b" | "B" => return Some(Wire::Battery),
        _ => {}
    }
    let rest = line.strip_prefix("D,")?;
    let (l, r) = rest.split_once(',')?;
    Some(Wire::Speeds {
        left: l.trim().parse().ok()?,
        right: r.trim().parse().ok()?,
    })
}

#[cfg(test)]
mod tests {
    use super::super::tests::chunked;
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn encodes_the_firmware_s_commands() {
        let c = AsciiCodec::new(LineEnding::Cr);
        assert_eq!(c.encode(&Wire::Speeds { left: 465, right: -463 }), b"D,465,-463\r");
        assert_eq!(c.encode(&Wire::Stop), b"S\r");
        assert_eq!(c.encode(&Wire::Battery), b"b\r");
        let n = AsciiCodec::new(LineEnding::Lf);
        assert_eq!(n.encode(&Wire::Speeds { left: 1, right: 2 }), b"D,1,2\n");
        assert!(!n.expects_reply(&Wire::Stop) && c.expects_reply(&Wire::Stop));
    }

    #[test]
    fn decodes_replies_across_chunks_and_reports_garbage() {
        let mut c = AsciiCodec::new(LineEnding::Cr);
        let r = chunked(&mut c, b"d\r\ns\r\nb,3812\r\nxyz\r\n\xff\xfe\r\n", 3, &[]);
        let reading = |raw, percent| Reply::Battery(Battery::Reading { raw, percent });
        assert_eq!(r[..3], [Reply::SpeedsAck, Reply::StopAck, reading(3812, None)]);
        assert!(matches!(r[3], Reply::Malformed(_)) && matches!(r[4], Reply::Malformed(_)));
        // An endless line is reported once and does not grow the buffer.
        let long = vec![b'x'; 10_000];
        let r = c.decode(&long, &[]);
        assert_eq!(r.len(), 1);
        assert!(c.line.len() <= MAX_LINE);
        assert_eq!(c.decode(b"\r\nd\r", &[]), vec![Reply::SpeedsAck]);
    }

    /// The three battery forms of the published firmware: GCtronic
    /// e-puck2_main-processor `src/epuck1x/Asercom2.c` (e-puck2, e-puck1 rev 1.3:
    /// `b,<raw> (<pct>%)`) and York Robotics Lab e-puck_mplabx_master
    /// `program/YorkRoboticsLabEPUCK/Asercom.c` (older e-puck1: the flag).
    #[test]
    fn every_battery_form_of_the_firmware_decodes() {
        let mut c = AsciiCodec::new(LineEnding::Cr);
        let got = c.decode(b"b,3812 (75%)\r\nb,1\r\nb,0\r\nb,4095 (100%)\r\n", &[]);
        assert_eq!(
            got,
            [
                Reply::Battery(Battery::Reading {
                    raw: 3812,
                    percent: Some(75)
                }),
                Reply::Battery(Battery::Flag { ok: true }),
                Reply::Battery(Battery::Flag { ok: false }),
                Reply::Battery(Battery::Reading {
                    raw: 4095,
                    percent: Some(100)
                }),
            ]
        );
        let r = c.decode(b"b,3812 (156%)\r\nb,2000 (-14%)\r\n", &[]);
        assert_eq!(
            r[0],
            Reply::Battery(Battery::Reading {
                raw: 3812,
                percent: Some(156)
            })
        );
        assert_eq!(
            r[1],
            Reply::Battery(Battery::Reading {
                raw: 2000,
                percent: Some(-14)
            })
        );
        for bad in ["b,3812 (75", "b,3812 (75)", "b,", "b,x (1%)", "b,-5"] {
            let r = c.decode(format!("{bad}\r\n").as_bytes(), &[]);
            assert!(matches!(r[..], [Reply::Malformed(_)]), "{bad}: {r:?}");
        }
    }

    proptest! {
        #[test]
        fn commands_round_trip_through_the_firmware_parser(left in any::<i16>(), right in any::<i16>()) {
            for ending in [LineEnding::Cr, LineEnding::Lf] {
                let c = AsciiCodec::new(ending);
                for w in [Wire::Speeds { left, right }, Wire::Stop, Wire::Battery] {
                    let bytes = c.encode(&w);
                    prop_assert_eq!(parse_command(std::str::from_utf8(&bytes).unwrap()), Some(w));
                }
            }
        }

        #[test]
        fn decoding_any_bytes_never_panics_and_stays_bounded(bytes in proptest::collection::vec(any::<u8>(), 0..512), chunk in 1usize..17) {
            let mut c = AsciiCodec::new(LineEnding::Cr);
            let _ = chunked(&mut c, &bytes, chunk, &[]);
            prop_assert!(c.line.len() <= MAX_LINE);
        }
    }
}
