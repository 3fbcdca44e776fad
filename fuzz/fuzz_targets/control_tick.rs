//! The control tick on tracks with any values (NaN, infinities, huge):
//! never a panic, and every drive command is finite.
#![no_main]
use libfuzzer_sys::fuzz_target;
use std::time::Duration;
use swarmrig::geometry::{Pose2, Vec2};
use swarmrig::link::Command;
use swarmrig::runtime::control_loop::ControlLoop;
use swarmrig::vision::Track;

fuzz_target!(|data: &[u8]| {
    let text = include_str!("../../configs/demo.toml").replace("../", "");
    let s = swarmrig::config::parse(&text, std::path::Path::new("lab.toml"), &Default::default()).unwrap();
    let mut c = ControlLoop::new(&s);
    let f = |i: usize| {
        let b: [u8; 8] = data.get(i * 8..i * 8 + 8).and_then(|b| b.try_into().ok()).unwrap_or([0; 8]);
        f64::from_le_bytes(b)
    };
    for k in 0..3u64 {
        let tracks: Vec<Track> = (0..s.robots.len())
            .map(|r| {
                let o = (k as usize * s.robots.len() + r) * 5;
                Track {
                    robot: r,
                    pose: Some(Pose2::new(f(o), f(o + 1), f(o + 2))),
                    seen: true,
                    age: Some(Duration::ZERO),
                    lost: false,
                    velocity: Vec2::new(f(o + 3), f(o + 4)),
                }
            })
            .collect();
        let t = Duration::from_millis(50 * k);
        for cmd in c.tick(t, &tracks, Some(t)).commands {
            if let Command::Drive(d) = cmd {
                assert!(d.v.is_finite() && d.w.is_finite());
            }
        }
    }
});
