//! A baseline JPEG's restart intervals, and each run of them as a JPEG of
//! its own.
//!
//! A JPEG's entropy-coded data cannot be entered in the middle, unless the
//! encoder wrote restart markers (`RST0`–`RST7`, every `Ri` MCUs, declared
//! by a `DRI` segment): at each marker the DC predictions start again, so
//! the data between two markers decodes on its own (ITU-T T.81, F.1.2.3
//! and B.2.4.4). When the interval is a whole number of MCU rows, each
//! interval is a band of image rows. [`Layout::parse`] finds the bands;
//! [`Layout::strip`] writes a run of consecutive bands as a standalone
//! JPEG: the same header with the band's height in its frame header, the
//! bands' data with the markers between them numbered from `RST0` again,
//! and an end marker. A reader then decodes only the bands it needs, and
//! bands on several threads at once.
//!
//! Pure byte work: nothing here decodes.

use std::ops::Range;

/// Where the restart intervals of a baseline, single-scan JPEG lie.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Layout {
    /// Image width, pixels.
    pub width: i32,
    /// Image height, pixels.
    pub height: i32,
    /// Image rows per restart interval (a whole number of MCU rows).
    pub band_rows: i32,
    /// Offset of the frame header's 16-bit height (big-endian).
    height_at: usize,
    /// Offset where the entropy-coded data starts (after the scan header).
    scan_start: usize,
    /// Each interval's entropy-coded bytes, markers excluded.
    intervals: Vec<Range<usize>>,
}

fn be16(data: &[u8], at: usize) -> Option<usize> {
    Some(usize::from(*data.get(at)?) << 8 | usize::from(*data.get(at + 1)?))
}

impl Layout {
    /// The restart layout of `data`, or `None` when it has none a reader can
    /// use: not a baseline (or extended sequential Huffman) JPEG with one
    /// scan of every component, no restart interval, an interval that is
    /// not a whole number of MCU rows, or markers missing, out of sequence
    /// or in excess (corrupt data is left to the decoder of whole images).
    /// Also `None` when a band's gray rows could depend on its neighbours:
    /// gray output upsamples every component it uses, across band borders,
    /// so components must share one sampling, or the image be YCbCr (only
    /// its luma is used) with the luma at the full sampling.
    pub fn parse(data: &[u8]) -> Option<Self> {
        if data.get(..2)? != [0xFF, 0xD8] {
            return None;
        }
        let mut at = 2;
        let (mut size, mut interval, mut components) = (None, 0usize, 0usize);
        let mut sampling = (1usize, 1usize);
        // Whether some component is subsampled, and the luma is not at the
        // full sampling or the image is not YCbCr (Adobe transform 0: RGB).
        let (mut mixed, mut luma_full, mut rgb) = (false, true, false);
        let scan_start = loop {
            // Markers may be preceded by fill bytes 0xFF.
            while *data.get(at)? == 0xFF && *data.get(at + 1)? == 0xFF {
                at += 1;
            }
            if *data.get(at)? != 0xFF {
                return None;
            }
            let marker = *data.get(at + 1)?;
            let len = be16(data, at + 2)?;
            let body = at + 4..at + 2 + len;
            if len < 2 || body.end > data.len() {
                return None;
            }
            match marker {
                // Baseline and extended sequential, Huffman-coded.
                0xC0 | 0xC1 => {
                    let b = &data[body.clone()];
                    let (h, w, n) = (be16(b, 1)?, be16(b, 3)?, usize::from(*b.get(5)?));
                    if w == 0 || h == 0 || n == 0 || b.len() < 6 + 3 * n {
                        return None;
                    }
                    let hv = |c: usize| (usize::from(b[6 + 3 * c + 1] >> 4), usize::from(b[6 + 3 * c + 1] & 0x0F));
                    for c in 0..n {
                        let (h, v) = hv(c);
                        if h == 0 || v == 0 {
                            return None;
                        }
                        sampling = (sampling.0.max(h), sampling.1.max(v));
                        mixed |= hv(c) != hv(0);
                    }
                    luma_full = hv(0) == sampling;
                    // Component ids 'R', 'G', 'B' mark RGB coding (libjpeg).
                    rgb |= n == 3 && (0..3).map(|c| b[6 + 3 * c]).eq(*b"RGB");
                    if n == 1 {
                        // A single component is not interleaved: one block per MCU.
                        sampling = (1, 1);
                    }
                    size = Some((w, h, at + 5));
                    components = n;
                }
                // Any other frame type (progressive, lossless, arithmetic).
                0xC2..=0xC3 | 0xC5..=0xC7 | 0xC9..=0xCB | 0xCD..=0xCF => return None,
                0xDD => interval = be16(data, at + 4)?,
                // Adobe: colour transform 0 codes RGB (or CMYK) unconverted.
                0xEE => rgb |= data[body.clone()].starts_with(b"Adobe") && data.get(at + 4 + 11) == Some(&0),
                0xDA => {
                    if usize::from(*data.get(at + 4)?) != components {
                        return None;
                    }
                    break body.end;
                }
                // EOI or a marker without a length before the scan.
                0xD8 | 0xD9 | 0xD0..=0xD7 | 0x01 => return None,
                _ => {}
            }
            at = body.end;
        };
        let (width, height, height_at) = size?;
        if mixed && (!luma_full || rgb || components != 3) {
            return None;
        }
        let (mcu_w, mcu_h) = (8 * sampling.0, 8 * sampling.1);
        let per_row = width.div_ceil(mcu_w);
        if interval == 0 || interval % per_row != 0 {
            return None;
        }
        let band_rows = interval / per_row * mcu_h;
        let expected = height.div_ceil(band_rows);
        let mut intervals = Vec::with_capacity(expected);
        let (mut start, mut i) = (scan_start, scan_start);
        loop {
            let byte = *data.get(i)?;
            if byte != 0xFF {
                i += 1;
                continue;
            }
            match *data.get(i + 1)? {
                // Stuffed zero and fill bytes belong to the data.
                0x00 | 0xFF => i += if data[i + 1] == 0x00 { 2 } else { 1 },
                m @ 0xD0..=0xD7 => {
                    if usize::from(m - 0xD0) != intervals.len() % 8 {
                        return None;
                    }
                    intervals.push(start..i);
                    i += 2;
                    start = i;
                }
                0xD9 => {
                    intervals.push(start..i);
                    break;
                }
                _ => return None,
            }
        }
        if intervals.len() != expected {
            return None;
        }
        Some(Self {
            width: i32::try_from(width).ok()?,
            height: i32::try_from(height).ok()?,
            band_rows: i32::try_from(band_rows).ok()?,
            height_at,
            scan_start,
            intervals,
        })
    }

