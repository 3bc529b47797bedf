//! The curve grid of force-volume and PeakForce maps.

use super::header::Section;
use crate::curve::Metadata;

/// The curve grid of a map and its placement on the scan area.
pub(super) struct Grid {
    nx: usize,
    ny: usize,
    /// Cell size (m), NaN when the scan size is unknown.
    cell: f64,
    x0: f64,
    y0: f64,
}

impl Grid {
    pub(super) fn new(scan: &Section, nx: usize, ny: usize) -> Grid {
        let length = |key: &str| {
            let v = scan.get(key)?;
            let mut p = v.split_whitespace();
            let x: f64 = p.next()?.parse().ok()?;
            let f = match p.next().unwrap_or("nm") {
                "nm" => 1e-9,
                "~m" | "um" | "µm" => 1e-6,
                _ => return None,
            };
            Some(x * f)
        };
        let size = length("Scan Size").unwrap_or(f64::NAN);
        Grid {
            nx,
            ny,
            cell: size / nx as f64,
            x0: length("X Offset").unwrap_or(0.0),
            y0: length("Y Offset").unwrap_or(0.0),
        }
    }

    /// Sets the grid index and position of curve `i` (row by row).
    pub(super) fn place(&self, i: usize, m: &mut Metadata) {
        let (col, row) = (i % self.nx, i / self.nx);
        m.grid_index = Some((col as u32, row as u32));
        if self.cell.is_finite() {
            m.position_x = Some(self.x0 + (col as f64 + 0.5 - self.nx as f64 / 2.0) * self.cell);
            m.position_y = Some(self.y0 + (row as f64 + 0.5 - self.ny as f64 / 2.0) * self.cell);
        }
    }
}
