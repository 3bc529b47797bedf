//! Turning an optimum into a [`FitResult`]: residual statistics, standard
//! errors from the Jacobian at the optimum (covariance s²·(JᵀWJ)⁻¹ with
//! s² = χ²/(n − p); derived quantities by the delta method), and flags.
//!
//! Parameters held at a bound (an active non-negativity constraint, or λ
//! within 0.5 % of its bound range) count as fixed: they get no standard
//! error and are flagged.

use super::contact_sums;
use super::problem::{Linear, Problem};
use super::{
    Estimate, FitOptions, FitResult, Flag, KvmParams, LambdaMap, Optimum, Params, Solver, Status,
};
use crate::models::{kvm, ModelKind};
use crate::preprocess::Indentation;
use nalgebra::DMatrix;

#[derive(Clone, Copy, PartialEq)]
enum P {
    Lin(usize),
    C,
    Lambda,
    /// η held fixed at the force-jump estimate, entered with its standard
    /// error as a prior so its uncertainty reaches E0, E1, Eu and Eapp.
    EtaPrior,
}

/// Builds the result of a separable fit.
pub(crate) fn finish(
    p: &Problem,
    opt: &Optimum,
    opts: &FitOptions,
    ind: &Indentation,
    jump: Option<(f64, f64)>,
) -> FitResult {
    let is_kvm = p.model == ModelKind::Kvm;
    let (model, off, slope) = p.unpack(&opt.theta);
    let (c, lambda) = (opt.c, opt.lambda);
    let k_scale = ind.deformation_factor;
    let mut r = FitResult {
        status: Status::Ok,
        solver: Some(Solver::Separable),
        evaluations: opt.evals,
        n_points: p.len(),
        ..FitResult::failed(opts.model, Status::Ok, "")
    };
    let n = p.len();
    let kern = p.kernel(lambda);
    let xmin = p.x[0];
    r.fit_range_m = Some((xmin / k_scale, p.x[n - 1] / k_scale));
    r.max_indentation_m = Some((c - xmin).max(0.0) / k_scale);

    // Which parameters are free and off their bounds.
    let names_model: &[Flag] = if is_kvm {
        &[Flag::E0AtBound, Flag::E1AtBound, Flag::EtaAtBound]
    } else {
        &[Flag::EAtBound]
    };
    let mut params: Vec<P> = Vec::new();
    for (q, l) in p.layout.iter().enumerate() {
        let at_bound = (0..p.constraints.n)
            .any(|k| opt.active & (1 << k) != 0 && p.constraints.rows[k][q] != 0.0);
        if at_bound {
            if let Linear::Model(j) = l {
                r.flag(names_model[*j].clone());
            }
        }
        // At-bound parameters stay in the Jacobian: the local curvature
        // says how poorly they are determined, and that uncertainty must
        // reach Eu and Eapp (leaving them out made those errors too small).
        params.push(P::Lin(q));
    }
    if opts.fixed.contact_point.is_none() {
        params.push(P::C);
    }
    let map = LambdaMap::new(opts, xmin, p.velocity);
    if is_kvm && opts.fixed.lambda.is_none() {
        let frac = map.fraction(c, lambda);
        if frac < 0.005 {
            r.flag(Flag::LambdaAtLowerBound);
        } else if frac > 0.995 {
            r.flag(Flag::LambdaAtUpperBound);
        }
        params.push(P::Lambda);
    }
    let eta_prior = jump
        .map(|j| j.1)
        .filter(|se| se.is_finite() && *se > 0.0 && is_kvm);
    if eta_prior.is_some() {
        params.push(P::EtaPrior);
    }
    if !opt.converged {
        r.flag(Flag::NotConverged);
    }
    if opt.c_edge {
        r.flag(Flag::ContactPointAtRangeEdge);
    }
    let n_contact = p.x.partition_point(|&x| x < c);
    if n_contact < 10 {
        r.flag(Flag::FewPointsInContact);
    }

    // JᵀWJ accumulated point by point (no n×p matrix): weighted rows of
    // the Jacobian, the nonlinear columns by central differences.
    let np = params.len();
    const NP: usize = 8;
    // One pass: residual statistics and JᵀWJ (no n×p matrix).
    let mut jtj = [[0.0; NP]; NP];
    let use_jac = n > np && np > 0 && np <= NP;
    let (mut chi2, mut ss, mut sst) = (0.0, 0.0, 0.0);
    let mean = p.y_raw.iter().sum::<f64>() / n as f64;
    let m_cols = p.m_cols;
    // Where each parameter's Jacobian column comes from.
    #[derive(Clone, Copy)]
    enum K {
        Col(usize),
        One,
        X,
        Dc,
        Dl,
    }
    let kinds: Vec<K> = params
        .iter()
        .map(|par| match *par {
            P::Lin(q) => match p.layout[q] {
                Linear::Model(j) => K::Col(j),
                Linear::Offset => K::One,
                Linear::Slope => K::X,
            },
            P::C => K::Dc,
            P::Lambda => K::Dl,
            P::EtaPrior => K::Col(2),
        })
        .collect();
    // Without weighting the points out of contact only touch the baseline
    // terms: their sums come from the problem's suffix sums.
    let weighted = p.weight_cp > 0.0;
    let k_contact = p.x.partition_point(|&x| x < c);
    let n_loop = if weighted { n } else { k_contact };
    // JᵀWJ over a fixed column order [model columns, 1, x, ∂/∂c, ∂/∂λ]
    // (no per-point dispatch), then picked out for the parameters.
    let m3 = m_cols == 3;
    let full_index = |k: K| match k {
        K::Col(j) => j,
        K::One => m_cols,
        K::X => m_cols + 1,
        K::Dc => m_cols + 2,
        K::Dl => m_cols + 3,
    };
    let (c2, s2, mut full) = if p.fast_path() {
        vectorised_pass(p, c, lambda, &model, off, slope, k_contact)
    } else if m3 {
        jacobian_pass::<3, 7>(p, &kern, c, &model, off, slope, n_loop, use_jac)
    } else {
        jacobian_pass::<1, 4>(p, &kern, c, &model, off, slope, n_loop, use_jac)
    };
    chi2 += c2;
    ss += s2;
    if !weighted {
        // Residual r = y − a − b·x with y the forces less the fixed
        // baseline parts and (a, b) the free parts of offset and slope.
        let [s0, sx, sxx, sy, sxy, syy] = p.suffix_at(k_contact);
        let a = off - p.offset_fixed.unwrap_or(0.0);
        let b = slope - p.slope_fixed.unwrap_or(0.0);
        let tail = syy - 2.0 * a * sy - 2.0 * b * sxy + a * a * s0 + 2.0 * a * b * sx + b * b * sxx;
        chi2 += tail.max(0.0);
        ss += tail.max(0.0);
        let (one, x) = (m_cols, m_cols + 1);
        full[one][one] += s0;
        full[one][x] += sx;
        full[x][x] += sxx;
    }
    if use_jac {
        for a in 0..np {
            for b in a..np {
                let (ia, ib) = (full_index(kinds[a]), full_index(kinds[b]));
                jtj[a][b] = full[ia.min(ib)][ia.max(ib)];
            }
        }
    }
    sst += p.y_raw.iter().map(|y| (y - mean).powi(2)).sum::<f64>();
    r.chi2_n2 = Some(chi2);
    r.rms_n = Some((ss / n as f64).sqrt());
    r.r2 = Some(if sst > 0.0 { 1.0 - ss / sst } else { f64::NAN });
    let cov = if use_jac {
        let s2 = chi2 / (n - np) as f64;
        if let (Some(se), Some(a)) = (eta_prior, params.iter().position(|q| *q == P::EtaPrior)) {
            jtj[a][a] += s2 / (se * se);
        }
        // Scale to unit diagonal before inverting (moduli and positions
        // differ by 20 orders of magnitude). A parameter with an all-zero
        // column (λ when E1 = 0) drops out: unit diagonal in the scaled
        // matrix, zero weight after unscaling.
        let d: Vec<f64> = (0..np)
            .map(|a| {
                if jtj[a][a] > 0.0 {
                    1.0 / jtj[a][a].sqrt()
                } else {
                    0.0
                }
            })
            .collect();
        let scaled = DMatrix::from_fn(np, np, |i, j| {
            let (a, b) = (i.min(j), i.max(j));
            if i == j && d[i] == 0.0 {
                1.0
            } else {
                jtj[a][b] * d[i] * d[j]
            }
        });
        scaled.cholesky().map(|ch| {
            let inv = ch.inverse();
            DMatrix::from_fn(np, np, |i, j| inv[(i, j)] * d[i] * d[j] * s2)
        })
    } else {
        None
    };
    let var_of = |grad: &dyn Fn(P) -> f64| -> Option<f64> {
        let cov = cov.as_ref()?;
        let g: Vec<f64> = params.iter().map(|&q| grad(q)).collect();
        let mut v = 0.0;
        for a in 0..np {
            for b in 0..np {
                v += g[a] * cov[(a, b)] * g[b];
            }
        }
        (v >= 0.0 && v.is_finite()).then(|| v.sqrt())
    };
    let lin_pos = |target: Linear| p.layout.iter().position(|l| *l == target);
    let se_lin = |target: Linear| -> Option<f64> {
        let q = lin_pos(target)?;
        if !params.contains(&P::Lin(q)) {
            return None;
        }
        var_of(&|par| if par == P::Lin(q) { 1.0 } else { 0.0 })
    };

    // Contact point, baseline.
    r.contact_point_m = Some(Estimate::new(
        c / k_scale,
        if params.contains(&P::C) {
            var_of(&|par| if par == P::C { 1.0 } else { 0.0 }).map(|v| v / k_scale)
        } else {
            None
        },
    ));
    let off_q = lin_pos(Linear::Offset);
    let slope_q = lin_pos(Linear::Slope);
    r.baseline_n = Some(Estimate::new(
        off + slope * c,
        var_of(&|par| match par {
            P::Lin(q) if Some(q) == off_q => 1.0,
            P::Lin(q) if Some(q) == slope_q => c,
            P::C => slope,
            _ => 0.0,
        })
        .filter(|_| off_q.is_some()),
    ));
    r.tilt_n_per_m = Some(Estimate::new(
        slope / k_scale,
        se_lin(Linear::Slope).map(|v| v / k_scale),
    ));

    if !is_kvm {
        r.params = Some(Params::Elastic {
            e_pa: Estimate::new(model[0], se_lin(Linear::Model(0))),
        });
        return r;
    }
    // KVM parameters and derived quantities.
    let (e0, e1, eta) = (model[0], model[1], model[2]);
    let t_ind = map.t_ind(c);
    let dt_dc = if opts.t_ind.is_some() {
        0.0
    } else {
        1.0 / p.velocity
    };
    let e = (-kvm::ALPHA1 * t_ind / lambda).exp();
    let eta_se = if params.contains(&P::EtaPrior) {
        var_of(&|par| if par == P::EtaPrior { 1.0 } else { 0.0 })
    } else {
        se_lin(Linear::Model(2))
    };
    r.force_jump_n = jump.map(|j| j.0);
    let lambda_se = if params.contains(&P::Lambda) {
        var_of(&|par| if par == P::Lambda { 1.0 } else { 0.0 })
    } else {
        None
    };
    let t_ind_se = if opts.t_ind.is_some() {
        Some(0.0)
    } else {
        var_of(&|par| if par == P::C { dt_dc } else { 0.0 })
    };
    let q0 = lin_pos(Linear::Model(0));
    let q1 = lin_pos(Linear::Model(1));
    let eu_se = var_of(&|par| match par {
        P::Lin(q) if Some(q) == q0 || Some(q) == q1 => 1.0,
        _ => 0.0,
    });
    let eapp_se = var_of(&|par| match par {
        P::Lin(q) if Some(q) == q0 => 1.0,
        P::Lin(q) if Some(q) == q1 => e,
        P::Lambda => e1 * e * kvm::ALPHA1 * t_ind / (lambda * lambda),
        P::C => -e1 * e * kvm::ALPHA1 / lambda * dt_dc,
        _ => 0.0,
    });
    r.params = Some(Params::Kvm(KvmParams {
        e0_pa: Estimate::new(e0, se_lin(Linear::Model(0))),
        e1_pa: Estimate::new(e1, se_lin(Linear::Model(1))),
        eta_pa_s: Estimate::new(eta, eta_se),
        lambda_s: Estimate::new(lambda, lambda_se),
        t_ind_s: Estimate::new(t_ind, t_ind_se),
        eu_pa: Estimate::new(e0 + e1, eu_se),
        eapp_pa: Estimate::new(super::apparent(e0, e1, lambda, t_ind), eapp_se),
    }));
    r
}

