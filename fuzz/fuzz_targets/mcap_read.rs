//! Reading a recording (`replay --log`, `report`): any bytes read up to
//! their last good message or refused; never a panic; times never go back.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(r) = swarmrig::record::read::read_from(data, std::path::Path::new("fuzz.mcap")) {
        assert!(r.frames.windows(2).all(|w| w[0].0 <= w[1].0));
    }
});
