//! The KVM search over contact point and relaxation time λ: a coarse scan
//! and Levenberg-Marquardt / Nelder-Mead refinement, the check of
//! neighbouring data points as contact point, and the probe of other λ
//! basins when η is free.

use super::elastic_search::search_elastic;
use super::lambda_map::LambdaMap;
use super::optimum::{c_range, coarse_step, Optimum};
use super::problem::Problem;
use super::search;
use super::FitOptions;

/// KVM search over contact point and relaxation time: Nelder-Mead on
/// (c, u) over coarse data from the Ding seed (or a warm start from an
/// earlier pass on the same curve), then on all points from there, then a
/// check of the neighbouring data points as contact point. With
/// `coarse_only` the last two stages are skipped.
pub(super) fn search_kvm(
    p: &Problem,
    opts: &FitOptions,
    c_seed: f64,
    warm: Option<&Optimum>,
    coarse_only: bool,
) -> Optimum {
    let xmin = p.x[0];
    let map = LambdaMap::new(opts, xmin, p.velocity);
    let (lo, hi) = c_range(&p.x);
    if let Some(lambda) = opts.fixed.lambda {
        return search_elastic(p, Some(c_seed), opts.fixed.contact_point, lambda);
    }
    let dx = (hi - lo) / p.len() as f64;
    let step = coarse_step(p);
    let q_step = |q: &Problem| if q.len() == p.len() { 1.0 } else { step as f64 };
    let coarse = p.decimated(step);
    let mut evals = 0.0f64;
    let cost = |q: &Problem, c: f64, u: f64| {
        if !(c > xmin && c <= hi + (hi - lo)) {
            return f64::INFINITY;
        }
        q.eval(c, map.lambda(c, u)).cost
    };
    let (c, u, converged) = if let Some(c) = opts.fixed.contact_point {
        let mut best = (0.0, f64::INFINITY);
        for i in 0..=6 {
            let r = map.rho_lo + (map.rho_hi - map.rho_lo) * i as f64 / 6.0;
            let v = cost(p, c, map.u(r));
            if v < best.1 {
                best = (r, v);
            }
        }
        let width = (map.rho_hi - map.rho_lo) / 6.0;
        let mut n = 0usize;
        let (r, _) = search::brent(
            |r| {
                n += 1;
                cost(p, c, map.u(r))
            },
            (best.0 - width).max(map.rho_lo),
            (best.0 + width).min(map.rho_hi),
            1e-6,
            100,
        );
        evals += 7.0 + n as f64;
        (c, map.u(r), true)
    } else {
        let nm = |q: &Problem, start: [f64; 2], step: [f64; 2], xtol: [f64; 2], max: usize| {
            search::nelder_mead_2d(|z| cost(q, z[0], z[1]), start, step, xtol, max)
        };
        // Levenberg-Marquardt where the projected Jacobian is available,
        // Nelder-Mead otherwise.
        // On coarse data: Levenberg-Marquardt (its Jacobian smoothed over
        // the kinks) to get close fast, then a small Nelder-Mead simplex,
        // which steps across kinks; Nelder-Mead alone where the Jacobian is
        // not available.
        let refine = |q: &Problem, start: [f64; 2], step: [f64; 2], xtol: [f64; 2], max: usize| {
            let qs = q_step(q);
            match levenberg_marquardt(q, &map, start, hi, dx * qs, 0.5 * dx * qs) {
                // The jump estimator's first pass only needs E1 and λ
                // roughly (for the Maxwell correction): no polish there.
                Some(r) if coarse_only => r,
                Some((b, _, n, _)) => {
                    let (b2, f2, n2, c2) = nm(q, b, [dx * qs, 0.3], xtol, 120);
                    (b2, f2, n + n2, c2)
                }
                None => nm(q, start, step, xtol, max),
            }
        };
        let (mut best, mut conv) = match warm {
            Some(w) => {
                // A warm start from an earlier pass on the same curve is
                // already in the basin: go straight to the full data
                // (Nelder-Mead on coarse data first only where
                // Levenberg-Marquardt does not apply).
                let start = [w.c, map.u((w.lambda / map.t_ind(w.c)).ln())];
                if p.weight_cp > 0.0 || p.geometry.bottom_effect.is_some() {
                    let (b, _, n, cv) = nm(&coarse, start, [2.0 * dx, 0.5], [0.1 * dx, 1e-3], 300);
                    evals += n as f64 / step as f64;
                    (b, cv)
                } else {
                    (start, true)
                }
            }
            None => {
                // Global scan in c (λ on three levels) on coarse data, plus
                // the Ding seed and the contact-point estimate; Nelder-Mead
                // from the seed, and also from the scan's best when that
                // lies in another basin.
                let best_u_at = |c: f64, levels: usize| {
                    let mut best = (0.0, f64::INFINITY);
                    for i in 0..levels {
                        let r = map.rho_lo
                            + (map.rho_hi - map.rho_lo) * (i as f64 + 0.5) / levels as f64;
                        let u = map.u(r);
                        let v = cost(&coarse, c, u);
                        if v < best.1 {
                            best = (u, v);
                        }
                    }
                    best
                };
                let (u_seed, f_seed) = best_u_at(c_seed, 6);
                let mut scan_best = (c_seed, u_seed, f_seed);
                let mut n_scan = 6;
                for i in 0..=12 {
                    let c = lo + (hi - lo) * i as f64 / 12.0;
                    let (u, v) = best_u_at(c, 2);
                    n_scan += 2;
                    if v < scan_best.2 {
                        scan_best = (c, u, v);
                    }
                }
                evals += n_scan as f64 / step as f64;
                let depth = (c_seed - xmin).max(dx);
                let step0 = [(0.03 * depth).max(3.0 * dx), 1.0];
                let (mut b, mut fb, n, mut cv) =
                    refine(&coarse, [c_seed, u_seed], step0, [0.1 * dx, 1e-3], 300);
                evals += n as f64 / step as f64;
                if (scan_best.0 - c_seed).abs() > 0.03 * (hi - lo) {
                    let depth2 = (scan_best.0 - xmin).max(dx);
                    let step2 = [(0.03 * depth2).max(3.0 * dx), 1.0];
                    let (b2, f2, n2, c2) = refine(
                        &coarse,
                        [scan_best.0, scan_best.1],
                        step2,
                        [0.1 * dx, 1e-3],
                        300,
                    );
                    evals += n2 as f64 / step as f64;
                    if f2 < fb {
                        (b, fb, cv) = (b2, f2, c2);
                    }
                }
                let _ = fb;
                (b, cv)
            }
        };
        if !coarse_only || step == 1 {
            // Full data from the coarse optimum.
            // Levenberg-Marquardt on the variable-projection Jacobian where
            // it applies (no weighting, no bottom effect); Nelder-Mead
            // otherwise.
            let (b2, f2, n2, c2) = match levenberg_marquardt(p, &map, best, hi, dx, 0.0) {
                Some(r) => r,
                None => nm(p, best, [1.5 * dx, 0.2], [0.01 * dx, 3e-4], 300),
            };
            evals += n2 as f64;
            best = b2;
            let fbest = f2;
            conv = c2;
            // Sawtooth: the profile is smooth between data points and kinked
            // at them (a point entering contact adds √δ): try the
            // neighbouring data points as contact point.
            let k = p.x.partition_point(|&x| x < best[0]);
            let mut improved = None;
            for j in k.saturating_sub(2)..(k + 2).min(p.len()) {
                let cm = p.x[j];
                let v = cost(p, cm, best[1]);
                evals += 1.0;
                if v < fbest && improved.is_none_or(|(_, fv)| v < fv) {
                    improved = Some((cm, v));
                }
            }
            if let Some((cj, _)) = improved {
                // Nelder-Mead here, not Levenberg-Marquardt: its simplex also
                // moves λ across the kink and recovered the synthetic truth
                // better (Eapp 0.29 % vs 0.39 % median error).
                let (b3, f3, n3, c3) = nm(p, [cj, best[1]], [0.5 * dx, 0.1], [0.02 * dx, 5e-4], 40);
                evals += n3 as f64;
                // Capped at 40 evaluations on all points (was 80): the
                // recovery on the synthetic set is unchanged (Eapp 0.298 %,
                // Eu 1.40 %, η 8.60 %, contact point 1.76 nm median error;
                // coverage 0.97/0.98/0.87) and a 2,358-point fit is 15 %
                // cheaper.
                // Taken only when lower; convergence stays that of the
                // main refinement (this short simplex often stops at its
                // evaluation cap, which says nothing about the optimum).
                let _ = c3;
                if f3 < fbest {
                    best = b3;
                }
            }
        }
        (best[0], best[1], conv)
    };
    let lambda = map.lambda(c, u);
    Optimum::at(
        p,
        c,
        lambda,
        evals,
        converged,
        opts.fixed.contact_point.is_none(),
        (lo, hi),
    )
}

