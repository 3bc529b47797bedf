//! Force curve with its fit and residuals.

use super::text::{self, Dir};
use super::{
    check_size, finite_min_max, fmt_tick, frame, line_h, no_label, padded, write_png, x_labels,
    y_desc, y_labels, Chart, PlotError, LABEL_SIZE, SUBTITLE_SIZE, TICK, TITLE_SIZE,
};
use plotters::prelude::*;
use std::path::Path;

/// Default PNG size of [`plot_curve`], (width, height) in pixels.
pub const CURVE_SIZE_PX: (u32, u32) = (900, 700);

/// Smallest size [`plot_curve_sized`] accepts, (width, height) in pixels.
const MIN_SIZE_PX: (u32, u32) = (400, 300);

const MEASURED: RGBColor = RGBColor(31, 119, 180);
const MODEL: RGBColor = RGBColor(214, 39, 40);
const SHADE: RGBColor = RGBColor(255, 240, 205);
const GRID: RGBColor = RGBColor(225, 225, 225);

/// One force curve and its fit, for a PNG.
///
/// `indentation_m`, `force_N` and `model_N` are parallel slices (same length,
/// sample `i` of each belongs together); they need not be sorted. A sample
/// whose indentation or force is NaN/±inf is skipped; a non-finite model
/// value only drops that sample from the model line and the residuals.
#[allow(non_snake_case)]
#[derive(Debug, Clone, Copy)]
pub struct CurvePlot<'a> {
    /// First line above the plot, e.g. `"spot3.jpk-force #0 — kvm"`.
    pub title: &'a str,
    /// Second, smaller line, e.g. `"Eapp 29.96 kPa, η 7.53 Pa·s, rms 26.7 pN"`;
    /// may be empty.
    pub subtitle: &'a str,
    /// x: indentation δ = contact point − tip position, in m (negative
    /// before contact). Shown in µm.
    pub indentation_m: &'a [f64],
    /// Measured force, in N. Shown in nN.
    pub force_N: &'a [f64],
    /// Fitted model force at the same points, in N (same length). Shown in
    /// nN; residuals (measured − model) in pN.
    pub model_N: &'a [f64],
    /// Indentation range `(start, end)` used by the fit, in m (either order);
    /// shaded in both panels. `None`, or a non-finite bound, shades nothing.
    pub fit_range_m: Option<(f64, f64)>,
}

/// Writes `p` as a PNG of [`CURVE_SIZE_PX`] (900×700 px) to `path`.
///
/// Top panel (about 2/3 of the height): force (nN) vs indentation δ (µm),
/// measured samples as small points, the model as a line, the fit range
/// shaded, with a legend. Bottom panel (about 1/3): residuals measured −
/// model (pN) vs the same indentation axis, with a zero line. Title and
/// subtitle above. Axis labels "indentation δ (µm)", "force (nN)",
/// "residual (pN)".
///
/// When the contact region is a small part of the curve (a real
/// instrument's long baseline: δ from −4.75 to +0.13 µm), both panels zoom
/// on it: δ from a little before the contact point (δ = 0) to the maximum
/// indentation (before contact: as much as the fit range covers there,
/// between 10 % and 50 % of the maximum indentation), with the whole
/// curve as an inset in the top panel's upper left corner, the zoomed
/// window marked on it by a box (the inset only when the force panel is
/// at least 500 × 250 px, as at the default size).
///
/// NaN/±inf samples are skipped (see [`CurvePlot`]). The file is written
/// atomically (temporary file + rename); any extension is fine.
///
/// # Errors
/// [`PlotError::InvalidInput`] if the three slices differ in length,
/// [`PlotError::NoData`] if they are empty or no sample has a finite
/// indentation and force, [`PlotError::Render`] / [`PlotError::Io`] if
/// drawing or writing fails (e.g. the directory does not exist). Never
/// panics on any input.
pub fn plot_curve(path: &Path, p: &CurvePlot) -> Result<(), PlotError> {
    plot_curve_sized(path, p, CURVE_SIZE_PX)
}

/// [`plot_curve`] with an explicit PNG size `(width, height)` in pixels
/// (at least 400×300, at most 16384×16384). Font sizes and margins are
/// fixed in pixels, so large sizes give relatively small text.
///
/// # Errors
/// As [`plot_curve`], plus [`PlotError::InvalidInput`] for a size out of
/// range.
pub fn plot_curve_sized(path: &Path, p: &CurvePlot, size_px: (u32, u32)) -> Result<(), PlotError> {
    check_size(path, size_px, MIN_SIZE_PX)?;
    let data = CurveData::new(path, p)?;
    write_png(path, size_px, |root| draw(root, p, &data, size_px))
}

