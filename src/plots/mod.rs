//! PNG plots: one force curve with its fit, and one fitted parameter over a
//! force map.
//!
//! This module is self-contained: plain slices in, PNG files out. It knows
//! nothing else of afmfit. Inputs are in SI units (m, N, Pa, ...); the plots
//! show convenient units (µm, nN, pN; a caller-given scale for maps).
//!
//! - [`plot_curve`]: force vs indentation with the model, and a residual
//!   panel below ([`CurvePlot`]);
//! - [`plot_map`]: a heat map with a colour bar ([`MapPlot`]).
//!
//! Text is drawn with the DejaVu Sans font embedded in the binary
//! (`assets/DejaVuSans.ttf`, DejaVu Fonts License, ~760 kB), so no system
//! fonts are needed; glyphs are placed by this module (see `text.rs`: the
//! plotters 0.3.7 `ab_glyph` layout ignores side bearings). Each PNG is
//! rendered to a temporary file next to the target and renamed into place,
//! so a failed plot never leaves a half-written file at `path`, and `path`
//! may have any extension. The functions are safe to call from several
//! threads at once.
//!
//! ```no_run
//! use afmfit::plots::{plot_curve, CurvePlot};
//! # fn main() -> Result<(), afmfit::plots::PlotError> {
//! let delta = [-1e-7, 0.0, 1e-7, 2e-7];
//! let force = [0.0, 0.0, 1e-10, 3e-10];
//! let model = [0.0, 0.0, 1.1e-10, 2.9e-10];
//! plot_curve(
//!     std::path::Path::new("curve.png"),
//!     &CurvePlot {
//!         title: "example",
//!         subtitle: "",
//!         indentation_m: &delta,
//!         force_N: &force,
//!         model_N: &model,
//!         fit_range_m: Some((0.0, 2e-7)),
//!     },
//! )?;
//! # Ok(())
//! # }
//! ```

mod curve;
mod map;
mod text;

pub use curve::{plot_curve, plot_curve_sized, CurvePlot, CURVE_SIZE_PX};
pub use map::{plot_map, plot_map_sized, ColourRange, MapPlot, MAP_SIZE_PX};

use plotters::coord::ranged1d::BoldPoints;
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::error::Error;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::OnceLock;
use text::{Anchor, Dir};

/// Why a plot could not be written. Every variant names the target file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PlotError {
    /// Nothing plottable: empty input, or no finite sample.
    #[error("{path}: nothing to plot: {reason}", path = .path.display())]
    NoData {
        /// The PNG that was not written.
        path: PathBuf,
        /// What was missing.
        reason: String,
    },
    /// Inconsistent or out-of-range input (lengths differ, a cell outside
    /// the grid, a zero-sized grid, an unusable size or scale, ...).
    #[error("{path}: invalid plot input: {reason}", path = .path.display())]
    InvalidInput {
        /// The PNG that was not written.
        path: PathBuf,
        /// What is wrong with the input.
        reason: String,
    },
    /// The embedded font could not be registered with plotters or parsed.
    #[error("{path}: the embedded font (assets/DejaVuSans.ttf) could not be loaded", path = .path.display())]
    Font {
        /// The PNG that was not written.
        path: PathBuf,
    },
    /// Drawing or PNG encoding failed (includes I/O errors while writing the
    /// temporary file, e.g. a missing directory).
    #[error("{path}: rendering failed: {reason}", path = .path.display())]
    Render {
        /// The PNG that was not written.
        path: PathBuf,
        /// The plotters / image error, as text.
        reason: String,
    },
    /// The rendered temporary file could not be moved to `path`.
    #[error("{path}: could not move the rendered PNG into place: {source}", path = .path.display())]
    Io {
        /// The PNG that was not written.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
}

impl PlotError {
    fn no_data(path: &Path, reason: impl Into<String>) -> Self {
        Self::NoData {
            path: path.to_path_buf(),
            reason: reason.into(),
        }
    }

    fn invalid(path: &Path, reason: impl Into<String>) -> Self {
        Self::InvalidInput {
            path: path.to_path_buf(),
            reason: reason.into(),
        }
    }
}

/// The embedded font (DejaVu Sans 2.37, DejaVu Fonts License).
const FONT_BYTES: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");

/// Family name the embedded font is registered under. "sans-serif" is what
/// plotters uses for any text without an explicit font, so defaults render
/// too.
const FONT: &str = "sans-serif";

