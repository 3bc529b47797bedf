//! Step 2 (optional): move the approach/retract split to the turning point,
//! as nanite's `correct_split_approach_retract`: normalise
//! x = (x − x\[cp\])/min and y = (F − mean(F\[..cp\]))/max over the joined
//! curve, zero what lies below the baseline noise, and split at
//! argmax(x² + y²). Corrects the piezo-reversal lag (force still rising
//! after the nominal turn).

use super::Trace;

/// Re-splits `approach` + `retract` in place at the turning point.
pub fn split_at_turning_point(approach: &mut Trace, retract: &mut Option<Trace>) {
    let Some(r) = retract.as_mut() else { return };
    let n_a = approach.len();
    let mut x: Vec<f64> = approach
        .tip_position
        .iter()
        .chain(&r.tip_position)
        .copied()
        .collect();
    let mut y: Vec<f64> = approach.force.iter().chain(&r.force).copied().collect();
    // nanite calls the estimator unclipped here and keeps the instrument's
    // split when it finds no contact (its CannotSplitWarning).
    let Some(idp) = super::contact_point::deviation_from_baseline_unclipped(&y) else {
        return;
    };
    let Some(&x0) = x.get(idp) else { return };
    x.iter_mut().for_each(|v| *v -= x0);
    let xmin = x.iter().copied().fold(f64::INFINITY, f64::min);
    if xmin >= 0.0 {
        return;
    }
    x.iter_mut().for_each(|v| *v = (*v / xmin).max(0.0));
    let base = &y[..idp.max(1)];
    let mean = base.iter().sum::<f64>() / base.len() as f64;
    y.iter_mut().for_each(|v| *v -= mean);
    let ymax = y.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if ymax <= 0.0 {
        return;
    }
    y.iter_mut().for_each(|v| *v /= ymax);
    let nb = idp.max(1) as f64;
    let m = y[..idp.max(1)].iter().sum::<f64>() / nb;
    let sd = (y[..idp.max(1)].iter().map(|v| (v - m).powi(2)).sum::<f64>() / nb).sqrt();
    y.iter_mut().for_each(|v| {
        if *v < sd {
            *v = 0.0
        }
    });
    let turn = x
        .iter()
        .zip(&y)
        .map(|(a, b)| a * a + b * b)
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(i, _)| i)
        .unwrap_or(n_a.saturating_sub(1));
    let split = turn; // nanite: segment[idturn:] = retract
    if split == n_a || split == 0 || split >= x.len() {
        return;
    }
    let join = |a: &[f64], b: &[f64]| -> Vec<f64> { a.iter().chain(b).copied().collect() };
    let tip = join(&approach.tip_position, &r.tip_position);
    let force = join(&approach.force, &r.force);
    let time = if approach.time.is_empty() || r.time.is_empty() {
        Vec::new()
    } else {
        join(&approach.time, &r.time)
    };
    approach.tip_position = tip[..split].to_vec();
    approach.force = force[..split].to_vec();
    r.tip_position = tip[split..].to_vec();
    r.force = force[split..].to_vec();
    if !time.is_empty() {
        approach.time = time[..split].to_vec();
        r.time = time[split..].to_vec();
    } else {
        approach.time.clear();
        r.time.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trace(tip: Vec<f64>, force: Vec<f64>) -> Trace {
        Trace {
            tip_position: tip,
            force,
            time: Vec::new(),
        }
    }

    /// Force still rising for 5 samples after the nominal turn while the
    /// height lags at its minimum: the split moves to the force maximum
    /// (the farthest point), as nanite's does.
    #[test]
    fn moves_split_to_the_farthest_point() {
        let n = 100;
        let tip: Vec<f64> = (0..n).map(|i| 1e-6 - 1e-8 * i as f64).collect();
        let force: Vec<f64> = (0..n)
            .map(|i| if i < 50 { 0.0 } else { 1e-10 * (i - 50) as f64 })
            .collect();
        let rtip: Vec<f64> = (0..n)
            .map(|i| tip[n - 1] + 1e-8 * i.saturating_sub(5) as f64)
            .collect();
        let rforce: Vec<f64> = (0..n)
            .map(|i| {
                if i <= 5 {
                    force[n - 1] + 1e-11 * i as f64
                } else {
                    0.0
                }
            })
            .collect();
        let mut a = trace(tip, force);
        let mut r = Some(trace(rtip, rforce));
        split_at_turning_point(&mut a, &mut r);
        assert_eq!(a.len(), n + 5);
        assert_eq!(r.map(|r| r.len()), Some(n - 5));
    }

    /// No sample above the baseline band of the whole joined curve: nanite's
    /// estimator gives NaN and the instrument's split is kept.
    #[test]
    fn keeps_split_without_contact() {
        let n = 50;
        let tip: Vec<f64> = (0..n).map(|i| 1e-6 - 1e-8 * i as f64).collect();
        // alternating noise of equal amplitude everywhere: never > 2× the band
        let force: Vec<f64> = (0..n)
            .map(|i| if i % 2 == 0 { 1e-12 } else { -1e-12 })
            .collect();
        let mut a = trace(tip.clone(), force.clone());
        let mut r = Some(trace(tip.iter().rev().copied().collect(), force));
        split_at_turning_point(&mut a, &mut r);
        assert_eq!(a.len(), n);
        assert_eq!(r.map(|r| r.len()), Some(n));
    }
}
