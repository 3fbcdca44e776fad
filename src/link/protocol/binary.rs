//! e-puck advanced sercom, binary (e-puck1, and e-puck2's v2 which keeps
//! the same commands): a negated command byte, int16 little-endian
//! arguments, chains ending with `0x00`. Set-speed (−'D') is not
//! acknowledged, so it is chained with read-speed (−'E'), whose 4-byte
//! answer acknowledges it.

use super::{Codec, Reply, Wire};

/// −'D': set motor speeds.
pub const SET_SPEED: u8 = (b'D' as i8).wrapping_neg() as u8;
/// −'E': read motor speeds.
pub const GET_SPEED: u8 = (b'E' as i8).wrapping_neg() as u8;

/// Binary commands out, 4-byte speed answers in.
#[derive(Debug, Clone, Default)]
pub struct BinaryCodec {
    pending: Vec<u8>,
}

impl BinaryCodec {
    /// A codec with an empty reply buffer.
    pub fn new() -> Self {
        Self::default()
    }
}

impl Codec for BinaryCodec {
    fn encode(&self, wire: &Wire) -> Vec<u8> {
        let (l, r) = match *wire {
            Wire::Speeds { left, right } => (left, right),
            Wire::Stop => (0, 0),
            // No battery command in the binary set: read the speeds instead
            // (a liveness probe).
            Wire::Battery => return vec![GET_SPEED, 0x00],
        };
        let mut out = Vec::with_capacity(7);
        out.push(SET_SPEED);
        out.extend_from_slice(&l.to_le_bytes());
        out.extend_from_slice(&r.to_le_bytes());
        out.push(GET_SPEED);
        out.push(0x00);
        out
    }

    fn expects_reply(&self, _wire: &Wire) -> bool {
        true
    }

    fn decode(&mut self, bytes: &[u8]) -> Vec<Reply> {
        self.pending.extend_from_slice(bytes);
        let mut out = Vec::new();
        let whole = self.pending.len() / 4 * 4;
        for c in self.pending[..whole].chunks_exact(4) {
            out.push(Reply::Speeds {
                left: i16::from_le_bytes([c[0], c[1]]),
                right: i16::from_le_bytes([c[2], c[3]]),
            });
        }
        self.pending.drain(..whole);
        out
    }
}

/// Firmware side (for simulated robots and tests): split a received byte
/// stream into commands. Returns the commands of complete chains and the
/// number of bytes consumed; an unknown command byte is reported as `Err`
/// with its offset, as the firmware would reject the chain.
pub fn parse_chain(bytes: &[u8]) -> (Vec<Result<Wire, usize>>, usize) {
    let mut out = Vec::new();
    let mut i = 0;
    let mut chain_start = 0;
    let mut chain = Vec::new();
    while i < bytes.len() {
        match bytes[i] {
            0x00 => {
                out.append(&mut chain);
                i += 1;
                chain_start = i;
            }
            SET_SPEED => {
                if i + 5 > bytes.len() {
                    break;
                }
                let l = i16::from_le_bytes([bytes[i + 1], bytes[i + 2]]);
                let r = i16::from_le_bytes([bytes[i + 3], bytes[i + 4]]);
                chain.push(Ok(Wire::Speeds { left: l, right: r }));
                i += 5;
            }
            GET_SPEED => {
                chain.push(Ok(Wire::Battery));
                i += 1;
            }
            _ => {
                chain.push(Err(i));
                i += 1;
            }
        }
    }
    (out, chain_start)
}

#[cfg(test)]
mod tests {
    use super::super::tests::chunked;
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn encodes_negated_command_bytes_little_endian() {
        let c = BinaryCodec::new();
        assert_eq!(SET_SPEED, 0xBC);
        assert_eq!(GET_SPEED, 0xBB);
        assert_eq!(
            c.encode(&Wire::Speeds { left: 465, right: -463 }),
            [0xBC, 0xD1, 0x01, 0x31, 0xFE, 0xBB, 0x00]
        );
        assert_eq!(c.encode(&Wire::Stop), [0xBC, 0, 0, 0, 0, 0xBB, 0x00]);
    }

    #[test]
    fn replies_split_anywhere_decode_whole() {
        let mut c = BinaryCodec::new();
        let mut bytes = Vec::new();
        for (l, r) in [(465i16, -463i16), (0, 0), (-1000, 1000)] {
            bytes.extend_from_slice(&l.to_le_bytes());
            bytes.extend_from_slice(&r.to_le_bytes());
        }
        let r = chunked(&mut c, &bytes, 3);
        assert_eq!(
            r,
            vec![
                Reply::Speeds { left: 465, right: -463 },
                Reply::Speeds { left: 0, right: 0 },
                Reply::Speeds {
                    left: -1000,
                    right: 1000
                },
            ]
        );
        assert!(c.pending.is_empty());
    }

    proptest! {
        #[test]
        fn commands_round_trip_through_the_firmware_parser(left in any::<i16>(), right in any::<i16>()) {
            let c = BinaryCodec::new();
            let bytes = c.encode(&Wire::Speeds { left, right });
            let (cmds, used) = parse_chain(&bytes);
            prop_assert_eq!(used, bytes.len());
            prop_assert_eq!(cmds, vec![Ok(Wire::Speeds { left, right }), Ok(Wire::Battery)]);
        }

        #[test]
        fn decoding_any_bytes_never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..512), chunk in 1usize..9) {
            let mut c = BinaryCodec::new();
            let n = chunked(&mut c, &bytes, chunk).len();
            prop_assert_eq!(n, bytes.len() / 4);
            prop_assert!(c.pending.len() < 4);
            let _ = parse_chain(&bytes);
        }
    }
}
