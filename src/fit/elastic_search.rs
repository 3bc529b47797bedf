//! The contact-point search of elastic models (and of KVM at a fixed λ): a
//! global grid on coarse data, then Brent on finer data in the best
//! brackets.

use super::optimum::{c_range, coarse_step, Optimum};
use super::problem::Problem;
use super::search;

/// Global 1-D search of the contact point for a fixed λ: a grid over the
/// whole range (and around the seed) on coarse data, then Brent on all
/// points in the best bracket.
pub(super) fn search_elastic(
    p: &Problem,
    seed: Option<f64>,
    fixed_c: Option<f64>,
    lambda: f64,
) -> Optimum {
    let mut evals = 0.0;
    let (lo, hi) = c_range(&p.x);
    let (c, converged) = if let Some(c) = fixed_c {
        (c, true)
    } else {
        let step = coarse_step(p);
        let coarse = p.decimated(step);
        let xmin = p.x[0];
        // With contact-point weighting the profile is rougher: scan finer
        // and refine more local minima.
        let (n_grid, n_starts) = if p.weight_cp > 0.0 { (64, 4) } else { (20, 2) };
        let mut cands: Vec<f64> = (0..=n_grid)
            .map(|i| lo + (hi - lo) * i as f64 / n_grid as f64)
            .collect();
        if let Some(s) = seed.filter(|s| *s > lo && *s < hi) {
            let w = 0.3 * (s - xmin);
            cands.extend((0..=8).map(|i| (s - w + 2.0 * w * i as f64 / 8.0).clamp(lo, hi)));
        }
        cands.sort_by(f64::total_cmp);
        cands.dedup();
        let vals: Vec<f64> = cands.iter().map(|&c| coarse.eval(c, lambda).cost).collect();
        evals += cands.len() as f64 / step as f64;
        // Local minima of the scan, best first.
        let mut minima: Vec<usize> = (0..vals.len())
            .filter(|&i| {
                (i == 0 || vals[i] <= vals[i - 1])
                    && (i + 1 == vals.len() || vals[i] <= vals[i + 1])
            })
            .collect();
        minima.sort_by(|&a, &b| vals[a].total_cmp(&vals[b]));
        minima.truncate(n_starts);
        // Refine a second basin only when the scan cannot tell it apart.
        if let Some(&first) = minima.first() {
            let margin = if p.weight_cp > 0.0 {
                f64::INFINITY
            } else {
                1.05
            };
            minima.retain(|&i| vals[i] <= vals[first] * margin);
        }
        let dx = (hi - lo) / p.len() as f64;
        let mut best = (f64::NAN, f64::INFINITY);
        let mut n_full = 0usize;
        for &b in &minima {
            let a = cands[b.saturating_sub(1)];
            let z = cands[(b + 1).min(cands.len() - 1)];
            // Refine on coarse data (cheap), then on all points in a narrow
            // bracket around the coarse optimum.
            let mut n_coarse = 0usize;
            let (cc, _) = search::brent(
                |c| {
                    n_coarse += 1;
                    coarse.eval(c, lambda).cost
                },
                a,
                z,
                0.2 * dx * step as f64,
                100,
            );
            evals += n_coarse as f64 / step as f64;
            let mut half = if step > 1 {
                1.5 * step as f64 * dx
            } else {
                (z - a) / 2.0
            };
            // On more points the optimum can sit just past the coarse
            // bracket (2 nm past it, 0.24 % lower in χ², on one of the
            // twelve reference-test curves): the finer stages may widen
            // their window up to the next candidates.
            let wide = (
                cands[b.saturating_sub(2)],
                cands[(b + 2).min(cands.len() - 1)],
            );
            // Long curves: an intermediate level (every √step-th point)
            // narrows the bracket before the full data.
            let mut cc = cc;
            if step >= 8 {
                let ms = (step as f64).sqrt().round() as usize;
                let mid = p.decimated(ms);
                let mut n_mid = 0usize;
                let (cm, _) = windowed_brent(
                    |c| {
                        n_mid += 1;
                        mid.eval(c, lambda).cost
                    },
                    cc,
                    half,
                    wide,
                    0.2 * dx * ms as f64,
                );
                evals += n_mid as f64 / ms as f64;
                cc = cm;
                half = 1.5 * ms as f64 * dx;
            }
            let (c, fc) = windowed_brent(
                |c| {
                    n_full += 1;
                    p.eval(c, lambda).cost
                },
                cc,
                half,
                wide,
                1e-2 * dx,
            );
            if fc < best.1 {
                best = (c, fc);
            }
        }
        // Contact-point weights put kinks in the profile wherever a point
        // crosses c or c ± w: scan the neighbourhood finely for a
        // neighbouring, slightly deeper minimum.
        if p.weight_cp > 0.0 && best.0.is_finite() {
            let (w_lo, w_hi) = ((best.0 - 8.0 * dx).max(lo), (best.0 + 8.0 * dx).min(hi));
            let grid: Vec<f64> = (0..=64)
                .map(|i| w_lo + (w_hi - w_lo) * i as f64 / 64.0)
                .collect();
            let vals: Vec<f64> = grid.iter().map(|&c| p.eval(c, lambda).cost).collect();
            n_full += grid.len();
            let mut order: Vec<usize> = (0..grid.len()).collect();
            order.sort_by(|&a, &b| vals[a].total_cmp(&vals[b]));
            for &i in order.iter().take(3) {
                let (a, z) = (grid[i.saturating_sub(1)], grid[(i + 1).min(grid.len() - 1)]);
                let (c, fc) = search::brent(
                    |c| {
                        n_full += 1;
                        p.eval(c, lambda).cost
                    },
                    a,
                    z,
                    1e-4 * dx,
                    100,
                );
                if fc < best.1 {
                    best = (c, fc);
                }
            }
        }
        let c = best.0;
        evals += n_full as f64;
        (c, true)
    };
    Optimum::at(p, c, lambda, evals, converged, fixed_c.is_none(), (lo, hi))
}

/// Brent in the window `centre ± half` within `bracket`; when the minimum
/// lands on an edge of the window (the finer data's optimum lay outside
/// it), the window moves there and doubles, up to four times.
fn windowed_brent(
    mut f: impl FnMut(f64) -> f64,
    centre: f64,
    half: f64,
    bracket: (f64, f64),
    tol: f64,
) -> (f64, f64) {
    let (mut centre, mut half) = (centre, half);
    let mut best = (centre, f64::INFINITY);
    for _ in 0..5 {
        let (lo, hi) = (
            (centre - half).max(bracket.0),
            (centre + half).min(bracket.1),
        );
        let (c, fc) = search::brent(&mut f, lo, hi, tol, 100);
        if fc < best.1 {
            best = (c, fc);
        }
        let edge = 1e-3 * (hi - lo) + 2.0 * tol;
        let at_lo = c - lo < edge && lo > bracket.0;
        let at_hi = hi - c < edge && hi < bracket.1;
        if !(at_lo || at_hi) {
            break;
        }
        centre = c;
        half *= 2.0;
    }
    best
}
