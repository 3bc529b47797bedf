//! Hertz with the Ding et al. 2017 correction for large indentation of a
//! sphere (paper Eq. 2 / Eq. 4):
//!
//! F = 4/3 · E/(1−ν²) · √R · δ^{3/2} · (1 − 0.15 δ/R)
//!
//! Parameters as [`super::hertz_para`]. Also the elastic term of the KVM
//! model. nanite has no standalone model; the reference results call it
//! `hertz_ding`.

use super::Geometry;

/// Force per unit modulus, N/Pa, at indentation `delta` (m, ≥ 0).
#[inline]
pub fn shape(delta: f64, g: &Geometry) -> f64 {
    super::hertz_para::shape(delta, g) * (1.0 - 0.15 * delta / g.radius)
}
