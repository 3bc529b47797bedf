//! Hertz model for a paraboloidal indenter (sphere with R ≫ δ).
//!
//! F = 4/3 · E/(1−ν²) · √R · δ^{3/2}
//!
//! Parameters: E (Pa, ≥ 0), contact point (m), baseline (N); known R (m),
//! ν. Holds for small indentations of a homogeneous, isotropic, linear
//! elastic half space. Sneddon 1965 eq. 6.9; nanite `hertz_para`.

use super::Geometry;

/// Force per unit modulus, N/Pa, at indentation `delta` (m, ≥ 0).
///
/// ```
/// use afmfit::models::{hertz_para, Geometry};
/// let g = Geometry { radius: 1e-6, ..Geometry::default() };
/// // E = 1 kPa, δ = 1 µm, ν = 0.5: F = 4/3 · 1000/0.75 · 1e-3 · 1e-9 N
/// let f = 1e3 * hertz_para::shape(1e-6, &g);
/// assert!((f - 4.0 / 3.0 * 1e3 / 0.75 * 1e-12).abs() < 1e-24);
/// ```
#[inline]
pub fn shape(delta: f64, g: &Geometry) -> f64 {
    4.0 / 3.0 / (1.0 - g.poisson * g.poisson) * g.radius.sqrt() * delta * delta.sqrt()
}
