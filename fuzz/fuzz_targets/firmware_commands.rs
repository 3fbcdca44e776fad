//! The simulated firmware's command parsers (ASCII lines and binary chains).
#![no_main]
use libfuzzer_sys::fuzz_target;
use swarmrig::link::protocol::firmware::Firmware;
use swarmrig::link::Protocol;

fuzz_target!(|data: &[u8]| {
    for p in [Protocol::Epuck1Ascii, Protocol::Epuck1Binary, Protocol::Epuck2, Protocol::NusLine] {
        let mut fw = Firmware::new(p);
        let _ = fw.feed(data);
    }
});
