//! Property tests of `config::parse`: the lab files a colleague might send.
//! Whatever the text, parsing returns settings or problems, never panics;
//! and settings that pass hold finite, bounded rates and durations.

use super::*;
use proptest::prelude::*;

/// The demo lab, as shipped.
const DEMO: &str = include_str!("../../configs/demo.toml");

/// Values a field might be set to: extreme, non-finite, of another type.
fn value() -> impl Strategy<Value = String> {
    prop_oneof![
        Just("nan".to_string()),
        Just("inf".to_string()),
        Just("-inf".to_string()),
        Just("1e308".to_string()),
        Just("-1e308".to_string()),
        Just("1e-300".to_string()),
        Just("0".to_string()),
        Just("-1".to_string()),
        Just("18446744073709551615".to_string()),
        Just("\"\"".to_string()),
        Just("\"<img src=x onerror=alert(1)>\"".to_string()),
        Just("[]".to_string()),
        Just("{}".to_string()),
        any::<i64>().prop_map(|v| v.to_string()),
        any::<f64>()
            .prop_filter("TOML has its own words for these", |v| v.is_finite())
            .prop_map(|v| format!("{v:e}")),
    ]
}

fn parse_text(text: &str) -> Result<Settings, ConfigError> {
    parse(text, Path::new("configs/lab.toml"), &Overrides::default())
}

proptest! {
    /// One `key = value` line of the demo replaced by another value.
    #[test]
    fn any_value_in_any_field_is_settings_or_problems(line in 0usize..200, v in value()) {
        let lines: Vec<&str> = DEMO.lines().collect();
        let i = line % lines.len();
        let mut changed: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
        if let Some((key, _)) = lines[i].split_once('=') {
            changed[i] = format!("{key}= {v}");
        }
        if let Ok(s) = parse_text(&changed.join("\n")) {
            let rate = s.controller.rate_hz;
            prop_assert!(rate.is_finite() && (1.0..=1000.0).contains(&rate), "{rate}");
            prop_assert!(s.safety.camera_stall.as_secs() <= 10 && !s.safety.camera_stall.is_zero());
            prop_assert!(s.controller.max_speed.is_finite() && s.controller.max_speed > 0.0);
            for r in &s.robots {
                prop_assert!(r.heading_offset.is_finite());
            }
            prop_assert!(s.arena.width.is_finite() && s.arena.height.is_finite());
        }
    }

    /// Arbitrary text: never a panic.
    #[test]
    fn arbitrary_text_never_panics(text in "\\PC{0,400}") {
        let _ = parse_text(&text);
    }

    /// The demo cut short anywhere: never a panic.
    #[test]
    fn a_truncated_file_never_panics(at in 0usize..5000) {
        let cut = &DEMO[..DEMO.char_indices().map(|(i, _)| i).find(|&i| i >= at.min(DEMO.len())).unwrap_or(DEMO.len())];
        let _ = parse_text(cut);
    }
}

/// Inputs the fuzzer found (`fuzz/fuzz_targets/config_parse.rs`): toml_edit
/// 0.23.10 panicked indexing this document's spans.
#[test]
fn the_fuzzers_findings_are_problems_not_panics() {
    for text in ["==\"\"]\r.=", "==\"\"]..=", "a=1\n==\"\"]"] {
        assert!(parse_text(text).is_err(), "{text:?}");
    }
}

#[test]
fn the_rate_and_durations_are_bounded() {
    for (from, to, field) in [
        ("rate_hz = 20.0", "rate_hz = 1e-300", "controller.rate_hz"),
        ("rate_hz = 20.0", "rate_hz = 0.001", "controller.rate_hz"),
        ("rate_hz = 20.0", "rate_hz = nan", "controller.rate_hz"),
        (
            "heading_offset_deg = 0.0",
            "heading_offset_deg = nan",
            "heading_offset_deg",
        ),
        (
            "heading_offset_deg = 0.0",
            "heading_offset_deg = inf",
            "heading_offset_deg",
        ),
    ] {
        assert!(DEMO.contains(from), "{from}");
        let e = parse_text(&DEMO.replacen(from, to, 1)).unwrap_err().to_string();
        assert!(e.contains(field), "{to}: {e}");
    }
    let e = parse_text(&DEMO.replacen("camera_stall_ms = 500", "camera_stall_ms = 3600000", 1))
        .unwrap_err()
        .to_string();
    assert!(e.contains("safety.camera_stall_ms"), "{e}");
    let late = "camera_stall_ms = 500\nstop_latency_ms = 5000";
    let e = parse_text(&DEMO.replacen("camera_stall_ms = 500", late, 1))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("safety.stop_latency_ms") && e.contains("[0, 2000] ms"),
        "{e}"
    );
}
