//! e-puck advanced sercom, binary (e-puck1, and e-puck2's v2 which keeps
//! the same commands): a negated command byte, int16 little-endian
//! arguments, chains ending with `0x00`. Set-speed (−'D') is not
//! acknowledged, so it is chained with read-speed (−'E'), whose 4-byte
//! answer acknowledges it; battery (−'b') answers 2 bytes.
//!
//! The replies have no framing. The decoder cuts them by the commands still
//! waiting for an answer (4 bytes for speeds, 2 for the battery) and checks a
//! speed answer against the speeds it answers; bytes that fit no waiting
//! answer are skipped one at a time until one fits again (resynchronisation),
//! so a stray or lost byte costs at most the exchange it falls in.

use super::{Battery, Codec, Reply, Wire};

/// −'D': set motor speeds.
pub const SET_SPEED: u8 = (b'D' as i8).wrapping_neg() as u8;
/// −'E': read motor speeds.
pub const GET_SPEED: u8 = (b'E' as i8).wrapping_neg() as u8;
/// −'b': read the battery.
pub const GET_BATTERY: u8 = (b'b' as i8).wrapping_neg() as u8;

/// Most reply bytes kept while waiting for them to fit; beyond, the oldest are dropped.
const MAX_PENDING_BYTES: usize = 64;

/// Binary commands out, speed and battery answers in.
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

/// The speeds a command's −'E' answer reports.
fn speeds_of(wire: &Wire) -> Option<(i16, i16)> {
    match *wire {
        Wire::Speeds { left, right } => Some((left, right)),
        Wire::Stop => Some((0, 0)),
        Wire::Battery => None,
    }
}

fn speed_bytes((l, r): (i16, i16)) -> [u8; 4] {
    let (l, r) = (l.to_le_bytes(), r.to_le_bytes());
    [l[0], l[1], r[0], r[1]]
}

/// The 2-byte −'b' answer: the raw reading (LE), or on older e-puck1 boards
/// the low-battery flag followed by 0.
fn battery_of(b: [u8; 2]) -> Battery {
    match b {
        [flag @ (0 | 1), 0] => Battery::Flag { ok: flag == 1 },
        _ => Battery::Reading {
            raw: u16::from_le_bytes(b) as u32,
            percent: None,
        },
    }
}

impl Codec for BinaryCodec {
    fn encode(&self, wire: &Wire) -> Vec<u8> {
        let (l, r) = match *wire {
            Wire::Speeds { left, right } => (left, right),
            Wire::Stop => (0, 0),
            Wire::Battery => return vec![GET_BATTERY, 0x00],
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

    fn resync(&mut self) {
        self.pending.clear();
    }

    fn decode(&mut self, bytes: &[u8], expected: &[Wire]) -> Vec<Reply> {
        self.pending.extend_from_slice(bytes);
        let mut out = Vec::new();
        let mut next = 0;
        let mut skipped = 0usize;
        while let Some(wire) = expected.get(next) {
            let Some(want) = speeds_of(wire) else {
                // A battery answer: two bytes, nothing to check them against.
                if self.pending.len() < 2 {
                    break;
                }
                let b = [self.pending[0], self.pending[1]];
                self.pending.drain(..2);
                out.push(Reply::Battery(battery_of(b)));
                next += 1;
                continue;
            };
            if self.pending.len() < 4 {
                break;
            }
            if self.pending[..4] == speed_bytes(want) {
                self.pending.drain(..4);
                out.push(Reply::Speeds {
                    left: want.0,
                    right: want.1,
                });
                next += 1;
                continue;
            }
            // Not this command's answer here: a later command's answer (the
            // robot never answered this one), or stray bytes before it.
            let later = expected[next + 1..]
                .iter()
                .position(|w| speeds_of(w).is_some_and(|s| self.pending[..4] == speed_bytes(s)));
            if let Some(k) = later {
                next += 1 + k;
                continue;
            }
            self.pending.remove(0);
            skipped += 1;
        }
        if expected.len() <= next && !self.pending.is_empty() {
            // Nothing waits for these bytes.
            skipped += self.pending.len();
            self.pending.clear();
        }
        if self.pending.len() > MAX_PENDING_BYTES {
            // Bytes that still wait for a command to fit: keep the newest.
            let extra = self.pending.len() - MAX_PENDING_BYTES;
            self.pending.drain(..extra);
            skipped += extra;
        }
        if skipped > 0 {
            out.push(Reply::Malformed(format!(
                "{skipped} reply bytes fit no command; skipped"
            )));
        }
        out
    }
}

/// A binary command as the firmware sees it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BinaryCommand {
    /// −'D': set the wheel speeds (no answer).
    SetSpeed {
        /// Left, steps/s.
        left: i16,
        /// Right, steps/s.
        right: i16,
    },
    /// −'E': answer the speeds now set (4 bytes).
    GetSpeed,
    /// −'b': answer the battery (2 bytes).
    GetBattery,
}

/// Firmware side (for simulated robots and tests): split a received byte
/// stream into commands. Returns the commands of complete chains and the
/// number of bytes consumed; an unknown command byte is reported as `Err`
/// with its offset.
pub fn parse_chain(bytes: &[u8]) -> (Vec<Result<BinaryCommand, usize>>, usize) {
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
                let left = i16::from_le_bytes([bytes[i + 1], bytes[i + 2]]);
                let right = i16::from_le_bytes([bytes[i + 3], bytes[i + 4]]);
                chain.push(Ok(BinaryCommand::SetSpeed { left, right }));
                i += 5;
            }
            GET_SPEED => {
                chain.push(Ok(BinaryCommand::GetSpeed));
                i += 1;
            }
            GET_BATTERY => {
                chain.push(Ok(BinaryCommand::GetBattery));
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
        assert_eq!(GET_BATTERY, 0x9E);
        assert_eq!(c.encode(&Wire::Battery), [0x9E, 0x00]);
    }

