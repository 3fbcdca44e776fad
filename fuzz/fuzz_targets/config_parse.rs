//! `config::parse` on any text: settings or problems, never a panic.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        if let Ok(s) = swarmrig::config::parse(text, std::path::Path::new("lab.toml"), &Default::default()) {
            assert!(s.controller.rate_hz.is_finite() && s.controller.rate_hz >= 1.0);
        }
    }
});
