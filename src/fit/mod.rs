//! Fitting an [`Indentation`] with one model: options, the separable
//! solver (default) and the reference Nelder-Mead, results.
//!
//! The separable solver (model.md §6) profiles out the linear parameters
//! ([`problem`]): elastic models search only the contact point (a global
//! grid over the whole fit range, then Brent); KVM searches contact point
//! and relaxation time (seeded by a global Ding fit, then a 2-D
//! Nelder-Mead with a smooth bound transform for λ and a final check of
//! the neighbouring data points as contact point, where the √δ term makes
//! the profile a sawtooth). Nothing is carried from one curve to the next.

pub mod contact_sums;
pub mod eta_jump;
pub mod evaluate;
pub mod linear;
pub mod problem;
pub mod reference;
pub mod result;
pub mod search;
pub mod uncertainty;

pub use evaluate::model_force;
pub use result::FitResult;

use crate::models::{kvm, ModelKind};
use crate::preprocess::Indentation;
use problem::Problem;
use serde::{Deserialize, Serialize};

/// Parameters fixed at given values (SI). `None` = fitted.
#[allow(non_snake_case)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FixedParams {
    /// E of an elastic model, Pa.
    pub e: Option<f64>,
    /// KVM E0, Pa.
    pub e0: Option<f64>,
    /// KVM E1, Pa.
    pub e1: Option<f64>,
    /// KVM η, Pa·s.
    pub eta: Option<f64>,
    /// KVM λ, s.
    pub lambda: Option<f64>,
    /// Contact point (tip position), m.
    pub contact_point: Option<f64>,
    /// Baseline offset, N.
    pub baseline: Option<f64>,
    /// Baseline slope, N/m.
    pub tilt: Option<f64>,
}

impl FixedParams {
    /// Sets a parameter by name (`E`, `E0`, `E1`, `eta`, `lambda`,
    /// `contact_point`, `baseline`, `tilt`, with or without the unit suffix
    /// of the result field, e.g. `eta_Pa_s`). Returns false for an unknown name.
    pub fn set(&mut self, name: &str, value: f64) -> bool {
        let slot = match name.trim() {
            "E" | "E_Pa" => &mut self.e,
            "E0" | "E0_Pa" => &mut self.e0,
            "E1" | "E1_Pa" => &mut self.e1,
            "eta" | "eta_Pa_s" => &mut self.eta,
            "lambda" | "lambda_s" => &mut self.lambda,
            "contact_point" | "contact_point_m" => &mut self.contact_point,
            "baseline" | "baseline_N" => &mut self.baseline,
            "tilt" | "tilt_N_per_m" => &mut self.tilt,
            _ => return false,
        };
        *slot = Some(value);
        true
    }
}

/// Where KVM's η comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EtaMode {
    /// All parameters from the approach (paper Eq. 3).
    Fit,
    /// η from the force jump at the turning point, the rest from the
    /// approach (default: better recovery on the synthetic set, see
    /// BENCHMARKS.md).
    #[default]
    Jump,
}

/// Which solver.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Solver {
    /// Variable projection over the linear parameters (fast, default).
    #[default]
    Separable,
    /// Plain Nelder-Mead (argmin) over all parameters: the reference.
    NelderMead,
}

/// Constraint set on the KVM moduli.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum KvmConstraints {
    /// E0 ≥ 0, E1 ≥ 0, η ≥ 0 (physical; default).
    #[default]
    Physical,
    /// nanite-community's: E1 ≥ 0, Eu = E0 + E1 ≥ 0, η ≥ 0 (E0 may be
    /// negative), to compare on nanite's own feasible set.
    Nanite,
}

/// Options of one fit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FitOptions {
    /// The model.
    pub model: ModelKind,
    /// Contact-point weighting width in m (nanite's `weight_cp`; residuals
    /// × min(1, |x − c|/w)); 0 = off (default).
    pub weight_cp: f64,
    /// Fit a baseline slope (tilt) as well as the offset (default true).
    pub fit_tilt: bool,
    /// Fixed parameters.
    pub fixed: FixedParams,
    /// KVM: η from the fit or from the force jump.
    pub eta_mode: EtaMode,
    /// KVM: indentation time in s, instead of δ_max/v (sets λ bounds and Eapp).
    pub t_ind: Option<f64>,
    /// KVM: λ bounds as multiples of t_ind (default 1/5 and 10).
    pub lambda_bounds: (f64, f64),
    /// Solver.
    pub solver: Solver,
    /// KVM constraint set.
    pub kvm_constraints: KvmConstraints,
}

