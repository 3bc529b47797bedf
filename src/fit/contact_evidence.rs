//! Is there a contact at all? The evidence, after a fit, that the contact
//! model explains the approach better than a baseline alone (issue 17).
//!
//! A force law with a free contact point fits *something* to any data: on
//! pure noise it finds E ≈ 0.1 Pa, on a drifting baseline it bends the
//! Hertz term to the drift (a real JPK curve without contact gave E = 4 Pa,
//! r² = 0.48). Two numbers decide, from sums the fit already has (one more
//! pass over the points off the sample, and for KVM two evaluations):
//!
//! 1. **Significance**: an F statistic of the contact model against the
//!    null model "a baseline that may drift and tilt": its own baseline
//!    without the contact terms, a straight line a + b·x over the whole
//!    fit range (x the tip position, m; with `--no-tilt` or a fixed
//!    baseline, what of it the fit leaves free):
//!
//!    F = ((RSS₀ − RSS₁) / q) / (RSS₁ / (n − p)),
//!
//!    RSS₀ the null model's residual sum of squares (N², closed form from
//!    Σ1, Σx, Σx², Σy, Σxy, Σy²: [`line_rss`]), RSS₁ the contact model's (N²),
//!    q the contact parameters searched (moduli, a fitted η, the contact
//!    point, λ), p all free parameters, n the points. With E = 0 the
//!    contact model *is* the line, so without contact F is what a free
//!    contact point scrapes from noise. As the contact point is searched,
//!    F is then the maximum over c of such statistics, not Fisher's F:
//!    simulated on pure noise (Hertz, 30, 100 and 1,000 points, 200–300
//!    draws each) its 99th percentile is 3–4 and its largest value 4.7.
//!    Hence **F < 10: no contact**, F < 50: weak.
//! 2. **Size**: the contact force at the deepest point of the fit range
//!    (the fitted contact terms there, baseline excluded, N) against the
//!    noise s (N): the rms residual about a straight line through the
//!    points off the sample (x ≥ c, at least 10 of them: drift a line
//!    misses counts as noise, a misfit of the force law in contact does
//!    not), else √(RSS₁/(n − p)). With tens of thousands of points F is large for
//!    any shape a line cannot follow (a slow drift, a thermal bend), but
//!    the force the contact term claims stays within a few noise widths:
//!    3.6 s on that JPK curve, at most 1.3 s on noise of 1,000 points (6 s
//!    on 30 points, where F says no). A force trigger, as instruments end
//!    an approach, is tens to hundreds of s above the baseline (at least
//!    14 s on the shared synthetic set). Hence **contact force < 4 s: no
//!    contact**, < 10 s: weak.
//!
//! Below either "no contact" bound the result is `no_contact`
//! ([`Status::NoContact`](super::Status), the fitted values dropped, the
//! reason giving both numbers); below either "weak" bound it stays `ok`
//! with the flag `weak_contact` ([`Flag::WeakContact`](super::Flag)). The
//! bounds are dimensionless (F, force over noise); every input is SI.
//! With contact-point weighting (`--weight-cp`, nanite's default) the fit
//! leaves the points near its contact point out on purpose, so unweighted
//! residuals cannot refuse it: "no contact" is then only flagged
//! `weak_contact`.
//!
//! KVM is judged on its elastic seed (the Ding fit of the same points and
//! baseline that starts its search, at the better of the seed's and KVM's
//! contact point): η from the force jump is imposed on the approach, not
//! found in it, and would otherwise count as contact force (or, absorbing
//! the curve with E0 = E1 = 0, hide one). So KVM and the elastic models
//! agree on whether a curve has a contact. With the reference solver a
//! KVM fit counts its own terms, η only when fitted.
//!
//! ```
//! use afmfit::fit::contact_evidence::{ContactEvidence, Verdict};
//! // 1,000 points; the baseline alone leaves 1.0e-20 N², the contact model 2.5e-22 N²
//! // with 4 free parameters, 2 of them (E, contact point) for the contact.
//! let e = ContactEvidence::new(1000, 1.0e-20, 2.5e-22, 2, 4, 2.0e-9, None);
//! assert!(e.f_statistic > 1e4);
//! assert!((e.noise_n - (2.5e-22_f64 / 996.0).sqrt()).abs() < 1e-18);
//! assert_eq!(e.verdict(), Verdict::Clear);
//! // The same fit, but its contact force only 2 noise widths.
//! let weak = ContactEvidence::new(1000, 1.0e-20, 2.5e-22, 2, 4, 2.0 * e.noise_n, None);
//! assert_eq!(weak.verdict(), Verdict::None);
//! ```

use super::problem::{range_sums, Problem};
use super::{EtaSource, FitOptions, FitResult, Flag, Optimum, Params, Status};
use crate::models::{elastic_shape, kvm, ModelKind};
use crate::preprocess::Indentation;

