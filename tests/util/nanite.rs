//! nanite's reference run (`../shared/data/reference/nanite_results.csv`)
//! as afmfit options, for the tests that compare with it row by row.

use super::num;
use afmfit::fit::{EtaMode, FitOptions, FixedParams, KvmConstraints};
use afmfit::models::ModelKind;
use afmfit::pipeline::PipelineOptions;
use afmfit::preprocess::PreprocessOptions;
use std::collections::HashMap;

/// A row of `nanite_results.csv`, by column name.
pub type Row = HashMap<String, String>;

/// The row's model.
pub fn model(row: &Row) -> ModelKind {
    row["model"].parse().expect("known model")
}

/// nanite's fit of the row: its model, `weight_cp = 1e-6` m, no tilt; for
/// KVM as nanite did it: η and t_ind fixed to the row's (nanite's pre-step
/// values), baseline 0, nanite's feasible set, λ ∈ [0.2, 10]·t_ind.
pub fn fit_options(row: &Row) -> FitOptions {
    let model = model(row);
    let mut fit = FitOptions {
        weight_cp: 1e-6,
        fit_tilt: false,
        ..FitOptions::for_model(model)
    };
    if model == ModelKind::Kvm {
        fit.fixed = FixedParams {
            eta: Some(num(&row["eta"])),
            baseline: Some(0.0),
            ..FixedParams::default()
        };
        fit.eta_mode = EtaMode::Fit;
        fit.t_ind = Some(num(&row["time_ind"]));
        fit.lambda_bounds = (0.2, 10.0);
        fit.kvm_constraints = KvmConstraints::Nanite;
    }
    fit
}

/// `preprocess` with the row's tip radius and velocity.
fn with_row_geometry(row: &Row, preprocess: PreprocessOptions) -> PreprocessOptions {
    PreprocessOptions {
        tip_radius: Some(num(&row["R"])),
        velocity: Some(num(&row["velocity_used"])),
        ..preprocess
    }
}

/// The row's options: `preprocess` with the row's tip radius and
/// velocity, and nanite's fit ([`fit_options`]).
pub fn options(row: &Row, preprocess: PreprocessOptions) -> PipelineOptions {
    PipelineOptions {
        preprocess: with_row_geometry(row, preprocess),
        fits: vec![fit_options(row)],
    }
}
