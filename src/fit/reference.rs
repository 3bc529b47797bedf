//! The reference method: a plain Nelder-Mead (argmin) over all free
//! parameters at once, as the paper did with lmfit. Slow, but independent
//! of the separable machinery except for the shared problem definition, so
//! tests can show that the fast path reaches the same or a lower residual.
//!
//! Bounds by smooth transforms: non-negative moduli as
//! `scale · (√(z² + 1) − 1)` (lmfit's one-sided transform), λ through the
//! same logistic map as the fast path. Restarted from its own optimum until
//! the cost stops improving. η is fitted (or fixed by the user); the
//! force-jump estimator belongs to the fast path only.

use super::problem::{Linear, Problem};
use super::{
    uncertainty, EtaSource, Failure, FitOptions, FitResult, LambdaMap, Optimum, Solver, Status,
};
use crate::models::{elastic_shape, ModelKind};
use crate::preprocess::Indentation;
use argmin::core::{CostFunction, Error, Executor, State};
use argmin::solver::neldermead::NelderMead;

struct Cost<'a> {
    p: &'a Problem,
    map: LambdaMap,
    scales: Vec<f64>,
    c_fixed: Option<f64>,
    lambda_free: bool,
    bounded: Vec<bool>,
    /// 1 / Σ y² (1/N²): the simplex sees χ² relative to the data's scale.
    /// In N² a χ² is ~1e-19, below any absolute tolerance, and the
    /// Nelder-Mead would stop before its first step.
    norm: f64,
}

impl Cost<'_> {
    /// (theta in layout order, c, λ) from the search vector.
    fn decode(&self, z: &[f64]) -> ([f64; super::linear::MAXP], f64, f64) {
        let nl = self.p.layout.len();
        let mut theta = [0.0; super::linear::MAXP];
        for q in 0..nl {
            theta[q] = if self.bounded[q] {
                self.scales[q] * ((z[q] * z[q] + 1.0).sqrt() - 1.0)
            } else {
                self.scales[q] * z[q]
            };
        }
        let mut i = nl;
        let c = match self.c_fixed {
            Some(c) => c,
            None => {
                i += 1;
                self.p.x[0] + self.scales[nl] * z[nl]
            }
        };
        let lambda = if self.lambda_free {
            self.map.lambda(c, z[i])
        } else {
            f64::NAN
        };
        (theta, c, lambda)
    }
}

impl CostFunction for Cost<'_> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, z: &Self::Param) -> Result<f64, Error> {
        let (theta, c, lambda) = self.decode(z);
        let (model, off, slope) = self.p.unpack(&theta);
        let mut s = 0.0;
        for (x, y) in self.p.x.iter().zip(&self.p.y_raw) {
            let w = self.p.weight(*x, c);
            let r = y - self.p.model_force(*x, c, lambda, &model, off, slope);
            s += w * w * r * r;
        }
        let s = s * self.norm;
        Ok(if s.is_finite() { s } else { f64::MAX })
    }
}

