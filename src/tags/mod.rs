//! Printable marker sheets: AprilTags at their exact physical size, laid out
//! on pages with labels, cut marks and a 100 mm scale bar, written as PDF or
//! SVG (`swarmrig tags`).
//!
//! [`layout`] is pure: it turns a list of [`Card`]s into [`Page`]s of
//! drawing primitives in millimetres (origin top left, y down); [`pdf`] and
//! [`svg`] only serialise them. A printed sheet is checked by measuring its
//! scale bar: a printer that scaled the page to fit shows it there first.

pub mod pdf;
pub mod svg;

use crate::vision::detect::{black_fraction, tag_bitmap};

/// Paper sizes, millimetres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Paper {
    /// Width, mm.
    pub width: f64,
    /// Height, mm.
    pub height: f64,
}

impl Paper {
    /// ISO A4 portrait.
    pub const A4: Paper = Paper {
        width: 210.0,
        height: 297.0,
    };
    /// US Letter portrait.
    pub const LETTER: Paper = Paper {
        width: 215.9,
        height: 279.4,
    };
}

/// One marker to print.
#[derive(Debug, Clone, PartialEq)]
pub struct Card {
    /// Tag id.
    pub id: u32,
    /// Side of the black square, metres (what the detector measures, and
    /// what `size` means in a reference-marker file).
    pub size: f64,
    /// Text under the marker (its id, and the robot or position it belongs to).
    pub label: String,
}

/// A drawing primitive, millimetres from the page's top-left corner.
#[derive(Debug, Clone, PartialEq)]
pub enum Item {
    /// A filled black rectangle.
    Rect {
        /// Left edge.
        x: f64,
        /// Top edge.
        y: f64,
        /// Width.
        w: f64,
        /// Height.
        h: f64,
    },
    /// A straight line of `width` mm in grey `grey` (0 black, 1 white).
    Line {
        /// Start.
        from: [f64; 2],
        /// End.
        to: [f64; 2],
        /// Stroke width, mm.
        width: f64,
        /// Grey level.
        grey: f64,
    },
    /// A filled black polygon.
    Polygon(Vec<[f64; 2]>),
    /// Text with its baseline's left end at `at`, `size` mm high (Helvetica).
    Text {
        /// Baseline start.
        at: [f64; 2],
        /// Font size, mm.
        size: f64,
        /// The text.
        text: String,
    },
}

/// One page of a sheet.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Page {
    /// What is drawn, in order.
    pub items: Vec<Item>,
}

/// Why a sheet cannot be made.
#[derive(Debug, thiserror::Error)]
pub enum TagsError {
    /// A marker does not fit on the paper.
    #[error("tag {id}: a {size_mm:.1} mm marker needs {need_mm:.1} mm with its border and cut marks; the paper's printable area is {have_mm:.1} mm")]
    TooLarge {
        /// Tag id.
        id: u32,
        /// Black-square side, mm.
        size_mm: f64,
        /// Card side with its margins, mm.
        need_mm: f64,
        /// Usable width of the page, mm.
        have_mm: f64,
    },
    /// A size that is not a positive length.
    #[error("tag {id}: size {size} m must be a positive length of at most 1 m")]
    BadSize {
        /// Tag id.
        id: u32,
        /// The size given.
        size: f64,
    },
    /// The family or id is not one the detector knows.
    #[error("{0}")]
    Family(String),
}

/// Page margin, mm: inside what most printers can print.
const MARGIN: f64 = 12.0;
/// Cut-mark length and its distance from the cut corner, mm.
const MARK: f64 = 4.0;
const MARK_OFFSET: f64 = 1.0;
/// Space between neighbouring cards' cut lines: both cards' marks and 1 mm.
const GAP: f64 = 2.0 * (MARK_OFFSET + MARK) + 1.0;
/// Label text height, and the band under a card that holds its cut marks
/// and its label, mm.
const LABEL: f64 = 3.2;
const LABEL_BAND: f64 = MARK_OFFSET + MARK + LABEL + 2.0;
/// Where the first row starts below the top margin: the title line and the
/// first cards' upper cut marks.
const TOP: f64 = LABEL + MARK_OFFSET + MARK + 2.0;
/// The scale bar: length and the band it takes at the page's foot, mm.
const BAR: f64 = 100.0;
const BAR_BAND: f64 = 18.0;

/// The families printed: those whose bitmap is a black square inside the
/// white border the detector needs, the square's side a known fraction of
/// the bitmap. (In the newer families, tagStandard41h12 and the like, the
/// outer ring holds data bits and the detected square is an inner one.)
pub const PRINTABLE: &[&str] = &["tag36h11", "tag25h9", "tag16h5"];

