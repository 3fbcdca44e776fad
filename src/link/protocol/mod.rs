//! Wire protocols: what bytes a command becomes, and what the robot's
//! replies mean. Pure code, no I/O; decoders take whatever bytes arrived
//! (any split, any garbage) and never panic or grow without bound.
//!
//! | protocol | command | reply |
//! |---|---|---|
//! | `epuck1-ascii` | `D,<l>,<r>\r`, `S\r`, `b\r` | `d`, `s`, `b,<raw>` lines |
//! | `epuck1-binary` | `0xBC l:i16le r:i16le` (−'D'), then `0xBB` (−'E', read speeds), chain ends `0x00` | 4 bytes: the speeds now set |
//! | `epuck2` | advanced sercom v2: the same binary −'D' / −'E' chain, speeds up to ±1100 | 4 bytes: the speeds |
//! | `nus-line` | `D,<l>,<r>\n`, `S\n`, `B\n` over the Nordic UART RX characteristic | notifications `d`, `s`, `b,<mV>` (optional) |
//!
//! Set-commands of the binary protocol are not acknowledged by the
//! firmware, so each speed command is chained with a speed read, whose
//! answer is the acknowledgement (and proof that the robot applied it).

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
    /// Battery level as the firmware reports it (raw ADC for e-puck1, mV for NUS).
    Battery(u32),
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
    /// Feed received bytes; complete replies come out.
    fn decode(&mut self, bytes: &[u8]) -> Vec<Reply>;
}

/// The codec of a configured protocol.
pub fn codec(protocol: Protocol) -> Box<dyn Codec> {
    match protocol {
        Protocol::Epuck1Ascii => Box::new(AsciiCodec::new(LineEnding::Cr)),
        Protocol::NusLine => Box::new(AsciiCodec::new(LineEnding::Lf)),
        Protocol::Epuck1Binary | Protocol::Epuck2 => Box::new(BinaryCodec::new()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Round trip through a codec and a firmware-side parser: the robot
    /// receives exactly what was meant, at any chunking of the replies.
    pub(super) fn chunked(codec: &mut dyn Codec, bytes: &[u8], chunk: usize) -> Vec<Reply> {
        bytes.chunks(chunk.max(1)).flat_map(|c| codec.decode(c)).collect()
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
