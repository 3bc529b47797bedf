//! Which time stamps of a segment are usable (for the approach and
//! retract velocities and the hold time): finite ones in line with the
//! segment's sampling.
//!
//! A segment is sampled at a steady rate, so its stamps lie on a line
//! over the sample index. A few stamps far off that line are glitches (a
//! counter reset to 0, a stray 1e308, a sign flipped) that would throw a
//! least-squares velocity far off (one stamp reset to 0 in the middle of
//! an approach moved it by 17 %; one at 1e308 left no velocity at all).
//! Many stamps off the line are the sampling itself (a gap, a change of
//! rate) and are all kept.

/// A stamp further than this fraction of the segment's duration from the
/// line through the stamps is off the line (s/s).
pub const OFF_LINE_OF_DURATION: f64 = 0.02;

/// At most this fraction of a segment's stamps may be off the line for
/// them to be taken as glitches and left out; beyond it, none is.
pub const GLITCHES_AT_MOST: f64 = 0.05;

/// Fewest samples in a segment for its stamps to be screened.
const SCREENED_FROM: usize = 10;

/// For each stamp of `time` (s), whether it can be used: finite, and not
/// a glitch off the line of the others (see the module's text). `None`
/// when every stamp can be (the common case, found in one pass).
///
/// ```
/// use afmfit::preprocess::time_stamps::usable;
/// let mut t: Vec<f64> = (0..100).map(|i| i as f64 * 1e-3).collect();
/// assert_eq!(usable(&t), None);
/// t[40] = 0.0; // a counter reset
/// t[70] = f64::NAN;
/// let ok = usable(&t).unwrap();
/// assert!(!ok[40] && !ok[70]);
/// assert_eq!(ok.iter().filter(|u| **u).count(), 98);
/// ```
pub fn usable(time: &[f64]) -> Option<Vec<bool>> {
    if steady(time) {
        return None;
    }
    let finite: Vec<bool> = time.iter().map(|t| t.is_finite()).collect();
    if time.len() < SCREENED_FROM {
        return Some(finite);
    }
    // The line: the median step between neighbouring finite stamps, and
    // the median intercept.
    let mut steps: Vec<f64> = time
        .windows(2)
        .map(|w| w[1] - w[0])
        .filter(|d| d.is_finite())
        .collect();
    let Some(step) = median(&mut steps).filter(|s| *s != 0.0) else {
        return Some(finite);
    };
    let mut starts: Vec<f64> = time
        .iter()
        .enumerate()
        .filter(|(_, t)| t.is_finite())
        .map(|(i, t)| t - step * i as f64)
        .collect();
    let Some(start) = median(&mut starts) else {
        return Some(finite);
    };
    let tolerance =
        (OFF_LINE_OF_DURATION * step.abs() * (time.len() - 1) as f64).max(2.0 * step.abs());
    let off: Vec<bool> = time
        .iter()
        .enumerate()
        .map(|(i, t)| {
            let gap = (t - (start + step * i as f64)).abs();
            t.is_finite() && (gap > tolerance || gap.is_nan())
        })
        .collect();
    let n_off = off.iter().filter(|o| **o).count();
    if n_off as f64 > GLITCHES_AT_MOST * time.len() as f64 {
        return Some(finite);
    }
    Some(finite.iter().zip(&off).map(|(f, o)| *f && !o).collect())
}

/// True when every step between neighbours is finite, of the sign of the
/// whole and at most 10 times the mean step: every stamp is then finite
/// and none can be a glitch (one pass, no division, nothing allocated).
/// An empty or one-stamp column is steady; one of equal stamps is not.
fn steady(time: &[f64]) -> bool {
    let (Some(first), Some(last)) = (time.first(), time.last()) else {
        return true;
    };
    if time.len() == 1 {
        return first.is_finite();
    }
    let mean = (last - first) / (time.len() - 1) as f64;
    if !(mean.is_finite() && mean != 0.0) {
        return false;
    }
    let (lo, hi) = if mean > 0.0 {
        (0.0, 10.0 * mean)
    } else {
        (10.0 * mean, 0.0)
    };
    // No early exit, so that the loop vectorises.
    time.iter().zip(&time[1..]).fold(true, |ok, (a, b)| {
        let d = b - a;
        ok & (d >= lo) & (d <= hi)
    })
}

/// The median (upper of the two middle values for an even count).
fn median(v: &mut [f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mid = v.len() / 2;
    let (_, m, _) = v.select_nth_unstable_by(mid, f64::total_cmp);
    Some(*m)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::usable;

    fn ramp(n: usize, dt: f64) -> Vec<f64> {
        (0..n).map(|i| 0.25 + i as f64 * dt).collect()
    }

    fn dropped(t: &[f64]) -> Vec<usize> {
        usable(t)
            .unwrap_or_else(|| vec![true; t.len()])
            .iter()
            .enumerate()
            .filter(|(_, u)| !**u)
            .map(|(i, _)| i)
            .collect()
    }

    #[test]
    fn steady_stamps_are_all_kept_and_non_finite_ones_left_out() {
        let mut t = ramp(500, 1e-4);
        assert_eq!(usable(&t), None);
        assert!(dropped(&t).is_empty());
        t[3] = f64::NAN;
        t[9] = f64::NEG_INFINITY;
        assert_eq!(dropped(&t), [3, 9]);
        // Descending stamps are a line too.
        let t: Vec<f64> = ramp(500, 1e-4).into_iter().rev().collect();
        assert!(dropped(&t).is_empty());
    }

    #[test]
    fn a_few_stamps_off_the_line_are_glitches() {
        for bad in [1e308, -1e308, 1e30, -1e12, 0.0, 1e-300] {
            let mut t = ramp(400, 1e-3);
            t[120] = bad;
            t[121] = bad;
            t[399] = bad;
            assert_eq!(dropped(&t), [120, 121, 399], "{bad}");
        }
    }

    #[test]
    fn the_sampling_itself_is_never_taken_for_glitches() {
        // A gap half-way: half the stamps are off any one line.
        let mut t = ramp(400, 1e-3);
        for x in &mut t[200..] {
            *x += 0.5;
        }
        assert!(dropped(&t).is_empty());
        // A change of rate.
        let t: Vec<f64> = (0..400)
            .map(|i| {
                if i < 100 {
                    i as f64 * 1e-3
                } else {
                    0.1 + (i - 100) as f64 * 4e-3
                }
            })
            .collect();
        assert!(dropped(&t).is_empty());
        // Jitter of a tenth of a step.
        let t: Vec<f64> = (0..400)
            .map(|i| i as f64 * 1e-3 + if i % 3 == 0 { 1e-4 } else { -1e-4 })
            .collect();
        assert!(dropped(&t).is_empty());
        // All equal: nothing to screen against (no velocity from them).
        assert!(dropped(&[0.0; 50]).is_empty());
        // Too many glitches: none is taken out (6 % of the stamps).
        let mut t = ramp(100, 1e-3);
        for i in (0..100).step_by(17) {
            t[i] = 1e9;
        }
        assert_eq!(dropped(&t).len(), 0);
    }

    #[test]
    fn short_segments_are_not_screened() {
        let mut t = ramp(8, 1e-3);
        t[4] = 1e308;
        assert!(dropped(&t).is_empty());
    }
}