/// Lay `cards` of `family` out on pages of `paper`, left to right and top
/// to bottom, each page with a scale bar and a title line.
pub fn layout(family: &str, cards: &[Card], paper: Paper, title: &str) -> Result<Vec<Page>, TagsError> {
    if !PRINTABLE.contains(&family) {
        return Err(TagsError::Family(format!(
            "`{family}`: markers of this family are not printed (their size would not be the detector's); \
             tags prints {}",
            PRINTABLE.join(", ")
        )));
    }
    let usable_w = paper.width - 2.0 * MARGIN;
    let usable_h = paper.height - 2.0 * MARGIN - BAR_BAND - TOP;
    let fraction = black_fraction(family);
    let mut pages = vec![Page::default()];
    let (mut x, mut y, mut row_h) = (MARGIN + MARK_OFFSET + MARK, MARGIN + TOP, 0.0f64);
    for card in cards {
        if !(card.size > 0.0 && card.size <= 1.0) {
            return Err(TagsError::BadSize {
                id: card.id,
                size: card.size,
            });
        }
        let bits = tag_bitmap(family, card.id).map_err(|e| TagsError::Family(e.to_string()))?;
        // The printed square is the whole bitmap: the black square plus the
        // library's white border, which the detector needs around it.
        let side = card.size * 1000.0 / fraction;
        let need = side + 2.0 * (MARK + MARK_OFFSET);
        if need > usable_w || side + LABEL_BAND > usable_h {
            return Err(TagsError::TooLarge {
                id: card.id,
                size_mm: card.size * 1000.0,
                need_mm: need.max(side + LABEL_BAND),
                have_mm: usable_w.min(usable_h),
            });
        }
        if x + side + MARK_OFFSET + MARK > paper.width - MARGIN {
            x = MARGIN + MARK_OFFSET + MARK;
            y += row_h + LABEL_BAND + GAP;
            row_h = 0.0;
        }
        if y + side + LABEL_BAND > MARGIN + TOP + usable_h {
            pages.push(Page::default());
            x = MARGIN + MARK_OFFSET + MARK;
            y = MARGIN + TOP;
            row_h = 0.0;
        }
        let page = pages.last_mut().expect("at least one page");
        draw_card(page, &bits, [x, y], side, card);
        x += side + GAP;
        row_h = row_h.max(side);
    }
    let n = pages.len();
    for (i, page) in pages.iter_mut().enumerate() {
        page.items.push(Item::Text {
            at: [MARGIN, MARGIN],
            size: LABEL,
            text: format!("{title} - page {} of {n}", i + 1),
        });
        draw_scale_bar(page, [MARGIN, paper.height - MARGIN - BAR_BAND + 6.0]);
    }
    Ok(pages)
}

/// A card: the tag's cells (black runs merged per row), cut marks at the
/// corners of its outer square, its label and an arrow along its +x axis.
fn draw_card(page: &mut Page, bits: &[Vec<bool>], at: [f64; 2], side: f64, card: &Card) {
    let n = bits.len() as f64;
    let cell = side / n;
    for (row, cells) in bits.iter().enumerate() {
        let mut col = 0;
        while col < cells.len() {
            if cells[col] {
                col += 1;
                continue;
            }
            let start = col;
            while col < cells.len() && !cells[col] {
                col += 1;
            }
            page.items.push(Item::Rect {
                x: at[0] + start as f64 * cell,
                y: at[1] + row as f64 * cell,
                w: (col - start) as f64 * cell,
                h: cell,
            });
        }
    }
    let [x0, y0] = at;
    let (x1, y1) = (x0 + side, y0 + side);
    for (cx, cy, sx, sy) in [
        (x0, y0, -1.0, -1.0),
        (x1, y0, 1.0, -1.0),
        (x0, y1, -1.0, 1.0),
        (x1, y1, 1.0, 1.0),
    ] {
        let mark = |from: [f64; 2], to: [f64; 2]| Item::Line {
            from,
            to,
            width: 0.2,
            grey: 0.4,
        };
        let (a, b) = (MARK_OFFSET, MARK_OFFSET + MARK);
        page.items.push(mark([cx + sx * a, cy], [cx + sx * b, cy]));
        page.items.push(mark([cx, cy + sy * a], [cx, cy + sy * b]));
    }
    let base = y1 + MARK_OFFSET + MARK + LABEL + 1.0;
    page.items.push(Item::Text {
        at: [x0, base],
        size: LABEL,
        text: card.label.clone(),
    });
    // The marker's +x axis (printed left → right) is the heading the
    // localiser measures: mount it pointing to the robot's front.
    let (ax, ay) = (x1 - 8.0, base - LABEL * 0.35);
    page.items.push(Item::Line {
        from: [ax, ay],
        to: [x1 - 1.5, ay],
        width: 0.5,
        grey: 0.0,
    });
    page.items.push(Item::Polygon(vec![
        [x1, ay],
        [x1 - 2.0, ay - 1.0],
        [x1 - 2.0, ay + 1.0],
    ]));
}

