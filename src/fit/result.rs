//! What a fit returns (model.md §5), typed: the model, a [`Status`], the
//! parameters of that model with their standard errors, and [`Flags`].
//! Tables and messages carry it as a flat [`FitRow`](super::FitRow).

use super::{Flag, Flags, Solver, Status};
use crate::models::ModelKind;

/// A fitted value and its standard error (same unit). `stderr` is `None`
/// where the fit could not estimate it (a fixed parameter, a singular
/// covariance).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// The value.
    pub value: f64,
    /// Its standard error, same unit.
    pub stderr: Option<f64>,
}

impl Estimate {
    /// A value with its standard error.
    pub fn new(value: f64, stderr: Option<f64>) -> Self {
        Estimate { value, stderr }
    }
}

/// The Kelvin-Voigt-Maxwell parameters of a fit (model.md §2) and the
/// robust moduli derived from them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KvmParams {
    /// Relaxed (Kelvin-Voigt) spring modulus E0, Pa.
    pub e0_pa: Estimate,
    /// Maxwell-arm modulus E1, Pa.
    pub e1_pa: Estimate,
    /// Dashpot viscosity η, Pa·s.
    pub eta_pa_s: Estimate,
    /// Maxwell relaxation time λ, s (its error is not trustworthy near
    /// the bounds).
    pub lambda_s: Estimate,
    /// Indentation time t_ind = δ_max/v, s (error 0 when given).
    pub t_ind_s: Estimate,
    /// Unrelaxed modulus Eu = E0 + E1, Pa.
    pub eu_pa: Estimate,
    /// Apparent modulus Eapp = E0 + E1·exp(−α1·t_ind/λ), Pa.
    pub eapp_pa: Estimate,
}

/// The fitted parameters of the model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Params {
    /// An elastic model's Young's modulus E, Pa.
    Elastic {
        /// Young's modulus, Pa.
        e_pa: Estimate,
    },
    /// The viscoelastic model's parameters.
    Kvm(KvmParams),
}

/// Where a KVM fit's η came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EtaSource {
    /// Fitted with the other parameters (paper Eq. 3).
    Fit,
    /// From the force jump at the turning point.
    Jump,
    /// Fixed by the options.
    Fixed,
}

impl EtaSource {
    /// The code of the `eta_mode` column.
    pub fn code(self) -> &'static str {
        match self {
            EtaSource::Fit => "fit",
            EtaSource::Jump => "jump",
            EtaSource::Fixed => "fixed",
        }
    }
}

/// One fit of one model to one curve.
///
/// ```
/// use afmfit::fit::{fit, FitOptions, Params, Status};
/// use afmfit::preprocess::{preprocess, PreprocessOptions};
/// use afmfit::synth::{synthesize, SynthParams};
/// let ind = preprocess(&synthesize(&SynthParams::default(), 0), &PreprocessOptions::default()).unwrap();
/// let r = fit(&ind, &FitOptions::default());
/// assert_eq!(r.status, Status::Ok);
/// let Some(Params::Kvm(p)) = r.params else { panic!("a KVM fit") };
/// assert!(p.eapp_pa.value > 0.0 && p.eapp_pa.stderr.is_some());
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct FitResult {
    /// The model fitted.
    pub model: ModelKind,
    /// `Ok`, or why not.
    pub status: Status,
    /// Why the status is not `Ok` (empty when ok), naming the curve.
    pub reason: String,
    /// The model's parameters (`None` when the fit failed).
    pub params: Option<Params>,
    /// Contact point, m: the tip position where the tip meets the sample,
    /// in the file's own height coordinate.
    pub contact_point_m: Option<Estimate>,
    /// Force baseline at the contact point, N.
    pub baseline_n: Option<Estimate>,
    /// Baseline slope, N per m of tip position.
    pub tilt_n_per_m: Option<Estimate>,
    /// Sum of squared weighted residuals of the objective minimised, N².
    pub chi2_n2: Option<f64>,
    /// Root mean square of the (unweighted) residuals, N.
    pub rms_n: Option<f64>,
    /// Coefficient of determination of the fit points.
    pub r2: Option<f64>,
    /// Number of points fitted.
    pub n_points: usize,
    /// Maximum indentation δ_max = contact point − min tip position, m.
    pub max_indentation_m: Option<f64>,
    /// Fit range (tip position, lower and upper end), m.
    pub fit_range_m: Option<(f64, f64)>,
    /// Approach velocity used, m/s.
    pub velocity_m_per_s: Option<f64>,
    /// KVM: where η came from.
    pub eta_source: Option<EtaSource>,
    /// KVM: force jump at the turning point used for η, N.
    pub force_jump_n: Option<f64>,
    /// Warnings.
    pub flags: Flags,
    /// Solver used (`None` when no fit was tried).
    pub solver: Option<Solver>,
    /// Objective evaluations.
    pub evaluations: usize,
    /// Wall time of the fit, s.
    pub fit_time_s: f64,
}

