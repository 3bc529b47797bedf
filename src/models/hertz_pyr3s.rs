//! Three-sided pyramid (Bilodeau 1992) with face inclination α:
//!
//! F = 0.8887 · tan α · E/(1−ν²) · δ²
//!
//! nanite `hertz_pyr3s` (its code uses 0.8887; the docstring says 0.887).

use super::Geometry;

/// Force per unit modulus, N/Pa, at indentation `delta` (m, ≥ 0).
#[inline]
pub fn shape(delta: f64, g: &Geometry) -> f64 {
    0.8887 * g.pyramid_face_angle.tan() / (1.0 - g.poisson * g.poisson) * delta * delta
}
