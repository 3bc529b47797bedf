//! Heat map of one parameter over a force map, with a colour bar.

use super::text::{self, Dir};
use super::{
    check_size, fmt_tick, frame, line_h, no_label, padded, write_png, x_labels, y_desc, y_labels,
    PlotError, DESC_SIZE, LABEL_SIZE, TICK, TITLE_SIZE,
};
use plotters::prelude::*;
use std::path::Path;

/// Default PNG size of [`plot_map`], (width, height) in pixels.
pub const MAP_SIZE_PX: (u32, u32) = (800, 700);

/// Smallest size [`plot_map_sized`] accepts, (width, height) in pixels.
const MIN_SIZE_PX: (u32, u32) = (400, 300);

/// Largest grid [`plot_map`] accepts (columns × rows).
const MAX_CELLS: usize = 1 << 24;

/// Colour of missing / non-finite cells ("no fit").
const NO_FIT: RGBColor = RGBColor(190, 190, 190);

/// How the colour scale's ends are chosen.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[non_exhaustive]
pub enum ColourRange {
    /// Minimum to maximum of the finite values.
    #[default]
    MinMax,
    /// 2nd to 98th percentile of the finite values (linear interpolation
    /// between ranks); values outside are drawn in the end colours. Robust
    /// against a few outlier fits.
    Robust,
    /// A fixed range, in the same SI unit as the cell values (before
    /// `scale`); values outside are drawn in the end colours. Both ends must
    /// be finite and differ.
    Fixed {
        /// One end, SI.
        min: f64,
        /// The other end, SI.
        max: f64,
    },
}

/// One parameter over a force map.
///
/// Cell `(column, row)` covers `[column·dx, (column+1)·dx] ×
/// [row·dy, (row+1)·dy]`; column 0 is at the left and row 0 at the
/// **bottom** (the y axis points up). Without a pixel size, the axes show
/// the grid index and cell `(c, r)` is centred on `(c, r)`.
#[derive(Debug, Clone, Copy)]
pub struct MapPlot<'a> {
    /// Line above the map, e.g. `"map.jpk-force-map — kvm Eapp"`.
    pub title: &'a str,
    /// Colour-bar label: the unit of `value × scale`, e.g. `"kPa"`.
    pub unit: &'a str,
    /// Display factor: `value × scale` is shown (e.g. `1e-3` for Pa → kPa).
    /// Must be finite and non-zero.
    pub scale: f64,
    /// Grid width: number of columns, ≥ 1.
    pub nx: usize,
    /// Grid height: number of rows, ≥ 1.
    pub ny: usize,
    /// `(column, row, value in SI)`. Cells not listed, or NaN/±inf, are
    /// drawn grey ("no fit"); if a cell is listed twice the last wins.
    pub cells: &'a [(usize, usize, f64)],
    /// Grid spacing `(dx, dy)` in m (finite, > 0): axes in µm with the
    /// physical aspect ratio. `None`: axes in grid index, square cells.
    pub pixel_size_m: Option<(f64, f64)>,
    /// Colour-scale range; [`ColourRange::MinMax`] by default.
    pub range: ColourRange,
}

/// Writes `p` as a PNG heat map of [`MAP_SIZE_PX`] (800×700 px) to `path`.
///
/// Viridis colour map over the chosen [`ColourRange`], a colour bar on the
/// right labelled with `unit` (and "2–98 %" for [`ColourRange::Robust`]),
/// a grey "no fit" key if any cell is missing, axes in µm ("x (µm)",
/// "y (µm)") or grid index ("column", "row"), the title above. The map keeps
/// the physical aspect ratio and is as large as the image allows.
///
/// A map with no finite value at all is **not** an error: it is drawn all
/// grey, with "no finite values" instead of a colour bar. A 1×1 map, or
/// all values equal, gets a small range around the value (cells in the
/// middle colour). The file is written atomically (temporary file +
/// rename); any extension is fine.
///
/// # Errors
/// [`PlotError::InvalidInput`] for `nx` or `ny` zero (or more than 2²⁴
/// cells), a cell outside the grid, a bad `scale`, `pixel_size_m` or
/// [`ColourRange::Fixed`] range; [`PlotError::Render`] / [`PlotError::Io`]
/// if drawing or writing fails. Never panics on any input.
pub fn plot_map(path: &Path, p: &MapPlot) -> Result<(), PlotError> {
    plot_map_sized(path, p, MAP_SIZE_PX)
}

