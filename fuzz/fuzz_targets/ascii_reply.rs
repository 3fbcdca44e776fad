//! e-puck1 ASCII reply decoder: any bytes, any split, never a panic, bounded buffer.
#![no_main]
use libfuzzer_sys::fuzz_target;
use swarmrig::link::protocol::{AsciiCodec, Codec, LineEnding};

fuzz_target!(|data: &[u8]| {
    let mut c = AsciiCodec::new(LineEnding::Cr);
    let split = data.first().map_or(1, |b| usize::from(*b % 16) + 1);
    for chunk in data.chunks(split) {
        let _ = c.decode(chunk, &[]);
    }
});
