//! Line protocols: e-puck1 advanced sercom ASCII (`\r`-terminated
//! commands) and the NUS line protocol for BLE robots (`\n`).

use super::{Codec, Reply, Wire};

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
    line: Vec<u8>,
    /// Inside an over-long line: drop bytes until its end.
    skipping: bool,
}

impl AsciiCodec {
    /// A codec whose commands end with `ending`.
    pub fn new(ending: LineEnding) -> Self {
        Self {
            ending,
            line: Vec::with_capacity(MAX_LINE),
            skipping: false,
        }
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
                Some(("b" | "B", v)) => v
                    .trim()
                    .parse::<u32>()
                    .map(Reply::Battery)
                    .unwrap_or_else(|_| Reply::Malformed(format!("bad battery reply `{text}`"))),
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

    fn decode(&mut self, bytes: &[u8]) -> Vec<Reply> {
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
        let r = chunked(&mut c, b"d\r\ns\r\nb,3812\r\nxyz\r\n\xff\xfe\r\n", 3);
        assert_eq!(r[..3], [Reply::SpeedsAck, Reply::StopAck, Reply::Battery(3812)]);
        assert!(matches!(r[3], Reply::Malformed(_)) && matches!(r[4], Reply::Malformed(_)));
        // An endless line is reported once and does not grow the buffer.
        let long = vec![b'x'; 10_000];
        let r = c.decode(&long);
        assert_eq!(r.len(), 1);
        assert!(c.line.len() <= MAX_LINE);
        assert_eq!(c.decode(b"\r\nd\r"), vec![Reply::SpeedsAck]);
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
            let _ = chunked(&mut c, &bytes, chunk);
            prop_assert!(c.line.len() <= MAX_LINE);
        }
    }
}
