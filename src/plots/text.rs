//! Text layout with the embedded font.
//!
//! plotters 0.3.7's `ab_glyph` renderer places each glyph bitmap at the pen
//! position without adding the glyph's left side bearing, and truncates the
//! pen to whole pixels per glyph, so strings come out unevenly spaced
//! ("spot3. jpk", "k vm"). This module takes the few metrics it needs from
//! `ab_glyph`, the crate plotters renders with (advance widths, left side
//! bearings, the kerning pairs plotters applies), and draws a string one
//! glyph at a time at the right place, still through plotters (so
//! rasterization and anti-aliasing are plotters'). It also anchors text on the font's ascender/descender.
//!
//! Font sizes must be even pixel counts: plotters offsets each glyph by
//! `(size / 2 + y_min) as i32`, which is exact only then.

use super::FONT;
use ab_glyph::{Font, FontRef, GlyphId};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use plotters::style::FontTransform;
use std::sync::OnceLock;

/// The embedded font, parsed by `ab_glyph`, and the vertical metrics the
/// layout anchors on.
pub(super) struct Metrics {
    font: FontRef<'static>,
    /// Ascender − descender, font units: what plotters' font size (px)
    /// spans (plotters scales the font with `ab_glyph` too).
    height: f64,
    /// Ascender (> 0), font units.
    ascender: f64,
    /// Descender (< 0), font units.
    descender: f64,
}

/// Parsed once; `None` if the font could not be parsed.
pub(super) fn metrics() -> Option<&'static Metrics> {
    static M: OnceLock<Option<Metrics>> = OnceLock::new();
    M.get_or_init(|| Metrics::parse(super::FONT_BYTES)).as_ref()
}

impl Metrics {
    fn parse(b: &'static [u8]) -> Option<Self> {
        let font = FontRef::try_from_slice(b).ok()?;
        let ascender = f64::from(font.ascent_unscaled());
        let descender = f64::from(font.descent_unscaled());
        if ascender - descender <= 0.0 {
            return None;
        }
        Some(Self {
            font,
            height: ascender - descender,
            ascender,
            descender,
        })
    }

    /// Glyph of `c` (0, the missing glyph, if the font has none).
    fn glyph(&self, c: char) -> GlyphId {
        self.font.glyph_id(c)
    }

    /// Advance width of `g`, font units.
    fn advance(&self, g: GlyphId) -> f64 {
        f64::from(self.font.h_advance_unscaled(g))
    }

    /// Left side bearing of `g` (`hmtx`), font units: the x-minimum of its
    /// outline (in this font for all glyphs but six never drawn here:
    /// polytonic Greek, Lao, a combining mark, U+2422, off by one unit).
    fn x_min(&self, g: GlyphId) -> f64 {
        f64::from(self.font.h_side_bearing_unscaled(g))
    }

    /// Kerning of the pair (`a`, `b`), font units, as plotters applies it.
    fn kern(&self, a: GlyphId, b: GlyphId) -> f64 {
        f64::from(self.font.kern_unscaled(a, b))
    }

    /// Pen position of every char of `text` and the total width, in px at
    /// font size `size`; kerning as plotters applies it.
    fn layout(&self, text: &str, size: f64) -> (Vec<(char, f64, f64)>, f64) {
        let s = size / self.height;
        let mut pen = 0.0;
        let mut prev: Option<GlyphId> = None;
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
            assert_ne!(m.glyph(c).0, 0, "{c} missing");
        }
        // Digits are tabular.
        assert_eq!(m.advance(m.glyph('0')), m.advance(m.glyph('8')));
        // The font has kerning pairs, e.g. A-V.
        assert!(m.kern(m.glyph('A'), m.glyph('V')) < 0.0);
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