/// Least pre-contact part of the zoomed panels, as a fraction of the
/// maximum indentation: enough baseline to see the contact point.
const BEFORE_MIN: f64 = 0.1;
/// Most pre-contact part of the zoomed panels, as a fraction of the
/// maximum indentation (a fit range reaching further back is shown whole
/// in the inset only).
const BEFORE_MAX: f64 = 0.5;
/// The panels zoom only when the zoomed span is below this fraction of the
/// whole curve's.
const ZOOM_BELOW: f64 = 0.6;

/// The indentation range `(start, end)`, m, the force and residual panels
/// show when they zoom on the contact region; `None` for the whole curve.
///
/// `data_m` is the (min, max) indentation of the samples, m; `fit_m` the
/// fit range, m, ascending, if any. Zoomed: from the contact point (δ = 0)
/// back by the fit range's pre-contact part, at least 10 % and at most
/// 50 % of the maximum indentation (never past the first sample), to the
/// maximum indentation. Only when that is below 60 % of the whole span and
/// the curve reaches contact (maximum indentation > 0); so a fit range
/// relative to the contact point that starts less than half the maximum
/// indentation before contact is shown whole.
pub(super) fn zoom_range_m(data_m: (f64, f64), fit_m: Option<(f64, f64)>) -> Option<(f64, f64)> {
    let (lo, hi) = data_m;
    if !(lo.is_finite() && hi.is_finite()) || hi <= 0.0 || hi <= lo {
        return None;
    }
    let pre = fit_m.map_or(f64::INFINITY, |(a, _)| -a);
    let before = if pre.is_nan() {
        BEFORE_MAX * hi
    } else {
        pre.clamp(BEFORE_MIN * hi, BEFORE_MAX * hi)
    };
    let z = ((-before).max(lo), hi);
    (z.1 - z.0 < ZOOM_BELOW * (hi - lo)).then_some(z)
}

/// The whole curve, drawn as an inset when the panels zoom.
struct Inset {
    /// Axis ranges, µm and nN.
    x: (f64, f64),
    y: (f64, f64),
    /// Fit range in µm, clipped to `x`, if any.
    fit_um: Option<(f64, f64)>,
}

/// The finite samples in display units (µm, nN, pN) and the axis ranges.
struct CurveData {
    /// (δ µm, F nN), finite.
    measured: Vec<(f64, f64)>,
    /// (δ µm, model nN), finite, sorted by δ.
    model: Vec<(f64, f64)>,
    /// (δ µm, residual pN), finite.
    residual: Vec<(f64, f64)>,
    /// Fit range in µm, clipped to the x axis, if any.
    fit_um: Option<(f64, f64)>,
    /// Axis ranges of the panels (zoomed or not): δ µm, F nN, residual pN.
    x: (f64, f64),
    y: (f64, f64),
    r: (f64, f64),
    /// The whole curve, when the panels zoom.
    inset: Option<Inset>,
}