/// One pass over the first `n_loop` points: weighted χ² (N²), unweighted
/// residual sum of squares (N²) and JᵀWJ in the column order [M model
/// columns, 1, x, ∂/∂c, ∂/∂λ] (upper triangle, `ND` = M + 3 or M + 4
/// columns used), at contact point `c` (m) with model values `model`,
/// offset `off` (N) and slope `slope` (N/m). Sizes are compile-time so the
/// accumulators stay in registers.
#[allow(clippy::too_many_arguments)]
fn jacobian_pass<const M: usize, const ND: usize>(
    p: &Problem,
    kern: &super::problem::Kernel,
    c: f64,
    model: &[f64; 3],
    off: f64,
    slope: f64,
    n_loop: usize,
    use_jac: bool,
) -> (f64, f64, [[f64; 7]; 7]) {
    let (mut chi2, mut ss) = (0.0, 0.0);
    let mut acc = [[0.0; ND]; ND];
    for i in 0..n_loop {
        let xi = p.x[i];
        let w = p.weight(xi, c);
        let delta = c - xi;
        let inside = delta > 0.0;
        let (cols, dcols) = if inside {
            kern.columns_and_derivatives(delta)
        } else {
            ([0.0; 3], [0.0; 3])
        };
        let mut fit = 0.0;
        let mut dfc = 0.0;
        for j in 0..M {
            fit += model[j] * cols[j];
            dfc += model[j] * dcols[j];
        }
        let res = p.y_raw[i] - (off + slope * xi + fit);
        chi2 += (w * res).powi(2);
        ss += res * res;
        if !use_jac {
            continue;
        }
        let mut g = [0.0; ND];
        for j in 0..M {
            g[j] = w * cols[j];
        }
        g[M] = w;
        g[M + 1] = w * xi;
        g[M + 2] = w * dfc;
        if M == 3 && inside {
            g[ND - 1] = w * kern.lambda_derivative(delta, &cols)[1] * model[1];
        }
        for a in 0..ND {
            for b in a..ND {
                acc[a][b] += g[a] * g[b];
            }
        }
    }
    let mut full = [[0.0; 7]; 7];
    for a in 0..ND {
        full[a][..ND].copy_from_slice(&acc[a]);
    }
    (chi2, ss, full)
}

