//! `swarmrig tags`: the sheets are rendered by real renderers (poppler's
//! `pdftoppm` for PDF, librsvg's `rsvg-convert` for SVG, both installed by
//! `scripts/test`) and the markers detected back: the right ids, at the
//! right physical size.

use std::path::Path;
use std::process::Command;

use opencv::imgcodecs;
use opencv::prelude::*;
use swarmrig::vision::{DetectorSettings, TagDetector};

use crate::common::{path, stderr, stdout, swarmrig};

/// Rendering resolution, dots per inch.
const DPI: f64 = 200.0;

/// Each detected tag: id and mean side of its black square, mm.
fn detect_sides(png: &Path) -> Vec<(u32, f64)> {
    let gray = imgcodecs::imread(png.to_str().unwrap(), imgcodecs::IMREAD_GRAYSCALE).unwrap();
    assert!(!gray.empty(), "{} rendered nothing", png.display());
    let mut det = TagDetector::new(&DetectorSettings::default()).unwrap();
    let mut found: Vec<(u32, f64)> = det
        .detect(&gray)
        .unwrap()
        .iter()
        .map(|d| {
            let c = d.corners;
            let side: f64 = (0..4)
                .map(|i| {
                    let (a, b) = (c[i], c[(i + 1) % 4]);
                    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
                })
                .sum::<f64>()
                / 4.0;
            (d.id, side / DPI * 25.4)
        })
        .collect();
    found.sort_by_key(|f| f.0);
    found
}

fn run(tool: &str, args: &[&str]) {
    let out = Command::new(tool)
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("{tool} (installed by scripts/test): {e}"));
    assert!(out.status.success(), "{tool}: {}", String::from_utf8_lossy(&out.stderr));
}

#[test]
fn a_pdf_of_the_lab_s_robots_renders_to_its_markers_at_their_size() {
    let dir = tempfile::tempdir().unwrap();
    let pdf = dir.path().join("robots.pdf");
    let config = path("configs/lab-12-epuck.toml");
    let o = swarmrig(&[
        "tags",
        "--config",
        config.to_str().unwrap(),
        "--size",
        "0.05",
        "--out",
        pdf.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(stdout(&o).trim(), pdf.to_str().unwrap());
    let prefix = dir.path().join("page");
    run(
        "pdftoppm",
        &[
            "-r",
            &DPI.to_string(),
            "-gray",
            "-png",
            pdf.to_str().unwrap(),
            prefix.to_str().unwrap(),
        ],
    );
    let mut all = Vec::new();
    for page in ["page-1.png", "page-2.png"] {
        all.extend(detect_sides(&dir.path().join(page)));
    }
    assert!(
        !dir.path().join("page-3.png").exists(),
        "12 markers of 50 mm fit on two A4 pages"
    );
    let ids: Vec<u32> = all.iter().map(|f| f.0).collect();
    assert_eq!(ids, (0..12).collect::<Vec<_>>(), "every robot's tag, once");
    for (id, side) in all {
        // One pixel at 200 dpi is 0.13 mm: the side is within a pixel of 50 mm.
        assert!((side - 50.0).abs() < 0.2, "tag {id}: {side:.3} mm");
    }
}

#[test]
fn an_svg_of_the_reference_markers_renders_each_at_its_own_size() {
    let dir = tempfile::tempdir().unwrap();
    let refs = crate::common::write(
        dir.path(),
        "refs.toml",
        "[[marker]]\nid = 20\nx = 0.1\ny = 0.1\nsize = 0.04\n\n[[marker]]\nid = 23\nx = 2.0\ny = 1.0\nsize = 0.06\n",
    );
    let svg = dir.path().join("refs.svg");
    let o = swarmrig(&[
        "tags",
        "--references",
        refs.to_str().unwrap(),
        "--out",
        svg.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(
        text.contains("ref 23  at x 2.000 m, y 1.000 m"),
        "labelled with its position"
    );
    let png = dir.path().join("refs.png");
    let dpi = DPI.to_string();
    run(
        "rsvg-convert",
        &[
            "--dpi-x",
            &dpi,
            "--dpi-y",
            &dpi,
            "--background-color",
            "white",
            svg.to_str().unwrap(),
            "-o",
            png.to_str().unwrap(),
        ],
    );
    let found = detect_sides(&png);
    assert_eq!(found.iter().map(|f| f.0).collect::<Vec<_>>(), [20, 23]);
    assert!((found[0].1 - 40.0).abs() < 0.2, "{found:?}");
    assert!((found[1].1 - 60.0).abs() < 0.2, "{found:?}");
}

#[test]
fn impossible_sheets_are_refused_with_what_is_wrong() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("t.pdf");
    let out = out.to_str().unwrap();
    for (args, expect) in [
        (vec!["--ids", "0-3", "--size", "0.3"], "tag 0: a 300.0 mm marker"),
        (vec!["--ids", "0-3"], "--size"),
        (vec!["--size", "0.05"], "--ids"),
        (vec!["--ids", "3-1", "--size", "0.05"], "runs backwards"),
        (vec!["--ids", "600", "--size", "0.05"], "tag36h11 has ids 0..587"),
    ] {
        let mut all = vec!["tags", "--out", out];
        all.extend(args);
        let o = swarmrig(&all);
        assert_eq!(o.status.code(), Some(2), "{all:?}: {}", stderr(&o));
        assert!(stderr(&o).contains(expect), "{all:?}: {}", stderr(&o));
    }
    let o = swarmrig(&["tags", "--ids", "1", "--size", "0.05", "--out", &format!("{out}.png")]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("name a .pdf or .svg file"), "{}", stderr(&o));
    assert!(!Path::new(out).exists(), "nothing written for a refused sheet");
}
