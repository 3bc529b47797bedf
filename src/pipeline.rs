//! The one path every front end takes: curve → preprocess → fit each
//! model → results. Synchronous and free of I/O.

use crate::curve::Curve;
use crate::fit::{fit, FitOptions, FitResult, Flag, Status};
use crate::preprocess::{preprocess, FitRange, Indentation, PreprocessOptions};
use serde::{Deserialize, Serialize};

/// Everything that decides a result: preprocessing, then one fit per entry.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PipelineOptions {
    /// Preprocessing.
    pub preprocess: PreprocessOptions,
    /// One entry per model to fit.
    pub fits: Vec<FitOptions>,
}

impl Default for PipelineOptions {
    fn default() -> Self {
        PipelineOptions {
            preprocess: PreprocessOptions::default(),
            fits: vec![FitOptions::default()],
        }
    }
}

/// Preprocesses `curve` once and fits every model of `opts`, in order.
/// Bad input gives results whose status and reason say why; never panics.
///
/// ```
/// use afmfit::pipeline::{run_curve, PipelineOptions};
/// use afmfit::synth::{synthesize, SynthParams};
/// let results = run_curve(&synthesize(&SynthParams::default(), 3), &PipelineOptions::default());
/// assert_eq!(results[0].model, afmfit::ModelKind::Kvm);
/// assert_eq!(results[0].status, afmfit::fit::Status::Ok);
/// ```
pub fn run_curve(curve: &Curve, opts: &PipelineOptions) -> Vec<FitResult> {
    run_curve_keep(curve, opts).results
}

/// Results of one curve together with the preprocessed curve they were
/// fitted to (for plots and fitted-curve messages).
#[derive(Debug, Clone)]
pub struct CurveFits {
    /// The preprocessed curve, or `None` when preprocessing failed.
    pub indentation: Option<Indentation>,
    /// One result per entry of [`PipelineOptions::fits`], in order.
    pub results: Vec<FitResult>,
}

/// [`run_curve`], keeping the preprocessed curve.
pub fn run_curve_keep(curve: &Curve, opts: &PipelineOptions) -> CurveFits {
    match preprocess(curve, &opts.preprocess) {
        Ok(ind) => CurveFits {
            results: opts
                .fits
                .iter()
                .map(|f| {
                    let mut r = fit_with_range(&ind, f, &opts.preprocess.range);
                    if ind.tip_radius_defaulted && f.model.uses_tip_radius() {
                        r.flag(Flag::TipRadiusDefault);
                    }
                    if ind.cycles > 1 {
                        r.flag(Flag::LaterCyclesNotFitted(format!(
                            "{} approach–retract cycles; the first is fitted",
                            ind.cycles
                        )));
                    }
                    r
                })
                .collect(),
            indentation: Some(ind),
        },
        Err(e) => CurveFits {
            indentation: None,
            results: opts
                .fits
                .iter()
                .map(|f| FitResult::failed(f.model, Status::from(&e), e.to_string()))
                .collect(),
        },
    }
}

/// Fits one model, honouring a range relative to the contact point the
/// way nanite does: a first fit over the whole segment gives the contact
/// point, then three fits over contact point + range, each re-centred on
/// the previous contact point.
pub fn fit_with_range(ind: &Indentation, opts: &FitOptions, range: &FitRange) -> FitResult {
    let mut r = fit(ind, opts);
    if let FitRange::RelativeToContact { min, max } = *range {
        let k = ind.deformation_factor;
        let mut local = ind.clone();
        let mut total = r.fit_time_s;
        for _ in 0..3 {
            let Some(c) = r.contact_point_m.filter(|_| r.is_ok()).map(|c| c.value) else {
                break;
            };
            local.range = ((c + min) * k, (c + max) * k);
            r = fit(&local, opts);
            total += r.fit_time_s;
        }
        r.fit_time_s = total;
    }
    r
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::models::ModelKind;
    use crate::synth::{synthesize, SynthParams};

    /// With a range relative to the contact point, the result reports the
    /// last fit's range (a window around its contact point), and that is
    /// what `--plots` shades, as indentation; the full-range fit shades the
    /// whole approach.
    #[test]
    fn plots_shade_the_range_the_last_fit_used() {
        let curve = synthesize(&SynthParams::default(), 7);
        let ind = preprocess(&curve, &PreprocessOptions::default()).unwrap();
        let hertz = FitOptions {
            model: ModelKind::HertzPara,
            ..FitOptions::default()
        };
        let k = ind.deformation_factor;
        let full = fit_with_range(&ind, &hertz, &FitRange::Full);
        let c = full.contact_point_m.unwrap().value * k;
        let (lo, hi) = full.fit_range_indentation_m(k).unwrap();
        let whole = (c - ind.range.1, c - ind.range.0);
        assert!((lo - whole.0).abs() < 1e-12 && (hi - whole.1).abs() < 1e-12);

        // Tip positions c − 0.3 µm … c + 0.1 µm: δ from −0.1 to +0.3 µm.
        let rel = FitRange::RelativeToContact {
            min: -0.3e-6,
            max: 0.1e-6,
        };
        let r = fit_with_range(&ind, &hertz, &rel);
        assert!(r.is_ok(), "{}", r.reason);
        let c = r.contact_point_m.unwrap().value;
        let (a, b) = r.fit_range_m.unwrap();
        // The reported range is the last fit's: inside its own contact
        // point + [min, max] (the points nearest those ends).
        assert!(
            a >= c - 0.3e-6 - 1e-12 && b <= c + 0.1e-6 + 1e-12,
            "{a} {b} {c}"
        );
        let (lo, hi) = r.fit_range_indentation_m(k).unwrap();
        assert!((-0.1e-6 - 1e-12..-0.09e-6).contains(&lo), "{lo}");
        assert!((0.29e-6..0.3e-6 + 1e-12).contains(&hi), "{hi}");
        assert!(
            hi - lo < 0.5 * (whole.1 - whole.0),
            "{lo}..{hi} vs {whole:?}"
        );

        let mut failed = r.clone();
        failed.contact_point_m = None;
        assert_eq!(failed.fit_range_indentation_m(k), None);
    }
}
