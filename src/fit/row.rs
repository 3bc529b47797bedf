//! The flat row of one fit (model.md §5). Field names are the contract every
//! front end and consumer shares (CSV columns, JSON keys): units are in the
//! names, missing values are `None` (empty in CSV, `null` in JSON).

use super::{Estimate, FitResult, KvmParams, Params, Status};
use crate::models::ModelKind;
use serde::{Deserialize, Serialize};

/// One fit as the tables and the wire carry it: one flat row of strings
/// and numbers, made from a [`FitResult`] by `From`. Its field names and
/// their order are the CSV/JSONL columns and the JSON Schema's fields.
///
/// ```
/// use afmfit::fit::{FitResult, FitRow, Status};
/// use afmfit::models::ModelKind;
/// let r = FitResult::failed(ModelKind::Kvm, Status::NoContact, "the force never rises");
/// let row = FitRow::from(&r);
/// assert_eq!((row.model.as_str(), row.status.as_str()), ("kvm", "no_contact"));
/// ```
#[allow(non_snake_case)]
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[schemars(rename = "FitResult")]
pub struct FitRow {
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
    /// nor in the file: 2.5 µm used), `weak_contact` (the contact model
    /// beats a tilted baseline only marginally: F or contact force over
    /// noise below the clear bounds, both given in the detail),
    /// `later_cycles_not_fitted` (the curve has more than one
    /// approach–retract cycle; the first is fitted).
    pub flags: String,
    /// Solver used: `separable` or `nelder_mead`.
    pub solver: String,
    /// Objective evaluations.
    pub evaluations: usize,
    /// Wall time of the fit, s.
    pub fit_time_s: f64,
}

impl From<&FitResult> for FitRow {
    fn from(r: &FitResult) -> Self {
        let v = |e: Option<Estimate>| e.map(|e| e.value);
        let se = |e: Option<Estimate>| e.and_then(|e| e.stderr);
        let (e, kvm) = match r.params {
            Some(Params::Elastic { e_pa }) => (Some(e_pa), None),
            Some(Params::Kvm(p)) => (None, Some(p)),
            None => (None, None),
        };
        let k = |f: fn(&KvmParams) -> Estimate| kvm.as_ref().map(f);
        FitRow {
            model: r.model.key().to_string(),
            status: r.status.code().to_string(),
            reason: r.reason.clone(),
            E_Pa: v(e),
            E_Pa_stderr: se(e),
            E0_Pa: v(k(|p| p.e0_pa)),
            E0_Pa_stderr: se(k(|p| p.e0_pa)),
            E1_Pa: v(k(|p| p.e1_pa)),
            E1_Pa_stderr: se(k(|p| p.e1_pa)),
            eta_Pa_s: v(k(|p| p.eta_pa_s)),
            eta_Pa_s_stderr: se(k(|p| p.eta_pa_s)),
            lambda_s: v(k(|p| p.lambda_s)),
            lambda_s_stderr: se(k(|p| p.lambda_s)),
            Eu_Pa: v(k(|p| p.eu_pa)),
            Eu_Pa_stderr: se(k(|p| p.eu_pa)),
            Eapp_Pa: v(k(|p| p.eapp_pa)),
            Eapp_Pa_stderr: se(k(|p| p.eapp_pa)),
            t_ind_s: v(k(|p| p.t_ind_s)),
            t_ind_s_stderr: se(k(|p| p.t_ind_s)),
            contact_point_m: v(r.contact_point_m),
            contact_point_m_stderr: se(r.contact_point_m),
            baseline_N: v(r.baseline_n),
            baseline_N_stderr: se(r.baseline_n),
            tilt_N_per_m: v(r.tilt_n_per_m),
            tilt_N_per_m_stderr: se(r.tilt_n_per_m),
            chi2_N2: r.chi2_n2,
            rms_N: r.rms_n,
            r2: r.r2,
            n_points: r.n_points,
            max_indentation_m: r.max_indentation_m,
            fit_range_min_m: r.fit_range_m.map(|x| x.0),
            fit_range_max_m: r.fit_range_m.map(|x| x.1),
            velocity_m_per_s: r.velocity_m_per_s,
            eta_mode: r.eta_source.map(|s| s.code().to_string()),
            force_jump_N: r.force_jump_n,
            flags: r.flags.to_string(),
            solver: r.solver.map(|s| s.key().to_string()).unwrap_or_default(),
            evaluations: r.evaluations,
            fit_time_s: r.fit_time_s,
        }
    }
}

impl From<FitResult> for FitRow {
    fn from(r: FitResult) -> Self {
        FitRow::from(&r)
    }
}