/// [`jacobian_pass`] for Hertz, Ding and KVM without weighting or bottom
/// effect, through the vectorised sums of [`contact_sums`] (the KVM
/// Gauss-Newton sums at fixed λ: ∂/∂ρ = λ·∂/∂λ; elastic models as KVM with
/// E1 = η = 0). Same outputs, over the `k` contact points.
fn vectorised_pass(
    p: &Problem,
    c: f64,
    lambda: f64,
    model: &[f64; 3],
    off: f64,
    slope: f64,
    k: usize,
) -> (f64, f64, [[f64; 7]; 7]) {
    let m = p.m_cols;
    let kvm_model = p.model == ModelKind::Kvm;
    let law = p.law(lambda);
    let at = contact_sums::GnPoint {
        model: if kvm_model {
            *model
        } else {
            [model[0], 0.0, 0.0]
        },
        off,
        slope,
        dlnl_dc: 0.0,
        delta_floor: 0.0,
    };
    let s = if kvm_model {
        contact_sums::gauss_newton_sums(&p.x[..k], &p.y_raw[..k], c, &law, &at)
    } else {
        contact_sums::elastic_jacobian_sums(&p.x[..k], &p.y_raw[..k], c, &law, &at)
    };
    // Order [model columns, 1, x, ∂/∂c, ∂/∂λ]; ∂/∂λ = (∂/∂ρ)/λ.
    let (one, x, dc, dl) = (m, m + 1, m + 2, m + 3);
    let mut full = [[0.0; 7]; 7];
    for a in 0..m {
        full[a][a..m].copy_from_slice(&s.aa[a][a..m]);
        full[a][one] = s.a1[a];
        full[a][x] = s.ax[a];
        full[a][dc] = s.ad[a][0];
        if kvm_model {
            full[a][dl] = s.ad[a][1] / lambda;
        }
    }
    full[one][one] = s.n1x[0];
    full[one][x] = s.n1x[1];
    full[x][x] = s.n1x[2];
    full[one][dc] = s.d1[0];
    full[x][dc] = s.dx[0];
    full[dc][dc] = s.dd[0][0];
    if kvm_model {
        full[one][dl] = s.d1[1] / lambda;
        full[x][dl] = s.dx[1] / lambda;
        full[dc][dl] = s.dd[0][1] / lambda;
        full[dl][dl] = s.dd[1][1] / (lambda * lambda);
    }
    (s.rr, s.rr, full)
}