    /// Number of bands (restart intervals).
    pub fn bands(&self) -> usize {
        self.intervals.len()
    }

    /// The image rows of band `b` (the last may be short).
    pub fn rows_of(&self, b: usize) -> Range<i32> {
        let start = b as i32 * self.band_rows;
        start..(start + self.band_rows).min(self.height)
    }

    /// The bands holding any row of `spans` (inside the image), ascending,
    /// without repeats, whatever the spans' order.
    pub fn bands_for(&self, spans: &[Range<i32>]) -> Vec<usize> {
        let mut bands: Vec<usize> = Vec::new();
        for s in spans {
            let (start, end) = (s.start.max(0), s.end.min(self.height));
            if start >= end {
                continue;
            }
            let (first, last) = ((start / self.band_rows) as usize, ((end - 1) / self.band_rows) as usize);
            bands.extend(first..=last);
        }
        bands.sort_unstable();
        bands.dedup();
        bands
    }

    /// Write bands `run` (consecutive, not empty, of this layout) of `data`
    /// (the image this layout was parsed from) as a JPEG of their rows into
    /// `out` (cleared first).
    pub fn strip(&self, data: &[u8], run: Range<usize>, out: &mut Vec<u8>) {
        assert!(
            run.start < run.end && run.end <= self.bands(),
            "bands {run:?} of {}",
            self.bands()
        );
        out.clear();
        let rows = self.rows_of(run.start).start..self.rows_of(run.end - 1).end;
        out.extend_from_slice(&data[..self.scan_start]);
        let h = (rows.end - rows.start) as u16;
        out[self.height_at..self.height_at + 2].copy_from_slice(&h.to_be_bytes());
        for (k, b) in run.enumerate() {
            if k > 0 {
                out.extend_from_slice(&[0xFF, 0xD0 + ((k - 1) % 8) as u8]);
            }
            out.extend_from_slice(&data[self.intervals[b].clone()]);
        }
        out.extend_from_slice(&[0xFF, 0xD9]);
    }
}

/// Consecutive runs in an ascending list of bands.
pub fn runs(bands: &[usize]) -> Vec<Range<usize>> {
    let mut out: Vec<Range<usize>> = Vec::new();
    for &b in bands {
        match out.last_mut() {
            Some(r) if r.end == b => r.end = b + 1,
            _ => out.push(b..b + 1),
        }
    }
    out
}

#[cfg(test)]
#[allow(clippy::single_range_in_vec_init)] // lists of row spans, some of one span
mod tests {
    use super::*;

