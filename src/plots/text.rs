//! Text layout with the embedded font.
//!
//! plotters 0.3.7's `ab_glyph` renderer places each glyph bitmap at the pen
//! position without adding the glyph's left side bearing, and truncates the
//! pen to whole pixels per glyph, so strings come out unevenly spaced
//! ("spot3. jpk", "k vm"). This module reads the few metrics it needs from
//! the font file itself (advance widths, glyph x-minima, the `kern` pairs
//! plotters applies) and draws a string one glyph at a time at the right
//! place, still through plotters (so rasterization and anti-aliasing are
//! plotters'). It also anchors text on the font's ascender/descender.
//!
//! Font sizes must be even pixel counts: plotters offsets each glyph by
//! `(size / 2 + y_min) as i32`, which is exact only then.

use super::FONT;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use plotters::style::FontTransform;
use std::collections::HashMap;
use std::sync::OnceLock;

/// Horizontal metrics of the embedded font, in font units.
pub(super) struct Metrics {
    /// hhea ascender − descender: what plotters' font size (px) spans.
    height: f64,
    /// hhea ascender (> 0).
    ascender: f64,
    /// hhea descender (< 0).
    descender: f64,
    /// Advance width per glyph id.
    advance: Vec<u16>,
    /// Outline x-minimum per glyph id (0 for empty glyphs).
    x_min: Vec<i16>,
    /// Unicode scalar → glyph id (cmap format 4, BMP).
    cmap: HashMap<u32, u16>,
    /// (left glyph << 16 | right glyph) → kerning, from the `kern` table.
    kern: HashMap<u32, i16>,
}

/// Parsed once; `None` if the font could not be parsed.
pub(super) fn metrics() -> Option<&'static Metrics> {
    static M: OnceLock<Option<Metrics>> = OnceLock::new();
    M.get_or_init(|| Metrics::parse(super::FONT_BYTES)).as_ref()
}

fn u16_at(b: &[u8], at: usize) -> Option<u16> {
    let s = b.get(at..at.checked_add(2)?)?;
    Some(u16::from_be_bytes([s[0], s[1]]))
}

fn i16_at(b: &[u8], at: usize) -> Option<i16> {
    u16_at(b, at).map(|v| v as i16)
}

fn u32_at(b: &[u8], at: usize) -> Option<u32> {
    let s = b.get(at..at.checked_add(4)?)?;
    Some(u32::from_be_bytes([s[0], s[1], s[2], s[3]]))
}

impl Metrics {
    fn parse(b: &[u8]) -> Option<Self> {
        let n_tables = usize::from(u16_at(b, 4)?);
        let mut tables = HashMap::new();
        for i in 0..n_tables {
            let rec = 12 + 16 * i;
            let tag = b.get(rec..rec + 4)?;
            let off = u32_at(b, rec + 8)? as usize;
            let len = u32_at(b, rec + 12)? as usize;
            let data = b.get(off..off.checked_add(len)?)?;
            tables.insert(tag.to_vec(), data);
        }
        let table = |tag: &[u8]| tables.get(tag).copied();
        let (head, hhea, maxp) = (table(b"head")?, table(b"hhea")?, table(b"maxp")?);
        let (hmtx, loca, glyf) = (table(b"hmtx")?, table(b"loca")?, table(b"glyf")?);
        let ascender = f64::from(i16_at(hhea, 4)?);
        let descender = f64::from(i16_at(hhea, 6)?);
        let n_hmetrics = usize::from(u16_at(hhea, 34)?);
        let n_glyphs = usize::from(u16_at(maxp, 4)?);
        let long_loca = i16_at(head, 50)? != 0;
        if n_hmetrics == 0 || ascender - descender <= 0.0 {
            return None;
        }

        let mut advance = Vec::with_capacity(n_glyphs);
        let mut x_min = Vec::with_capacity(n_glyphs);
        for g in 0..n_glyphs {
            advance.push(u16_at(hmtx, 4 * g.min(n_hmetrics - 1))?);
            let (start, end) = if long_loca {
                (
                    u32_at(loca, 4 * g)? as usize,
                    u32_at(loca, 4 * g + 4)? as usize,
                )
            } else {
                (
                    2 * usize::from(u16_at(loca, 2 * g)?),
                    2 * usize::from(u16_at(loca, 2 * g + 2)?),
                )
            };
            x_min.push(if end > start {
                i16_at(glyf, start + 2)?
            } else {
                0
            });
        }

        Some(Self {
            height: ascender - descender,
            ascender,
            descender,
            advance,
            x_min,
            cmap: parse_cmap(table(b"cmap")?)?,
            kern: table(b"kern").map(parse_kern).unwrap_or_default(),
        })
    }

