//! NUS line decoder (notifications from BLE robots).
#![no_main]
use libfuzzer_sys::fuzz_target;
use swarmrig::link::protocol::{AsciiCodec, Codec, LineEnding};

fuzz_target!(|data: &[u8]| {
    let mut c = AsciiCodec::new(LineEnding::Lf);
    let _ = c.decode(data, &[]);
});
