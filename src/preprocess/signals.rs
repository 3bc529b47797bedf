//! Step 1: force and tip position per segment (model.md §1), dropping
//! samples that are not finite. A time column is kept when most of its
//! stamps are usable: finite, and not one of a few glitches off the line
//! of the others ([`super::time_stamps`]). The samples with the other
//! stamps are dropped too, so that a file with a few stamps missing or
//! garbled still gives the approach velocity. A column mostly unusable is
//! left out.
//!
//! force = column `force`, else spring constant × deflection, else
//! spring constant × sensitivity × deflection (V);
//! tip position = column `tip_position`, else height (measured, else
//! piezo) + force / spring constant (nanite's `compute_tip_position`).

use super::InvalidKind;
use super::{PreprocessError, Trace};
use crate::curve::{Curve, Segment, SegmentKind};

fn missing(curve: &str, what: &str, setting: &str) -> PreprocessError {
    PreprocessError::MissingMetadata {
        curve: curve.to_string(),
        what: what.to_string(),
        setting: setting.to_string(),
    }
}

fn checked_constant(
    value: Option<f64>,
    curve: &str,
    what: &str,
    setting: &str,
    unit: &str,
    lo: f64,
    hi: f64,
) -> Result<f64, PreprocessError> {
    let v = value.ok_or_else(|| missing(curve, what, setting))?;
    if !(v.is_finite() && v > lo && v < hi) {
        use crate::settings::human;
        return Err(PreprocessError::invalid(
            curve,
            InvalidKind::AbsurdMetadata,
            format!(
                "{what} {} is outside the physical range ({}, {}); override metadata {setting}",
                human(v, unit),
                human(lo, unit),
                human(hi, unit)
            ),
        ));
    }
    Ok(v)
}

/// Spring constant in N/m, checked to lie in (1e-5, 1e4).
pub fn spring_constant(curve: &Curve, name: &str) -> Result<f64, PreprocessError> {
    checked_constant(
        curve.meta.spring_constant,
        name,
        "spring constant",
        "spring_constant",
        "N/m",
        1e-5,
        1e4,
    )
}

/// Force (N) of one segment.
pub fn segment_force(
    seg: &Segment,
    curve: &Curve,
    name: &str,
) -> Result<Vec<f64>, PreprocessError> {
    if !seg.force.is_empty() {
        return Ok(seg.force.clone());
    }
    let k = spring_constant(curve, name)?;
    if !seg.deflection.is_empty() {
        return Ok(seg.deflection.iter().map(|d| d * k).collect());
    }
    if !seg.deflection_volts.is_empty() {
        let s = checked_constant(
            curve.meta.sensitivity,
            name,
            "sensitivity",
            "sensitivity",
            "m/V",
            1e-12,
            1e-3,
        )?;
        return Ok(seg.deflection_volts.iter().map(|d| d * s * k).collect());
    }
    Err(PreprocessError::invalid(
        name,
        InvalidKind::NoForce,
        format!("{} segment has no force or deflection column", seg.kind),
    ))
}

/// Tip position (m) of one segment, given its force (N).
pub fn segment_tip_position(
    seg: &Segment,
    force: &[f64],
    curve: &Curve,
    name: &str,
) -> Result<Vec<f64>, PreprocessError> {
    if !seg.tip_position.is_empty() && seg.tip_position.iter().any(|x| x.is_finite()) {
        return Ok(seg.tip_position.clone());
    }
    let height = if !seg.height_measured.is_empty() {
        &seg.height_measured
    } else if !seg.height_piezo.is_empty() {
        &seg.height_piezo
    } else {
        return Err(PreprocessError::invalid(
            name,
            InvalidKind::NoHeight,
            format!("{} segment has no tip position or height column", seg.kind),
        ));
    };
    let k = spring_constant(curve, name)?;
    Ok(height.iter().zip(force).map(|(h, f)| h + f / k).collect())
}

