//! Wire protocols: what bytes a command becomes, and what the robot's
//! replies mean. Pure code, no I/O; decoders take whatever bytes arrived
//! (any split, any garbage) and never panic or grow without bound.
//!
//! | protocol | command | reply (as the published firmware sends it) |
//! |---|---|---|
//! | `epuck1-ascii` | `D,<l>,<r>\r`, `S\r`, `b\r` | `d\r\n`, `s\r\n`, `b,<raw> (<pct>%)\r\n` (e-puck1 rev 1.3, e-puck2) or `b,<0\|1>\r\n` (older e-puck1) |
//! | `epuck1-binary` | `0xBC l:i16le r:i16le` (−'D'), then `0xBB` (−'E', read speeds), chain ends `0x00`; battery `0x9E 0x00` (−'b') | −'E': 4 bytes, the speeds now set; −'b': 2 bytes, the raw reading (LE), or the flag then 0 on older e-puck1 |
//! | `epuck2` | advanced sercom v2: the same binary chains, speeds up to ±1100 | the same |
//! | `nus-line` | `W,<ms>\n` (command timeout), `D,<l>,<r>\n`, `S\n`, `B\n` over the Nordic UART RX characteristic | notifications `d`, `s`, `b,<mV>` (optional) |
//!
//! Set-commands of the binary protocol are not acknowledged by the
//! firmware, so each speed command is chained with a speed read, whose
//! answer is the acknowledgement (and proof that the robot applied it).
//! The binary replies carry no framing: the decoder is told which replies
//! it is waiting for (their lengths and, for speeds, their content), and
//! after bytes that fit none it looks for the next reply that fits, so a
//! stray or missing byte costs at most the exchange it falls in.

pub mod ascii;
pub mod binary;
pub mod firmware;

pub use ascii::{AsciiCodec, LineEnding};
pub use binary::BinaryCodec;

use super::Protocol;

/// A command as the protocol sees it: wheel speeds in motor steps per second.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wire {
    /// Set both wheel speeds.
    Speeds {
        /// Left wheel, steps/s.
        left: i16,
        /// Right wheel, steps/s.
        right: i16,
    },
    /// Stop both wheels.
    Stop,
    /// Ask for the battery level (where the protocol has it).
    Battery,
}

/// A battery report, in the form the firmware gives it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Battery {
    /// A reading: the raw ADC value (e-puck1 rev 1.3, e-puck2) or millivolts
    /// (NUS robots), with the firmware's percentage when it gives one.
    Reading {
        /// Raw value.
        raw: u32,
        /// Charge, per cent, as the firmware computed it (unclamped: above 100
        /// while charging, negative when flat).
        percent: Option<i16>,
    },
    /// Older e-puck1 boards report only a flag: `true` is above 3.4 V.
    Flag {
        /// Not low.
        ok: bool,
    },
}

impl std::fmt::Display for Battery {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Battery::Reading { raw, percent: Some(p) } => write!(f, "{raw} ({p}%)"),
            Battery::Reading { raw, percent: None } => write!(f, "{raw}"),
            Battery::Flag { ok: true } => f.write_str("ok"),
            Battery::Flag { ok: false } => f.write_str("low"),
        }
    }
}

/// A decoded reply.
#[derive(Debug, Clone, PartialEq)]
pub enum Reply {
    /// A speed command was applied (ASCII `d`).
    SpeedsAck,
    /// A stop was applied (ASCII `s`).
    StopAck,
    /// The speeds the robot reports now (binary −'E').
    Speeds {
        /// Left, steps/s.
        left: i16,
        /// Right, steps/s.
        right: i16,
    },
    /// Battery level as the firmware reports it.
    Battery(Battery),
    /// Bytes that are not a valid reply; counted and logged by the link.
    Malformed(String),
}

impl Reply {
    /// Whether this reply acknowledges `wire`.
    pub fn acknowledges(&self, wire: &Wire) -> bool {
        match (self, wire) {
            (Reply::SpeedsAck, Wire::Speeds { .. }) | (Reply::StopAck, Wire::Stop) => true,
            (Reply::Speeds { left, right }, Wire::Speeds { left: l, right: r }) => left == l && right == r,
            (Reply::Speeds { left: 0, right: 0 }, Wire::Stop) => true,
            (Reply::Battery(_), Wire::Battery) => true,
            _ => false,
        }
    }
}

/// Encoder and decoder of one protocol.
pub trait Codec: Send {
    /// The bytes for one command.
    fn encode(&self, wire: &Wire) -> Vec<u8>;
    /// Whether the robot answers `wire` (so a missing answer is an error).
    fn expects_reply(&self, wire: &Wire) -> bool;
    /// Feed received bytes; complete replies come out. `expected` lists the
    /// commands still waiting for an answer, oldest first (a protocol without
    /// framing needs it to cut the bytes into replies; a line protocol does not).
    fn decode(&mut self, bytes: &[u8], expected: &[Wire]) -> Vec<Reply>;
    /// Forget partial input (a new connection, or the replies waited for were given up).
    fn resync(&mut self);
    /// Bytes to send once on every new connection (a command timeout the
    /// robot applies), if the protocol has any.
    fn greeting(&self) -> Option<Vec<u8>> {
        None
    }
}

/// The command timeout announced to NUS robots on every connection: a robot
/// that hears no command for this long stops its wheels (a requirement of the
/// NUS line protocol's robot firmware; docs/lab-guide.md). At the 20 Hz control
/// rate that is 10 commands missed in a row.
pub const NUS_COMMAND_TIMEOUT_MS: u32 = 500;

/// The codec of a configured protocol.
pub fn codec(protocol: Protocol) -> Box<dyn Codec> {
    match protocol {
        Protocol::Epuck1Ascii => Box::new(AsciiCodec::new(LineEnding::Cr)),
        Protocol::NusLine => Box::new(AsciiCodec::new(LineEnding::Lf).with_command_timeout(NUS_COMMAND_TIMEOUT_MS)),
        Protocol::Epuck1Binary | Protocol::Epuck2 => Box::new(BinaryCodec::new()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Decode `bytes` in chunks of `chunk`, waiting for `expected` (each
    /// reply decoded takes its command off the front).
    pub(super) fn chunked(codec: &mut dyn Codec, bytes: &[u8], chunk: usize, expected: &[Wire]) -> Vec<Reply> {
        let mut waiting = expected.to_vec();
        let mut out = Vec::new();
        for c in bytes.chunks(chunk.max(1)) {
            for r in codec.decode(c, &waiting) {
                if let Some(i) = waiting.iter().position(|w| r.acknowledges(w)) {
                    waiting.drain(..=i);
                }
                out.push(r);
            }
        }
        out
    }

    #[test]
    fn acknowledgement_matching() {
        let w = Wire::Speeds { left: 10, right: -5 };
        assert!(Reply::SpeedsAck.acknowledges(&w));
        assert!(Reply::Speeds { left: 10, right: -5 }.acknowledges(&w));
        assert!(!Reply::Speeds { left: 10, right: 5 }.acknowledges(&w));
        assert!(Reply::Speeds { left: 0, right: 0 }.acknowledges(&Wire::Stop));
        assert!(!Reply::StopAck.acknowledges(&w));
    }
}