/// Fits with the reference Nelder-Mead.
pub(crate) fn fit(
    ind: &Indentation,
    opts: &FitOptions,
    x: &[f64],
    y: &[f64],
) -> Result<FitResult, Failure> {
    let v = if opts.model == ModelKind::Kvm {
        ind.velocity.filter(|v| *v > 0.0).ok_or((
            Status::MissingVelocity,
            "KVM needs the approach velocity: set preprocess.velocity (m/s)".to_string(),
        ))?
    } else {
        f64::NAN
    };
    let ref_opts = FitOptions {
        eta_mode: super::EtaMode::Fit,
        ..opts.clone()
    };
    let p = Problem::new(x, y, opts.model, ind.geometry, v, &ref_opts);
    let xmin = p.x[0];
    let xmax = p.x[p.len() - 1];
    let c0 = ind
        .contact_estimate
        .filter(|c| *c > xmin && *c < xmax)
        .unwrap_or(0.5 * (xmin + xmax));
    let depth = c0 - xmin;
    let fmax = p.y_raw.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let e_guess = (fmax / elastic_shape(opts.model, depth, &ind.geometry))
        .abs()
        .max(1.0);
    let map = LambdaMap::new(&ref_opts, xmin, v);
    let lambda_free = opts.model == ModelKind::Kvm && opts.fixed.lambda.is_none();
    let mut scales = Vec::new();
    let mut bounded = Vec::new();
    let mut z0 = Vec::new();
    for l in &p.layout {
        let (scale, start, b) = match l {
            Linear::Model(2) => (1.0, 0.5, true),     // η, Pa·s
            Linear::Model(1) => (e_guess, 0.5, true), // E1
            Linear::Model(_) => (e_guess, 1.2, true), // E or E0
            Linear::Offset => (1e-10, 0.0, false),    // N
            Linear::Slope => (1e-3, 0.0, false),      // N/m
        };
        scales.push(scale);
        bounded.push(b);
        z0.push(start);
    }
    let c_fixed = opts.fixed.contact_point;
    if c_fixed.is_none() {
        scales.push(1e-7);
        z0.push((c0 - xmin) / 1e-7);
    }
    if lambda_free {
        z0.push(0.0);
    }
    let mut cost = Cost {
        p: &p,
        map,
        scales,
        c_fixed,
        lambda_free,
        bounded,
        norm: 1.0
            / p.y_raw
                .iter()
                .map(|y| y * y)
                .sum::<f64>()
                .max(f64::MIN_POSITIVE),
    };
    let fixed_lambda = opts.fixed.lambda.unwrap_or(f64::NAN);
    let mut best = z0;
    let mut best_cost = cost.cost(&best).unwrap_or(f64::MAX);
    let mut evals = 0usize;
    for _restart in 0..8 {
        let mut simplex = vec![best.clone()];
        for i in 0..best.len() {
            let mut v = best.clone();
            v[i] += if v[i].abs() > 1e-3 {
                0.1 * v[i].abs()
            } else {
                0.05
            };
            simplex.push(v);
        }
        let solver = NelderMead::new(simplex)
            .with_sd_tolerance(1e-14)
            .map_err(|e| (Status::FitFailed, e.to_string()))?;
        let res = Executor::new(cost, solver)
            .configure(|s| s.max_iters(4000))
            .run()
            .map_err(|e| (Status::FitFailed, e.to_string()))?;
        evals += res.state().get_iter() as usize;
        let fbest = res.state().get_best_cost();
        let zb = res.state().get_best_param().cloned();
        cost = res
            .problem
            .problem
            .ok_or((Status::FitFailed, "solver lost its problem".to_string()))?;
        let Some(zb) = zb else { break };
        let improved = fbest < best_cost * (1.0 - 1e-10);
        if fbest < best_cost {
            best_cost = fbest;
            best = zb;
        }
        if !improved {
            break;
        }
    }
    let (mut theta, c, lambda) = cost.decode(&best);
    let lambda = if lambda_free { lambda } else { fixed_lambda };
    let mut active = 0u32;
    for k in 0..p.constraints.n {
        if let Some(q) = (0..p.layout.len()).find(|&q| p.constraints.rows[k][q] != 0.0) {
            if theta[q].abs() <= 1e-9 * cost.scales[q] {
                theta[q] = 0.0;
                active |= 1 << k;
            }
        }
    }
    let opt = Optimum {
        c,
        lambda,
        theta,
        active,
        evals,
        converged: true,
        c_edge: false,
    };
    let mut r = uncertainty::finish(&p, &opt, &ref_opts, ind, None);
    r.solver = Some(Solver::NelderMead);
    if opts.model == ModelKind::Kvm {
        r.velocity_m_per_s = Some(v);
        r.eta_source = Some(if opts.fixed.eta.is_some() {
            EtaSource::Fixed
        } else {
            EtaSource::Fit
        });
    }
    Ok(r)
}
