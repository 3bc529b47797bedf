//! Preprocessing: from a raw [`Curve`] to an [`Indentation`] ready to fit
//! (model.md §4), one step per file, in this order:
//!
//! 1. [`signals`]: force from deflection, tip position from height and force,
//!    samples whose time stamps are glitches left out ([`time_stamps`]);
//! 2. [`split`]: approach / retract at the turning point (optional, nanite's
//!    `correct_split_approach_retract`);
//! 3. [`baseline`]: force offset (and optional tilt) from the non-contact part;
//! 4. [`contact_point`]: first estimate of the contact point (nanite's six
//!    estimators), which seeds the fit;
//! 5. [`geometry`]: effective radius, round-cell deformation factor K,
//!    bottom-effect correction;
//! 6. [`range`]: the fit range;
//! 7. [`velocity`]: approach and retract indentation speed.
//!
//! Every step is a pure function on plain data; errors name the curve.

pub mod baseline;
pub mod contact_point;
pub mod geometry;
pub mod range;
pub mod signals;
pub mod split;
pub mod time_stamps;
pub mod velocity;

pub use contact_point::ContactPointMethod;
pub use geometry::GeometryOptions;
pub use range::FitRange;

use crate::curve::Curve;
use crate::models::Geometry;
use serde::{Deserialize, Serialize};

/// One segment after preprocessing: tip position (m), force (N) and time
/// (s, empty when unknown), all finite and of equal length.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Trace {
    /// Tip position in m (decreases into the sample).
    pub tip_position: Vec<f64>,
    /// Force in N, baseline offset removed.
    pub force: Vec<f64>,
    /// Time in s, or empty.
    pub time: Vec<f64>,
}

impl Trace {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.tip_position.len()
    }
    /// True without samples.
    pub fn is_empty(&self) -> bool {
        self.tip_position.is_empty()
    }
}

/// A curve ready to fit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Indentation {
    /// `source#index` of the curve, for messages.
    pub name: String,
    /// Approach segment (after geometry scaling by K).
    pub approach: Trace,
    /// Retract segment, if any (same scaling).
    pub retract: Option<Trace>,
    /// Geometry the force laws use (effective radius, ν, bottom effect).
    pub geometry: Geometry,
    /// Deformation factor K applied to tip positions (1 = none).
    pub deformation_factor: f64,
    /// Approach indentation speed in m/s (already × K), if known.
    pub velocity: Option<f64>,
    /// Retract speed in m/s (already × K), if known.
    pub retract_velocity: Option<f64>,
    /// Where the velocity came from: `option`, `metadata`, `tip_position_over_time`.
    pub velocity_source: Option<String>,
    /// Contact point estimate in m (tip position, × K), if found.
    pub contact_estimate: Option<f64>,
    /// Fit range on the approach, in tip position (m, × K).
    pub range: (f64, f64),
    /// Steps applied, for provenance.
    pub steps: Vec<String>,
    /// True when neither the options nor the file gave a tip radius and
    /// the default (2.5 µm) was used: results then carry the flag
    /// `tip_radius_default`.
    pub tip_radius_defaulted: bool,
    /// Why the retract does not turn around from the fitted (first)
    /// approach, when it does not: another approach segment lies between
    /// them (a stepped ramp script). The force jump at the retract's
    /// turnaround then says nothing of that approach, so KVM fits η
    /// instead of taking it from the jump (flag `eta_jump_unavailable`).
    pub retract_unpaired: Option<String>,
    /// Approach–retract cycles in the curve (a new approach after a
    /// retract starts one; 1 for a plain curve). Only the first is fitted:
    /// with more, every fit carries the flag `later_cycles_not_fitted`.
    pub cycles: usize,
}

/// How to split approach and retract.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SplitMode {
    /// Keep the segments the source gives.
    #[default]
    Source,
    /// Move the split to the turning point (nanite's
    /// `correct_split_approach_retract`, corrects piezo-reversal lag).
    TurningPoint,
}

/// Preprocessing options; `Default` gives the recommended pipeline.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PreprocessOptions {
    /// Approach/retract split.
    pub split: SplitMode,
    /// Subtract the force offset of the non-contact part (default true).
    pub correct_offset: bool,
    /// Also subtract a linear baseline tilt fitted on the non-contact part
    /// (default false: the fit has its own tilt parameter).
    pub correct_tilt: bool,
    /// Contact point estimator that seeds the fit.
    pub contact_point_method: ContactPointMethod,
    /// Tip radius in m; overrides the file. Default: file, else 2.5 µm.
    pub tip_radius: Option<f64>,
    /// Poisson's ratio (default 0.5).
    pub poisson: f64,
    /// Approach velocity in m/s; overrides the file and the estimate.
    pub velocity: Option<f64>,
    /// Geometry corrections.
    pub geometry: GeometryOptions,
    /// Fit range.
    pub range: FitRange,
}

impl Default for PreprocessOptions {
    fn default() -> Self {
        PreprocessOptions {
            split: SplitMode::Source,
            correct_offset: true,
            correct_tilt: false,
            contact_point_method: ContactPointMethod::DeviationFromBaseline,
            tip_radius: None,
            poisson: 0.5,
            velocity: None,
            geometry: GeometryOptions::default(),
            range: FitRange::Full,
        }
    }
}