/// Below this F the contact model is not significantly better than its
/// baseline alone: `no_contact`.
pub const F_NONE: f64 = 10.0;
/// Below this F (and at or above [`F_NONE`]) the contact is weak.
pub const F_CLEAR: f64 = 50.0;
/// Below this contact force, in noise standard deviations, there is no
/// contact worth a modulus: `no_contact`.
pub const FORCE_NONE: f64 = 4.0;
/// Below this contact force, in noise standard deviations (and at or
/// above [`FORCE_NONE`]), the contact is weak.
pub const FORCE_CLEAR: f64 = 10.0;

/// What the evidence says.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Significant and well above the noise.
    Clear,
    /// Between the bounds: fitted, flagged `weak_contact`.
    Weak,
    /// No contact: `no_contact`.
    None,
}

/// The two numbers of the test (module docs) and their inputs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactEvidence {
    /// F of the contact model against its baseline alone (dimensionless).
    pub f_statistic: f64,
    /// Contact force at the deepest fitted point, baseline removed, N.
    pub contact_force_n: f64,
    /// Noise standard deviation, N: the rms about a line through the points
    /// off the sample, else s = √(RSS₁/(n − p)).
    pub noise_n: f64,
}

impl ContactEvidence {
    /// From `n` points, the null model's (the baseline alone) residual sum
    /// of squares `rss_null` (N²),
    /// the contact model's `rss_contact` (N²), its `contact_params` (q) and
    /// `free_params` (p), its `contact_force` (N) and the noise (N) of the
    /// points off the sample, if known (else √(RSS₁/(n − p))).
    pub fn new(
        n: usize,
        rss_null: f64,
        rss_contact: f64,
        contact_params: usize,
        free_params: usize,
        contact_force: f64,
        baseline_noise: Option<f64>,
    ) -> Self {
        let dof = n.saturating_sub(free_params).max(1) as f64;
        let s2 = rss_contact.max(0.0) / dof;
        let q = contact_params.max(1) as f64;
        let f_statistic = if s2 > 0.0 {
            (rss_null - rss_contact) / q / s2
        } else if rss_null > 0.0 {
            f64::INFINITY
        } else {
            0.0
        };
        ContactEvidence {
            f_statistic,
            contact_force_n: contact_force,
            noise_n: baseline_noise.unwrap_or(s2.sqrt()),
        }
    }

    /// Contact force over noise (dimensionless); infinite without noise.
    pub fn force_to_noise(&self) -> f64 {
        if self.noise_n > 0.0 {
            self.contact_force_n / self.noise_n
        } else if self.contact_force_n > 0.0 {
            f64::INFINITY
        } else {
            0.0
        }
    }

    /// The verdict by the bounds of the module docs (NaN counts as none).
    pub fn verdict(&self) -> Verdict {
        let (f, a) = (self.f_statistic, self.force_to_noise());
        // NaN fails every comparison: no evidence.
        let some = f >= F_NONE && a >= FORCE_NONE;
        if !some {
            Verdict::None
        } else if f < F_CLEAR || a < FORCE_CLEAR {
            Verdict::Weak
        } else {
            Verdict::Clear
        }
    }

    /// The numbers, for a reason or a flag's detail (no `;`: the flags
    /// column is `;`-separated).
    pub fn describe(&self) -> String {
        format!(
            "F = {:.3} against the baseline alone, contact force {:.2} × the noise {:.3e} N",
            self.f_statistic,
            self.force_to_noise(),
            self.noise_n
        )
    }

    /// The reason of a `no_contact` result.
    pub fn reason(&self) -> String {
        format!(
            "no contact: the contact model does not explain the approach clearly better than a baseline that drifts and tilts ({}, while a contact needs F ≥ {F_NONE} and a contact force ≥ {FORCE_NONE} × the noise)",
            self.describe()
        )
    }
}

/// Residual sum of squares (N²) of the least-squares line through points
/// whose sums are `s` = [Σ1, Σx, Σx², Σy, Σxy, Σy²] (x in m, y in N).
/// Subtracting any line from y leaves it unchanged, so sums of forces less
/// a fixed baseline serve as well.
///
/// ```
/// use afmfit::fit::contact_evidence::line_rss;
/// // y = 1 + 2x exactly, plus one point 1 off.
/// let pts = [(0.0, 1.0), (1.0, 3.0), (2.0, 5.0), (3.0, 8.0)];
/// let mut s = [0.0; 6];
/// for (x, y) in pts {
///     s = [s[0] + 1.0, s[1] + x, s[2] + x * x, s[3] + y, s[4] + x * y, s[5] + y * y];
/// }
/// assert!((line_rss(&s) - 0.3).abs() < 1e-12);
/// ```
pub fn line_rss(s: &[f64; 6]) -> f64 {
    let n = s[0];
    if n < 1.0 {
        return 0.0;
    }
    let sxx = s[2] - s[1] * s[1] / n;
    let sxy = s[4] - s[1] * s[3] / n;
    let syy = s[5] - s[3] * s[3] / n;
    let rss = if sxx > 0.0 {
        syy - sxy * sxy / sxx
    } else {
        syy
    };
    rss.max(0.0)
}