/// With η free (`eta = fit`) the KVM profile in (c, λ) has separate λ
/// basins that the scan of [`search_kvm`] can miss: against the reference
/// Nelder-Mead over all parameters it ended 3.9 % and 0.44 % higher in χ²
/// on 2 of 6 synthetic curves, each time in another λ basin (the profile
/// at the reference's λ, c free, reaches the reference's χ²). Here λ is
/// probed on six levels across its bounds away from the optimum's, each
/// with a short Brent search of c nearby on all points (coarse data do
/// not tell these basins apart: on one curve the reference's optimum is
/// the worse one there); the full search is restarted from the best probe
/// and kept when its χ² is lower (then at most 2e-4 above the reference
/// on 12 seeded curves). Only for a free η: with η fixed (as `eta = jump`
/// fixes it) the search was at or below the reference on all 12, and the
/// probe would nearly double the fit's cost.
pub(super) fn other_lambda_basin(
    p: &Problem,
    opts: &FitOptions,
    c_seed: f64,
    opt: Optimum,
) -> Optimum {
    // Six levels and twelve Brent steps each: eight and twenty reached the
    // same basins on the test curves (tests/reference_solver.rs).
    const LEVELS: usize = 6;
    const STEPS: usize = 12;
    let map = LambdaMap::new(opts, p.x[0], p.velocity);
    let (lo, hi) = c_range(&p.x);
    let xmin = p.x[0];
    let cost = |c: f64, rho: f64| {
        if !(c > xmin && c <= hi + (hi - lo)) {
            return f64::INFINITY;
        }
        p.eval(c, map.t_ind(c) * rho.exp()).cost
    };
    let width = (map.rho_hi - map.rho_lo) / LEVELS as f64;
    let rho_opt = (opt.lambda / map.t_ind(opt.c)).ln();
    let w = (0.1 * (opt.c - xmin)).max(5.0 * (hi - lo) / p.len() as f64);
    let mut evals = 0usize;
    let mut probe: Option<(f64, f64, f64)> = None;
    for i in 0..LEVELS {
        let rho = map.rho_lo + width * (i as f64 + 0.5);
        if (rho - rho_opt).abs() < width {
            continue;
        }
        let (c, f) = search::brent(
            |c| {
                evals += 1;
                cost(c, rho)
            },
            opt.c - w,
            opt.c + w,
            1e-3 * w,
            STEPS,
        );
        if probe.is_none_or(|(_, _, fb)| f < fb) {
            probe = Some((c, rho, f));
        }
    }
    let mut opt = opt;
    let Some((c, rho, _)) = probe else {
        return opt;
    };
    let warm = Optimum {
        c,
        lambda: map.t_ind(c) * rho.exp(),
        ..opt
    };
    let other = search_kvm(p, opts, c_seed, Some(&warm), false);
    opt.evals += evals + other.evals + 2;
    if p.eval(other.c, other.lambda).cost < p.eval(opt.c, opt.lambda).cost {
        Optimum {
            evals: opt.evals,
            ..other
        }
    } else {
        opt
    }
}

