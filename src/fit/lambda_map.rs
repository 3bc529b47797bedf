//! KVM's relaxation time λ in its bounds: a smooth transform to an
//! unbounded search variable.

use super::FitOptions;

/// Bounded transform of λ: ρ = ln(λ/t_ind) ∈ [ln lo, ln hi] as a smooth
/// function of the unbounded u (a logistic curve).
#[derive(Debug, Clone, Copy)]
pub(crate) struct LambdaMap {
    pub rho_lo: f64,
    pub rho_hi: f64,
    pub t_ind_fixed: Option<f64>,
    pub x_min: f64,
    pub velocity: f64,
}

impl LambdaMap {
    pub fn new(opts: &FitOptions, x_min: f64, velocity: f64) -> Self {
        let (lo, hi) = opts.lambda_bounds;
        LambdaMap {
            rho_lo: lo.max(1e-6).ln(),
            rho_hi: hi.max(lo * (1.0 + 1e-9)).ln(),
            t_ind_fixed: opts.t_ind,
            x_min,
            velocity,
        }
    }
    /// t_ind (s) for contact point c (m).
    pub fn t_ind(&self, c: f64) -> f64 {
        self.t_ind_fixed.unwrap_or((c - self.x_min) / self.velocity)
    }
    pub fn rho(&self, u: f64) -> f64 {
        self.rho_lo + (self.rho_hi - self.rho_lo) / (1.0 + (-u).exp())
    }
    pub fn u(&self, rho: f64) -> f64 {
        let s = ((rho - self.rho_lo) / (self.rho_hi - self.rho_lo)).clamp(1e-9, 1.0 - 1e-9);
        (s / (1.0 - s)).ln()
    }
    pub fn lambda(&self, c: f64, u: f64) -> f64 {
        self.t_ind(c) * self.rho(u).exp()
    }
    /// Position of λ in its bounds: 0 = lower, 1 = upper.
    pub fn fraction(&self, c: f64, lambda: f64) -> f64 {
        ((lambda / self.t_ind(c)).ln() - self.rho_lo) / (self.rho_hi - self.rho_lo)
    }
}
