//! e-puck binary (advanced sercom v1 / v2) reply decoder, waiting for a
//! speed answer, a battery answer and a stop (the resynchronisation path).
#![no_main]
use libfuzzer_sys::fuzz_target;
use swarmrig::link::protocol::{BinaryCodec, Codec, Wire};

fuzz_target!(|data: &[u8]| {
    let mut c = BinaryCodec::new();
    let split = data.first().map_or(1, |b| usize::from(*b % 8) + 1);
    for chunk in data.chunks(split) {
        let _ = c.decode(chunk, &[Wire::Speeds { left: 1, right: -1 }, Wire::Battery, Wire::Stop]);
    }
});