/// Levenberg-Marquardt refinement of a KVM optimum in (c, ρ) from
/// `start` = (c, u), with Gauss-Newton terms from
/// [`Problem::kvm_gauss_newton`]. Returns (c, u), cost, evaluations
/// (a Gauss-Newton pass counts as two) and convergence, or `None` where
/// the Jacobian is not available.
fn levenberg_marquardt(
    p: &Problem,
    map: &LambdaMap,
    start: [f64; 2],
    hi: f64,
    dx: f64,
    delta_floor: f64,
) -> Option<([f64; 2], f64, usize, bool)> {
    let xmin = p.x[0];
    let dlnl = |c: f64| {
        if map.t_ind_fixed.is_some() {
            0.0
        } else {
            1.0 / (c - xmin)
        }
    };
    let lam = |c: f64, rho: f64| map.t_ind(c) * rho.exp();
    let (mut c, mut rho) = (start[0], map.rho(start[1]));
    let mut sol = p.eval(c, lam(c, rho));
    let mut evals = 1usize;
    let mut mu = 1e-3;
    let mut converged = false;
    for _ in 0..30 {
        let (jj, g) = p.kvm_gauss_newton(c, lam(c, rho), dlnl(c), &sol, delta_floor)?;
        evals += 2;
        let mut accepted = false;
        for _ in 0..8 {
            let a = [
                [jj[0][0] * (1.0 + mu), jj[0][1]],
                [jj[1][0], jj[1][1] * (1.0 + mu)],
            ];
            let det = a[0][0] * a[1][1] - a[0][1] * a[1][0];
            if !(det.abs() > 0.0 && det.is_finite()) {
                mu *= 10.0;
                continue;
            }
            let mut dc = (a[1][1] * g[0] - a[0][1] * g[1]) / det;
            let mut dr = (a[0][0] * g[1] - a[1][0] * g[0]) / det;
            // On a λ bound with the step pointing out: the step in c alone.
            if (rho <= map.rho_lo && dr < 0.0) || (rho >= map.rho_hi && dr > 0.0) {
                dr = 0.0;
                dc = g[0] / a[0][0];
            }
            let c_new = (c + dc).clamp(xmin + 1e-3 * dx, hi);
            let r_new = (rho + dr).clamp(map.rho_lo, map.rho_hi);
            let s_new = p.eval(c_new, lam(c_new, r_new));
            evals += 1;
            if s_new.cost < sol.cost {
                let small = (c_new - c).abs() < 1e-3 * dx && (r_new - rho).abs() < 1e-5;
                let tiny = sol.cost - s_new.cost <= 1e-10 * sol.cost;
                c = c_new;
                rho = r_new;
                sol = s_new;
                mu = (mu / 3.0).max(1e-9);
                accepted = true;
                converged = small || tiny;
                break;
            }
            mu *= 4.0;
        }
        if !accepted || converged {
            converged = true;
            break;
        }
    }
    Some(([c, map.u(rho)], sol.cost, evals, converged))
}
