//! Hertz (Love 1939, Sneddon 1965 eq. 6.4) for an infinitely sharp cone of
//! half opening angle α:
//!
//! F = 2 tan α/π · E/(1−ν²) · δ²
//!
//! nanite `hertz_cone` (α default 25°).

use super::Geometry;

/// Force per unit modulus, N/Pa, at indentation `delta` (m, ≥ 0).
#[inline]
pub fn shape(delta: f64, g: &Geometry) -> f64 {
    2.0 * g.cone_half_angle.tan() / std::f64::consts::PI / (1.0 - g.poisson * g.poisson)
        * delta
        * delta
}