impl CurveData {
    fn new(path: &Path, p: &CurvePlot) -> Result<Self, PlotError> {
        let n = p.indentation_m.len();
        if p.force_N.len() != n || p.model_N.len() != n {
            return Err(PlotError::invalid(
                path,
                format!(
                    "slice lengths differ: indentation {n}, force {}, model {}",
                    p.force_N.len(),
                    p.model_N.len()
                ),
            ));
        }
        if n == 0 {
            return Err(PlotError::no_data(path, "the curve has no samples"));
        }
        let mut measured = Vec::with_capacity(n);
        let mut model = Vec::with_capacity(n);
        let mut residual = Vec::with_capacity(n);
        let mut data_m = None::<(f64, f64)>;
        for ((&d, &f), &m) in p.indentation_m.iter().zip(p.force_N).zip(p.model_N) {
            let x = d * 1e6;
            if !x.is_finite() {
                continue;
            }
            let (f_nn, m_nn, r_pn) = (f * 1e9, m * 1e9, (f - m) * 1e12);
            if f_nn.is_finite() {
                measured.push((x, f_nn));
                data_m = Some(data_m.map_or((d, d), |(a, b)| (a.min(d), b.max(d))));
            }
            if m_nn.is_finite() {
                model.push((x, m_nn));
            }
            if f_nn.is_finite() && m_nn.is_finite() && r_pn.is_finite() {
                residual.push((x, r_pn));
            }
        }
        let Some(data_m) = data_m else {
            return Err(PlotError::no_data(
                path,
                format!("none of the {n} samples has a finite indentation and force"),
            ));
        };
        model.sort_by(|a, b| a.0.total_cmp(&b.0));
        let fit_m = p
            .fit_range_m
            .filter(|(a, b)| a.is_finite() && b.is_finite())
            .map(|(a, b)| (a.min(b), a.max(b)));

        // The whole curve; `measured` is non-empty and finite, so these
        // are `Some`.
        let all = || measured.iter().chain(&model);
        let (x0, x1) = finite_min_max(all().map(|s| s.0)).unwrap_or((0.0, 1.0));
        let (y0, y1) = finite_min_max(all().map(|s| s.1)).unwrap_or((0.0, 1.0));
        let whole_x = padded(x0, x1, 0.02);
        let whole_y = padded(y0, y1, 0.06);
        let zoom = zoom_range_m(data_m, fit_m);
        // The inset's force axis is the measured data's: a model fitted near
        // the contact can extrapolate far off along a long baseline (a
        // fitted tilt), and would squash the curve into a line.
        let inset_y = finite_min_max(measured.iter().map(|s| s.1))
            .map_or(whole_y, |(a, b)| padded(a, b, 0.08));
        let (x, y, within) = match zoom {
            Some((a, b)) => {
                let (a, b) = (a * 1e6, b * 1e6);
                let x = padded(a, b, 0.02);
                let inside = move |v: f64| v >= x.0 && v <= x.1;
                let (y0, y1) =
                    finite_min_max(all().filter(|s| inside(s.0)).map(|s| s.1)).unwrap_or((y0, y1));
                (x, padded(y0, y1, 0.06), x)
            }
            None => (whole_x, whole_y, whole_x),
        };
        let rmax = residual
            .iter()
            .filter(|s| s.0 >= within.0 && s.0 <= within.1)
            .fold(0.0_f64, |a, s| a.max(s.1.abs()));
        let r = if rmax > 0.0 {
            (-1.12 * rmax, 1.12 * rmax)
        } else {
            (-1.0, 1.0)
        };
        let bounds = [x, y, r, whole_x, whole_y, inset_y];
        if bounds
            .iter()
            .any(|a| !(a.0.is_finite() && a.1.is_finite() && (a.1 - a.0).is_finite()))
        {
            return Err(PlotError::invalid(
                path,
                "values too large to plot (axis range overflows f64)",
            ));
        }
        let clip = |axis: (f64, f64)| {
            fit_m.and_then(|(a, b)| {
                let (lo, hi) = ((a * 1e6).max(axis.0), (b * 1e6).min(axis.1));
                (lo < hi).then_some((lo, hi))
            })
        };
        let inset = zoom.map(|_| Inset {
            x: whole_x,
            y: inset_y,
            fit_um: clip(whole_x),
        });
        Ok(Self {
            fit_um: clip(x),
            measured,
            model,
            residual,
            x,
            y,
            r,
            inset,
        })
    }

    /// True when δ (µm) is on the panels' x axis.
    fn on_x(&self, x: f64) -> bool {
        x >= self.x.0 && x <= self.x.1
    }
}