impl FitResult {
    /// A result that carries only a failure.
    pub fn failed(model: ModelKind, status: Status, reason: impl Into<String>) -> Self {
        FitResult {
            model,
            status,
            reason: reason.into(),
            params: None,
            contact_point_m: None,
            baseline_n: None,
            tilt_n_per_m: None,
            chi2_n2: None,
            rms_n: None,
            r2: None,
            n_points: 0,
            max_indentation_m: None,
            fit_range_m: None,
            velocity_m_per_s: None,
            eta_source: None,
            force_jump_n: None,
            flags: Flags::default(),
            solver: None,
            evaluations: 0,
            fit_time_s: 0.0,
        }
    }

    /// True when the fit succeeded.
    pub fn is_ok(&self) -> bool {
        self.status.is_ok()
    }

    /// Adds a flag (once per kind).
    pub fn flag(&mut self, f: Flag) {
        self.flags.insert(f);
    }

    /// The elastic modulus E of an elastic model, Pa.
    pub fn e_pa(&self) -> Option<Estimate> {
        match self.params {
            Some(Params::Elastic { e_pa }) => Some(e_pa),
            _ => None,
        }
    }

    /// The KVM parameters of a KVM fit.
    pub fn kvm(&self) -> Option<&KvmParams> {
        match &self.params {
            Some(Params::Kvm(p)) => Some(p),
            _ => None,
        }
    }

    /// The modulus a map or a summary shows: Eapp for KVM, E otherwise, Pa.
    pub fn modulus_pa(&self) -> Option<f64> {
        match &self.params {
            Some(Params::Elastic { e_pa }) => Some(e_pa.value),
            Some(Params::Kvm(p)) => Some(p.eapp_pa.value),
            None => None,
        }
    }

    /// The range of points the fit used ([`FitResult::fit_range_m`], tip
    /// positions) as indentation δ = contact point − tip position, m,
    /// ascending: what a plot against δ shades. `deformation_factor` is the
    /// K the fitted [`Indentation`](crate::preprocess::Indentation) applied
    /// to its tip positions (results are reported with K divided out; the
    /// δ returned is in the indentation's scaled coordinates, × K). For a
    /// range relative to the contact point this is the last fit's range
    /// around its own contact point, not the whole approach. `None` without
    /// a contact point or a fit range (a failed fit), or for a non-finite
    /// bound.
    ///
    /// ```
    /// use afmfit::fit::{Estimate, FitResult, Status};
    /// let mut r = FitResult::failed(afmfit::ModelKind::HertzPara, Status::Ok, "");
    /// r.contact_point_m = Some(Estimate::new(18e-6, None));
    /// r.fit_range_m = Some((17.9e-6, 18.5e-6));
    /// let (lo, hi) = r.fit_range_indentation_m(1.0).unwrap();
    /// assert!((lo + 0.5e-6).abs() < 1e-12 && (hi - 0.1e-6).abs() < 1e-12);
    /// ```
    pub fn fit_range_indentation_m(&self, deformation_factor: f64) -> Option<(f64, f64)> {
        let c = self.contact_point_m?.value;
        let (a, b) = self.fit_range_m?;
        let k = deformation_factor;
        let (d0, d1) = ((c - a) * k, (c - b) * k);
        (d0.is_finite() && d1.is_finite()).then(|| (d0.min(d1), d0.max(d1)))
    }
}
