//! Exact Sneddon solution for a rigid sphere of radius R (Sneddon 1965
//! eqs. 6.13/6.15; nanite `sneddon_spher`):
//!
//! δ = a/2 · ln((R+a)/(R−a)),
//! F = E/(1−ν²) · [(R²+a²)/2 · ln((R+a)/(R−a)) − aR]
//!
//! with contact radius a ∈ [0, R) found per point by safeguarded Newton
//! iteration to a relative error below 1e-12 (nanite bisects to the same
//! tolerance).

use super::Geometry;

/// Indentation (m) for contact radius `a` (m) of a sphere of radius `r`.
fn delta_of_a(a: f64, r: f64) -> f64 {
    0.5 * a * ((r + a) / (r - a)).ln()
}

/// Contact radius a (m) at indentation `delta` (m).
pub fn contact_radius(delta: f64, r: f64) -> f64 {
    if delta <= 0.0 || r <= 0.0 {
        return 0.0;
    }
    // Small-δ start: δ ≈ a²/R.
    let (mut lo, mut hi) = (0.0, r);
    let mut a = (delta * r).sqrt().min(0.999 * r);
    for _ in 0..100 {
        let d = delta_of_a(a, r) - delta;
        if d > 0.0 {
            hi = a;
        } else {
            lo = a;
        }
        // dδ/da = ½ ln((R+a)/(R−a)) + aR/(R²−a²)
        let slope = 0.5 * ((r + a) / (r - a)).ln() + a * r / (r * r - a * a);
        let mut next = a - d / slope;
        if !(next > lo && next < hi && next.is_finite()) {
            next = 0.5 * (lo + hi);
        }
        if (next - a).abs() <= 1e-13 * a.max(f64::MIN_POSITIVE) {
            return next;
        }
        a = next;
    }
    a
}

/// Force per unit modulus, N/Pa, at indentation `delta` (m, ≥ 0).
#[inline]
pub fn shape(delta: f64, g: &Geometry) -> f64 {
    let r = g.radius;
    let a = contact_radius(delta, r);
    if a <= 0.0 {
        return 0.0;
    }
    ((r * r + a * a) / 2.0 * ((r + a) / (r - a)).ln() - a * r) / (1.0 - g.poisson * g.poisson)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn approaches_hertz_for_small_indentation() {
        let g = Geometry::default();
        let d = 1e-9;
        let ratio = shape(d, &g) / super::super::hertz_para::shape(d, &g);
        assert!((ratio - 1.0).abs() < 1e-3, "{ratio}");
        let a = contact_radius(0.5e-6, g.radius);
        assert!((delta_of_a(a, g.radius) - 0.5e-6).abs() < 1e-18);
    }
}