fn draw(
    root: &super::Area<'_>,
    p: &CurvePlot,
    d: &CurveData,
    (w, h): (u32, u32),
) -> super::DrawResult {
    root.fill(&WHITE)?;
    let cx = (w / 2) as i32;
    let max_w = f64::from(w) - 24.0;
    text::draw(
        root,
        &text::fit(p.title, f64::from(TITLE_SIZE), max_w),
        (cx, 12),
        TITLE_SIZE,
        text::TOP_CENTER,
        Dir::Right,
        &BLACK,
    )?;
    let mut header_h = 12 + line_h(TITLE_SIZE) + 10;
    if !p.subtitle.is_empty() {
        text::draw(
            root,
            &text::fit(p.subtitle, f64::from(SUBTITLE_SIZE), max_w),
            (cx, header_h - 4),
            SUBTITLE_SIZE,
            text::TOP_CENTER,
            Dir::Right,
            &BLACK,
        )?;
        header_h += line_h(SUBTITLE_SIZE) + 6;
    }
    let header_h = header_h as u32;

    // Shared horizontal layout, so both panels have the same x pixels.
    let (m_left, m_right, y_area) = (10, 28, 80);
    let x_area = 56;
    let body_h = h - header_h;
    // Split so the plotting areas are about 2 : 1.
    let top_h = (body_h.saturating_sub(x_area) * 2 / 3).max(1);
    let (_, body) = root.split_vertically(header_h);
    let (top, bottom) = body.split_vertically(top_h);

    let (x_span, y_span, r_span) = (d.x.1 - d.x.0, d.y.1 - d.y.0, d.r.1 - d.r.0);
    let fx = move |v: f64| fmt_tick(v, x_span);
    let fy = move |v: f64| fmt_tick(v, y_span);
    let fr = move |v: f64| fmt_tick(v, r_span);
    let (nx, ny, nr) = (10, 8, 5);

    // --- top: force vs indentation ---
    let mut c = ChartBuilder::on(&top)
        .margin_left(m_left)
        .margin_right(m_right)
        .margin_top(4)
        .margin_bottom(10)
        .x_label_area_size(0)
        .y_label_area_size(y_area)
        .build_cartesian_2d(d.x.0..d.x.1, d.y.0..d.y.1)?;
    if let Some(fit) = d.fit_um {
        shade(root, &c, fit)?;
    }
    c.configure_mesh()
        .x_labels(nx)
        .y_labels(ny)
        .x_label_formatter(&no_label)
        .y_label_formatter(&no_label)
        .set_all_tick_mark_size(TICK)
        .bold_line_style(GRID)
        .max_light_lines(0)
        .draw()?;
    c.draw_series(
        d.measured
            .iter()
            .filter(|s| d.on_x(s.0))
            .map(|&(x, y)| Circle::new((x, y), 2, MEASURED.mix(0.55).filled())),
    )?;
    if !d.model.is_empty() {
        c.draw_series(LineSeries::new(
            d.model.iter().copied().filter(|s| d.on_x(s.0)),
            MODEL.stroke_width(2),
        ))?;
    }
    frame(root, &c)?;
    let w_top = y_labels(root, &c, ny, &fy, false)?;
    let inset_right = match &d.inset {
        Some(inset) => draw_inset(root, &c, d, inset)?,
        None => None,
    };
    let legend_x = inset_right.unwrap_or(c.plotting_area().get_pixel_range().0.start) + 12;
    legend(root, &c, legend_x, d.fit_um.is_some(), !d.model.is_empty())?;
    let top_chart = c;

    // --- bottom: residuals ---
    let mut c = ChartBuilder::on(&bottom)
        .margin_left(m_left)
        .margin_right(m_right)
        .margin_top(0)
        .margin_bottom(6)
        .x_label_area_size(x_area)
        .y_label_area_size(y_area)
        .build_cartesian_2d(d.x.0..d.x.1, d.r.0..d.r.1)?;
    if let Some(fit) = d.fit_um {
        shade(root, &c, fit)?;
    }
    c.configure_mesh()
        .x_labels(nx)
        .y_labels(nr)
        .x_label_formatter(&no_label)
        .y_label_formatter(&no_label)
        .set_all_tick_mark_size(TICK)
        .bold_line_style(GRID)
        .max_light_lines(0)
        .draw()?;
    c.draw_series(
        d.residual
            .iter()
            .filter(|s| d.on_x(s.0))
            .map(|&(x, y)| Circle::new((x, y), 2, MEASURED.mix(0.55).filled())),
    )?;
    c.draw_series(std::iter::once(PathElement::new(
        vec![(d.x.0, 0.0), (d.x.1, 0.0)],
        BLACK.stroke_width(1),
    )))?;
    frame(root, &c)?;
    x_labels(root, &c, nx, &fx, "indentation δ (µm)")?;
    let w_bottom = y_labels(root, &c, nr, &fr, false)?;
    // Both axis labels at the same x, beyond the wider tick labels.
    let w_labels = w_top.max(w_bottom);
    y_desc(root, &top_chart, "force (nN)", w_labels, false)?;
    y_desc(root, &c, "residual (pN)", w_labels, false)?;
    Ok(())
}

