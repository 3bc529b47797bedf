//! Step 5: geometry corrections (model.md §4.5): effective radius for a
//! round cell, the deformation factor K of a round cell pressed against the
//! dish, and the bottom-effect correction for thin samples.
//!
//! - 1/R_eff = 1/R_cell + 1/R_bead
//! - K = R_cell^{1/3} / (R_cell^{1/3} + R_eff^{1/3}) multiplies tip positions
//!   (nanite's `gcf_k`); reported contact points are divided by K again.
//!   R_cell 7.5 µm, R_bead 2.5 µm give R_eff 1.875 µm and K 0.613.

use super::InvalidKind;
use super::{PreprocessError, PreprocessOptions};
use crate::curve::Curve;
use crate::models::{BottomEffect, Geometry};
use serde::{Deserialize, Serialize};

/// Geometry options (all lengths in m).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GeometryOptions {
    /// Radius of a round cell in m: the effective radius combines it with
    /// the tip radius.
    pub cell_radius: Option<f64>,
    /// Also scale the indentation by the round-cell deformation factor K.
    pub deformation: bool,
    /// Explicit deformation factor (overrides the one from the radii).
    pub deformation_factor: Option<f64>,
    /// Bottom-effect correction for a thin sample.
    pub bottom_effect: Option<BottomEffect>,
    /// Cone half angle in rad (`hertz_cone`), default 25°.
    pub cone_half_angle: Option<f64>,
    /// Pyramid face angle in rad (`hertz_pyr3s`), default 5°.
    pub pyramid_face_angle: Option<f64>,
}

/// Effective radius 1/R_eff = 1/R_cell + 1/R_bead (m).
///
/// ```
/// let r = afmfit::preprocess::geometry::effective_radius(7.5e-6, 2.5e-6);
/// assert!((r - 1.875e-6).abs() < 1e-15);
/// ```
pub fn effective_radius(cell: f64, bead: f64) -> f64 {
    1.0 / (1.0 / cell + 1.0 / bead)
}

/// Deformation factor K = R_cell^{1/3} / (R_cell^{1/3} + R_eff^{1/3}).
///
/// ```
/// use afmfit::preprocess::geometry::{deformation_factor, effective_radius};
/// let k = deformation_factor(7.5e-6, effective_radius(7.5e-6, 2.5e-6));
/// assert!((k - 0.613).abs() < 1e-3);
/// ```
pub fn deformation_factor(cell: f64, effective: f64) -> f64 {
    cell.cbrt() / (cell.cbrt() + effective.cbrt())
}

/// Geometry for the force laws and the factor K.
pub fn resolve(
    curve: &Curve,
    opts: &PreprocessOptions,
    name: &str,
) -> Result<(Geometry, f64), PreprocessError> {
    let radius = opts.tip_radius.or(curve.meta.tip_radius).unwrap_or(2.5e-6);
    let check = |what: &str, v: f64, unit: &str, lo: f64, hi: f64, setting: &str| {
        use crate::settings::human;
        if v.is_finite() && v > lo && v < hi {
            Ok(v)
        } else {
            Err(PreprocessError::invalid(
                name,
                InvalidKind::AbsurdMetadata,
                format!(
                    "{what} {} is outside ({}, {}); set {setting}",
                    human(v, unit),
                    human(lo, unit),
                    human(hi, unit)
                ),
            ))
        }
    };
    let radius = check(
        "tip radius",
        radius,
        "m",
        1e-10,
        1e-2,
        "preprocess.tip_radius",
    )?;
    let poisson = check(
        "Poisson's ratio",
        opts.poisson,
        "",
        -1.0,
        0.5 + 1e-12,
        "preprocess.poisson",
    )?;
    let mut g = Geometry {
        radius,
        poisson,
        bottom_effect: opts.geometry.bottom_effect,
        ..Geometry::default()
    };
    if let Some(a) = opts.geometry.cone_half_angle {
        g.cone_half_angle = a;
    }
    if let Some(a) = opts.geometry.pyramid_face_angle {
        g.pyramid_face_angle = a;
    }
    let mut k = 1.0;
    if let Some(cell) = opts.geometry.cell_radius {
        let cell = check(
            "cell radius",
            cell,
            "m",
            1e-9,
            1.0,
            "preprocess.geometry.cell_radius",
        )?;
        g.radius = effective_radius(cell, radius);
        if opts.geometry.deformation {
            k = deformation_factor(cell, g.radius);
        }
    }
    if let Some(f) = opts.geometry.deformation_factor {
        k = check(
            "deformation factor",
            f,
            "",
            0.0,
            10.0,
            "preprocess.geometry.deformation_factor",
        )?;
    }
    if let Some(b) = g.bottom_effect {
        check(
            "sample thickness",
            b.thickness(),
            "m",
            0.0,
            1.0,
            "preprocess.geometry.bottom_effect.thickness",
        )?;
    }
    Ok((g, k))
}
