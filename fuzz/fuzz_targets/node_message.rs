//! A camera node's message through the server's intake and fusion: any key,
//! any bytes, any time of receipt; never a panic, and what is fused is finite.
#![no_main]
use libfuzzer_sys::fuzz_target;
use std::sync::OnceLock;
use std::time::Duration;
use swarmrig::nodes::feed::CameraHealth;
use swarmrig::nodes::intake::{Intake, Taken};
use swarmrig::vision::fuse::{Fusion, FusionSettings};

fn settings() -> &'static swarmrig::config::Settings {
    static S: OnceLock<swarmrig::config::Settings> = OnceLock::new();
    S.get_or_init(|| {
        let mut text = String::from(
            "[lab]\nname = \"lab\"\n[arena]\nwidth = 2.0\nheight = 1.0\n[camera]\nsource = \"x.avi\"\n\
             [[teams]]\nname = \"A\"\ngoal = [1.0, 0.5]\n",
        );
        for i in 0..4 {
            text.push_str(&format!("[[robots]]\nname = \"r{i}\"\ntag = {i}\nteam = \"A\"\n"));
        }
        for c in ["left", "right"] {
            text.push_str(&format!(
                "[[cameras]]\nname = \"{c}\"\nsource = \"/dev/video0\"\ncalibration = \"c.toml\"\nremote = true\n"
            ));
        }
        text.push_str("[network]\nendpoint = \"tls/127.0.0.1:7447\"\nkeys = \"keys\"\n");
        swarmrig::config::parse(&text, std::path::Path::new("lab.toml"), &Default::default()).unwrap()
    })
}

fuzz_target!(|data: &[u8]| {
    let s = settings();
    let t0 = 1_700_000_000_000_000_000u64;
    let mut intake = Intake::new(s, CameraHealth::of(s), t0, Default::default());
    let mut fusion = Fusion::new(2, FusionSettings::default());
    // Several messages: a key selector byte, an 8-byte receipt offset, a body.
    for chunk in data.split(|b| *b == 0xff) {
        let Some((&k, rest)) = chunk.split_first() else { continue };
        let key = ["swarmrig/lab/camera/left/poses", "swarmrig/lab/camera/right/health", "swarmrig/lab/camera/x/poses"]
            [usize::from(k) % 3];
        let (at, body) = rest.split_at(rest.len().min(8));
        let mut ns = [0u8; 8];
        ns[..at.len()].copy_from_slice(at);
        let received = t0.saturating_add(u64::from_le_bytes(ns) % 1_000_000_000_000);
        let now = Duration::from_nanos(received - t0);
        match intake.take(key, body, received) {
            Taken::Frame(f) => fusion.push(f, now),
            Taken::Heard(c) => fusion.heard(c, now),
            Taken::Nothing => {}
        }
        for m in fusion.step(now).markers {
            assert!(m.pose.x.is_finite() && m.pose.y.is_finite());
        }
    }
});
