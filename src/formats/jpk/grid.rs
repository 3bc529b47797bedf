//! The grid of a force map or QI map, and the grid (column, row) of a curve
//! from its position index or its position.

use super::properties::{parse_f64, Props};
use super::view::TYPES;

/// Map grid from the top-level header: `<type>.position-pattern.grid.*`.
#[derive(Debug, Clone, Copy)]
pub(super) struct Grid {
    ilength: u64,
    jlength: u64,
    back_and_forth: bool,
    /// `(xcenter, ycenter, ulength, vlength)` in m, for the position fallback.
    geometry: Option<(f64, f64, f64, f64)>,
}

impl Grid {
    pub(super) fn from_top(top: &Props) -> Option<Grid> {
        TYPES.iter().find_map(|&t| {
            let f = |k: &str| {
                top.get_parts(&[t, ".position-pattern.", k])
                    .and_then(parse_f64)
            };
            let shape = |k: &str| {
                f(k).filter(|v| *v >= 1.0 && v.fract() == 0.0 && *v <= f64::from(u32::MAX))
                    .map(|v| v as u64)
            };
            let ilength = shape("grid.ilength")?;
            let jlength = shape("grid.jlength")?;
            let back_and_forth = top
                .get_parts(&[t, ".position-pattern.back-and-forth"])
                .is_some_and(|v| v.trim() == "true");
            let geometry = match (
                f("grid.xcenter"),
                f("grid.ycenter"),
                f("grid.ulength"),
                f("grid.vlength"),
            ) {
                (Some(x), Some(y), Some(u), Some(v)) => Some((x, y, u, v)),
                _ => None,
            };
            Some(Grid {
                ilength,
                jlength,
                back_and_forth,
                geometry,
            })
        })
    }

    /// Grid (column, row) of a curve, from its position index (row-major,
    /// odd rows reversed when scanning back and forth), else from its
    /// position (nearest pixel centre).
    pub(super) fn index(
        &self,
        position_index: Option<f64>,
        x: Option<f64>,
        y: Option<f64>,
    ) -> Option<(u32, u32)> {
        if let Some(p) = position_index.filter(|p| *p >= 0.0 && p.fract() == 0.0 && *p < 9.0e15) {
            let p = p as u64;
            let row = p / self.ilength;
            let mut col = p % self.ilength;
            if self.back_and_forth && row % 2 == 1 {
                col = self.ilength - 1 - col;
            }
            if row < self.jlength {
                return Some((u32::try_from(col).ok()?, u32::try_from(row).ok()?));
            }
        }
        let (xc, yc, ul, vl) = self.geometry?;
        let nearest = |pos: f64, center: f64, size: f64, n: u64| -> Option<u32> {
            let step = size / n as f64;
            let f = ((pos - (center - size / 2.0)) / step - 0.5).round();
            if !f.is_finite() {
                return None;
            }
            u32::try_from(f.clamp(0.0, (n - 1) as f64) as u64).ok()
        };
        Some((
            nearest(x?, xc, ul, self.ilength)?,
            nearest(y?, yc, vl, self.jlength)?,
        ))
    }
}