/// [`plot_map`] with an explicit PNG size `(width, height)` in pixels (at
/// least 400×300, at most 16384×16384).
///
/// # Errors
/// As [`plot_map`], plus [`PlotError::InvalidInput`] for a size out of range.
pub fn plot_map_sized(path: &Path, p: &MapPlot, size_px: (u32, u32)) -> Result<(), PlotError> {
    check_size(path, size_px, MIN_SIZE_PX)?;
    let grid = Grid::new(path, p)?;
    write_png(path, size_px, |root| draw(root, p, &grid, size_px))
}

/// Validated map: values in display units, row-major, NaN = no fit.
struct Grid {
    nx: usize,
    ny: usize,
    /// `value × scale`, index `row * nx + column`; NaN if missing.
    shown: Vec<f64>,
    /// Colour-scale ends in display units, `lo < hi`; `None` if no value is
    /// finite.
    range: Option<(f64, f64)>,
    any_missing: bool,
    /// Cell size in axis units (µm or 1) and the axis origin (0 or −0.5).
    step: (f64, f64),
    origin: f64,
}

impl Grid {
    fn new(path: &Path, p: &MapPlot) -> Result<Self, PlotError> {
        let (nx, ny) = (p.nx, p.ny);
        if nx == 0 || ny == 0 {
            return Err(PlotError::invalid(path, format!("empty grid {nx}×{ny}")));
        }
        let n = nx
            .checked_mul(ny)
            .filter(|&n| n <= MAX_CELLS)
            .ok_or_else(|| {
                PlotError::invalid(path, format!("grid {nx}×{ny} exceeds {MAX_CELLS} cells"))
            })?;
        if !(p.scale.is_finite() && p.scale != 0.0) {
            return Err(PlotError::invalid(
                path,
                format!("scale {} must be finite and non-zero", p.scale),
            ));
        }
        let (step, origin) = match p.pixel_size_m {
            Some((dx, dy)) => {
                let (sx, sy) = (dx * 1e6, dy * 1e6);
                if !(sx.is_finite() && sy.is_finite() && sx > 0.0 && sy > 0.0) {
                    return Err(PlotError::invalid(
                        path,
                        format!("pixel size ({dx}, {dy}) m must be finite and > 0"),
                    ));
                }
                ((sx, sy), 0.0)
            }
            None => ((1.0, 1.0), -0.5),
        };
        let (ex, ey) = (nx as f64 * step.0, ny as f64 * step.1);
        if !(ex.is_finite() && ey.is_finite()) {
            return Err(PlotError::invalid(
                path,
                "pixel size too large to plot (map extent overflows f64)",
            ));
        }
        let mut shown = vec![f64::NAN; n];
        for &(c, r, v) in p.cells {
            if c >= nx || r >= ny {
                return Err(PlotError::invalid(
                    path,
                    format!("cell (column {c}, row {r}) is outside the {nx}×{ny} grid"),
                ));
            }
            shown[r * nx + c] = v * p.scale;
        }
        let mut finite: Vec<f64> = shown.iter().copied().filter(|v| v.is_finite()).collect();
        let any_missing = finite.len() < n;
        let range = if finite.is_empty() {
            None
        } else {
            finite.sort_by(f64::total_cmp);
            let (lo, hi) = match p.range {
                ColourRange::MinMax => (finite[0], finite[finite.len() - 1]),
                ColourRange::Robust => (percentile(&finite, 0.02), percentile(&finite, 0.98)),
                ColourRange::Fixed { min, max } => {
                    let (a, b) = (min * p.scale, max * p.scale);
                    if !(a.is_finite() && b.is_finite() && a != b) {
                        return Err(PlotError::invalid(
                            path,
                            format!(
                                "fixed colour range ({min}, {max}) must be finite and non-empty"
                            ),
                        ));
                    }
                    (a.min(b), a.max(b))
                }
            };
            let (lo, hi) = if hi > lo {
                (lo, hi)
            } else {
                padded(lo, hi, 0.0)
            };
            if !(hi - lo).is_finite() {
                return Err(PlotError::invalid(
                    path,
                    format!("colour range {lo:e}..{hi:e} overflows f64"),
                ));
            }
            Some((lo, hi))
        };
        Ok(Self {
            nx,
            ny,
            shown,
            range,
            any_missing,
            step,
            origin,
        })
    }

