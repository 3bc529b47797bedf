//! Kelvin-Voigt-Maxwell (KVM) explicit model, Abuhattum et al. 2022
//! (iScience 25, 104016), Eq. 3, on the approach segment:
//!
//! F(δ) = F_D(E0, δ) + F_D(E1, δ) · exp(−α1 · δ/(v·λ)) + α2 · √(R·δ) · η · v
//!
//! with F_D the Ding-corrected Hertz force ([`super::ding`]), α1 = 0.365,
//! α2 = 7.25 (fitted by the authors to phase-field simulations), δ/v the
//! time since contact at constant indentation velocity v.
//!
//! Parameters: E0 (Pa, ≥ 0), E1 (Pa, ≥ 0), η (Pa·s, ≥ 0), λ (s, bounded to
//! [t_ind/5, 10·t_ind] by default), contact point (m), baseline (N).
//! Derived: t_ind = δ_max/v, Eu = E0 + E1, Eapp = E0 + E1·exp(−α1·t_ind/λ).
//! Matches nanite-community `hertz_corr_visco_KVM` (which parameterises by
//! Eu, Eapp and λ/t_ind).
//!
//! With a bottom-effect correction the elastic terms take its factor and
//! the viscous term its first-order factor 1 + 1.511χ.

use super::{elastic_shape, Geometry, ModelKind};

/// α1 of Eq. 3 (dimensionless).
pub const ALPHA1: f64 = 0.365;
/// α2 of Eq. 3 (dimensionless).
pub const ALPHA2: f64 = 7.25;

/// The three columns of the KVM model at indentation `delta` (m): force
/// per unit E0 (N/Pa), per unit E1 (N/Pa) and per unit η (N/(Pa·s)), for
/// velocity `velocity` (m/s) and relaxation time `lambda` (s).
#[inline]
pub fn columns(delta: f64, velocity: f64, lambda: f64, g: &Geometry) -> [f64; 3] {
    let fd = elastic_shape(ModelKind::Kvm, delta, g);
    let relax = (-ALPHA1 * delta / (velocity * lambda)).exp();
    [fd, fd * relax, viscous_shape(delta, velocity, g)]
}

/// Viscous force per unit η, N/(Pa·s): α2 · √(R·δ) · v (× bottom factor).
#[inline]
pub fn viscous_shape(delta: f64, velocity: f64, g: &Geometry) -> f64 {
    let base = ALPHA2 * (g.radius * delta).sqrt() * velocity;
    match g.bottom_effect {
        Some(b) => base * b.viscous_factor(delta, g.radius),
        None => base,
    }
}

/// The KVM force (N, without baseline) for moduli `e0`, `e1` (Pa),
/// viscosity `eta` (Pa·s), relaxation time `lambda` (s).
///
/// ```
/// use afmfit::models::{kvm, Geometry};
/// let g = Geometry::default();
/// let f = kvm::force(0.5e-6, 1e3, 0.0, 0.0, 1.0, 5e-6, &g);
/// let hertz_ding = 1e3 * afmfit::models::ding::shape(0.5e-6, &g);
/// assert!((f - hertz_ding).abs() < 1e-20);
/// ```
pub fn force(
    delta: f64,
    e0: f64,
    e1: f64,
    eta: f64,
    lambda: f64,
    velocity: f64,
    g: &Geometry,
) -> f64 {
    let [a, b, c] = columns(delta, velocity, lambda, g);
    e0 * a + e1 * b + eta * c
}

/// Apparent modulus Eapp = E0 + E1 · exp(−α1 · t_ind/λ), Pa.
pub fn apparent_modulus(e0: f64, e1: f64, lambda: f64, t_ind: f64) -> f64 {
    e0 + e1 * (-ALPHA1 * t_ind / lambda).exp()
}

/// Force jump at the turning point, N: 2 · α2 · η · v · √(R · δ_max) for
/// equal approach and retract speed; in general α2 · η · (v_a + v_r) · √(R δ_max).
pub fn force_jump(eta: f64, v_approach: f64, v_retract: f64, delta_max: f64, g: &Geometry) -> f64 {
    ALPHA2 * eta * (v_approach + v_retract) * (g.radius * delta_max).sqrt()
}
