//! Marker sheets as SVG 1.1: one file per page, in millimetres (`width="210mm"`
//! with a matching `viewBox`), so a viewer or printer that honours the
//! document size prints the markers at their size.

use std::fmt::Write as _;

use super::{Item, Page, Paper};

/// One page as an SVG document.
pub fn write(page: &Page, paper: Paper) -> String {
    let (w, h) = (paper.width, paper.height);
    let mut s = format!(
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n\
         <svg xmlns=\"http://www.w3.org/2000/svg\" version=\"1.1\" width=\"{w}mm\" height=\"{h}mm\" viewBox=\"0 0 {w} {h}\">\n\
         <rect x=\"0\" y=\"0\" width=\"{w}\" height=\"{h}\" fill=\"#ffffff\"/>\n\
         <g fill=\"#000000\" shape-rendering=\"crispEdges\">\n"
    );
    for item in &page.items {
        let _ = match item {
            Item::Rect { x, y, w, h } => {
                writeln!(s, "<rect x=\"{x:.4}\" y=\"{y:.4}\" width=\"{w:.4}\" height=\"{h:.4}\"/>")
            }
            Item::Line { from, to, width, grey } => {
                let g = (grey.clamp(0.0, 1.0) * 255.0).round() as u8;
                writeln!(
                    s,
                    "<line x1=\"{:.4}\" y1=\"{:.4}\" x2=\"{:.4}\" y2=\"{:.4}\" stroke=\"#{g:02x}{g:02x}{g:02x}\" stroke-width=\"{width:.3}\"/>",
                    from[0], from[1], to[0], to[1]
                )
            }
            Item::Polygon(points) => {
                let pts: Vec<String> = points.iter().map(|p| format!("{:.4},{:.4}", p[0], p[1])).collect();
                writeln!(s, "<polygon points=\"{}\"/>", pts.join(" "))
            }
            Item::Text { at, size, text } => writeln!(
                s,
                "<text x=\"{:.4}\" y=\"{:.4}\" font-family=\"Helvetica, Arial, sans-serif\" font-size=\"{size:.2}\">{}</text>",
                at[0],
                at[1],
                escape(text)
            ),
        };
    }
    s.push_str("</g>\n</svg>\n");
    s
}

/// Text as XML character data.
fn escape(text: &str) -> String {
    text.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_page_is_well_formed_xml_in_millimetres() {
        let page = Page {
            items: vec![
                Item::Rect {
                    x: 1.0,
                    y: 2.0,
                    w: 3.0,
                    h: 4.0,
                },
                Item::Text {
                    at: [1.0, 9.0],
                    size: 3.0,
                    text: "robot <A> & co".into(),
                },
            ],
        };
        let svg = write(&page, Paper::A4);
        assert!(svg.contains("width=\"210mm\" height=\"297mm\" viewBox=\"0 0 210 297\""));
        let mut depth = 0i32;
        for event in xml::reader::EventReader::from_str(&svg) {
            match event.expect("well-formed") {
                xml::reader::XmlEvent::StartElement { .. } => depth += 1,
                xml::reader::XmlEvent::EndElement { .. } => depth -= 1,
                xml::reader::XmlEvent::Characters(t) => assert_eq!(t, "robot <A> & co"),
                _ => {}
            }
        }
        assert_eq!(depth, 0);
    }
}
