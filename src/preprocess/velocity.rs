//! Step 7: indentation velocity (m/s) for the viscoelastic model.
//!
//! Precedence: the user's value, then the file's approach speed, then an
//! estimate: the least-squares slope of tip position over time in the
//! contact part of the approach (the indentation rate the model's δ/v
//! stands for), or over the whole approach when too few points are in
//! contact. Values from options or metadata are multiplied by the
//! deformation factor K, like the tip positions.

use super::{PreprocessOptions, Trace};
use crate::curve::Curve;

/// The least-squares slope of `x` over `t` (m/s), from the samples whose
/// time and position are both finite (a file with a few time stamps
/// missing still gives its velocity); `None` with fewer than 3 of them.
fn slope(t: &[f64], x: &[f64]) -> Option<f64> {
    let fit = |t: &[f64], x: &[f64]| {
        (t.len() >= 3)
            .then(|| crate::linefit::Line::fit(t, x))
            .flatten()
            .map(|l| l.slope)
    };
    let finite = |(t, x): (&f64, &f64)| t.is_finite() && x.is_finite();
    if t.iter().zip(x).all(finite) {
        return fit(t, x);
    }
    let (t, x): (Vec<f64>, Vec<f64>) = t.iter().zip(x).filter(|p| finite(*p)).unzip();
    fit(&t, &x)
}

/// Approach velocity (m/s, positive) and where it came from.
pub fn approach_velocity(
    approach: &Trace,
    curve: &Curve,
    opts: &PreprocessOptions,
    contact: Option<f64>,
    k: f64,
) -> (Option<f64>, Option<String>) {
    if let Some(v) = opts.velocity {
        return (Some(v.abs() * k), Some("option".into()));
    }
    if let Some(v) = curve
        .meta
        .speed_approach
        .filter(|v| v.is_finite() && *v > 0.0)
    {
        return (Some(v * k), Some("metadata".into()));
    }
    if approach.time.len() == approach.len() && approach.len() >= 3 {
        let start = contact
            .and_then(|c| approach.tip_position.iter().position(|x| *x < c))
            .filter(|&i| approach.len() - i >= 10)
            .unwrap_or(0);
        if let Some(s) = slope(&approach.time[start..], &approach.tip_position[start..]) {
            if s < 0.0 {
                return (Some(-s), Some("tip_position_over_time".into()));
            }
        }
    }
    (None, None)
}

/// Retract velocity (m/s, positive): file's retract speed × K, else the
/// slope of tip position over time after the turnaround.
pub fn retract_velocity(retract: &Trace, curve: &Curve, k: f64) -> Option<f64> {
    if let Some(v) = curve
        .meta
        .speed_retract
        .filter(|v| v.is_finite() && *v > 0.0)
    {
        return Some(v * k);
    }
    if retract.time.len() != retract.len() {
        return None;
    }
    let xmin = retract
        .tip_position
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min);
    let start = retract.tip_position.iter().rposition(|x| *x <= xmin)?;
    let end = (start + 40).min(retract.len());
    slope(&retract.time[start..end], &retract.tip_position[start..end]).filter(|s| *s > 0.0)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::slope;

    /// Tip position falling at 2 µm/s, sampled every 10 ms.
    fn falling(n: usize) -> (Vec<f64>, Vec<f64>) {
        let t: Vec<f64> = (0..n).map(|i| i as f64 * 0.01).collect();
        let x = t.iter().map(|t| 5e-6 - 2e-6 * t).collect();
        (t, x)
    }

    #[test]
    fn the_slope_leaves_out_samples_whose_time_or_position_is_not_finite() {
        let (mut t, mut x) = falling(40);
        t[7] = f64::NAN;
        t[8] = f64::INFINITY;
        x[20] = f64::NAN;
        let s = slope(&t, &x).unwrap();
        assert!((s + 2e-6).abs() < 1e-15, "{s}");
        let (t, x) = falling(40);
        assert!((slope(&t, &x).unwrap() + 2e-6).abs() < 1e-15);
    }

    #[test]
    fn fewer_than_three_finite_samples_give_no_slope() {
        let (mut t, x) = falling(4);
        t[1] = f64::NAN;
        t[2] = f64::NAN;
        assert_eq!(slope(&t, &x), None);
    }
}