    fn answer(l: i16, r: i16) -> Vec<u8> {
        speed_bytes((l, r)).to_vec()
    }

    #[test]
    fn replies_split_anywhere_decode_whole() {
        let mut c = BinaryCodec::new();
        let waiting = [
            Wire::Speeds { left: 465, right: -463 },
            Wire::Stop,
            Wire::Battery,
            Wire::Speeds {
                left: -1000,
                right: 1000,
            },
        ];
        let mut bytes = answer(465, -463);
        bytes.extend(answer(0, 0));
        bytes.extend(3812u16.to_le_bytes());
        bytes.extend(answer(-1000, 1000));
        for chunk in 1..8 {
            let r = chunked(&mut c, &bytes, chunk, &waiting);
            assert_eq!(
                r,
                vec![
                    Reply::Speeds { left: 465, right: -463 },
                    Reply::Speeds { left: 0, right: 0 },
                    Reply::Battery(Battery::Reading {
                        raw: 3812,
                        percent: None
                    }),
                    Reply::Speeds {
                        left: -1000,
                        right: 1000
                    },
                ],
                "chunks of {chunk}"
            );
            assert!(c.pending.is_empty());
        }
        // Older e-puck1 boards answer −'b' with the flag, then 0.
        assert_eq!(
            c.decode(&[1, 0], &[Wire::Battery]),
            [Reply::Battery(Battery::Flag { ok: true })]
        );
    }

    #[test]
    fn a_stray_byte_costs_at_most_its_exchange() {
        let mut c = BinaryCodec::new();
        let first = Wire::Speeds { left: 10, right: 20 };
        let second = Wire::Speeds { left: 30, right: 40 };
        // A stray byte before the answer: skipped, the answer still decodes.
        let mut bytes = vec![0x55];
        bytes.extend(answer(10, 20));
        let r = c.decode(&bytes, &[first]);
        assert_eq!(r[0], Reply::Speeds { left: 10, right: 20 });
        assert!(matches!(r[1], Reply::Malformed(_)));
        // An answer cut short (3 of 4 bytes), then the next exchange's answer:
        // the cut one is lost, the next one decodes.
        let r = c.decode(&answer(10, 20)[..3], &[first]);
        assert!(r.is_empty());
        let r = c.decode(&answer(30, 40), &[first, second]);
        assert_eq!(r[0], Reply::Speeds { left: 30, right: 40 }, "{r:?}");
        assert!(c.pending.is_empty());
        // The answer to the newer command is never taken for the older one's.
        let r = c.decode(&answer(30, 40), &[first, second]);
        assert_eq!(r, [Reply::Speeds { left: 30, right: 40 }]);
        assert!(!r[0].acknowledges(&first));
    }

    proptest! {
        #[test]
        fn commands_round_trip_through_the_firmware_parser(left in any::<i16>(), right in any::<i16>()) {
            let c = BinaryCodec::new();
            let bytes = c.encode(&Wire::Speeds { left, right });
            let (cmds, used) = parse_chain(&bytes);
            prop_assert_eq!(used, bytes.len());
            prop_assert_eq!(cmds, vec![Ok(BinaryCommand::SetSpeed { left, right }), Ok(BinaryCommand::GetSpeed)]);
        }

        #[test]
        fn decoding_any_bytes_never_panics_and_stays_bounded(
            bytes in proptest::collection::vec(any::<u8>(), 0..512),
            chunk in 1usize..9,
            l in any::<i16>(),
        ) {
            let mut c = BinaryCodec::new();
            let waiting = [Wire::Speeds { left: l, right: 1 }, Wire::Battery, Wire::Stop];
            let _ = chunked(&mut c, &bytes, chunk, &waiting);
            prop_assert!(c.pending.len() <= MAX_PENDING_BYTES);
            let _ = parse_chain(&bytes);
        }
    }
}