    /// A minimal baseline header: SOI, SOF0 (w × h, `n` components with
    /// `hv` sampling for the first), DRI `ri`, SOS of every component.
    fn header(w: u16, h: u16, n: u8, hv: u8, ri: u16) -> Vec<u8> {
        let mut d = vec![0xFF, 0xD8];
        let sof_len = 8 + 3 * u16::from(n);
        d.extend([0xFF, 0xC0]);
        d.extend(sof_len.to_be_bytes());
        d.push(8);
        d.extend(h.to_be_bytes());
        d.extend(w.to_be_bytes());
        d.push(n);
        for c in 0..n {
            d.extend([c + 1, if c == 0 { hv } else { 0x11 }, 0]);
        }
        if ri > 0 {
            d.extend([0xFF, 0xDD, 0, 4]);
            d.extend(ri.to_be_bytes());
        }
        d.extend([0xFF, 0xDA]);
        d.extend((6 + 2 * u16::from(n)).to_be_bytes());
        d.push(n);
        for c in 0..n {
            d.extend([c + 1, 0]);
        }
        d.extend([0, 63, 0]);
        d
    }

    /// `header` followed by `k` intervals of fake data (with a stuffed
    /// 0xFF 0x00 and a fill byte in each), markers numbered from `first`.
    fn image(w: u16, h: u16, ri: u16, k: usize, first: u8) -> (Vec<u8>, Vec<Vec<u8>>) {
        let mut d = header(w, h, 3, 0x22, ri);
        let mut bodies = Vec::new();
        for i in 0..k {
            if i > 0 {
                d.extend([0xFF, 0xD0 + (first + i as u8 - 1) % 8]);
            }
            let body = vec![i as u8 + 1, 0xFF, 0x00, 0x42, 0xFF, 0xFF, 0x00, 7];
            d.extend(&body);
            bodies.push(body);
        }
        d.extend([0xFF, 0xD9]);
        (d, bodies)
    }

    #[test]
    fn the_bands_of_an_image_with_a_restart_every_mcu_row() {
        // 4:2:0, 64 × 40: MCUs 16 × 16, 4 per row, 3 rows (the last short).
        let (data, bodies) = image(64, 40, 4, 3, 0);
        let l = Layout::parse(&data).expect("layout");
        assert_eq!((l.width, l.height, l.band_rows, l.bands()), (64, 40, 16, 3));
        for (b, body) in bodies.iter().enumerate() {
            assert_eq!(&data[l.intervals[b].clone()], &body[..], "band {b}");
        }
        assert_eq!(l.rows_of(2), 32..40);
        assert_eq!(l.bands_for(&[3..5, 10..17, 39..40]), vec![0, 1, 2]);
        assert_eq!(l.bands_for(&[17..20]), vec![1]);
        assert_eq!(l.bands_for(&[]), Vec::<usize>::new());
        // Two MCU rows per interval: bands of 32 rows.
        let (data, _) = image(64, 40, 8, 2, 0);
        assert_eq!(Layout::parse(&data).expect("layout").band_rows, 32);
    }

    #[test]
    fn a_strip_is_the_header_with_its_height_and_its_bands_renumbered() {
        let (data, bodies) = image(64, 40, 4, 3, 0);
        let l = Layout::parse(&data).expect("layout");
        let mut out = Vec::new();
        l.strip(&data, 1..3, &mut out);
        let mut want = header(64, 24, 3, 0x22, 4);
        want.extend(&bodies[1]);
        want.extend([0xFF, 0xD0]);
        want.extend(&bodies[2]);
        want.extend([0xFF, 0xD9]);
        assert_eq!(out, want);
        // A strip parses as an image of its own.
        let s = Layout::parse(&out).expect("strip layout");
        assert_eq!((s.height, s.bands()), (24, 2));
        // Past eight intervals the markers wrap, in the image and the strip.
        let (data, bodies) = image(64, 16 * 11, 4, 11, 0);
        let l = Layout::parse(&data).expect("eleven bands");
        l.strip(&data, 1..11, &mut out);
        let s = Layout::parse(&out).expect("ten bands");
        assert_eq!(s.bands(), 10);
        assert_eq!(&out[s.intervals[9].clone()], &bodies[10][..]);
    }

    #[test]
    fn images_a_reader_cannot_enter_in_the_middle_have_no_layout() {
        // No restart interval; an interval of part of an MCU row.
        assert_eq!(Layout::parse(&image(64, 40, 0, 1, 0).0), None);
        assert_eq!(Layout::parse(&image(64, 40, 2, 6, 0).0), None);
        // Markers out of sequence, one missing, one too many.
        assert_eq!(Layout::parse(&image(64, 40, 4, 3, 1).0), None);
        assert_eq!(Layout::parse(&image(64, 40, 4, 2, 0).0), None);
        assert_eq!(Layout::parse(&image(64, 40, 4, 4, 0).0), None);
        // Progressive; cut short; not a JPEG.
        let (mut data, _) = image(64, 40, 4, 3, 0);
        data[3] = 0xC2;
        assert_eq!(Layout::parse(&data), None);
        let (data, _) = image(64, 40, 4, 3, 0);
        assert_eq!(Layout::parse(&data[..data.len() - 2]), None);
        assert_eq!(Layout::parse(b"not a jpeg"), None);
        // A scan of some components only (a progressive-like split).
        let (mut partial, _) = image(64, 40, 4, 3, 0);
        // The scan header is the header's last 14 bytes; Ns is its fifth.
        let sos = header(64, 40, 3, 0x22, 4).len() - 14;
        assert_eq!(partial[sos..sos + 5], [0xFF, 0xDA, 0, 12, 3]);
        partial[sos + 4] = 1;
        assert_eq!(Layout::parse(&partial), None);
    }

