//! The fitted model evaluated at tip positions, for plots and fitted-curve
//! messages.

use super::FitResult;
use crate::models::{elastic_shape, kvm, ModelKind};
use crate::preprocess::Indentation;

/// Model force in N (baseline included) of a successful `result` at tip
/// position `x` in m, in the frame of `ind` (tip positions × K). `None`
/// when the fit failed or lacks a parameter.
///
/// ```
/// use afmfit::fit::{fit, model_force, FitOptions};
/// use afmfit::preprocess::{preprocess, PreprocessOptions};
/// use afmfit::synth::{synthesize, SynthParams};
/// let ind = preprocess(&synthesize(&SynthParams::default(), 1), &PreprocessOptions::default()).unwrap();
/// let r = fit(&ind, &FitOptions::default());
/// let x = ind.approach.tip_position[ind.approach.len() - 1];
/// let f = ind.approach.force[ind.approach.len() - 1];
/// assert!((model_force(&r, &ind, x).unwrap() - f).abs() < 5.0 * r.rms_N.unwrap());
/// ```
pub fn model_force(result: &FitResult, ind: &Indentation, x: f64) -> Option<f64> {
    if !result.is_ok() {
        return None;
    }
    let kind: ModelKind = result.model.parse().ok()?;
    let k = ind.deformation_factor;
    let c = result.contact_point_m? * k;
    let slope = result.tilt_N_per_m.unwrap_or(0.0) * k;
    let base = result.baseline_N? + slope * (x - c);
    if x >= c {
        return Some(base);
    }
    let delta = c - x;
    let g = &ind.geometry;
    Some(
        base + match kind {
            ModelKind::Kvm => kvm::force(
                delta,
                result.E0_Pa?,
                result.E1_Pa?,
                result.eta_Pa_s?,
                result.lambda_s?,
                result.velocity_m_per_s?,
                g,
            ),
            _ => result.E_Pa? * elastic_shape(kind, delta, g),
        },
    )
}
