//! Fitting an [`Indentation`] with one model: options, the separable
//! solver (default) and the reference Nelder-Mead, results.
//!
//! The separable solver (model.md §6) profiles out the linear parameters
//! (`problem`): elastic models search only the contact point (a global
//! grid over the whole fit range, then Brent); KVM searches contact point
//! and relaxation time (seeded by a global Ding fit, then a 2-D
//! Nelder-Mead with a smooth bound transform for λ and a final check of
//! the neighbouring data points as contact point, where the √δ term makes
//! the profile a sawtooth). Nothing is carried from one curve to the next.
//!
//! Where things are: [`FitOptions`] and the other settings in `options`;
//! [`fit`], which checks the data and runs the searches (the Ding seed, the
//! η jump, the final KVM search), here; the contact-point search of elastic
//! models (and of KVM at a fixed λ) in `elastic_search`; the KVM search over
//! contact point and λ in `kvm_search`, with λ's bound transform in
//! `lambda_map`; the end point both searches return in `optimum`; the 1-D
//! and 2-D minimisers they use in `search`; whether the fit found a contact
//! at all (`no_contact`, `weak_contact`) in [`contact_evidence`].

pub mod contact_evidence;
pub(crate) mod contact_sums;
mod elastic_search;
pub(crate) mod eta_jump;
pub(crate) mod evaluate;
mod flags;
mod kvm_search;
mod lambda_map;
pub(crate) mod linear;
mod optimum;
mod options;
pub(crate) mod problem;
pub mod reference;
mod result;
mod row;
pub(crate) mod search;
mod status;
pub(crate) mod uncertainty;

pub use evaluate::model_force;
pub use flags::{Flag, Flags};
pub use options::{EtaMode, FitOptions, FixedParams, KvmConstraints, Solver};
pub use result::{Estimate, EtaSource, FitResult, KvmParams, Params};
pub use row::FitRow;
pub use status::Status;

pub(crate) use lambda_map::LambdaMap;
pub(crate) use optimum::Optimum;

use crate::models::{kvm, ModelKind};
use crate::preprocess::Indentation;
use elastic_search::search_elastic;
use kvm_search::{other_lambda_basin, search_kvm};
use optimum::coarse_step;
use problem::Problem;

/// Failure before a fit could be tried: (status code, reason).
pub(crate) type Failure = (Status, String);

/// Fits one model to a preprocessed curve. Never panics on bad data: a
/// curve that cannot be fitted gives a result with a status and a reason.
///
/// ```
/// use afmfit::fit::{fit, FitOptions, Status};
/// use afmfit::models::ModelKind;
/// use afmfit::synth::{synthesize, SynthParams};
/// use afmfit::preprocess::{preprocess, PreprocessOptions};
/// let curve = synthesize(&SynthParams::default(), 0);
/// let ind = preprocess(&curve, &PreprocessOptions::default()).unwrap();
/// let r = fit(&ind, &FitOptions::for_model(ModelKind::HertzPara));
/// assert_eq!(r.status, Status::Ok);
/// assert!(r.e_pa().unwrap().value > 0.0);
/// ```
pub fn fit(ind: &Indentation, opts: &FitOptions) -> FitResult {
    let t0 = std::time::Instant::now();
    let mut r = match fit_inner(ind, opts) {
        Ok((r, sums)) => contact_evidence::judge(r, ind, opts, &sums),
        Err((status, reason)) => FitResult::failed(opts.model, status, reason),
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

/// A quick refusal before any fit, of curves whose force never leaves the
/// noise. It cannot see drift (the first fifth's noise against the peak),
/// so the decisive test comes after the fit: [`contact_evidence`].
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
            Status::NoContact,
            format!(
                "the force never rises above the baseline noise (peak {:.3e} N over baseline, noise {:.3e} N)",
                peak, sd
            ),
        ));
    }
    Ok(())
}

/// A fit before the contact evidence is judged: the result and the sums
/// the judgement needs.
type Fitted = (FitResult, contact_evidence::FitSums);

fn fit_inner(ind: &Indentation, opts: &FitOptions) -> Result<Fitted, Failure> {
    let (x, y) = fit_points(ind);
    if x.len() < 10 {
        return Err((
            Status::TooFewPoints,
            format!("{} points in the fit range, at least 10 needed", x.len()),
        ));
    }
    check_contact(&x, &y)?;
    if opts.solver == Solver::NelderMead {
        let r = reference::fit(ind, opts, &x, &y)?;
        return Ok((r, contact_evidence::FitSums::of_points(&x, &y, opts)));
    }
    if opts.model != ModelKind::Kvm {
        let problem = Problem::new(&x, &y, opts.model, ind.geometry, f64::NAN, opts);
        let opt = search_elastic(
            &problem,
            ind.contact_estimate,
            opts.fixed.contact_point,
            f64::NAN,
        );
        let r = uncertainty::finish(&problem, &opt, opts, ind, None);
        return Ok((r, contact_evidence::FitSums::of_problem(&problem, &opt)));
    }
    let v = ind
        .velocity
        .filter(|v| v.is_finite() && *v > 0.0 && *v < 1.0)
        .ok_or_else(|| {
            let why = if ind.approach.time.is_empty() {
                "KVM needs the approach velocity: set preprocess.velocity (m/s), or give time stamps to estimate it"
            } else {
                // Stamps were there, but the tip position does not fall
                // over them (all equal, out of order, or absurd).
                "KVM needs the approach velocity, and the time stamps give none (the tip position does not fall over them): set preprocess.velocity (m/s)"
            };
            (Status::MissingVelocity, why.to_string())
        })?;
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
        match ind.retract.as_ref().map(|r| match &ind.retract_unpaired {
            Some(why) => Err(why.clone()),
            None => eta_jump::measure(&ind.approach, r),
        }) {
            Some(Ok(j)) => jump = Some(j),
            Some(Err(e)) => flags.push(Flag::EtaJumpUnavailable(e.to_string())),
            None => flags.push(Flag::EtaJumpUnavailable("no retract segment".into())),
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
            None => flags.push(Flag::EtaJumpUnavailable(
                "no indentation at the turning point".into(),
            )),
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
    let sums = contact_evidence::FitSums::of_elastic_seed(&ding, &[seed.c, opt.c]);
    let mut r = uncertainty::finish(&problem, &opt, &final_opts, ind, jump_info);
    r.velocity_m_per_s = Some(v);
    r.eta_source = Some(if jump_info.is_some() {
        EtaSource::Jump
    } else if opts.fixed.eta.is_some() {
        EtaSource::Fixed
    } else {
        EtaSource::Fit
    });
    for f in flags {
        r.flag(f);
    }
    Ok((r, sums))
}

pub(crate) fn x_min(x: &[f64]) -> f64 {
    x.iter().copied().fold(f64::INFINITY, f64::min)
}

/// Eapp (Pa) from E0, E1 (Pa), λ, t_ind (s).
pub(crate) fn apparent(e0: f64, e1: f64, lambda: f64, t_ind: f64) -> f64 {
    kvm::apparent_modulus(e0, e1, lambda, t_ind)
}
