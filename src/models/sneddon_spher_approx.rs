//! Spherical indenter, Sneddon's relation as a truncated power series in
//! δ/R (what the JPK/Bruker data processing uses; nanite
//! `sneddon_spher_approx`):
//!
//! F = F_Hertz · (1 − δ/(10R) − (δ/R)²/840 + 11(δ/R)³/15120 + 1357(δ/R)⁴/6652800)

use super::Geometry;

/// Force per unit modulus, N/Pa, at indentation `delta` (m, ≥ 0).
#[inline]
pub fn shape(delta: f64, g: &Geometry) -> f64 {
    let u = delta / g.radius;
    let series = 1.0 - u / 10.0 - u * u / 840.0
        + 11.0 * u.powi(3) / 15120.0
        + 1357.0 * u.powi(4) / 6_652_800.0;
    super::hertz_para::shape(delta, g) * series
}