/// Registers the embedded font once per process and parses its metrics;
/// `false` if either failed.
fn font_ready() -> bool {
    static READY: OnceLock<bool> = OnceLock::new();
    *READY.get_or_init(|| {
        plotters::style::register_font(FONT, FontStyle::Normal, FONT_BYTES).is_ok()
            && text::metrics().is_some()
    })
}

/// The drawing area every renderer gets: the whole PNG.
type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;

/// What renderers return: any plotters error, boxed.
type DrawResult<T = ()> = Result<T, Box<dyn Error>>;

/// A chart with f64 axes on the PNG.
type Chart<'a, 'b> =
    ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// Tick mark length, px.
const TICK: i32 = 5;
/// Gap between tick marks, tick labels and axis labels, px.
const GAP: i32 = 5;
/// Font sizes, px (even, see `text`).
const TITLE_SIZE: u32 = 22;
const SUBTITLE_SIZE: u32 = 16;
const DESC_SIZE: u32 = 16;
const LABEL_SIZE: u32 = 14;

/// Line height of text at `size` px: plotters' size is ascender−descender.
fn line_h(size: u32) -> i32 {
    size as i32
}

/// The tick values plotters' mesh uses for `n` labels, with their pixel
/// positions, inside the plotting area.
fn ticks(c: &Chart, n: usize, x_axis: bool) -> Vec<(f64, i32)> {
    let (xr, yr) = c.plotting_area().get_pixel_range();
    let spec = c.as_coord_spec();
    let (x0, y0) = (c.x_range().start, c.y_range().start);
    if x_axis {
        spec.x_spec()
            .key_points(BoldPoints(n))
            .into_iter()
            .map(|v| (v, c.backend_coord(&(v, y0)).0))
            .filter(|&(_, p)| p >= xr.start && p <= xr.end)
            .collect()
    } else {
        spec.y_spec()
            .key_points(BoldPoints(n))
            .into_iter()
            .map(|v| (v, c.backend_coord(&(x0, v)).1))
            .filter(|&(_, p)| p >= yr.start && p <= yr.end)
            .collect()
    }
}

/// Draws x tick labels under the plotting area and, if `desc` is not empty,
/// the axis label under them.
fn x_labels(
    root: &Area,
    c: &Chart,
    n: usize,
    fmt: &dyn Fn(f64) -> String,
    desc: &str,
) -> DrawResult {
    let (xr, yr) = c.plotting_area().get_pixel_range();
    let y = yr.end + TICK + GAP;
    for (v, px) in ticks(c, n, true) {
        text::draw(
            root,
            &fmt(v),
            (px, y),
            LABEL_SIZE,
            text::TOP_CENTER,
            Dir::Right,
            &BLACK,
        )?;
    }
    if !desc.is_empty() {
        let y = y + line_h(LABEL_SIZE) + GAP;
        text::draw(
            root,
            desc,
            ((xr.start + xr.end) / 2, y),
            DESC_SIZE,
            text::TOP_CENTER,
            Dir::Right,
            &BLACK,
        )?;
    }
    Ok(())
}

/// Draws y tick labels left (or right) of the plotting area; returns the
/// width of the widest label, px (for [`y_desc`]).
fn y_labels(
    root: &Area,
    c: &Chart,
    n: usize,
    fmt: &dyn Fn(f64) -> String,
    right: bool,
) -> DrawResult<f64> {
    let (xr, _) = c.plotting_area().get_pixel_range();
    let mut widest = 0.0_f64;
    for (v, py) in ticks(c, n, false) {
        let label = fmt(v);
        widest = widest.max(text::width(&label, f64::from(LABEL_SIZE)));
        let (x, anchor) = if right {
            (xr.end + TICK + GAP, text::CENTER_LEFT)
        } else {
            (xr.start - TICK - GAP, text::CENTER_RIGHT)
        };
        text::draw(
            root,
            &label,
            (x, py),
            LABEL_SIZE,
            anchor,
            Dir::Right,
            &BLACK,
        )?;
    }
    Ok(widest)
}

/// Draws the rotated y-axis label `desc`, centred on the plotting area,
/// beyond tick labels `labels_w` px wide.
fn y_desc(root: &Area, c: &Chart, desc: &str, labels_w: f64, right: bool) -> DrawResult {
    use plotters::style::text_anchor::{HPos, VPos};
    let (xr, yr) = c.plotting_area().get_pixel_range();
    let off = TICK + 2 * GAP + labels_w.ceil() as i32 + 2;
    let (x, across) = if right {
        (xr.end + off, VPos::Top)
    } else {
        (xr.start - off, VPos::Bottom)
    };
    let anchor = Anchor {
        along: HPos::Center,
        across,
    };
    let at = (x, (yr.start + yr.end) / 2);
    text::draw(root, desc, at, DESC_SIZE, anchor, Dir::Up, &BLACK)?;
    Ok(())
}

