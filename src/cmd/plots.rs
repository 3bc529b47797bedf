//! `afmfit fit --plots DIR`: a PNG per curve and model (force against
//! indentation with the fitted model, residuals below), and for force maps
//! a heat map per fitted parameter. Drawing is in the library
//! (`afmfit::plots`); this file picks what to draw and names the files.

use afmfit::curve::Curve;
use afmfit::fit::model_force;
use afmfit::output::Row;
use afmfit::pipeline::CurveFits;
use afmfit::plots::{plot_curve, plot_map, ColourRange, CurvePlot, MapPlot};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// A file-name-safe stem of `source`.
fn stem(source: &str) -> String {
    let name = Path::new(source)
        .file_name()
        .map_or_else(|| source.to_string(), |n| n.to_string_lossy().into_owned());
    name.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '.' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// `v × scale` to 4 significant digits with `unit` (scientific notation
/// for values far from 1: an odd curve's modulus of 3e9 kPa is not
/// written with ten digits, nor a tiny one as 0.000).
fn si(v: Option<f64>, scale: f64, unit: &str) -> Option<String> {
    v.map(|x| format!("{} {unit}", afmfit::settings::sig4(x * scale)))
}

/// One PNG per model for `curve`; returns the problems (a curve without
/// a successful fit is skipped, not an error).
pub fn curve_pngs(dir: &Path, source: &str, curve: &Curve, fits: &CurveFits) -> Vec<String> {
    let Some(ind) = &fits.indentation else {
        return Vec::new();
    };
    let mut problems = Vec::new();
    for r in fits.results.iter().filter(|r| r.is_ok()) {
        let Some(c) = r.contact_point_m.map(|c| c.value * ind.deformation_factor) else {
            continue;
        };
        let (mut x, mut f, mut m) = (Vec::new(), Vec::new(), Vec::new());
        for (&tip, &force) in ind.approach.tip_position.iter().zip(&ind.approach.force) {
            if let Some(model) = model_force(r, ind, tip) {
                x.push(c - tip);
                f.push(force);
                m.push(model);
            }
        }
        let title = format!("{} #{} — {}", stem(source), curve.index, r.model);
        let parts: Vec<String> = [
            si(r.kvm().map(|p| p.eapp_pa.value), 1e-3, "kPa").map(|s| format!("Eapp {s}")),
            si(r.e_pa().map(|e| e.value), 1e-3, "kPa").map(|s| format!("E {s}")),
            si(r.kvm().map(|p| p.eta_pa_s.value), 1.0, "Pa·s").map(|s| format!("η {s}")),
            si(r.rms_n, 1e12, "pN").map(|s| format!("rms {s}")),
        ]
        .into_iter()
        .flatten()
        .collect();
        let subtitle = parts.join(", ");
        // The points the (last) fit used, around its own contact point:
        // for a range relative to the contact point a window, not the
        // whole approach the first fit saw.
        let range = r.fit_range_indentation_m(ind.deformation_factor);
        let path = dir.join(format!("{}_c{}_{}.png", stem(source), curve.index, r.model));
        let plot = CurvePlot {
            title: &title,
            subtitle: &subtitle,
            indentation_m: &x,
            force_N: &f,
            model_N: &m,
            fit_range_m: range,
        };
        if let Err(e) = plot_curve(&path, &plot) {
            problems.push(e.to_string());
        }
    }
    problems
}

/// Parameters drawn as maps: (column label, unit, scale, value).
type Param = (&'static str, &'static str, f64, fn(&Row) -> Option<f64>);
const PARAMS: [Param; 5] = [
    ("E", "kPa", 1e-3, |r| r.fit.e_pa().map(|e| e.value)),
    ("Eapp", "kPa", 1e-3, |r| {
        r.fit.kvm().map(|p| p.eapp_pa.value)
    }),
    ("Eu", "kPa", 1e-3, |r| r.fit.kvm().map(|p| p.eu_pa.value)),
    ("eta", "Pa·s", 1.0, |r| {
        r.fit.kvm().map(|p| p.eta_pa_s.value)
    }),
    ("contact_point", "µm", 1e6, |r| {
        r.fit.contact_point_m.map(|c| c.value)
    }),
];

/// Heat maps for every source whose rows carry grid indices; returns the
/// files written and the problems.
pub fn map_pngs(dir: &Path, rows: &[Row]) -> (Vec<PathBuf>, Vec<String>) {
    let mut by_map: BTreeMap<(&str, &str), Vec<&Row>> = BTreeMap::new();
    for r in rows.iter().filter(|r| r.provenance.grid_index.is_some()) {
        by_map
            .entry((r.source.as_str(), r.fit.model.key()))
            .or_default()
            .push(r);
    }
    let (mut written, mut problems) = (Vec::new(), Vec::new());
    for ((source, model), rows) in by_map {
        let grid: Vec<(u32, u32)> = rows
            .iter()
            .filter_map(|r| r.provenance.grid_index)
            .collect();
        let nx = grid.iter().map(|g| g.0).max().unwrap_or(0) as usize + 1;
        let ny = grid.iter().map(|g| g.1).max().unwrap_or(0) as usize + 1;
        if nx * ny < 2 {
            continue;
        }
        let spacing = |pos: fn(&Row) -> Option<f64>, n: usize| {
            let v: Vec<f64> = rows.iter().filter_map(|r| pos(r)).collect();
            let (lo, hi) = v
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
                    (a.min(*x), b.max(*x))
                });
            (n > 1 && hi > lo).then(|| (hi - lo) / (n - 1) as f64)
        };
        let pixel = match (
            spacing(|r| r.provenance.position_x_m, nx),
            spacing(|r| r.provenance.position_y_m, ny),
        ) {
            (Some(dx), Some(dy)) => Some((dx, dy)),
            (Some(d), None) | (None, Some(d)) => Some((d, d)),
            _ => None,
        };
        for (name, unit, scale, value) in PARAMS {
            let cells: Vec<(usize, usize, f64)> = rows
                .iter()
                .filter_map(|r| {
                    let (gx, gy) = r.provenance.grid_index?;
                    let v = if r.fit.is_ok() {
                        value(r).unwrap_or(f64::NAN)
                    } else {
                        f64::NAN
                    };
                    Some((gx as usize, gy as usize, v))
                })
                .collect();
            if !cells.iter().any(|c| c.2.is_finite()) {
                continue;
            }
            let title = format!("{} — {model} {name}", stem(source));
            let path = dir.join(format!("{}_map_{model}_{name}.png", stem(source)));
            let plot = MapPlot {
                title: &title,
                unit,
                scale,
                nx,
                ny,
                cells: &cells,
                pixel_size_m: pixel,
                range: ColourRange::Robust,
            };
            match plot_map(&path, &plot) {
                Ok(()) => written.push(path),
                Err(e) => problems.push(e.to_string()),
            }
        }
    }
    (written, problems)
}