    /// Headers a colleague's file could carry: never a panic, no layout.
    #[test]
    fn broken_headers_have_no_layout() {
        let (good, _) = image(64, 40, 4, 3, 0);
        // Every cut of a valid image, and every byte of it set to 0xFF.
        for cut in 0..good.len() {
            assert_eq!(Layout::parse(&good[..cut]), None, "cut at {cut}");
        }
        for at in 0..good.len() {
            let mut d = good.clone();
            d[at] = 0xFF;
            let _ = Layout::parse(&d);
        }
        // A segment length below 2; no components; a sampling factor of 0.
        let mut d = good.clone();
        d[5] = 1;
        d[4] = 0;
        assert_eq!(Layout::parse(&d), None);
        let mut d = header(64, 40, 0, 0x22, 4);
        d.extend([1, 2, 0xFF, 0xD9]);
        assert_eq!(Layout::parse(&d), None);
        let mut d = good.clone();
        d[2 + 4 + 6 + 1] = 0x20;
        assert_eq!(Layout::parse(&d), None);
        // The scan before any frame header.
        let mut d = vec![
            0xFF, 0xD8, 0xFF, 0xDA, 0, 12, 3, 1, 0, 2, 0, 3, 0, 0, 63, 0, 1, 2, 0xFF, 0xD9,
        ];
        assert_eq!(Layout::parse(&d), None);
        d.truncate(d.len() - 1);
        assert_eq!(Layout::parse(&d), None);
    }

    /// A band decodes alone only if its gray rows need no neighbour's: the
    /// luma at full sampling in YCbCr, or one sampling for every component.
    #[test]
    fn subsampled_images_whose_gray_rows_need_neighbouring_bands_have_no_layout() {
        let with = |hv: [u8; 3], ids: [u8; 3]| {
            let (mut d, _) = image(64, 40, 4, 3, 0);
            // SOF0 component entries start 10 bytes into its segment.
            let sof = 2;
            assert_eq!(d[sof..sof + 2], [0xFF, 0xC0]);
            for c in 0..3 {
                d[sof + 10 + 3 * c] = ids[c];
                d[sof + 10 + 3 * c + 1] = hv[c];
            }
            d
        };
        let yuv420 = [0x22, 0x11, 0x11];
        assert!(Layout::parse(&with(yuv420, [1, 2, 3])).is_some());
        // Luma subsampled beside a full-sampled chroma component.
        assert_eq!(Layout::parse(&with([0x11, 0x22, 0x11], [1, 2, 3])), None);
        // RGB coding with subsampled components; without, a layout.
        assert_eq!(Layout::parse(&with(yuv420, *b"RGB")), None);
        assert!(Layout::parse(&with([0x22; 3], *b"RGB")).is_some());
        // Adobe's transform 0 (RGB) with subsampling: none; with transform 1
        // (YCbCr): a layout.
        let adobe = |transform: u8| {
            let d = with(yuv420, [1, 2, 3]);
            let mut out = d[..2].to_vec();
            out.extend([0xFF, 0xEE, 0, 14]);
            out.extend(b"Adobe");
            out.extend([0, 100, 0, 0, 0, 0, transform]);
            out.extend(&d[2..]);
            out
        };
        assert_eq!(Layout::parse(&adobe(0)), None);
        assert!(Layout::parse(&adobe(1)).is_some());
    }

    #[test]
    fn bands_for_any_spans_are_sorted_and_strips_check_their_run() {
        let (data, _) = image(64, 40, 4, 3, 0);
        let l = Layout::parse(&data).expect("layout");
        assert_eq!(l.bands_for(&[33..35, 0..20, 5..10, -40..-17, 38..400]), vec![0, 1, 2]);
        let mut out = Vec::new();
        for run in [0..0, 2..4] {
            let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| l.strip(&data, run.clone(), &mut out)));
            assert!(r.is_err(), "{run:?}");
        }
    }

    #[test]
    fn runs_join_consecutive_bands() {
        assert_eq!(runs(&[0, 1, 2, 5, 7, 8]), vec![0..3, 5..6, 7..9]);
        assert_eq!(runs(&[]), Vec::<Range<usize>>::new());
    }
}
