//! The fitted model evaluated at tip positions, for plots and fitted-curve
//! messages.

use super::{FitResult, Params};
use crate::models::{elastic_shape, kvm};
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
/// assert!((model_force(&r, &ind, x).unwrap() - f).abs() < 5.0 * r.rms_n.unwrap());
/// ```
pub fn model_force(result: &FitResult, ind: &Indentation, x: f64) -> Option<f64> {
    if !result.is_ok() {
        return None;
    }
    let k = ind.deformation_factor;
    let c = result.contact_point_m?.value * k;
    let slope = result.tilt_n_per_m.map_or(0.0, |t| t.value) * k;
    let base = result.baseline_n?.value + slope * (x - c);
    if x >= c {
        return Some(base);
    }
    let delta = c - x;
    let g = &ind.geometry;
    Some(
        base + match result.params? {
            Params::Kvm(p) => kvm::force(
                delta,
                p.e0_pa.value,
                p.e1_pa.value,
                p.eta_pa_s.value,
                p.lambda_s.value,
                result.velocity_m_per_s?,
                g,
            ),
            Params::Elastic { e_pa } => e_pa.value * elastic_shape(result.model, delta, g),
        },
    )
}