/// Why a curve could not be preprocessed. Messages name the curve.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PreprocessError {
    /// A quantity the conversion needs is missing.
    #[error("{curve}: missing {what} (metadata {setting})")]
    MissingMetadata {
        /// Curve name.
        curve: String,
        /// What is missing.
        what: String,
        /// The [`crate::curve::Metadata`] field that supplies it
        /// (`spring_constant`, `sensitivity`).
        setting: String,
    },
    /// Input that cannot be fitted (empty, too short, NaN, absurd values).
    #[error("{curve}: {reason}")]
    Invalid {
        /// Curve name.
        curve: String,
        /// What is wrong, as a closed set.
        kind: InvalidKind,
        /// Human-readable reason.
        reason: String,
    },
}

/// What makes a curve's input unfit for fitting.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InvalidKind {
    /// The curve or its approach has no points.
    Empty,
    /// Too few finite points.
    TooFewPoints,
    /// No approach segment.
    NoApproach,
    /// No force or deflection signal.
    NoForce,
    /// No height signal.
    NoHeight,
    /// Columns of different lengths.
    LengthMismatch,
    /// The approach tip position does not decrease toward the sample.
    NonMonotonic,
    /// Metadata out of any physical range.
    AbsurdMetadata,
}

impl PreprocessError {
    pub(crate) fn invalid(curve: &str, kind: InvalidKind, reason: impl Into<String>) -> Self {
        PreprocessError::Invalid {
            curve: curve.to_string(),
            kind,
            reason: reason.into(),
        }
    }
}

/// Approach then retract force (N), as nanite's contact-point estimators
/// see a curve.
pub(crate) fn whole_force(approach: &Trace, retract: Option<&Trace>) -> Vec<f64> {
    approach
        .force
        .iter()
        .chain(retract.map(|r| r.force.as_slice()).unwrap_or(&[]))
        .copied()
        .collect()
}

/// Runs the whole preprocessing on one curve.
///
/// ```
/// use afmfit::curve::{Curve, Metadata, Segment, SegmentKind};
/// use afmfit::preprocess::{preprocess, PreprocessOptions};
/// let mut seg = Segment::new(SegmentKind::Approach);
/// for i in 0..200 {
///     let x = 1e-6 - i as f64 * 1e-8; // tip moves 2 µm down
///     seg.tip_position.push(x);
///     seg.force.push(if x < 0.0 { 1e-3 * (-x).powf(1.5) } else { 0.0 });
/// }
/// let curve = Curve { source: "doc".into(), index: 0, segments: vec![seg], meta: Metadata::default() };
/// let ind = preprocess(&curve, &PreprocessOptions::default()).unwrap();
/// assert_eq!(ind.approach.len(), 200);
/// assert!(ind.contact_estimate.unwrap().abs() < 5e-8);
/// ```
pub fn preprocess(curve: &Curve, opts: &PreprocessOptions) -> Result<Indentation, PreprocessError> {
    let name = curve.name();
    let mut steps = Vec::new();
    let (mut approach, mut retract) = signals::approach_retract(curve, &name)?;
    steps.push("tip_position".to_string());
    if opts.split == SplitMode::TurningPoint {
        split::split_at_turning_point(&mut approach, &mut retract);
        steps.push("split_turning_point".to_string());
    }
    if approach.len() < 2 {
        return Err(PreprocessError::invalid(
            &name,
            if approach.is_empty() {
                InvalidKind::Empty
            } else {
                InvalidKind::TooFewPoints
            },
            format!(
                "approach segment has {} finite point(s); at least 10 are needed",
                approach.len()
            ),
        ));
    }
    signals::check_moves_toward_sample(&approach, &name)?;
    if opts.correct_offset || opts.correct_tilt {
        baseline::correct(&mut approach, retract.as_mut(), opts.correct_tilt);
        steps.push(
            if opts.correct_tilt {
                "baseline_offset_tilt"
            } else {
                "baseline_offset"
            }
            .to_string(),
        );
    }
    let (geometry, k) = geometry::resolve(curve, opts, &name)?;
    if k != 1.0 {
        for t in std::iter::once(&mut approach).chain(retract.as_mut()) {
            t.tip_position.iter_mut().for_each(|x| *x *= k);
        }
        steps.push(format!("deformation_factor {k}"));
    }
    let whole = whole_force(&approach, retract.as_ref());
    let contact_estimate = contact_point::estimate_index(&whole, opts.contact_point_method)
        .and_then(|i| {
            approach
                .tip_position
                .get(i.min(approach.len() - 1))
                .copied()
        });
    let (velocity, velocity_source) =
        velocity::approach_velocity(&approach, curve, opts, contact_estimate, k);
    if let Some(v) = velocity.filter(|v| !(v.is_finite() && *v > 1e-10 && *v < 1.0)) {
        return Err(PreprocessError::invalid(
            &name,
            InvalidKind::AbsurdMetadata,
            format!(
                "approach velocity {} ({}) is outside (100 pm/s, 1 m/s); set preprocess.velocity",
                crate::settings::human(v, "m/s"),
                velocity_source.as_deref().unwrap_or("unknown source")
            ),
        ));
    }
    let retract_velocity = retract
        .as_ref()
        .and_then(|r| velocity::retract_velocity(r, curve, k))
        .or(velocity);
    let range = range::resolve(&opts.range, &approach);
    Ok(Indentation {
        name,
        approach,
        retract,
        geometry,
        deformation_factor: k,
        velocity,
        retract_velocity,
        velocity_source,
        contact_estimate,
        range,
        steps,
        tip_radius_defaulted: opts.tip_radius.is_none() && curve.meta.tip_radius.is_none(),
        retract_unpaired: signals::retract_unpaired(curve),
        cycles: signals::cycles(curve),
    })
}
