//! The live view's control messages (a page's WebSocket text or a
//! `POST /api/control` body): parsed or refused, never a panic; a goal only
//! ever lands inside the arena.
#![no_main]
use libfuzzer_sys::fuzz_target;
use swarmrig::view::server::{apply, ControlMsg};

fuzz_target!(|data: &[u8]| {
    let text = "[arena]\nwidth = 2.0\nheight = 1.0\n[camera]\nsource = \"x.avi\"\n\
                [[teams]]\nname = \"A\"\ngoal = [1.0, 0.5]\n[[robots]]\nname = \"a\"\ntag = 0\nteam = \"A\"\n";
    let s = swarmrig::config::parse(text, std::path::Path::new("t.toml"), &Default::default()).unwrap();
    let controls = swarmrig::operator::Controls::new(&s);
    if let Ok(msg) = serde_json::from_slice::<ControlMsg>(data) {
        let _ = apply(&controls, msg, "fuzz");
    }
    for g in controls.inputs().goals.borrow().iter() {
        assert!((0.0..=2.0).contains(&g[0]) && (0.0..=1.0).contains(&g[1]));
    }
});