/// A 1-px black box just outside the plotting area, on the same pixels as
/// the axes plotters draws (left and bottom, where a label area exists).
fn frame(root: &Area, c: &Chart) -> DrawResult {
    let (xr, yr) = c.plotting_area().get_pixel_range();
    root.draw(&Rectangle::new(
        [(xr.start - 1, yr.start - 1), (xr.end, yr.end)],
        BLACK.stroke_width(1),
    ))?;
    Ok(())
}

/// A formatter for plotters' mesh that prints nothing (labels are drawn by
/// `x_labels` / `y_labels`; the mesh still draws the tick marks).
fn no_label(_: &f64) -> String {
    String::new()
}

/// Renders `draw` into a temporary PNG next to `path`, then renames it to
/// `path`. On any failure the temporary file is removed.
fn write_png(
    path: &Path,
    size_px: (u32, u32),
    draw: impl FnOnce(&Area<'_>) -> DrawResult,
) -> Result<(), PlotError> {
    if !font_ready() {
        return Err(PlotError::Font {
            path: path.to_path_buf(),
        });
    }
    let tmp = temp_path(path)?;
    let rendered = {
        let root = BitMapBackend::new(&tmp, size_px).into_drawing_area();
        draw(&root).and_then(|()| root.present().map_err(Into::into))
        // `root` is dropped here; on error its drop may still write `tmp`.
    };
    if let Err(e) = rendered {
        let _ = std::fs::remove_file(&tmp);
        return Err(PlotError::Render {
            path: path.to_path_buf(),
            reason: e.to_string(),
        });
    }
    std::fs::rename(&tmp, path).map_err(|source| {
        let _ = std::fs::remove_file(&tmp);
        PlotError::Io {
            path: path.to_path_buf(),
            source,
        }
    })
}

/// A unique sibling of `path` ending in `.png` (the encoder picks the format
/// from the extension).
fn temp_path(path: &Path) -> Result<PathBuf, PlotError> {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let name = path
        .file_name()
        .ok_or_else(|| PlotError::invalid(path, "the path has no file name"))?;
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let tmp_name = format!(
        ".{}.{}-{}.tmp.png",
        name.to_string_lossy(),
        std::process::id(),
        n
    );
    Ok(path.with_file_name(tmp_name))
}

/// Checks a requested image size against a minimum.
fn check_size(path: &Path, size_px: (u32, u32), min: (u32, u32)) -> Result<(), PlotError> {
    let (w, h) = size_px;
    if w < min.0 || h < min.1 || w > 16_384 || h > 16_384 {
        return Err(PlotError::invalid(
            path,
            format!(
                "image size {w}×{h} px is outside {}×{} ..= 16384×16384 px",
                min.0, min.1
            ),
        ));
    }
    Ok(())
}

/// Formats a tick value with a precision fitting an axis spanning `span`,
/// without trailing zeros, with a proper minus sign (U+2212) and never
/// "−0". Axes beyond 10⁶ or with steps below 10⁻⁶ use `1.5e7`-style labels.
fn fmt_tick(v: f64, span: f64) -> String {
    let sane = span.is_finite() && span > 0.0;
    let big = v.abs().max(if sane { span } else { 0.0 });
    let mut s = if big >= 1e6 || (sane && span < 1e-5) {
        let mant_digits = if sane && v != 0.0 {
            (v.abs().log10().floor() - span.log10().floor() + 1.0).clamp(1.0, 6.0) as usize
        } else {
            2
        };
        let e = format!("{v:.mant_digits$e}");
        match e.split_once('e') {
            Some((m, x)) => format!("{}e{x}", trim_zeros(m)),
            None => e,
        }
    } else {
        let decimals = if sane {
            (2.0 - span.log10().floor()).clamp(0.0, 9.0) as usize
        } else {
            3
        };
        trim_zeros(&format!("{v:.decimals$}")).to_owned()
    };
    if s == "-0" || s.starts_with("-0e") {
        s = "0".to_owned();
    }
    if v == 0.0 {
        s = "0".to_owned();
    }
    match s.strip_prefix('-') {
        Some(rest) => format!("\u{2212}{rest}"),
        None => s,
    }
}

/// "1.500" → "1.5", "2.0" → "2", "10" → "10".
fn trim_zeros(s: &str) -> &str {
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.')
    } else {
        s
    }
}

