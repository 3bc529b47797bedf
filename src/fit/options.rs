//! The settings of one fit: model, fixed parameters, KVM's η source, λ
//! bounds and constraint set, solver.

use crate::models::ModelKind;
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

impl Solver {
    /// The key of the `solver` column.
    pub fn key(self) -> &'static str {
        match self {
            Solver::Separable => "separable",
            Solver::NelderMead => "nelder_mead",
        }
    }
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
