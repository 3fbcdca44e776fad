//! Marker sheets as PDF 1.4 (ISO 32000-1 subset): one content stream of
//! filled rectangles, lines and Helvetica text per page. Helvetica is one of
//! the standard 14 fonts every PDF reader has, so nothing is embedded; vector
//! drawing keeps the cells' edges exact at any printer resolution.

use std::fmt::Write as _;

use super::{Item, Page, Paper};

/// Points per millimetre (a PDF unit is 1/72 inch).
const PT_PER_MM: f64 = 72.0 / 25.4;

/// The sheet as a PDF file.
pub fn write(pages: &[Page], paper: Paper) -> Vec<u8> {
    let mut out: Vec<u8> = b"%PDF-1.4\n%\xe2\xe3\xcf\xd3\n".to_vec();
    let mut offsets: Vec<usize> = Vec::new();
    let mut object = |out: &mut Vec<u8>, body: &[u8]| {
        offsets.push(out.len());
        let n = offsets.len();
        out.extend_from_slice(format!("{n} 0 obj\n").as_bytes());
        out.extend_from_slice(body);
        out.extend_from_slice(b"\nendobj\n");
    };
    // 1: catalog, 2: page tree, 3: font, then a page and its content per page.
    let kids: Vec<String> = (0..pages.len()).map(|i| format!("{} 0 R", 4 + 2 * i)).collect();
    object(&mut out, b"<< /Type /Catalog /Pages 2 0 R >>");
    object(
        &mut out,
        format!("<< /Type /Pages /Kids [{}] /Count {} >>", kids.join(" "), pages.len()).as_bytes(),
    );
    object(
        &mut out,
        b"<< /Type /Font /Subtype /Type1 /BaseFont /Helvetica /Encoding /WinAnsiEncoding >>",
    );
    let (w, h) = (paper.width * PT_PER_MM, paper.height * PT_PER_MM);
    for (i, page) in pages.iter().enumerate() {
        let content = content_stream(page, paper);
        object(
            &mut out,
            format!(
                "<< /Type /Page /Parent 2 0 R /MediaBox [0 0 {w:.3} {h:.3}] /Resources << /Font << /F1 3 0 R >> >> /Contents {} 0 R >>",
                5 + 2 * i
            )
            .as_bytes(),
        );
        let mut body = format!("<< /Length {} >>\nstream\n", content.len()).into_bytes();
        body.extend_from_slice(content.as_bytes());
        body.extend_from_slice(b"\nendstream");
        object(&mut out, &body);
    }
    let xref = out.len();
    let mut table = format!("xref\n0 {}\n0000000000 65535 f \n", offsets.len() + 1);
    for o in &offsets {
        let _ = writeln!(table, "{o:010} 00000 n ");
    }
    let _ = write!(
        table,
        "trailer\n<< /Size {} /Root 1 0 R >>\nstartxref\n{xref}\n%%EOF\n",
        offsets.len() + 1
    );
    out.extend_from_slice(table.as_bytes());
    out
}

/// A page's drawing operators, in points with the origin at the bottom left.
fn content_stream(page: &Page, paper: Paper) -> String {
    let x = |mm: f64| mm * PT_PER_MM;
    let y = |mm: f64| (paper.height - mm) * PT_PER_MM;
    let mut s = String::from("0 g\n");
    for item in &page.items {
        let _ = match item {
            Item::Rect { x: rx, y: ry, w, h } => {
                writeln!(
                    s,
                    "{:.4} {:.4} {:.4} {:.4} re f",
                    x(*rx),
                    y(ry + h),
                    w * PT_PER_MM,
                    h * PT_PER_MM
                )
            }
            Item::Line { from, to, width, grey } => writeln!(
                s,
                "q {grey:.3} G {:.3} w {:.4} {:.4} m {:.4} {:.4} l S Q",
                width * PT_PER_MM,
                x(from[0]),
                y(from[1]),
                x(to[0]),
                y(to[1])
            ),
            Item::Polygon(points) => {
                for (i, p) in points.iter().enumerate() {
                    let op = if i == 0 { "m" } else { "l" };
                    let _ = write!(s, "{:.4} {:.4} {op} ", x(p[0]), y(p[1]));
                }
                writeln!(s, "h f")
            }
            Item::Text { at, size, text } => writeln!(
                s,
                "BT /F1 {:.2} Tf {:.4} {:.4} Td ({}) Tj ET",
                size * PT_PER_MM,
                x(at[0]),
                y(at[1]),
                escape(text)
            ),
        };
    }
    s
}

/// A PDF literal string's body: backslash and parentheses escaped, anything
/// outside printable ASCII replaced by `?` (Helvetica's WinAnsi encoding has
/// no glyphs for it that this writer maps).
fn escape(text: &str) -> String {
    let mut s = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '\\' | '(' | ')' => {
                s.push('\\');
                s.push(c);
            }
            ' '..='~' => s.push(c),
            _ => s.push('?'),
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cross_reference_table_points_at_every_object() {
        let page = Page {
            items: vec![
                Item::Rect {
                    x: 10.0,
                    y: 10.0,
                    w: 5.0,
                    h: 5.0,
                },
                Item::Text {
                    at: [10.0, 30.0],
                    size: 3.0,
                    text: "id (7) \\ é".into(),
                },
            ],
        };
        let pdf = write(&[page.clone(), page], Paper::A4);
        // One ASCII character per byte, so string offsets are file offsets.
        let text: String = pdf
            .iter()
            .map(|&b| if b.is_ascii() { b as char } else { '?' })
            .collect();
        let xref: usize = text
            .rsplit("startxref\n")
            .next()
            .unwrap()
            .lines()
            .next()
            .unwrap()
            .parse()
            .unwrap();
        assert!(text[xref..].starts_with("xref\n0 8\n"));
        for (n, line) in text[xref..].lines().skip(3).take(7).enumerate() {
            let at: usize = line[..10].parse().unwrap();
            assert!(text[at..].starts_with(&format!("{} 0 obj", n + 1)), "object {}", n + 1);
        }
        assert!(text.contains("(id \\(7\\) \\\\ ?) Tj"));
        // 10 mm from the top of A4 (297 mm) is 287 mm up; the 5 mm square's foot at 282 mm.
        assert!(text.contains(&format!(
            "{:.4} {:.4} {:.4} {:.4} re f",
            28.3465,
            282.0 * PT_PER_MM,
            14.1732,
            14.1732
        )));
    }
}