impl Default for FitOptions {
    fn default() -> Self {
        FitOptions {
            model: ModelKind::Kvm,
            weight_cp: 0.0,
            fit_tilt: true,
            fixed: FixedParams::default(),
            eta_mode: EtaMode::Jump,
            t_ind: None,
            lambda_bounds: (0.2, 10.0),
            solver: Solver::Separable,
            kvm_constraints: KvmConstraints::Physical,
        }
    }
}

impl FitOptions {
    /// Default options for `model`.
    pub fn for_model(model: ModelKind) -> Self {
        FitOptions {
            model,
            ..FitOptions::default()
        }
    }
}

/// Where the nonlinear search ended.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Optimum {
    pub c: f64,
    pub lambda: f64,
    pub theta: [f64; linear::MAXP],
    pub active: u32,
    pub evals: usize,
    pub converged: bool,
    pub c_edge: bool,
}

impl Optimum {
    /// The optimum at (c, λ) with the linear solution there; `c_free`
    /// says whether c was searched (and may sit on the edge of `range`).
    fn at(
        p: &Problem,
        c: f64,
        lambda: f64,
        evals: f64,
        converged: bool,
        c_free: bool,
        range: (f64, f64),
    ) -> Self {
        let s = p.eval(c, lambda);
        let (lo, hi) = range;
        let span = hi - lo;
        Optimum {
            c,
            lambda,
            theta: s.theta,
            active: s.active,
            evals: evals.round() as usize + 1,
            converged,
            c_edge: c_free && (c - lo < 1e-6 * span || hi - c < 1e-6 * span),
        }
    }
}