/// `[lo, hi]` widened by `frac` of its span on each side; a degenerate
/// range gets a width of its own.
fn padded(lo: f64, hi: f64, frac: f64) -> (f64, f64) {
    let span = hi - lo;
    let scale = lo.abs().max(hi.abs());
    if span.is_nan() || span <= 1e-9 * scale || span < 1e-100 {
        let d = if scale > 0.0 { 0.1 * scale } else { 1.0 };
        (lo - d, hi + d)
    } else {
        (lo - frac * span, hi + frac * span)
    }
}

/// Min and max of finite values, `None` if there is none.
fn finite_min_max(values: impl IntoIterator<Item = f64>) -> Option<(f64, f64)> {
    values
        .into_iter()
        .filter(|v| v.is_finite())
        .fold(None, |acc, v| match acc {
            None => Some((v, v)),
            Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
        })
}

#[cfg(test)]
mod test_util {
    use std::path::Path;

    /// Checks the PNG signature and returns (width, height) from IHDR and
    /// the file size in bytes.
    pub fn png_info(path: &Path) -> (u32, u32, usize) {
        let bytes = std::fs::read(path).unwrap();
        assert!(bytes.len() > 33, "too short for a PNG");
        assert_eq!(
            &bytes[..8],
            &[0x89, b'P', b'N', b'G', 0x0D, 0x0A, 0x1A, 0x0A],
            "PNG signature"
        );
        // First chunk: length (4), type "IHDR" (4), width (4), height (4).
        assert_eq!(&bytes[8..12], &[0, 0, 0, 13], "IHDR length");
        assert_eq!(&bytes[12..16], b"IHDR");
        let w = u32::from_be_bytes([bytes[16], bytes[17], bytes[18], bytes[19]]);
        let h = u32::from_be_bytes([bytes[20], bytes[21], bytes[22], bytes[23]]);
        (w, h, bytes.len())
    }

    /// No `.tmp.png` leftovers in `dir`.
    pub fn assert_no_temp_files(dir: &Path) {
        for e in std::fs::read_dir(dir).unwrap() {
            let name = e.unwrap().file_name();
            let name = name.to_string_lossy();
            assert!(!name.ends_with(".tmp.png"), "leftover {name}");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tick_format() {
        assert_eq!(fmt_tick(0.30000000000000004, 0.9), "0.3");
        assert_eq!(fmt_tick(-0.0, 1.0), "0");
        assert_eq!(fmt_tick(-0.2, 1.0), "\u{2212}0.2");
        assert_eq!(fmt_tick(250.0, 600.0), "250");
        assert_eq!(fmt_tick(1.5, 3.0), "1.5");
        assert_eq!(fmt_tick(2e7, 5e7), "2e7");
        assert_eq!(fmt_tick(-1.5e307, 2e307), "\u{2212}1.5e307");
        assert_eq!(fmt_tick(0.0, 2e307), "0");
        assert_eq!(fmt_tick(3e-7, 1e-6), "3e-7");
    }

    #[test]
    fn padding_degenerate() {
        assert_eq!(padded(0.0, 0.0, 0.05), (-1.0, 1.0));
        let (lo, hi) = padded(2.0, 2.0, 0.05);
        assert!(lo < 2.0 && hi > 2.0);
        let (lo, hi) = padded(0.0, 10.0, 0.1);
        assert!((lo + 1.0).abs() < 1e-12 && (hi - 11.0).abs() < 1e-12);
    }

    #[test]
    fn font_registers() {
        assert!(font_ready());
    }

    #[test]
    fn concurrent_plots() {
        let dir = tempfile::tempdir().unwrap();
        let handles: Vec<_> = (0..4)
            .map(|i| {
                let path = dir.path().join(format!("c{i}.png"));
                std::thread::spawn(move || {
                    let d: Vec<f64> = (0..100).map(|k| f64::from(k) * 1e-8).collect();
                    let f: Vec<f64> = d.iter().map(|x| x * 1e-3).collect();
                    let p = CurvePlot {
                        title: "t",
                        subtitle: "s",
                        indentation_m: &d,
                        force_N: &f,
                        model_N: &f,
                        fit_range_m: None,
                    };
                    plot_curve(&path, &p)
                })
            })
            .collect();
        for h in handles {
            h.join().unwrap().unwrap();
        }
        test_util::assert_no_temp_files(dir.path());
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 4);
    }

    #[test]
    fn no_file_name_is_an_error() {
        let err = temp_path(Path::new("/")).unwrap_err();
        assert!(matches!(err, PlotError::InvalidInput { .. }));
    }
}