    /// Axis extent `(x0, x1, y0, y1)` in axis units.
    fn extent(&self) -> (f64, f64, f64, f64) {
        let o = self.origin;
        (
            o,
            o + self.nx as f64 * self.step.0,
            o,
            o + self.ny as f64 * self.step.1,
        )
    }
}

/// `q`-quantile (0..=1) of sorted, non-empty `v`, linear between ranks.
fn percentile(v: &[f64], q: f64) -> f64 {
    let pos = q * (v.len() - 1) as f64;
    let i = pos.floor() as usize;
    let j = (i + 1).min(v.len() - 1);
    let f = pos - i as f64;
    v[i] * (1.0 - f) + v[j] * f
}

/// Viridis (matplotlib), 11 samples at t = 0, 0.1, …, 1.
const VIRIDIS: [(u8, u8, u8); 11] = [
    (68, 1, 84),
    (72, 36, 117),
    (65, 68, 135),
    (53, 95, 141),
    (42, 120, 142),
    (33, 145, 140),
    (34, 168, 132),
    (68, 191, 112),
    (122, 209, 81),
    (189, 223, 38),
    (253, 231, 37),
];

/// Viridis colour at `t` (clamped to 0..=1), linear between samples.
fn viridis(t: f64) -> RGBColor {
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let pos = t * 10.0;
    let i = (pos.floor() as usize).min(9);
    let f = pos - i as f64;
    let (a, b) = (VIRIDIS[i], VIRIDIS[i + 1]);
    let mix = |x: u8, y: u8| (f64::from(x) * (1.0 - f) + f64::from(y) * f).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

fn draw(root: &super::Area<'_>, p: &MapPlot, g: &Grid, (w, h): (u32, u32)) -> super::DrawResult {
    root.fill(&WHITE)?;
    let (w, h) = (w as i32, h as i32);
    text::draw(
        root,
        p.title,
        (w / 2, 12),
        TITLE_SIZE,
        text::TOP_CENTER,
        Dir::Right,
        &BLACK,
    )?;

    // Pixel layout.
    let m = 14; // chart margin on every side
    let (y_area, x_area) = (74, 56); // tick + axis-label areas of the map
    let (cb_gap, cb_w, cb_labels) = (26, 24, 72); // colour bar
    let cb_block = cb_gap + cb_w + cb_labels;
    let top = 12 + line_h(TITLE_SIZE) + 40; // below the title and the unit label
    let bottom = h - m - x_area;
    let avail_w = (w - 2 * m - y_area - cb_block).max(16);
    let avail_h = (bottom - top).max(16);

    let (x0, x1, y0, y1) = g.extent();
    let aspect = (x1 - x0) / (y1 - y0);
    let (pw, ph) = if aspect > f64::from(avail_w) / f64::from(avail_h) {
        (avail_w, (f64::from(avail_w) / aspect).round() as i32)
    } else {
        ((f64::from(avail_h) * aspect).round() as i32, avail_h)
    };
    let (pw, ph) = (pw.clamp(8, avail_w), ph.clamp(8, avail_h));
    // Centre map + colour bar horizontally, the map vertically.
    let group_w = y_area + pw + cb_block;
    let px0 = ((w - group_w) / 2).max(m) + y_area;
    let py0 = top + (avail_h - ph) / 2;

    // --- the map ---
    let area = root.clone().shrink(
        (px0 - y_area - m, py0 - m),
        (pw + y_area + 2 * m, ph + x_area + 2 * m),
    );
    let mut c = ChartBuilder::on(&area)
        .margin(m)
        .x_label_area_size(x_area)
        .y_label_area_size(y_area)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    let index_axes = p.pixel_size_m.is_none();
    let (xs, ys) = (x1 - x0, y1 - y0);
    let fx = move |v: f64| fmt_axis(v, xs, index_axes);
    let fy = move |v: f64| fmt_axis(v, ys, index_axes);
    let (xd, yd) = if index_axes {
        ("column", "row")
    } else {
        ("x (µm)", "y (µm)")
    };
    // Integer grid-index ticks only: ask for at most one label per cell.
    let nxl = if index_axes { (g.nx + 1).min(8) } else { 8 };
    let nyl = if index_axes { (g.ny + 1).min(8) } else { 8 };
    c.configure_mesh()
        .disable_mesh()
        .x_labels(nxl)
        .y_labels(nyl)
        .x_label_formatter(&no_label)
        .y_label_formatter(&no_label)
        .set_all_tick_mark_size(TICK)
        .draw()?;
    // Cells in pixel space: plotters fills rectangles end-exclusive and maps
    // the axis maximum to the last pixel, which would leave a 1-px seam at
    // the right and bottom edges.
    let (xr, yr) = c.plotting_area().get_pixel_range();
    root.draw(&Rectangle::new(
        [(xr.start, yr.start), (xr.end, yr.end)],
        NO_FIT.filled(),
    ))?;
    if let Some((lo, hi)) = g.range {
        let (sx, sy) = g.step;
        let px =
            |col: usize, row: usize| c.backend_coord(&(x0 + col as f64 * sx, y0 + row as f64 * sy));
        for (i, &v) in g.shown.iter().enumerate() {
            if !v.is_finite() {
                continue;
            }
            let (col, row) = (i % g.nx, i / g.nx);
            let (xa, yb) = px(col, row);
            let (xb, ya) = px(col + 1, row + 1);
            let xb = if col + 1 == g.nx { xb + 1 } else { xb };
            let yb = if row == 0 { yb + 1 } else { yb };
            root.draw(&Rectangle::new(
                [(xa, ya), (xb, yb)],
                viridis((v - lo) / (hi - lo)).filled(),
            ))?;
        }
    }
    frame(root, &c)?;
    let int_ticks = |v: f64| {
        if index_axes {
            (v - v.round()).abs() < 1e-6
        } else {
            true
        }
    };
    let fx = move |v: f64| if int_ticks(v) { fx(v) } else { String::new() };
    let fy = move |v: f64| if int_ticks(v) { fy(v) } else { String::new() };
    x_labels(root, &c, nxl, &fx, xd)?;
    let w_labels = y_labels(root, &c, nyl, &fy, false)?;
    y_desc(root, &c, yd, w_labels, false)?;

    // --- colour bar (or the no-data note) and the "no fit" key ---
    let cbx = px0 + pw + cb_gap;
    let cbh = ph.max(avail_h.min(240));
    let cby = (py0 + (ph - cbh) / 2).clamp(top, (bottom - cbh).max(top));
    let below = match g.range {
        Some((lo, hi)) => {
            colour_bar(root, (cbx, cby), (cb_w, cbh), cb_labels, (lo, hi))?;
            // Centred over the bar if it fits, else left-aligned with it.
            let unit = text::fit(p.unit, f64::from(DESC_SIZE), f64::from(w - cbx - 6));
            let half = text::width(&unit, f64::from(DESC_SIZE)) / 2.0;
            let (ux, anchor) = if half <= f64::from(cb_w / 2 + cb_gap - 6) {
                (cbx + cb_w / 2, text::BOTTOM_CENTER)
            } else {
                (cbx, text::BOTTOM_LEFT)
            };
            text::draw(
                root,
                &unit,
                (ux, cby - 10),
                DESC_SIZE,
                anchor,
                Dir::Right,
                &BLACK,
            )?;
            let mut y = cby + cbh + 12;
            if p.range == ColourRange::Robust {
                text::draw(
                    root,
                    "2–98 %",
                    (cbx, y),
                    LABEL_SIZE,
                    text::TOP_LEFT,
                    Dir::Right,
                    &BLACK,
                )?;
                y += 22;
            }
            y
        }
        None => {
            text::draw(
                root,
                "no finite",
                (cbx, py0 + ph / 2 - 10),
                LABEL_SIZE,
                text::CENTER_LEFT,
                Dir::Right,
                &BLACK,
            )?;
            text::draw(
                root,
                "values",
                (cbx, py0 + ph / 2 + 8),
                LABEL_SIZE,
                text::CENTER_LEFT,
                Dir::Right,
                &BLACK,
            )?;
            py0 + ph / 2 + 28
        }
    };
    if g.any_missing {
        root.draw(&Rectangle::new(
            [(cbx, below), (cbx + cb_w, below + 14)],
            NO_FIT.filled(),
        ))?;
        root.draw(&Rectangle::new(
            [(cbx, below), (cbx + cb_w, below + 14)],
            BLACK.stroke_width(1),
        ))?;
        text::draw(
            root,
            "no fit",
            (cbx + cb_w + 7, below + 7),
            LABEL_SIZE,
            text::CENTER_LEFT,
            Dir::Right,
            &BLACK,
        )?;
    }
    Ok(())
}

/// Draws a vertical viridis bar at pixel `(x, y)` of size `(w, h)`, with
/// tick labels (display units) in `labels_w` px to its right.
fn colour_bar(
    root: &super::Area<'_>,
    (x, y): (i32, i32),
    (w, h): (i32, i32),
    labels_w: i32,
    (lo, hi): (f64, f64),
) -> super::DrawResult {
    let m = 10;
    let area = root
        .clone()
        .shrink((x - m, y - m), (w + labels_w + 2 * m, h + 2 * m));
    let mut c = ChartBuilder::on(&area)
        .margin(m)
        .right_y_label_area_size(labels_w)
        .build_cartesian_2d(0.0..1.0, lo..hi)?;
    let span = hi - lo;
    let f = move |v: f64| fmt_tick(v, span);
    let n = 7;
    c.configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .y_labels(n)
        .y_label_formatter(&no_label)
        .set_all_tick_mark_size(TICK)
        .draw()?;
    // One pixel row at a time, matching the tick positions exactly.
    let (xr, yr) = c.plotting_area().get_pixel_range();
    let last = (yr.end - 1 - yr.start).max(1);
    for py in yr.clone() {
        let t = f64::from(yr.end - 1 - py) / f64::from(last);
        root.draw(&Rectangle::new(
            [(xr.start, py), (xr.end, py + 1)],
            viridis(t).filled(),
        ))?;
    }
    frame(root, &c)?;
    y_labels(root, &c, n, &f, true)?;
    Ok(())
}

/// Tick label: [`fmt_tick`] in µm, or integers only for grid-index axes.
fn fmt_axis(v: f64, span: f64, index: bool) -> String {
    if !index {
        return fmt_tick(v, span);
    }
    let r = v.round();
    if (v - r).abs() < 1e-6 {
        fmt_tick(r, 100.0)
    } else {
        String::new()
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_util::{assert_no_temp_files, png_info};
    use super::*;

    fn map<'a>(nx: usize, ny: usize, cells: &'a [(usize, usize, f64)]) -> MapPlot<'a> {
        MapPlot {
            title: "synthetic map — kvm Eapp",
            unit: "kPa",
            scale: 1e-3,
            nx,
            ny,
            cells,
            pixel_size_m: Some((2e-6, 2e-6)),
            range: ColourRange::MinMax,
        }
    }

    fn gradient(nx: usize, ny: usize) -> Vec<(usize, usize, f64)> {
        let mut cells = Vec::new();
        for r in 0..ny {
            for c in 0..nx {
                let v = if (c * 7 + r * 3) % 11 == 0 {
                    f64::NAN
                } else {
                    1000.0 + 4000.0 * (c + r) as f64 / (nx + ny) as f64
                };
                cells.push((c, r, v));
            }
        }
        cells
    }

    #[test]
    fn map_with_nan_cells_writes_png() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("map.png");
        let cells = gradient(16, 12);
        plot_map(&path, &map(16, 12, &cells)).unwrap();
        let (w, h, len) = png_info(&path);
        assert_eq!((w, h), MAP_SIZE_PX);
        assert!(len > 10_000, "PNG only {len} bytes");
        assert_no_temp_files(dir.path());
    }

    #[test]
    fn robust_fixed_and_index_axes() {
        let dir = tempfile::tempdir().unwrap();
        let mut cells = gradient(16, 12);
        cells.push((3, 3, 1e9)); // outlier
        let mut p = map(16, 12, &cells);
        p.range = ColourRange::Robust;
        p.pixel_size_m = None;
        plot_map(&dir.path().join("robust.png"), &p).unwrap();
        p.range = ColourRange::Fixed {
            min: 0.0,
            max: 6000.0,
        };
        plot_map(&dir.path().join("fixed.png"), &p).unwrap();
        p.range = ColourRange::Fixed { min: 1.0, max: 1.0 };
        let err = plot_map(&dir.path().join("bad.png"), &p).unwrap_err();
        assert!(matches!(err, PlotError::InvalidInput { .. }), "{err}");
    }

    #[test]
    fn one_by_one_map_plots() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("one.png");
        plot_map(&path, &map(1, 1, &[(0, 0, 2500.0)])).unwrap();
        assert_eq!(png_info(&path).0, MAP_SIZE_PX.0);
        let mut p = map(1, 1, &[(0, 0, 2500.0)]);
        p.pixel_size_m = None;
        plot_map(&path, &p).unwrap();
    }

    #[test]
    fn all_nan_map_is_a_grey_image() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("nan.png");
        let cells: Vec<_> = (0..4).map(|c| (c, 0, f64::NAN)).collect();
        plot_map(&path, &map(4, 3, &cells)).unwrap();
        assert_eq!(png_info(&path).1, MAP_SIZE_PX.1);
        let path = dir.path().join("none.png");
        plot_map(&path, &map(4, 3, &[])).unwrap();
        assert!(path.exists());
    }

    #[test]
    fn extreme_aspect_ratios_plot() {
        let dir = tempfile::tempdir().unwrap();
        let cells = gradient(200, 1);
        plot_map(&dir.path().join("wide.png"), &map(200, 1, &cells)).unwrap();
        let cells = gradient(1, 200);
        plot_map(&dir.path().join("tall.png"), &map(1, 200, &cells)).unwrap();
    }

    #[test]
    fn bad_grids_are_errors() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.png");
        let err = plot_map(&path, &map(0, 3, &[])).unwrap_err();
        assert!(matches!(err, PlotError::InvalidInput { .. }), "{err}");
        let err = plot_map(&path, &map(2, 2, &[(2, 0, 1.0)])).unwrap_err();
        assert!(err.to_string().contains("outside"), "{err}");
        assert!(err.to_string().contains("bad.png"), "{err}");
        let err = plot_map(&path, &map(usize::MAX, 2, &[])).unwrap_err();
        assert!(matches!(err, PlotError::InvalidInput { .. }), "{err}");
        let mut p = map(2, 2, &[]);
        p.scale = f64::NAN;
        assert!(plot_map(&path, &p).is_err());
        let mut p = map(2, 2, &[]);
        p.pixel_size_m = Some((0.0, 1e-6));
        assert!(plot_map(&path, &p).is_err());
        assert!(!path.exists());
    }

    #[test]
    fn overflowing_values_are_errors_not_hangs() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("huge.png");
        let cells = [(0, 0, -1e308), (1, 0, 1e308)];
        let mut p = map(2, 1, &cells);
        p.scale = 1.0;
        let err = plot_map(&path, &p).unwrap_err();
        assert!(matches!(err, PlotError::InvalidInput { .. }), "{err}");
        let mut p = map(2, 1, &[]);
        p.pixel_size_m = Some((1e305, 1.0));
        assert!(plot_map(&path, &p).is_err());
    }

    #[test]
    fn viridis_ends_and_percentile() {
        assert_eq!(viridis(0.0), RGBColor(68, 1, 84));
        assert_eq!(viridis(1.0), RGBColor(253, 231, 37));
        assert_eq!(viridis(f64::NAN), RGBColor(68, 1, 84));
        assert_eq!(viridis(2.0), RGBColor(253, 231, 37));
        let v: Vec<f64> = (0..=100).map(f64::from).collect();
        assert!((percentile(&v, 0.02) - 2.0).abs() < 1e-12);
        assert!((percentile(&v, 0.98) - 98.0).abs() < 1e-12);
        assert_eq!(percentile(&[5.0], 0.98), 5.0);
    }
}