/// Failure before a fit could be tried: (status code, reason).
pub(crate) type Failure = (&'static str, String);

/// Fits one model to a preprocessed curve. Never panics on bad data: a
/// curve that cannot be fitted gives a result with a status and a reason.
///
/// ```
/// use afmfit::fit::{fit, FitOptions};
/// use afmfit::models::ModelKind;
/// use afmfit::synth::{synthesize, SynthParams};
/// use afmfit::preprocess::{preprocess, PreprocessOptions};
/// let curve = synthesize(&SynthParams::default(), 0);
/// let ind = preprocess(&curve, &PreprocessOptions::default()).unwrap();
/// let r = fit(&ind, &FitOptions::for_model(ModelKind::HertzPara));
/// assert_eq!(r.status, "ok");
/// assert!(r.E_Pa.unwrap() > 0.0);
/// ```
pub fn fit(ind: &Indentation, opts: &FitOptions) -> FitResult {
    let t0 = std::time::Instant::now();
    let mut r = match fit_inner(ind, opts) {
        Ok(r) => r,
        Err((status, reason)) => FitResult::failed(opts.model.key(), status, reason),
    };
    r.fit_time_s = t0.elapsed().as_secs_f64();
    r
}

/// The fit points of the approach inside the fit range: (x m, y N).
pub(crate) fn fit_points(ind: &Indentation) -> (Vec<f64>, Vec<f64>) {
    let (lo, hi) = ind.range;
    let n = ind.approach.len();
    let (mut x, mut y) = (Vec::with_capacity(n), Vec::with_capacity(n));
    for (&xi, &yi) in ind.approach.tip_position.iter().zip(&ind.approach.force) {
        if xi >= lo && xi <= hi {
            x.push(xi);
            y.push(yi);
        }
    }
    (x, y)
}

fn check_contact(x: &[f64], y: &[f64]) -> Result<(), Failure> {
    // Noise from the first fifth of the approach (far from the sample in
    // acquisition order), signal from the largest force above it.
    let m = (x.len() / 5).max(3).min(y.len());
    let base = &y[..m];
    let mean = base.iter().sum::<f64>() / m as f64;
    let sd = (base.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / m as f64).sqrt();
    let peak = y.iter().copied().fold(f64::NEG_INFINITY, f64::max) - mean;
    if !(peak > 3.0 * sd && peak > 0.0) {
        return Err((
            "no_contact",
            format!(
                "the force never rises above the baseline noise (peak {:.3e} N over baseline, noise {:.3e} N)",
                peak, sd
            ),
        ));
    }
    Ok(())
}

fn fit_inner(ind: &Indentation, opts: &FitOptions) -> Result<FitResult, Failure> {
    let (x, y) = fit_points(ind);
    if x.len() < 10 {
        return Err((
            "too_few_points",
            format!("{} points in the fit range, at least 10 needed", x.len()),
        ));
    }
    check_contact(&x, &y)?;
    if opts.solver == Solver::NelderMead {
        return reference::fit(ind, opts, &x, &y);
    }
    if opts.model != ModelKind::Kvm {
        let problem = Problem::new(&x, &y, opts.model, ind.geometry, f64::NAN, opts);
        let opt = search_elastic(
            &problem,
            ind.contact_estimate,
            opts.fixed.contact_point,
            f64::NAN,
        );
        return Ok(uncertainty::finish(&problem, &opt, opts, ind, None));
    }
    let v = ind
        .velocity
        .filter(|v| v.is_finite() && *v > 0.0 && *v < 1.0)
        .ok_or((
            "missing_velocity",
            "KVM needs the approach velocity: give --velocity (m/s), or time stamps to estimate it"
                .to_string(),
        ))?;
    // Seed: the global Ding fit (same data, same free baseline).
    let seed_opts = FitOptions {
        model: ModelKind::Ding,
        fixed: FixedParams {
            e: None,
            ..opts.fixed
        },
        ..opts.clone()
    };
    let ding = Problem::new(&x, &y, ModelKind::Ding, ind.geometry, f64::NAN, &seed_opts);
    // The seed only starts the KVM search (which scans c again), so coarse
    // data are enough; on long curves (≥ 1024 points) a finer seed saves
    // more in the KVM search than it costs (measured: 2,358-point bench
    // 847 → 671 µs, while the 294-point one gains 157 → 139 µs from the
    // coarse seed).
    let cs = coarse_step(&ding);
    let seed_step = if ding.len() >= 1024 {
        (cs as f64).sqrt().floor() as usize
    } else {
        cs
    };
    let seed = search_elastic(
        &ding.decimated(seed_step),
        ind.contact_estimate,
        opts.fixed.contact_point,
        f64::NAN,
    );
    let mut evals = seed.evals;

    let mut flags = Vec::new();
    let mut jump = None;
    if opts.eta_mode == EtaMode::Jump && opts.fixed.eta.is_none() {
        match ind
            .retract
            .as_ref()
            .map(|r| eta_jump::measure(&ind.approach, r))
        {
            Some(Ok(j)) => jump = Some(j),
            Some(Err(e)) => flags.push(format!("eta_jump_unavailable ({e})")),
            None => flags.push("eta_jump_unavailable (no retract segment)".to_string()),
        }
    }
    let v_r = ind.retract_velocity.unwrap_or(v);
    let with_eta = |eta: Option<f64>| FitOptions {
        fixed: FixedParams { eta, ..opts.fixed },
        ..opts.clone()
    };
    let mut eta_fixed = opts.fixed.eta;
    let mut jump_info = None;
    let mut warm = None;
    if let Some(j) = jump {
        match eta_jump::viscosity(&j, seed.c, v, v_r, &ind.geometry, None) {
            Some((eta0, _)) => {
                // First pass with the raw jump, searched on coarse data
                // only: just E1 and λ are needed, for the Maxwell
                // relaxation during the hold.
                let o = with_eta(Some(eta0));
                let first = ding.reconfigured(ModelKind::Kvm, v, &o);
                let o1 = search_kvm(&first, &o, seed.c, None, true);
                evals += o1.evals;
                let (model, _, _) = first.unpack(&o1.theta);
                let e1 = opts.fixed.e1.unwrap_or(model[1]);
                let t_ind = opts.t_ind.unwrap_or((o1.c - x_min(&x)) / v);
                let (eta1, eta_se) = eta_jump::viscosity(
                    &j,
                    o1.c,
                    v,
                    v_r,
                    &ind.geometry,
                    Some((e1, o1.lambda, t_ind)),
                )
                .unwrap_or((eta0, f64::NAN));
                eta_fixed = Some(eta1);
                jump_info = Some((j.force_jump, eta_se));
                warm = Some(o1);
            }
            None => {
                flags.push("eta_jump_unavailable (no indentation at the turning point)".to_string())
            }
        }
    }
    let final_opts = with_eta(eta_fixed);
    let problem = ding.reconfigured(ModelKind::Kvm, v, &final_opts);
    let mut opt = search_kvm(&problem, &final_opts, seed.c, warm.as_ref(), false);
    if final_opts.fixed.eta.is_none()
        && final_opts.fixed.contact_point.is_none()
        && final_opts.fixed.lambda.is_none()
    {
        opt = other_lambda_basin(&problem, &final_opts, seed.c, opt);
    }
    opt.evals += evals;
    let mut r = uncertainty::finish(&problem, &opt, &final_opts, ind, jump_info);
    r.velocity_m_per_s = Some(v);
    r.eta_mode = Some(
        if jump_info.is_some() {
            "jump"
        } else if opts.fixed.eta.is_some() {
            "fixed"
        } else {
            "fit"
        }
        .to_string(),
    );
    for f in flags {
        r.flag(&f);
    }
    Ok(r)
}

pub(crate) fn x_min(x: &[f64]) -> f64 {
    x.iter().copied().fold(f64::INFINITY, f64::min)
}

/// Search range of the contact point over sorted tip positions: at least
/// five points in contact, at most all of them.
fn c_range(x: &[f64]) -> (f64, f64) {
    let n = x.len();
    (x[4.min(n - 1)], x[n - 1])
}

/// Decimation step for coarse scans: about 64 points. None with
/// contact-point weighting, whose profile decimated data does not follow
/// (the optimum moved by 100 nm on a real curve).
fn coarse_step(p: &Problem) -> usize {
    if p.weight_cp > 0.0 {
        1
    } else {
        (p.len() / 40).max(1)
    }
}

/// Global 1-D search of the contact point for a fixed λ: a grid over the
/// whole range (and around the seed) on coarse data, then Brent on all
/// points in the best bracket.
pub(crate) fn search_elastic(
    p: &Problem,
    seed: Option<f64>,
    fixed_c: Option<f64>,
    lambda: f64,
) -> Optimum {
    let mut evals = 0.0;
    let (lo, hi) = c_range(&p.x);
    let (c, converged) = if let Some(c) = fixed_c {
        (c, true)
    } else {
        let step = coarse_step(p);
        let coarse = p.decimated(step);
        let xmin = p.x[0];
        // With contact-point weighting the profile is rougher: scan finer
        // and refine more local minima.
        let (n_grid, n_starts) = if p.weight_cp > 0.0 { (64, 4) } else { (20, 2) };
        let mut cands: Vec<f64> = (0..=n_grid)
            .map(|i| lo + (hi - lo) * i as f64 / n_grid as f64)
            .collect();
        if let Some(s) = seed.filter(|s| *s > lo && *s < hi) {
            let w = 0.3 * (s - xmin);
            cands.extend((0..=8).map(|i| (s - w + 2.0 * w * i as f64 / 8.0).clamp(lo, hi)));
        }
        cands.sort_by(f64::total_cmp);
        cands.dedup();
        let vals: Vec<f64> = cands.iter().map(|&c| coarse.eval(c, lambda).cost).collect();
        evals += cands.len() as f64 / step as f64;
        // Local minima of the scan, best first.
        let mut minima: Vec<usize> = (0..vals.len())
            .filter(|&i| {
                (i == 0 || vals[i] <= vals[i - 1])
                    && (i + 1 == vals.len() || vals[i] <= vals[i + 1])
            })
            .collect();
        minima.sort_by(|&a, &b| vals[a].total_cmp(&vals[b]));
        minima.truncate(n_starts);
        // Refine a second basin only when the scan cannot tell it apart.
        if let Some(&first) = minima.first() {
            let margin = if p.weight_cp > 0.0 {
                f64::INFINITY
            } else {
                1.05
            };
            minima.retain(|&i| vals[i] <= vals[first] * margin);
        }
        let dx = (hi - lo) / p.len() as f64;
        let mut best = (f64::NAN, f64::INFINITY);
        let mut n_full = 0usize;
        for &b in &minima {
            let a = cands[b.saturating_sub(1)];
            let z = cands[(b + 1).min(cands.len() - 1)];
            // Refine on coarse data (cheap), then on all points in a narrow
            // bracket around the coarse optimum.
            let mut n_coarse = 0usize;
            let (cc, _) = search::brent(
                |c| {
                    n_coarse += 1;
                    coarse.eval(c, lambda).cost
                },
                a,
                z,
                0.2 * dx * step as f64,
                100,
            );
            evals += n_coarse as f64 / step as f64;
            let mut half = if step > 1 {
                1.5 * step as f64 * dx
            } else {
                (z - a) / 2.0
            };
            // On more points the optimum can sit just past the coarse
            // bracket (2 nm past it, 0.24 % lower in χ², on one of the
            // twelve reference-test curves): the finer stages may widen
            // their window up to the next candidates.
            let wide = (
                cands[b.saturating_sub(2)],
                cands[(b + 2).min(cands.len() - 1)],
            );
            // Long curves: an intermediate level (every √step-th point)
            // narrows the bracket before the full data.
            let mut cc = cc;
            if step >= 8 {
                let ms = (step as f64).sqrt().round() as usize;
                let mid = p.decimated(ms);
                let mut n_mid = 0usize;
                let (cm, _) = windowed_brent(
                    |c| {
                        n_mid += 1;
                        mid.eval(c, lambda).cost
                    },
                    cc,
                    half,
                    wide,
                    0.2 * dx * ms as f64,
                );
                evals += n_mid as f64 / ms as f64;
                cc = cm;
                half = 1.5 * ms as f64 * dx;
            }
            let (c, fc) = windowed_brent(
                |c| {
                    n_full += 1;
                    p.eval(c, lambda).cost
                },
                cc,
                half,
                wide,
                1e-2 * dx,
            );
            if fc < best.1 {
                best = (c, fc);
            }
        }
        // Contact-point weights put kinks in the profile wherever a point
        // crosses c or c ± w: scan the neighbourhood finely for a
        // neighbouring, slightly deeper minimum.
        if p.weight_cp > 0.0 && best.0.is_finite() {
            let (w_lo, w_hi) = ((best.0 - 8.0 * dx).max(lo), (best.0 + 8.0 * dx).min(hi));
            let grid: Vec<f64> = (0..=64)
                .map(|i| w_lo + (w_hi - w_lo) * i as f64 / 64.0)
                .collect();
            let vals: Vec<f64> = grid.iter().map(|&c| p.eval(c, lambda).cost).collect();
            n_full += grid.len();
            let mut order: Vec<usize> = (0..grid.len()).collect();
            order.sort_by(|&a, &b| vals[a].total_cmp(&vals[b]));
            for &i in order.iter().take(3) {
                let (a, z) = (grid[i.saturating_sub(1)], grid[(i + 1).min(grid.len() - 1)]);
                let (c, fc) = search::brent(
                    |c| {
                        n_full += 1;
                        p.eval(c, lambda).cost
                    },
                    a,
                    z,
                    1e-4 * dx,
                    100,
                );
                if fc < best.1 {
                    best = (c, fc);
                }
            }
        }
        let c = best.0;
        evals += n_full as f64;
        (c, true)
    };
    Optimum::at(p, c, lambda, evals, converged, fixed_c.is_none(), (lo, hi))
}

/// Brent in the window `centre ± half` within `bracket`; when the minimum
/// lands on an edge of the window (the finer data's optimum lay outside
/// it), the window moves there and doubles, up to four times.
fn windowed_brent(
    mut f: impl FnMut(f64) -> f64,
    centre: f64,
    half: f64,
    bracket: (f64, f64),
    tol: f64,
) -> (f64, f64) {
    let (mut centre, mut half) = (centre, half);
    let mut best = (centre, f64::INFINITY);
    for _ in 0..5 {
        let (lo, hi) = (
            (centre - half).max(bracket.0),
            (centre + half).min(bracket.1),
        );
        let (c, fc) = search::brent(&mut f, lo, hi, tol, 100);
        if fc < best.1 {
            best = (c, fc);
        }
        let edge = 1e-3 * (hi - lo) + 2.0 * tol;
        let at_lo = c - lo < edge && lo > bracket.0;
        let at_hi = hi - c < edge && hi < bracket.1;
        if !(at_lo || at_hi) {
            break;
        }
        centre = c;
        half *= 2.0;
    }
    best
}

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

/// KVM search over contact point and relaxation time: Nelder-Mead on
/// (c, u) over coarse data from the Ding seed (or a warm start from an
/// earlier pass on the same curve), then on all points from there, then a
/// check of the neighbouring data points as contact point. With
/// `coarse_only` the last two stages are skipped.
fn search_kvm(
    p: &Problem,
    opts: &FitOptions,
    c_seed: f64,
    warm: Option<&Optimum>,
    coarse_only: bool,
) -> Optimum {
    let xmin = p.x[0];
    let map = LambdaMap::new(opts, xmin, p.velocity);
    let (lo, hi) = c_range(&p.x);
    if let Some(lambda) = opts.fixed.lambda {
        return search_elastic(p, Some(c_seed), opts.fixed.contact_point, lambda);
    }
    let dx = (hi - lo) / p.len() as f64;
    let step = coarse_step(p);
    let q_step = |q: &Problem| if q.len() == p.len() { 1.0 } else { step as f64 };
    let coarse = p.decimated(step);
    let mut evals = 0.0f64;
    let cost = |q: &Problem, c: f64, u: f64| {
        if !(c > xmin && c <= hi + (hi - lo)) {
            return f64::INFINITY;
        }
        q.eval(c, map.lambda(c, u)).cost
    };
    let (c, u, converged) = if let Some(c) = opts.fixed.contact_point {
        let mut best = (0.0, f64::INFINITY);
        for i in 0..=6 {
            let r = map.rho_lo + (map.rho_hi - map.rho_lo) * i as f64 / 6.0;
            let v = cost(p, c, map.u(r));
            if v < best.1 {
                best = (r, v);
            }
        }
        let width = (map.rho_hi - map.rho_lo) / 6.0;
        let mut n = 0usize;
        let (r, _) = search::brent(
            |r| {
                n += 1;
                cost(p, c, map.u(r))
            },
            (best.0 - width).max(map.rho_lo),
            (best.0 + width).min(map.rho_hi),
            1e-6,
            100,
        );
        evals += 7.0 + n as f64;
        (c, map.u(r), true)
    } else {
        let nm = |q: &Problem, start: [f64; 2], step: [f64; 2], xtol: [f64; 2], max: usize| {
            search::nelder_mead_2d(|z| cost(q, z[0], z[1]), start, step, xtol, max)
        };
        // Levenberg-Marquardt where the projected Jacobian is available,
        // Nelder-Mead otherwise.
        // On coarse data: Levenberg-Marquardt (its Jacobian smoothed over
        // the kinks) to get close fast, then a small Nelder-Mead simplex,
        // which steps across kinks; Nelder-Mead alone where the Jacobian is
        // not available.
        let refine = |q: &Problem, start: [f64; 2], step: [f64; 2], xtol: [f64; 2], max: usize| {
            let qs = q_step(q);
            match levenberg_marquardt(q, &map, start, hi, dx * qs, 0.5 * dx * qs) {
                // The jump estimator's first pass only needs E1 and λ
                // roughly (for the Maxwell correction): no polish there.
                Some(r) if coarse_only => r,
                Some((b, _, n, _)) => {
                    let (b2, f2, n2, c2) = nm(q, b, [dx * qs, 0.3], xtol, 120);
                    (b2, f2, n + n2, c2)
                }
                None => nm(q, start, step, xtol, max),
            }
        };
        let (mut best, mut conv) = match warm {
            Some(w) => {
                // A warm start from an earlier pass on the same curve is
                // already in the basin: go straight to the full data
                // (Nelder-Mead on coarse data first only where
                // Levenberg-Marquardt does not apply).
                let start = [w.c, map.u((w.lambda / map.t_ind(w.c)).ln())];
                if p.weight_cp > 0.0 || p.geometry.bottom_effect.is_some() {
                    let (b, _, n, cv) = nm(&coarse, start, [2.0 * dx, 0.5], [0.1 * dx, 1e-3], 300);
                    evals += n as f64 / step as f64;
                    (b, cv)
                } else {
                    (start, true)
                }
            }
            None => {
                // Global scan in c (λ on three levels) on coarse data, plus
                // the Ding seed and the contact-point estimate; Nelder-Mead
                // from the seed, and also from the scan's best when that
                // lies in another basin.
                let best_u_at = |c: f64, levels: usize| {
                    let mut best = (0.0, f64::INFINITY);
                    for i in 0..levels {
                        let r = map.rho_lo
                            + (map.rho_hi - map.rho_lo) * (i as f64 + 0.5) / levels as f64;
                        let u = map.u(r);
                        let v = cost(&coarse, c, u);
                        if v < best.1 {
                            best = (u, v);
                        }
                    }
                    best
                };
                let (u_seed, f_seed) = best_u_at(c_seed, 6);
                let mut scan_best = (c_seed, u_seed, f_seed);
                let mut n_scan = 6;
                for i in 0..=12 {
                    let c = lo + (hi - lo) * i as f64 / 12.0;
                    let (u, v) = best_u_at(c, 2);
                    n_scan += 2;
                    if v < scan_best.2 {
                        scan_best = (c, u, v);
                    }
                }
                evals += n_scan as f64 / step as f64;
                let depth = (c_seed - xmin).max(dx);
                let step0 = [(0.03 * depth).max(3.0 * dx), 1.0];
                let (mut b, mut fb, n, mut cv) =
                    refine(&coarse, [c_seed, u_seed], step0, [0.1 * dx, 1e-3], 300);
                evals += n as f64 / step as f64;
                if (scan_best.0 - c_seed).abs() > 0.03 * (hi - lo) {
                    let depth2 = (scan_best.0 - xmin).max(dx);
                    let step2 = [(0.03 * depth2).max(3.0 * dx), 1.0];
                    let (b2, f2, n2, c2) = refine(
                        &coarse,
                        [scan_best.0, scan_best.1],
                        step2,
                        [0.1 * dx, 1e-3],
                        300,
                    );
                    evals += n2 as f64 / step as f64;
                    if f2 < fb {
                        (b, fb, cv) = (b2, f2, c2);
                    }
                }
                let _ = fb;
                (b, cv)
            }
        };
        if !coarse_only || step == 1 {
            // Full data from the coarse optimum.
            // Levenberg-Marquardt on the variable-projection Jacobian where
            // it applies (no weighting, no bottom effect); Nelder-Mead
            // otherwise.
            let (b2, f2, n2, c2) = match levenberg_marquardt(p, &map, best, hi, dx, 0.0) {
                Some(r) => r,
                None => nm(p, best, [1.5 * dx, 0.2], [0.01 * dx, 3e-4], 300),
            };
            evals += n2 as f64;
            best = b2;
            let fbest = f2;
            conv = c2;
            // Sawtooth: the profile is smooth between data points and kinked
            // at them (a point entering contact adds √δ): try the
            // neighbouring data points as contact point.
            let k = p.x.partition_point(|&x| x < best[0]);
            let mut improved = None;
            for j in k.saturating_sub(2)..(k + 2).min(p.len()) {
                let cm = p.x[j];
                let v = cost(p, cm, best[1]);
                evals += 1.0;
                if v < fbest && improved.is_none_or(|(_, fv)| v < fv) {
                    improved = Some((cm, v));
                }
            }
            if let Some((cj, _)) = improved {
                // Nelder-Mead here, not Levenberg-Marquardt: its simplex also
                // moves λ across the kink and recovered the synthetic truth
                // better (Eapp 0.29 % vs 0.39 % median error).
                let (b3, f3, n3, c3) = nm(p, [cj, best[1]], [0.5 * dx, 0.1], [0.02 * dx, 5e-4], 40);
                evals += n3 as f64;
                // Capped at 40 evaluations on all points (was 80): the
                // recovery on the synthetic set is unchanged (Eapp 0.298 %,
                // Eu 1.40 %, η 8.60 %, contact point 1.76 nm median error;
                // coverage 0.97/0.98/0.87) and a 2,358-point fit is 15 %
                // cheaper.
                // Taken only when lower; convergence stays that of the
                // main refinement (this short simplex often stops at its
                // evaluation cap, which says nothing about the optimum).
                let _ = c3;
                if f3 < fbest {
                    best = b3;
                }
            }
        }
        (best[0], best[1], conv)
    };
    let lambda = map.lambda(c, u);
    Optimum::at(
        p,
        c,
        lambda,
        evals,
        converged,
        opts.fixed.contact_point.is_none(),
        (lo, hi),
    )
}

/// With η free (`eta = fit`) the KVM profile in (c, λ) has separate λ
/// basins that the scan of [`search_kvm`] can miss: against the reference
/// Nelder-Mead over all parameters it ended 3.9 % and 0.44 % higher in χ²
/// on 2 of 6 synthetic curves, each time in another λ basin (the profile
/// at the reference's λ, c free, reaches the reference's χ²). Here λ is
/// probed on six levels across its bounds away from the optimum's, each
/// with a short Brent search of c nearby on all points (coarse data do
/// not tell these basins apart: on one curve the reference's optimum is
/// the worse one there); the full search is restarted from the best probe
/// and kept when its χ² is lower (then at most 2e-4 above the reference
/// on 12 seeded curves). Only for a free η: with η fixed (as `eta = jump`
/// fixes it) the search was at or below the reference on all 12, and the
/// probe would nearly double the fit's cost.
fn other_lambda_basin(p: &Problem, opts: &FitOptions, c_seed: f64, opt: Optimum) -> Optimum {
    // Six levels and twelve Brent steps each: eight and twenty reached the
    // same basins on the test curves (tests/reference_solver.rs).
    const LEVELS: usize = 6;
    const STEPS: usize = 12;
    let map = LambdaMap::new(opts, p.x[0], p.velocity);
    let (lo, hi) = c_range(&p.x);
    let xmin = p.x[0];
    let cost = |c: f64, rho: f64| {
        if !(c > xmin && c <= hi + (hi - lo)) {
            return f64::INFINITY;
        }
        p.eval(c, map.t_ind(c) * rho.exp()).cost
    };
    let width = (map.rho_hi - map.rho_lo) / LEVELS as f64;
    let rho_opt = (opt.lambda / map.t_ind(opt.c)).ln();
    let w = (0.1 * (opt.c - xmin)).max(5.0 * (hi - lo) / p.len() as f64);
    let mut evals = 0usize;
    let mut probe: Option<(f64, f64, f64)> = None;
    for i in 0..LEVELS {
        let rho = map.rho_lo + width * (i as f64 + 0.5);
        if (rho - rho_opt).abs() < width {
            continue;
        }
        let (c, f) = search::brent(
            |c| {
                evals += 1;
                cost(c, rho)
            },
            opt.c - w,
            opt.c + w,
            1e-3 * w,
            STEPS,
        );
        if probe.is_none_or(|(_, _, fb)| f < fb) {
            probe = Some((c, rho, f));
        }
    }
    let mut opt = opt;
    let Some((c, rho, _)) = probe else {
        return opt;
    };
    let warm = Optimum {
        c,
        lambda: map.t_ind(c) * rho.exp(),
        ..opt
    };
    let other = search_kvm(p, opts, c_seed, Some(&warm), false);
    opt.evals += evals + other.evals + 2;
    if p.eval(other.c, other.lambda).cost < p.eval(opt.c, opt.lambda).cost {
        Optimum {
            evals: opt.evals,
            ..other
        }
    } else {
        opt
    }
}

/// Levenberg-Marquardt refinement of a KVM optimum in (c, ρ) from
/// `start` = (c, u), with Gauss-Newton terms from
/// [`Problem::kvm_gauss_newton`]. Returns (c, u), cost, evaluations
/// (a Gauss-Newton pass counts as two) and convergence, or `None` where
/// the Jacobian is not available.
fn levenberg_marquardt(
    p: &Problem,
    map: &LambdaMap,
    start: [f64; 2],
    hi: f64,
    dx: f64,
    delta_floor: f64,
) -> Option<([f64; 2], f64, usize, bool)> {
    let xmin = p.x[0];
    let dlnl = |c: f64| {
        if map.t_ind_fixed.is_some() {
            0.0
        } else {
            1.0 / (c - xmin)
        }
    };
    let lam = |c: f64, rho: f64| map.t_ind(c) * rho.exp();
    let (mut c, mut rho) = (start[0], map.rho(start[1]));
    let mut sol = p.eval(c, lam(c, rho));
    let mut evals = 1usize;
    let mut mu = 1e-3;
    let mut converged = false;
    for _ in 0..30 {
        let (jj, g) = p.kvm_gauss_newton(c, lam(c, rho), dlnl(c), &sol, delta_floor)?;
        evals += 2;
        let mut accepted = false;
        for _ in 0..8 {
            let a = [
                [jj[0][0] * (1.0 + mu), jj[0][1]],
                [jj[1][0], jj[1][1] * (1.0 + mu)],
            ];
            let det = a[0][0] * a[1][1] - a[0][1] * a[1][0];
            if !(det.abs() > 0.0 && det.is_finite()) {
                mu *= 10.0;
                continue;
            }
            let mut dc = (a[1][1] * g[0] - a[0][1] * g[1]) / det;
            let mut dr = (a[0][0] * g[1] - a[1][0] * g[0]) / det;
            // On a λ bound with the step pointing out: the step in c alone.
            if (rho <= map.rho_lo && dr < 0.0) || (rho >= map.rho_hi && dr > 0.0) {
                dr = 0.0;
                dc = g[0] / a[0][0];
            }
            let c_new = (c + dc).clamp(xmin + 1e-3 * dx, hi);
            let r_new = (rho + dr).clamp(map.rho_lo, map.rho_hi);
            let s_new = p.eval(c_new, lam(c_new, r_new));
            evals += 1;
            if s_new.cost < sol.cost {
                let small = (c_new - c).abs() < 1e-3 * dx && (r_new - rho).abs() < 1e-5;
                let tiny = sol.cost - s_new.cost <= 1e-10 * sol.cost;
                c = c_new;
                rho = r_new;
                sol = s_new;
                mu = (mu / 3.0).max(1e-9);
                accepted = true;
                converged = small || tiny;
                break;
            }
            mu *= 4.0;
        }
        if !accepted || converged {
            converged = true;
            break;
        }
    }
    Some(([c, map.u(rho)], sol.cost, evals, converged))
}

/// Eapp (Pa) from E0, E1 (Pa), λ, t_ind (s).
pub(crate) fn apparent(e0: f64, e1: f64, lambda: f64, t_ind: f64) -> f64 {
    kvm::apparent_modulus(e0, e1, lambda, t_ind)
}