    fn glyph(&self, c: char) -> u16 {
        self.cmap.get(&u32::from(c)).copied().unwrap_or(0)
    }

    fn advance(&self, g: u16) -> f64 {
        self.advance
            .get(usize::from(g))
            .map_or(0.0, |&a| f64::from(a))
    }

    fn x_min(&self, g: u16) -> f64 {
        self.x_min
            .get(usize::from(g))
            .map_or(0.0, |&a| f64::from(a))
    }

    fn kern(&self, a: u16, b: u16) -> f64 {
        let key = (u32::from(a) << 16) | u32::from(b);
        self.kern.get(&key).map_or(0.0, |&k| f64::from(k))
    }

    /// Pen position of every char of `text` and the total width, in px at
    /// font size `size`; kerning as plotters applies it.
    fn layout(&self, text: &str, size: f64) -> (Vec<(char, f64, f64)>, f64) {
        let s = size / self.height;
        let mut pen = 0.0;
        let mut prev: Option<u16> = None;
        let mut out = Vec::with_capacity(text.len());
        for c in text.chars() {
            let g = self.glyph(c);
            if let Some(p) = prev {
                pen += self.kern(p, g) * s;
            }
            out.push((c, pen, (self.x_min(g) * s).floor()));
            pen += self.advance(g) * s;
            prev = Some(g);
        }
        (out, pen)
    }
}

/// cmap: the (3, 1) or (0, *) subtable in format 4.
fn parse_cmap(t: &[u8]) -> Option<HashMap<u32, u16>> {
    let n = usize::from(u16_at(t, 2)?);
    let mut sub = None;
    for i in 0..n {
        let rec = 4 + 8 * i;
        let (platform, encoding) = (u16_at(t, rec)?, u16_at(t, rec + 2)?);
        let off = u32_at(t, rec + 4)? as usize;
        if u16_at(t, off)? == 4 && ((platform == 3 && encoding == 1) || platform == 0) {
            sub = Some(off);
            if platform == 3 {
                break;
            }
        }
    }
    let st = sub?;
    let seg = usize::from(u16_at(t, st + 6)?) / 2;
    let (ends, starts) = (st + 14, st + 16 + 2 * seg);
    let (deltas, ranges) = (st + 16 + 4 * seg, st + 16 + 6 * seg);
    let mut map = HashMap::new();
    for i in 0..seg {
        let end = u32::from(u16_at(t, ends + 2 * i)?);
        let start = u32::from(u16_at(t, starts + 2 * i)?);
        let delta = u32::from(u16_at(t, deltas + 2 * i)?);
        let range = usize::from(u16_at(t, ranges + 2 * i)?);
        if start > end {
            continue;
        }
        for c in start..=end.min(0xFFFE) {
            let g = if range == 0 {
                (c + delta) & 0xFFFF
            } else {
                let at = ranges + 2 * i + range + 2 * (c - start) as usize;
                match u16_at(t, at) {
                    Some(0) | None => 0,
                    Some(g) => (u32::from(g) + delta) & 0xFFFF,
                }
            };
            if g != 0 {
                map.insert(c, g as u16);
            }
        }
    }
    Some(map)
}

/// kern (version 0): horizontal format-0 subtables.
fn parse_kern(t: &[u8]) -> HashMap<u32, i16> {
    let mut map = HashMap::new();
    let n = u16_at(t, 2).unwrap_or(0);
    let mut off = 4;
    for _ in 0..n {
        let (Some(len), Some(coverage)) = (u16_at(t, off + 2), u16_at(t, off + 4)) else {
            break;
        };
        // Format 0, horizontal, not cross-stream, not minimum.
        if coverage >> 8 == 0 && coverage & 0x7 == 1 {
            let pairs = usize::from(u16_at(t, off + 6).unwrap_or(0));
            for p in 0..pairs {
                let at = off + 14 + 6 * p;
                if let (Some(l), Some(r), Some(v)) =
                    (u16_at(t, at), u16_at(t, at + 2), i16_at(t, at + 4))
                {
                    map.insert((u32::from(l) << 16) | u32::from(r), v);
                }
            }
        }
        if len == 0 {
            break;
        }
        off += usize::from(len);
    }
    map
}

/// Width of `text` in px at font size `size` (px).
pub(super) fn width(text: &str, size: f64) -> f64 {
    match metrics() {
        Some(m) => m.layout(text, size).1,
        None => 0.6 * size * text.chars().count() as f64,
    }
}

