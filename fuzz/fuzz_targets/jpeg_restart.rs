//! A JPEG's restart layout (`frames::restart`), as a colleague's footage
//! could carry any bytes: never a panic; every band inside the image, and
//! every run of bands written as a strip that parses again as its bands.
#![no_main]
use libfuzzer_sys::fuzz_target;
use swarmrig::frames::restart::{runs, Layout};

fuzz_target!(|data: &[u8]| {
    let Some(layout) = Layout::parse(data) else {
        return;
    };
    let all: Vec<usize> = (0..layout.bands()).collect();
    assert_eq!(layout.bands_for(&[0..layout.height]), all);
    let mut strip = Vec::new();
    for run in runs(&all) {
        layout.strip(data, run.clone(), &mut strip);
        let again = Layout::parse(&strip).expect("a strip parses");
        assert_eq!(again.bands(), run.len());
        assert_eq!(again.height, layout.rows_of(run.end - 1).end - layout.rows_of(run.start).start);
    }
});