/// Shades the indentation range `(a, b)` (µm) over the full panel height.
fn shade(root: &super::Area<'_>, c: &Chart, (a, b): (f64, f64)) -> super::DrawResult {
    let (_, yr) = c.plotting_area().get_pixel_range();
    let y = c.y_range().start;
    let (xa, xb) = (c.backend_coord(&(a, y)).0, c.backend_coord(&(b, y)).0);
    root.draw(&Rectangle::new(
        [(xa, yr.start), (xb + 1, yr.end)],
        SHADE.filled(),
    ))?;
    Ok(())
}

/// Font size of the inset's text, px (even).
const INSET_SIZE: u32 = 12;

/// Smallest force panel, px, that gets the inset (the default size's is
/// about 780 × 370).
const INSET_MIN_PANEL: (i32, i32) = (500, 250);

/// Draws the whole curve `s` as an inset in the upper left corner of the
/// force panel `c` (whose zoomed window it marks); returns the inset's
/// right edge, px, or `None` (nothing drawn) when the panel is smaller
/// than [`INSET_MIN_PANEL`].
fn draw_inset(
    root: &super::Area<'_>,
    c: &Chart,
    d: &CurveData,
    s: &Inset,
) -> super::DrawResult<Option<i32>> {
    use plotters::coord::ranged1d::{BoldPoints, Ranged};
    use plotters::coord::types::RangedCoordf64;
    let (xr, yr) = c.plotting_area().get_pixel_range();
    let (pw, ph) = (xr.end - xr.start, yr.end - yr.start);
    if pw < INSET_MIN_PANEL.0 || ph < INSET_MIN_PANEL.1 {
        return Ok(None);
    }
    let (w, h) = (pw * 36 / 100, ph * 42 / 100);
    let (x0, y0) = (xr.start + 12, yr.start + 12);
    let size = INSET_SIZE;
    let lh = line_h(size);
    root.draw(&Rectangle::new(
        [(x0, y0), (x0 + w, y0 + h)],
        WHITE.filled(),
    ))?;
    root.draw(&Rectangle::new(
        [(x0, y0), (x0 + w, y0 + h)],
        RGBColor(170, 170, 170),
    ))?;
    text::draw(
        root,
        "whole curve (δ µm, F nN)",
        (x0 + 8, y0 + 5),
        size,
        text::TOP_LEFT,
        Dir::Right,
        &BLACK,
    )?;
    // Tick values depend only on the range, so the y labels' width is
    // known before the chart is laid out.
    let (nx, ny) = (5, 3);
    let (sx, sy) = (s.x.1 - s.x.0, s.y.1 - s.y.0);
    let fx = move |v: f64| fmt_tick(v, sx);
    let fy = move |v: f64| fmt_tick(v, sy);
    let y_ticks = RangedCoordf64::from(s.y.0..s.y.1).key_points(BoldPoints(ny));
    let label_w = y_ticks
        .iter()
        .map(|&v| text::width(&fy(v), f64::from(size)))
        .fold(0.0, f64::max)
        .ceil() as i32;
    let left = x0 + 8 + label_w + GAP_INSET;
    let top = y0 + 5 + lh + 8;
    let (right, bottom) = (x0 + w - 12, y0 + h - 5 - lh - GAP_INSET);
    let area = root
        .clone()
        .shrink((left, top), ((right - left).max(1), (bottom - top).max(1)));
    let mut ic = ChartBuilder::on(&area).build_cartesian_2d(s.x.0..s.x.1, s.y.0..s.y.1)?;
    if let Some(fit) = s.fit_um {
        shade(root, &ic, fit)?;
    }
    ic.draw_series(
        d.measured
            .iter()
            .map(|&(x, y)| Circle::new((x, y), 1, MEASURED.mix(0.6).filled())),
    )?;
    // The model where it is on the inset's axes, one line per stretch.
    for run in d
        .model
        .chunk_by(|a, b| inside(a.1, s.y) == inside(b.1, s.y))
        .filter(|run| run.first().is_some_and(|p| inside(p.1, s.y)))
    {
        ic.draw_series(LineSeries::new(run.iter().copied(), MODEL.stroke_width(1)))?;
    }
    // The zoomed window of the panels, within the inset's axes.
    let clamp = |v: f64, a: (f64, f64)| v.clamp(a.0, a.1);
    ic.draw_series(std::iter::once(Rectangle::new(
        [
            (clamp(d.x.0, s.x), clamp(d.y.1, s.y)),
            (clamp(d.x.1, s.x), clamp(d.y.0, s.y)),
        ],
        RGBColor(60, 60, 60).stroke_width(1),
    )))?;
    frame(root, &ic)?;
    let (ixr, iyr) = ic.plotting_area().get_pixel_range();
    for (v, px) in super::ticks(&ic, nx, true) {
        text::draw(
            root,
            &fx(v),
            (px, iyr.end + GAP_INSET),
            size,
            text::TOP_CENTER,
            Dir::Right,
            &BLACK,
        )?;
    }
    for (v, py) in super::ticks(&ic, ny, false) {
        text::draw(
            root,
            &fy(v),
            (ixr.start - GAP_INSET, py),
            size,
            text::CENTER_RIGHT,
            Dir::Right,
            &BLACK,
        )?;
    }
    Ok(Some(x0 + w))
}