/// A 100 mm bar with a tick every 10 mm and the instruction to measure it.
fn draw_scale_bar(page: &mut Page, at: [f64; 2]) {
    let [x, y] = at;
    page.items.push(Item::Rect { x, y, w: BAR, h: 1.0 });
    for i in 0..=10 {
        let tx = x + i as f64 * 10.0;
        let tall = if i % 5 == 0 { 3.0 } else { 1.8 };
        page.items.push(Item::Line {
            from: [tx, y],
            to: [tx, y - tall],
            width: 0.25,
            grey: 0.0,
        });
    }
    page.items.push(Item::Text {
        at: [x, y + 5.5],
        size: LABEL,
        text: "This bar is 100 mm. Print at 100 % (actual size) and measure it before cutting.".into(),
    });
}

/// Parse an id list such as `0-11` or `0-5,20,22-23`.
pub fn parse_ids(spec: &str) -> Result<Vec<u32>, String> {
    let mut ids = Vec::new();
    for part in spec.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let num = |s: &str| {
            s.trim()
                .parse::<u32>()
                .map_err(|_| format!("`{part}`: expected an id or a range such as 0-11"))
        };
        match part.split_once('-') {
            Some((a, b)) => {
                let (a, b) = (num(a)?, num(b)?);
                if a > b {
                    return Err(format!("`{part}`: the range runs backwards"));
                }
                if b - a >= 10_000 {
                    return Err(format!("`{part}`: more than 10000 markers"));
                }
                ids.extend(a..=b);
            }
            None => ids.push(num(part)?),
        }
    }
    if ids.is_empty() {
        return Err("no ids given".into());
    }
    let mut seen = std::collections::BTreeSet::new();
    if let Some(dup) = ids.iter().find(|i| !seen.insert(**i)) {
        return Err(format!("id {dup} is listed twice"));
    }
    Ok(ids)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cards(ids: std::ops::Range<u32>, size: f64) -> Vec<Card> {
        ids.map(|id| Card {
            id,
            size,
            label: format!("id {id}"),
        })
        .collect()
    }

    #[test]
    fn ids_parse_as_lists_and_ranges() {
        assert_eq!(parse_ids("0-3,7, 9-10").unwrap(), [0, 1, 2, 3, 7, 9, 10]);
        assert!(parse_ids("3-1").unwrap_err().contains("backwards"));
        assert!(parse_ids("1,1").unwrap_err().contains("twice"));
        assert!(parse_ids("a").is_err());
        assert!(parse_ids("").is_err());
    }

    #[test]
    fn cards_keep_their_physical_size_and_stay_on_the_paper() {
        let pages = layout("tag36h11", &cards(0..12, 0.05), Paper::A4, "t").unwrap();
        // 62.5 mm squares with their cut marks: 2 per row on A4's 186 mm, 3 rows a page.
        assert_eq!(pages.len(), 2);
        for page in &pages {
            for item in &page.items {
                if let Item::Rect { x, y, w, h } = item {
                    assert!(*x >= MARGIN - 1e-9 && x + w <= Paper::A4.width - MARGIN + 1e-9);
                    assert!(*y >= MARGIN - 1e-9 && y + h <= Paper::A4.height - MARGIN + 1e-9);
                }
            }
        }
        // The black square of the first tag: cells 1..9 of 10 along the top row 1.
        let row_1 = MARGIN + TOP + 6.25;
        let top_row: Vec<f64> = pages[0]
            .items
            .iter()
            .filter_map(|i| match i {
                Item::Rect { x, y, w, .. } if (*y - row_1).abs() < 1e-9 && *x < 80.0 => Some(*w),
                _ => None,
            })
            .collect();
        assert_eq!(top_row.len(), 1, "row 1 of the first tag36h11 is one black run");
        assert!((top_row[0] - 50.0).abs() < 1e-9, "{top_row:?}");
    }

    #[test]
    fn a_marker_larger_than_the_paper_is_refused_with_its_size() {
        let e = layout("tag36h11", &cards(3..4, 0.2), Paper::A4, "t").unwrap_err();
        assert!(e.to_string().contains("tag 3: a 200.0 mm marker"), "{e}");
        let e = layout("tag36h11", &cards(3..4, f64::NAN), Paper::A4, "t").unwrap_err();
        assert!(matches!(e, TagsError::BadSize { id: 3, .. }));
        assert!(layout("tag99", &cards(0..1, 0.05), Paper::A4, "t").is_err());
        let e = layout("tagStandard41h12", &cards(0..1, 0.05), Paper::A4, "t").unwrap_err();
        assert!(e.to_string().contains("tags prints tag36h11, tag25h9, tag16h5"), "{e}");
    }
}