fn trace_of(seg: &Segment, curve: &Curve, name: &str) -> Result<Trace, PreprocessError> {
    let force = segment_force(seg, curve, name)?;
    let tip = segment_tip_position(seg, &force, curve, name)?;
    if force.len() != tip.len() || (!seg.time.is_empty() && seg.time.len() != tip.len()) {
        return Err(PreprocessError::invalid(
            name,
            InvalidKind::LengthMismatch,
            format!(
                "{} segment columns disagree in length (force {}, position {}, time {})",
                seg.kind,
                force.len(),
                tip.len(),
                seg.time.len()
            ),
        ));
    }
    // `None`: every stamp usable.
    let time_ok = super::time_stamps::usable(&seg.time);
    let usable_times = time_ok
        .as_ref()
        .map_or(seg.time.len(), |ok| ok.iter().filter(|u| **u).count());
    let use_time = !seg.time.is_empty() && 2 * usable_times > seg.time.len();
    let time_usable = |i: usize| time_ok.as_ref().is_none_or(|ok| ok[i]);
    let mut t = Trace::default();
    for i in 0..tip.len() {
        if tip[i].is_finite() && force[i].is_finite() && (!use_time || time_usable(i)) {
            t.tip_position.push(tip[i]);
            t.force.push(force[i]);
            if use_time {
                t.time.push(seg.time[i]);
            }
        }
    }
    Ok(t)
}

/// The approach and (if present) retract traces of a curve. Pause
/// segments are not fitted and are skipped here.
pub fn approach_retract(
    curve: &Curve,
    name: &str,
) -> Result<(Trace, Option<Trace>), PreprocessError> {
    let approach = curve.segment(SegmentKind::Approach).ok_or_else(|| {
        PreprocessError::invalid(
            name,
            InvalidKind::NoApproach,
            "curve has no approach segment",
        )
    })?;
    if approach.is_empty() {
        return Err(PreprocessError::invalid(
            name,
            InvalidKind::Empty,
            "approach segment is empty",
        ));
    }
    let a = trace_of(approach, curve, name)?;
    let r = match curve.segment(SegmentKind::Retract) {
        Some(seg) if !seg.is_empty() => Some(trace_of(seg, curve, name)?),
        _ => None,
    };
    Ok((a, r.filter(|r| !r.is_empty())))
}

/// Why the curve's first retract does not turn around from its first
/// approach (the two the fits take), if it does not: more approach
/// segments lie between them, as in a stepped ramp script (approach,
/// hold, approach, hold, retract, …). Pauses between them are a hold at
/// the turnaround and pair them as usual.
pub fn retract_unpaired(curve: &Curve) -> Option<String> {
    let kinds = || curve.segments.iter().map(|s| s.kind);
    let first = kinds().position(|k| k == SegmentKind::Approach)?;
    let retract = kinds().position(|k| k == SegmentKind::Retract)?;
    let between = kinds()
        .take(retract)
        .skip(first + 1)
        .filter(|k| *k == SegmentKind::Approach)
        .count();
    (between > 0).then(|| {
        format!(
            "the retract turns around after {} approach segments (a stepped ramp), not after \
             the first, which is the one fitted",
            between + 1
        )
    })
}

/// Approach–retract cycles in `curve`: 1, plus one for each approach that
/// follows a retract (pauses between do not count); 0 without segments.
pub fn cycles(curve: &Curve) -> usize {
    let mut n = 0;
    let mut retracted = true;
    for k in curve.segments.iter().map(|s| s.kind) {
        match k {
            SegmentKind::Approach if retracted => {
                n += 1;
                retracted = false;
            }
            SegmentKind::Retract => retracted = true,
            _ => {}
        }
    }
    n.max(usize::from(!curve.segments.is_empty()))
}

/// Errors unless the approach moves toward the sample: the tip position
/// must fall overall (least-squares trend over the sample index < 0) and
/// span more than zero.
pub fn check_moves_toward_sample(t: &Trace, name: &str) -> Result<(), PreprocessError> {
    let n = t.len() as f64;
    let mean_i = (n - 1.0) / 2.0;
    let mean_x = t.tip_position.iter().sum::<f64>() / n;
    let slope: f64 = t
        .tip_position
        .iter()
        .enumerate()
        .map(|(i, x)| (i as f64 - mean_i) * (x - mean_x))
        .sum();
    if slope.partial_cmp(&0.0) != Some(std::cmp::Ordering::Less) {
        return Err(PreprocessError::invalid(
            name,
            InvalidKind::NonMonotonic,
            "approach tip position does not decrease toward the sample (is the height column inverted or the segment a retract?)",
        ));
    }
    Ok(())
}