/// True when `v` is in `[a.0, a.1]`.
fn inside(v: f64, a: (f64, f64)) -> bool {
    v >= a.0 && v <= a.1
}

/// Gap between the inset's axes and its tick labels, px.
const GAP_INSET: i32 = 4;

/// Legend box at the top of the force panel, its left edge at `x0` px.
fn legend(
    root: &super::Area<'_>,
    c: &Chart,
    x0: i32,
    shade: bool,
    model: bool,
) -> super::DrawResult {
    let (_, yr) = c.plotting_area().get_pixel_range();
    let mut rows: Vec<(&str, u8)> = Vec::new();
    if shade {
        rows.push(("fit range", 0));
    }
    rows.push(("measured", 1));
    if model {
        rows.push(("model", 2));
    }
    let size = LABEL_SIZE;
    let row_h = 22;
    let (sw, pad) = (22, 10);
    let text_w = rows
        .iter()
        .map(|r| text::width(r.0, f64::from(size)))
        .fold(0.0, f64::max)
        .ceil() as i32;
    let y0 = yr.start + 12;
    let (bw, bh) = (
        pad + sw + 8 + text_w + pad,
        6 + row_h * rows.len() as i32 + 6,
    );
    root.draw(&Rectangle::new(
        [(x0, y0), (x0 + bw, y0 + bh)],
        WHITE.mix(0.92).filled(),
    ))?;
    root.draw(&Rectangle::new(
        [(x0, y0), (x0 + bw, y0 + bh)],
        RGBColor(170, 170, 170),
    ))?;
    for (i, (label, kind)) in rows.iter().enumerate() {
        let yc = y0 + 6 + row_h * i as i32 + row_h / 2;
        let sx = x0 + pad;
        match kind {
            0 => root.draw(&Rectangle::new(
                [(sx, yc - 7), (sx + sw, yc + 7)],
                SHADE.filled(),
            ))?,
            1 => root.draw(&Circle::new((sx + sw / 2, yc), 3, MEASURED.filled()))?,
            _ => root.draw(&PathElement::new(
                vec![(sx, yc), (sx + sw, yc)],
                MODEL.stroke_width(2),
            ))?,
        }
        text::draw(
            root,
            label,
            (sx + sw + 8, yc),
            size,
            text::CENTER_LEFT,
            Dir::Right,
            &BLACK,
        )?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::super::test_util::{assert_no_temp_files, png_info};
    use super::*;

    /// A Hertz-like curve of `n` points from indentation `start` to `end`
    /// (m), reaching `f_max` (N) at `end`, with a ±20 pN wiggle: (δ m,
    /// measured N, model N).
    fn hertz_like(n: usize, start: f64, end: f64, f_max: f64) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let k = f_max / end.powf(1.5);
        let (mut d, mut f, mut m) = (Vec::new(), Vec::new(), Vec::new());
        for i in 0..n {
            let delta = start + (end - start) * i as f64 / (n - 1) as f64;
            let model = if delta > 0.0 {
                k * delta.powf(1.5)
            } else {
                0.0
            };
            d.push(delta);
            m.push(model);
            f.push(model + 20e-12 * (i as f64 * 0.7).sin());
        }
        (d, f, m)
    }

    /// Hertz-like synthetic curve: −0.3…+0.6 µm, 0…3 nN.
    fn hertz() -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        hertz_like(600, -0.3e-6, 0.6e-6, 3e-9)
    }

    fn plot<'a>(d: &'a [f64], f: &'a [f64], m: &'a [f64]) -> CurvePlot<'a> {
        CurvePlot {
            title: "synthetic #0 — hertz",
            subtitle: "Eapp 1.00 kPa, rms 14.1 pN",
            indentation_m: d,
            force_N: f,
            model_N: m,
            fit_range_m: Some((0.0, 0.6e-6)),
        }
    }

    #[test]
    fn writes_valid_png_of_documented_size() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("curve.png");
        let (d, f, m) = hertz();
        plot_curve(&path, &plot(&d, &f, &m)).unwrap();
        let (w, h, len) = png_info(&path);
        assert_eq!((w, h), CURVE_SIZE_PX);
        assert!(len > 10_000, "PNG only {len} bytes");
        assert_no_temp_files(dir.path());
    }

    #[test]
    fn custom_size_and_any_extension() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("curve.out");
        let (d, f, m) = hertz();
        plot_curve_sized(&path, &plot(&d, &f, &m), (640, 480)).unwrap();
        assert_eq!(png_info(&path).0, 640);
        assert_eq!(png_info(&path).1, 480);
        let err = plot_curve_sized(&path, &plot(&d, &f, &m), (10, 10)).unwrap_err();
        assert!(matches!(err, PlotError::InvalidInput { .. }));
    }

    #[test]
    fn empty_input_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("empty.png");
        let err = plot_curve(&path, &plot(&[], &[], &[])).unwrap_err();
        assert!(matches!(err, PlotError::NoData { .. }), "{err}");
        assert!(err.to_string().contains("empty.png"), "{err}");
        assert!(!path.exists());
    }

    #[test]
    fn all_nan_input_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("nan.png");
        let nan = [f64::NAN; 5];
        let inf = [f64::INFINITY; 5];
        let err = plot_curve(&path, &plot(&nan, &nan, &nan)).unwrap_err();
        assert!(matches!(err, PlotError::NoData { .. }), "{err}");
        let err = plot_curve(&path, &plot(&inf, &[1.0; 5], &[1.0; 5])).unwrap_err();
        assert!(matches!(err, PlotError::NoData { .. }), "{err}");
        assert!(!path.exists());
        assert_no_temp_files(dir.path());
    }

    #[test]
    fn length_mismatch_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.png");
        let err = plot_curve(&path, &plot(&[0.0, 1.0], &[0.0], &[0.0, 1.0])).unwrap_err();
        assert!(matches!(err, PlotError::InvalidInput { .. }), "{err}");
    }

    #[test]
    fn partial_nan_and_degenerate_inputs_plot() {
        let dir = tempfile::tempdir().unwrap();
        let (mut d, mut f, mut m) = hertz();
        d[3] = f64::NAN;
        f[10] = f64::INFINITY;
        m[20] = f64::NAN;
        let path = dir.path().join("holes.png");
        plot_curve(&path, &plot(&d, &f, &m)).unwrap();
        // One sample; all-NaN model; constant force; reversed fit range.
        let path = dir.path().join("one.png");
        let mut p = plot(&[1e-7], &[2e-9], &[f64::NAN]);
        p.fit_range_m = Some((3e-7, -1e-7));
        plot_curve(&path, &p).unwrap();
        let path = dir.path().join("flat.png");
        let p = plot(&[0.0, 1e-7, 2e-7], &[0.0; 3], &[0.0; 3]);
        plot_curve(&path, &p).unwrap();
        assert_no_temp_files(dir.path());
    }

    #[test]
    fn overflowing_values_are_errors_not_hangs() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("huge.png");
        let d = [-1.5e302, 1.5e302];
        let err = plot_curve(&path, &plot(&d, &[0.0, 1e-9], &[0.0, 1e-9])).unwrap_err();
        assert!(matches!(err, PlotError::InvalidInput { .. }), "{err}");
        // Huge or tiny but finite values still plot.
        let d = [-1e301, 1e301];
        plot_curve(&path, &plot(&d, &[0.0, 1e-9], &[0.0, 1e-9])).unwrap();
        let d = [0.0, 1e-300, 2e-300];
        plot_curve(&path, &plot(&d, &[0.0, 1e-310, 2e-310], &[0.0; 3])).unwrap();
    }

    /// Like a JPK curve: a 4.75 µm baseline, then 0.13 µm of indentation
    /// reaching 4 nN.
    fn long_baseline() -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        hertz_like(2000, -4.75e-6, 0.13e-6, 4e-9)
    }

    #[test]
    fn zoom_covers_contact_and_max_indentation_of_a_long_baseline() {
        // A whole-curve fit: the panels show δ from half the maximum
        // indentation before contact to the maximum indentation.
        let data = (-4.75e-6, 0.13e-6);
        let (a, b) = zoom_range_m(data, Some(data)).unwrap();
        assert!((-0.5 * 0.13e-6 - 1e-15..0.0).contains(&a), "{a}");
        assert_eq!(b, 0.13e-6);
        assert!(b - a < 0.05 * (data.1 - data.0));
        // Without a fit range, the same.
        assert_eq!(zoom_range_m(data, None), Some((a, b)));
        // A fit range relative to the contact point (δ −0.05…0.13 µm): shown
        // whole, with the contact point.
        let fit = (-0.05e-6, 0.13e-6);
        let (a, b) = zoom_range_m(data, Some(fit)).unwrap();
        assert!(a <= fit.0 && a <= 0.0 && b >= fit.1, "{a} {b}");
        // A fit range starting in contact: at least 10 % of δ_max before 0.
        let (a, _) = zoom_range_m(data, Some((0.02e-6, 0.1e-6))).unwrap();
        assert!((a + 0.013e-6).abs() < 1e-15, "{a}");
        // NaN bounds are treated as no fit range.
        assert_eq!(
            zoom_range_m(data, Some((f64::NAN, 0.1e-6))),
            zoom_range_m(data, None)
        );
    }

    #[test]
    fn no_zoom_when_contact_fills_the_curve_or_is_never_reached() {
        // The synthetic curves: 0.3 µm baseline, 0.6 µm indentation.
        assert_eq!(
            zoom_range_m((-0.3e-6, 0.6e-6), Some((-0.3e-6, 0.6e-6))),
            None
        );
        // No contact, degenerate or non-finite data.
        assert_eq!(zoom_range_m((-4e-6, -1e-6), None), None);
        assert_eq!(zoom_range_m((0.1e-6, 0.1e-6), None), None);
        assert_eq!(zoom_range_m((f64::NEG_INFINITY, 1e-7), None), None);
    }

    #[test]
    fn zoomed_plot_has_an_inset_and_shades_only_the_fit_range() {
        let (d, f, m) = long_baseline();
        let mut p = plot(&d, &f, &m);
        p.fit_range_m = Some((-0.05e-6, 0.13e-6));
        let path = Path::new("unused.png");
        let data = CurveData::new(path, &p).unwrap();
        let inset = data.inset.as_ref().expect("zoomed: an inset");
        // The panels cover the fit range, the contact point and δ_max; the
        // inset the whole curve.
        let fit = data.fit_um.unwrap();
        assert!(
            (fit.0 + 0.05).abs() < 1e-9 && (fit.1 - 0.13).abs() < 1e-9,
            "{fit:?}"
        );
        assert!(
            data.x.0 < -0.05 && data.x.1 > 0.13 && data.x.1 < 0.14,
            "{:?}",
            data.x
        );
        assert!(inset.x.0 < -4.75 && inset.x.1 > 0.13);
        // The force axis is the zoomed window's (0…4 nN), not more.
        assert!(
            data.y.0 < 0.0 && data.y.1 > 4.0 && data.y.1 < 4.5,
            "{:?}",
            data.y
        );

        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("jpk_like.png");
        plot_curve(&path, &p).unwrap();
        let (w, h, len) = png_info(&path);
        assert_eq!((w, h), CURVE_SIZE_PX);
        assert!(len > 10_000, "PNG only {len} bytes");
        // The smallest size zooms too, without an inset (no room).
        plot_curve_sized(&path, &p, (400, 300)).unwrap();
        assert_eq!(png_info(&path).0, 400);
        // The synthetic-like curve is not zoomed.
        let (d, f, m) = hertz();
        let data = CurveData::new(Path::new("unused.png"), &plot(&d, &f, &m)).unwrap();
        assert!(data.inset.is_none());
        assert_no_temp_files(dir.path());
    }

    #[test]
    fn missing_directory_is_an_error_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("no/such/dir/curve.png");
        let (d, f, m) = hertz();
        let err = plot_curve(&path, &plot(&d, &f, &m)).unwrap_err();
        assert!(err.to_string().contains("curve.png"), "{err}");
    }
}