impl FitRow {
    /// The status of a row read from a table or a message (`None` for a
    /// code this version does not know).
    pub fn status(&self) -> Option<Status> {
        Status::from_code(&self.status)
    }

    /// True when the row's status is `ok`.
    pub fn is_ok(&self) -> bool {
        self.status() == Some(Status::Ok)
    }

    /// The model of a row read from a table or a message.
    pub fn model(&self) -> Option<ModelKind> {
        self.model.parse().ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fit::{EtaSource, Flag, Solver};

    fn full(params: Params) -> FitResult {
        let e = |v: f64| Some(Estimate::new(v, Some(v / 10.0)));
        let mut r = FitResult::failed(ModelKind::Kvm, Status::Ok, "");
        r.params = Some(params);
        r.contact_point_m = e(1e-6);
        r.baseline_n = e(2e-10);
        r.tilt_n_per_m = e(3e-4);
        r.chi2_n2 = Some(1e-18);
        r.rms_n = Some(1e-10);
        r.r2 = Some(0.99);
        r.n_points = 100;
        r.max_indentation_m = Some(2e-6);
        r.fit_range_m = Some((-1e-6, 1e-6));
        r.velocity_m_per_s = Some(2e-6);
        r.eta_source = Some(EtaSource::Jump);
        r.force_jump_n = Some(1e-10);
        r.flag(Flag::NotConverged);
        r.flag(Flag::EtaJumpUnavailable("why".into()));
        r.solver = Some(Solver::Separable);
        r.evaluations = 7;
        r.fit_time_s = 1e-3;
        r
    }

    /// Every column of the row is filled from the typed result: a KVM
    /// result leaves only the elastic E empty, an elastic one only the KVM
    /// columns.
    #[test]
    fn every_column_comes_from_the_typed_result() {
        let est = |v: f64| Estimate::new(v, Some(v / 10.0));
        let kvm = full(Params::Kvm(KvmParams {
            e0_pa: est(1.0),
            e1_pa: est(2.0),
            eta_pa_s: est(3.0),
            lambda_s: est(4.0),
            t_ind_s: est(5.0),
            eu_pa: est(3.0),
            eapp_pa: est(2.5),
        }));
        let elastic = FitResult {
            model: ModelKind::HertzPara,
            ..full(Params::Elastic { e_pa: est(9.0) })
        };
        let nulls = |r: &FitResult| -> Vec<String> {
            let v = serde_json::to_value(FitRow::from(r)).expect("serialises");
            let obj = v.as_object().expect("an object").clone();
            obj.into_iter()
                .filter(|(_, v)| v.is_null())
                .map(|(k, _)| k)
                .collect()
        };
        assert_eq!(nulls(&kvm), ["E_Pa", "E_Pa_stderr"]);
        let mut want: Vec<String> = [
            "E0_Pa", "E1_Pa", "eta_Pa_s", "lambda_s", "Eu_Pa", "Eapp_Pa", "t_ind_s",
        ]
        .iter()
        .flat_map(|k| [k.to_string(), format!("{k}_stderr")])
        .collect();
        want.sort();
        let mut got = nulls(&elastic);
        got.sort();
        assert_eq!(got, want);
        let row = FitRow::from(&kvm);
        assert_eq!(row.Eapp_Pa, Some(2.5));
        assert_eq!(row.Eapp_Pa_stderr, Some(0.25));
        assert_eq!(
            (row.fit_range_min_m, row.fit_range_max_m),
            (Some(-1e-6), Some(1e-6))
        );
        assert_eq!(row.flags, "not_converged;eta_jump_unavailable (why)");
        assert_eq!(
            (row.eta_mode.as_deref(), row.solver.as_str()),
            (Some("jump"), "separable")
        );
        assert_eq!(
            (row.model(), row.status()),
            (Some(ModelKind::Kvm), Some(Status::Ok))
        );
    }

    #[test]
    fn every_status_code_is_its_own() {
        for s in Status::ALL {
            assert_eq!(Status::from_code(s.code()), Some(s));
        }
        let mut codes: Vec<&str> = Status::ALL.iter().map(|s| s.code()).collect();
        codes.sort();
        codes.dedup();
        assert_eq!(codes.len(), Status::ALL.len());
        let row = FitRow::from(FitResult::failed(
            ModelKind::Ding,
            Status::Shed,
            "overloaded",
        ));
        assert_eq!((row.status.as_str(), row.solver.as_str()), ("shed", ""));
        assert_eq!(row.status(), Some(Status::Shed));
    }
}