/// `text`, shortened with "…" so it is at most `max_w` px wide at `size`.
pub(super) fn fit(text: &str, size: f64, max_w: f64) -> String {
    if width(text, size) <= max_w {
        return text.to_owned();
    }
    let mut chars: Vec<char> = text.chars().collect();
    while !chars.is_empty() {
        chars.pop();
        let s: String = chars.iter().collect::<String>() + "…";
        if width(&s, size) <= max_w {
            return s;
        }
    }
    String::new()
}

/// Direction of a text run.
#[derive(Clone, Copy, PartialEq)]
pub(super) enum Dir {
    /// Left to right.
    Right,
    /// Bottom to top (rotated 90° counter-clockwise), for y-axis labels.
    Up,
}

/// How a run sits on its anchor point.
#[derive(Clone, Copy)]
pub(super) struct Anchor {
    /// Along the reading direction: Left = the text starts at the anchor.
    pub along: HPos,
    /// Across it: Top = the line box (ascender) starts at the anchor.
    pub across: VPos,
}

/// An anchor from its two positions.
const fn anchor(along: HPos, across: VPos) -> Anchor {
    Anchor { along, across }
}

/// Anchor shorthands (along, across).
pub(super) const TOP_CENTER: Anchor = anchor(HPos::Center, VPos::Top);
/// See [`TOP_CENTER`].
pub(super) const CENTER_LEFT: Anchor = anchor(HPos::Left, VPos::Center);
/// See [`TOP_CENTER`].
pub(super) const CENTER_RIGHT: Anchor = anchor(HPos::Right, VPos::Center);
/// See [`TOP_CENTER`].
pub(super) const TOP_LEFT: Anchor = anchor(HPos::Left, VPos::Top);
/// See [`TOP_CENTER`].
pub(super) const BOTTOM_LEFT: Anchor = anchor(HPos::Left, VPos::Bottom);
/// See [`TOP_CENTER`].
pub(super) const BOTTOM_CENTER: Anchor = anchor(HPos::Center, VPos::Bottom);

/// Draws `text` at pixel `at` of `area` (font size `size` px, even).
pub(super) fn draw<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    text: &str,
    at: (i32, i32),
    size: u32,
    anchor: Anchor,
    dir: Dir,
    color: &RGBColor,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let fsize = f64::from(size);
    let mut style = TextStyle::from((FONT, fsize).into_font())
        .pos(Pos::new(HPos::Left, VPos::Top))
        .color(color);
    if dir == Dir::Up {
        style = style.transform(FontTransform::Rotate270);
    }
    let Some(m) = metrics() else {
        // Fallback: plotters' own layout.
        return area.draw_text(text, &style, at);
    };
    let (glyphs, w) = m.layout(text, fsize);
    let s = fsize / m.height;
    let (asc, desc) = (m.ascender * s, m.descender * s);
    let start = match anchor.along {
        HPos::Left => 0.0,
        HPos::Center => -w / 2.0,
        HPos::Right => -w,
    };
    let baseline = match anchor.across {
        VPos::Top => asc,
        VPos::Center => (asc + desc) / 2.0,
        VPos::Bottom => desc,
    };
    let half = fsize / 2.0;
    let (x, y) = (f64::from(at.0), f64::from(at.1));
    let mut buf = [0u8; 4];
    for (c, pen, x_min) in glyphs {
        if c.is_whitespace() {
            continue;
        }
        let pos = match dir {
            Dir::Right => (
                (x + start + pen).round() + x_min,
                (y + baseline - half).round(),
            ),
            Dir::Up => (
                (x + baseline - half).round(),
                (y - start - pen).round() - x_min,
            ),
        };
        area.draw_text(
            c.encode_utf8(&mut buf),
            &style,
            (pos.0 as i32, pos.1 as i32),
        )?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn font_metrics_parse() {
        let m = metrics().unwrap();
        assert_eq!(m.height, 2384.0); // DejaVu Sans hhea 1901 − (−483)
        for c in "0123456789.−µδη·—kPa()".chars() {
            assert_ne!(m.glyph(c), 0, "{c} missing");
        }
        // Digits are tabular.
        assert_eq!(m.advance(m.glyph('0')), m.advance(m.glyph('8')));
        assert!(!m.kern.is_empty());
        // Width grows with text and size.
        assert!(width("force (nN)", 16.0) > width("force", 16.0));
        assert!((width("00", 20.0) - 2.0 * width("0", 20.0)).abs() < 1e-9);
        assert_eq!(fit("short", 16.0, 500.0), "short");
        let long = "x".repeat(500);
        let f = fit(&long, 16.0, 200.0);
        assert!(f.ends_with('…') && width(&f, 16.0) <= 200.0);
        assert_eq!(fit(&long, 16.0, 1.0), "");
    }
}