/// What the evidence needs from a fit besides its result.
#[derive(Debug, Clone, Copy)]
pub(crate) struct FitSums {
    /// [Σ1, Σx, Σx², Σy, Σxy, Σy²] over the fit points (m, N; y less the
    /// baseline parts the options fix).
    line: [f64; 6],
    /// The smallest tip position fitted, m (in the indentation's frame).
    x_min: f64,
    /// Points at or beyond the contact point (off the sample), and the
    /// residual sum of squares of a straight line through them (N²).
    off_sample: Option<(f64, f64)>,
    /// KVM's stand-in: its elastic seed (Ding, same points and baseline)
    /// at the seed's contact point.
    elastic_seed: Option<ElasticSeed>,
}

/// The Ding fit that seeds a KVM search, evaluated on all the points.
#[derive(Debug, Clone, Copy)]
struct ElasticSeed {
    /// Its cost (N²: the sum of squared residuals, weighted when
    /// contact-point weighting is on).
    rss: f64,
    /// Its modulus, Pa.
    e: f64,
    /// Its contact point, m (the indentation's frame).
    c: f64,
}

impl FitSums {
    /// From a separable fit: the problem's totals, and its suffix sums
    /// beyond the contact point of the optimum.
    pub(crate) fn of_problem(p: &Problem, opt: &Optimum) -> Self {
        Self::at(p, opt.c, None)
    }

    /// For KVM: from its elastic seed, the Ding problem `ding`, evaluated
    /// on all its points at each contact point of `cs` (m: the seed's,
    /// found on decimated data, and KVM's own), the best kept. KVM is
    /// judged on that elastic fit of the same data, so that an η imposed
    /// from the force jump neither makes nor hides a contact, and KVM and
    /// the elastic models agree on whether there is one.
    pub(crate) fn of_elastic_seed(ding: &Problem, cs: &[f64]) -> Self {
        let mut best: Option<ElasticSeed> = None;
        for &c in cs {
            let s = ding.eval(c, f64::NAN);
            if best.is_some_and(|b| b.rss <= s.cost) {
                continue;
            }
            let (model, _, _) = ding.unpack(&s.theta);
            best = Some(ElasticSeed {
                rss: s.cost,
                e: model[0],
                c,
            });
        }
        Self::at(ding, best.map_or(f64::NAN, |b| b.c), best)
    }

    fn at(p: &Problem, c: f64, seed: Option<ElasticSeed>) -> Self {
        let k = p.x.partition_point(|&x| x < c);
        let s = p.suffix_at(k);
        FitSums {
            line: p.totals(),
            x_min: p.x.first().copied().unwrap_or(f64::NAN),
            off_sample: Some((s[0], line_rss(&s))),
            elastic_seed: seed,
        }
    }

    /// From the fit points `x` (m), `y` (N) alone (the reference solver),
    /// the baseline parts `opts` fix taken off as [`Problem`] does.
    pub(crate) fn of_points(x: &[f64], y: &[f64], opts: &FitOptions) -> Self {
        let off = opts.fixed.baseline.unwrap_or(0.0);
        let slope = opts.fixed.tilt.unwrap_or(0.0);
        let y: Vec<f64> = x.iter().zip(y).map(|(x, y)| y - off - slope * x).collect();
        FitSums {
            line: range_sums(x, &y),
            x_min: x.iter().copied().fold(f64::INFINITY, f64::min),
            off_sample: None,
            elastic_seed: None,
        }
    }
}

