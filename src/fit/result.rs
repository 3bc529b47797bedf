//! What a fit reports (model.md §5). Field names are the contract every
//! front end and consumer shares (CSV columns, JSON keys): units are in the
//! names, missing values are `None` (empty in CSV, `null` in JSON).

use serde::{Deserialize, Serialize};

/// One fit of one model to one curve.
#[allow(non_snake_case)]
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct FitResult {
    /// Model key (`hertz_para`, `kvm`, …).
    pub model: String,
    /// `ok`, or a short code (`no_contact`, `too_few_points`, `invalid_input`, …).
    pub status: String,
    /// Why the status is not `ok` (empty when ok).
    pub reason: String,
    /// Young's modulus of an elastic model, Pa.
    pub E_Pa: Option<f64>,
    /// Standard error of `E_Pa`, Pa.
    pub E_Pa_stderr: Option<f64>,
    /// KVM relaxed (Kelvin-Voigt) spring modulus E0, Pa.
    pub E0_Pa: Option<f64>,
    /// Standard error of `E0_Pa`, Pa.
    pub E0_Pa_stderr: Option<f64>,
    /// KVM Maxwell-arm modulus E1, Pa.
    pub E1_Pa: Option<f64>,
    /// Standard error of `E1_Pa`, Pa.
    pub E1_Pa_stderr: Option<f64>,
    /// KVM dashpot viscosity η, Pa·s.
    pub eta_Pa_s: Option<f64>,
    /// Standard error of `eta_Pa_s`, Pa·s.
    pub eta_Pa_s_stderr: Option<f64>,
    /// KVM Maxwell relaxation time λ, s.
    pub lambda_s: Option<f64>,
    /// Standard error of `lambda_s`, s (not trustworthy near its bounds).
    pub lambda_s_stderr: Option<f64>,
    /// Unrelaxed modulus Eu = E0 + E1, Pa (robust).
    pub Eu_Pa: Option<f64>,
    /// Standard error of `Eu_Pa`, Pa.
    pub Eu_Pa_stderr: Option<f64>,
    /// Apparent modulus Eapp = E0 + E1·exp(−α1·t_ind/λ), Pa (robust).
    pub Eapp_Pa: Option<f64>,
    /// Standard error of `Eapp_Pa`, Pa.
    pub Eapp_Pa_stderr: Option<f64>,
    /// Indentation time t_ind = δ_max/v, s.
    pub t_ind_s: Option<f64>,
    /// Standard error of `t_ind_s`, s (0 when given).
    pub t_ind_s_stderr: Option<f64>,
    /// Contact point, m: the tip position where the tip meets the sample,
    /// in the file's own height coordinate (absolute: e.g. 18 µm for a JPK
    /// curve, near 0 for the synthetic ones), not relative to the curve.
    pub contact_point_m: Option<f64>,
    /// Standard error of `contact_point_m`, m.
    pub contact_point_m_stderr: Option<f64>,
    /// Force baseline at the contact point, N (offset relative to the
    /// preprocessed force).
    pub baseline_N: Option<f64>,
    /// Standard error of `baseline_N`, N.
    pub baseline_N_stderr: Option<f64>,
    /// Baseline slope, N per m of tip position.
    pub tilt_N_per_m: Option<f64>,
    /// Standard error of `tilt_N_per_m`, N/m.
    pub tilt_N_per_m_stderr: Option<f64>,
    /// Sum of squared weighted residuals of the objective minimised, N².
    pub chi2_N2: Option<f64>,
    /// Root mean square of the (unweighted) residuals, N.
    pub rms_N: Option<f64>,
    /// Coefficient of determination of the fit points.
    pub r2: Option<f64>,
    /// Number of points fitted.
    pub n_points: usize,
    /// Maximum indentation δ_max = contact point − min tip position, m.
    pub max_indentation_m: Option<f64>,
    /// Lower end of the fit range (tip position), m.
    pub fit_range_min_m: Option<f64>,
    /// Upper end of the fit range (tip position), m.
    pub fit_range_max_m: Option<f64>,
    /// Approach velocity used, m/s.
    pub velocity_m_per_s: Option<f64>,
    /// KVM viscosity source: `fit` or `jump`.
    pub eta_mode: Option<String>,
    /// Force jump at the turning point used for η, N.
    pub force_jump_N: Option<f64>,
    /// Flags, `;`-separated: `lambda_at_lower_bound`, `lambda_at_upper_bound`,
    /// `E0_at_bound`, `E1_at_bound`, `eta_at_bound`, `E_at_bound`,
    /// `not_converged`, `contact_point_at_range_edge`, `few_points_in_contact`,
    /// `eta_jump_unavailable`, `tip_radius_default` (no tip radius given
    /// nor in the file: 2.5 µm used).
    pub flags: String,
    /// Solver used: `separable` or `nelder_mead`.
    pub solver: String,
    /// Objective evaluations.
    pub evaluations: usize,
    /// Wall time of the fit, s.
    pub fit_time_s: f64,
}

impl FitResult {
    /// A result that carries only a failure.
    pub fn failed(model: &str, status: &str, reason: impl Into<String>) -> Self {
        FitResult {
            model: model.to_string(),
            status: status.to_string(),
            reason: reason.into(),
            ..FitResult::default()
        }
    }

    /// True when the fit succeeded.
    pub fn is_ok(&self) -> bool {
        self.status == "ok"
    }

    /// Adds a flag.
    pub fn flag(&mut self, f: &str) {
        if !self.flags.split(';').any(|x| x == f) {
            if !self.flags.is_empty() {
                self.flags.push(';');
            }
            self.flags.push_str(f);
        }
    }

    /// True when `f` is among the flags.
    pub fn has_flag(&self, f: &str) -> bool {
        self.flags.split(';').any(|x| x == f)
    }
}