/// The evidence of a successful fit `r` of `ind` with `opts`, from `sums`.
/// `None` when the fit searched no contact parameter (everything fixed) or
/// lacks its numbers.
pub(crate) fn of_fit(
    r: &FitResult,
    ind: &Indentation,
    opts: &FitOptions,
    sums: &FitSums,
) -> Option<ContactEvidence> {
    let f = &opts.fixed;
    let free = |fixed: Option<f64>| usize::from(fixed.is_none());
    let baseline = free(f.baseline) + usize::from(opts.fit_tilt && f.tilt.is_none());
    let n = r.n_points;
    let g = &ind.geometry;
    let k = ind.deformation_factor;
    let (contact, rss, force) = if let Some(seed) = sums.elastic_seed {
        let delta = (seed.c - sums.x_min).max(0.0);
        let force = seed.e * elastic_shape(ModelKind::Ding, delta, g);
        (1 + free(f.contact_point), seed.rss, force)
    } else {
        let contact = if r.model == ModelKind::Kvm {
            let eta_free = usize::from(r.eta_source == Some(EtaSource::Fit));
            free(f.e0) + free(f.e1) + eta_free + free(f.lambda)
        } else {
            free(f.e)
        } + free(f.contact_point);
        let delta = (r.contact_point_m?.value * k - sums.x_min).max(0.0);
        let force = match r.params? {
            Params::Elastic { e_pa } => e_pa.value * elastic_shape(r.model, delta, g),
            // A fixed η is imposed, not found in the approach: only a
            // fitted η counts as evidence.
            Params::Kvm(p) => {
                let eta = if r.eta_source == Some(EtaSource::Fit) {
                    p.eta_pa_s.value
                } else {
                    0.0
                };
                let v = r.velocity_m_per_s?;
                kvm::force(
                    delta,
                    p.e0_pa.value,
                    p.e1_pa.value,
                    eta,
                    p.lambda_s.value,
                    v,
                    g,
                )
            }
        };
        (contact, r.rms_n? * r.rms_n? * n as f64, force)
    };
    if contact == 0 {
        return None;
    }
    let noise = sums
        .off_sample
        .filter(|(nb, _)| *nb >= 10.0)
        .map(|(nb, rss_b)| (rss_b / (nb - 2.0)).sqrt());
    let offset_free = f.baseline.is_none();
    let slope_free = opts.fit_tilt && f.tilt.is_none();
    Some(ContactEvidence::new(
        n,
        baseline_rss(&sums.line, offset_free, slope_free),
        rss,
        contact,
        contact + baseline,
        force,
        noise,
    ))
}

/// Applies the verdict to a successful fit: `no_contact` (the fitted
/// values dropped, the reason giving the numbers) or the flag
/// `weak_contact`; anything else is returned as it is.
pub(crate) fn judge(
    r: FitResult,
    ind: &Indentation,
    opts: &FitOptions,
    sums: &FitSums,
) -> FitResult {
    if !r.is_ok() {
        return r;
    }
    let Some(e) = of_fit(&r, ind, opts, sums) else {
        return r;
    };
    tracing::debug!(curve = %ind.name, model = %r.model, f = e.f_statistic, force_to_noise = e.force_to_noise(), "contact evidence");
    // With contact-point weighting the fit leaves the points near its
    // contact point out on purpose, so unweighted residuals cannot refuse
    // it: at most flagged.
    let verdict = match e.verdict() {
        Verdict::None if opts.weight_cp > 0.0 => Verdict::Weak,
        v => v,
    };
    match verdict {
        Verdict::Clear => r,
        Verdict::Weak => {
            let mut r = r;
            r.flag(Flag::WeakContact(e.describe()));
            r
        }
        Verdict::None => FitResult {
            n_points: r.n_points,
            solver: r.solver,
            evaluations: r.evaluations,
            ..FitResult::failed(r.model, Status::NoContact, e.reason())
        },
    }
}

/// Residual sum of squares (N²) of the null model: the contact model's own
/// baseline with its contact terms removed, from the sums `s` (as
/// [`line_rss`], y less the fixed baseline parts): a free line, a free
/// offset, a free slope through 0, or nothing free.
fn baseline_rss(s: &[f64; 6], offset_free: bool, slope_free: bool) -> f64 {
    let rss = match (offset_free, slope_free) {
        (true, true) => return line_rss(s),
        (true, false) if s[0] > 0.0 => s[5] - s[3] * s[3] / s[0],
        (false, true) if s[2] > 0.0 => s[5] - s[4] * s[4] / s[2],
        _ => s[5],
    };
    rss.max(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn verdicts_follow_the_bounds() {
        let v = |f: f64, a: f64| {
            ContactEvidence {
                f_statistic: f,
                contact_force_n: a * 1e-11,
                noise_n: 1e-11,
            }
            .verdict()
        };
        assert_eq!(v(1e4, 100.0), Verdict::Clear);
        assert_eq!(v(30.0, 100.0), Verdict::Weak);
        assert_eq!(v(1e4, 6.0), Verdict::Weak);
        assert_eq!(v(5.0, 100.0), Verdict::None);
        assert_eq!(v(1e4, 3.0), Verdict::None);
        assert_eq!(v(f64::NAN, 100.0), Verdict::None);
        // A worse fit than the line is no evidence.
        let e = ContactEvidence::new(100, 1e-20, 2e-20, 2, 4, 1e-9, None);
        assert!(e.f_statistic < 0.0);
        assert_eq!(e.verdict(), Verdict::None);
    }
}
