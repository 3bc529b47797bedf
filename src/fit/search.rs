//! Searches over the nonlinear parameters: Brent's method in one
//! dimension and a small Nelder-Mead simplex in two. Both are written here
//! (not argmin) because they run inside every fit and must not allocate;
//! argmin's Nelder-Mead is kept as the independent reference method
//! ([`super::reference`]).

/// Brent's minimisation of `f` on [a, b] (golden section with parabolic
/// steps). Returns (x, f(x)). `tol` is the absolute tolerance on x.
pub fn brent(
    mut f: impl FnMut(f64) -> f64,
    a: f64,
    b: f64,
    tol: f64,
    max_iter: usize,
) -> (f64, f64) {
    const CGOLD: f64 = 0.381_966_011_250_105;
    let (mut a, mut b) = if a < b { (a, b) } else { (b, a) };
    let mut x = a + CGOLD * (b - a);
    let (mut w, mut v) = (x, x);
    let mut fx = f(x);
    let (mut fw, mut fv) = (fx, fx);
    let (mut d, mut e) = (0.0f64, 0.0f64);
    for _ in 0..max_iter {
        let xm = 0.5 * (a + b);
        let tol1 = tol + 1e-10 * x.abs();
        let tol2 = 2.0 * tol1;
        if (x - xm).abs() <= tol2 - 0.5 * (b - a) {
            break;
        }
        let mut golden = true;
        if e.abs() > tol1 {
            let r = (x - w) * (fx - fv);
            let mut q = (x - v) * (fx - fw);
            let mut p = (x - v) * q - (x - w) * r;
            q = 2.0 * (q - r);
            if q > 0.0 {
                p = -p;
            }
            q = q.abs();
            let etemp = e;
            e = d;
            if p.abs() < (0.5 * q * etemp).abs() && p > q * (a - x) && p < q * (b - x) {
                d = p / q;
                let u = x + d;
                if u - a < tol2 || b - u < tol2 {
                    d = if xm >= x { tol1 } else { -tol1 };
                }
                golden = false;
            }
        }
        if golden {
            e = if x >= xm { a - x } else { b - x };
            d = CGOLD * e;
        }
        let u = if d.abs() >= tol1 {
            x + d
        } else {
            x + tol1.copysign(d)
        };
        let fu = f(u);
        if fu <= fx {
            if u >= x {
                a = x;
            } else {
                b = x;
            }
            v = w;
            fv = fw;
            w = x;
            fw = fx;
            x = u;
            fx = fu;
        } else {
            if u < x {
                a = u;
            } else {
                b = u;
            }
            if fu <= fw || w == x {
                v = w;
                fv = fw;
                w = u;
                fw = fu;
            } else if fu <= fv || v == x || v == w {
                v = u;
                fv = fu;
            }
        }
    }
    (x, fx)
}

/// Nelder-Mead in two dimensions from `start` with initial steps `step`.
/// Stops when every vertex lies within `xtol` of the best (per
/// coordinate) or after `max_evals` evaluations. Returns (point, value,
/// evaluations, converged).
pub fn nelder_mead_2d(
    mut f: impl FnMut([f64; 2]) -> f64,
    start: [f64; 2],
    step: [f64; 2],
    xtol: [f64; 2],
    max_evals: usize,
) -> ([f64; 2], f64, usize, bool) {
    let mut pts = [
        start,
        [start[0] + step[0], start[1]],
        [start[0], start[1] + step[1]],
    ];
    let mut vals = [f(pts[0]), f(pts[1]), f(pts[2])];
    let mut evals = 3;
    let mut converged = false;
    while evals < max_evals {
        // order: best, middle, worst
        let mut order = [0usize, 1, 2];
        order.sort_by(|&a, &b| vals[a].total_cmp(&vals[b]));
        let (bi, mi, wi) = (order[0], order[1], order[2]);
        let best = pts[bi];
        let spread_ok = (0..3).all(|i| {
            (pts[i][0] - best[0]).abs() <= xtol[0] && (pts[i][1] - best[1]).abs() <= xtol[1]
        });
        if spread_ok {
            converged = true;
            break;
        }
        let centroid = [
            (pts[bi][0] + pts[mi][0]) / 2.0,
            (pts[bi][1] + pts[mi][1]) / 2.0,
        ];
        let along = |t: f64| {
            [
                centroid[0] + t * (pts[wi][0] - centroid[0]),
                centroid[1] + t * (pts[wi][1] - centroid[1]),
            ]
        };
        let xr = along(-1.0);
        let fr = f(xr);
        evals += 1;
        if fr < vals[bi] {
            let xe = along(-2.0);
            let fe = f(xe);
            evals += 1;
            if fe < fr {
                pts[wi] = xe;
                vals[wi] = fe;
            } else {
                pts[wi] = xr;
                vals[wi] = fr;
            }
        } else if fr < vals[mi] {
            pts[wi] = xr;
            vals[wi] = fr;
        } else {
            let (xc, fc) = if fr < vals[wi] {
                let xc = along(-0.5);
                (xc, f(xc))
            } else {
                let xc = along(0.5);
                (xc, f(xc))
            };
            evals += 1;
            if fc < vals[wi].min(fr) {
                pts[wi] = xc;
                vals[wi] = fc;
            } else {
                // shrink toward the best
                for i in [mi, wi] {
                    pts[i] = [(pts[i][0] + best[0]) / 2.0, (pts[i][1] + best[1]) / 2.0];
                    vals[i] = f(pts[i]);
                    evals += 1;
                }
            }
        }
    }
    let bi = (0..3)
        .min_by(|&a, &b| vals[a].total_cmp(&vals[b]))
        .unwrap_or(0);
    (pts[bi], vals[bi], evals, converged)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn brent_finds_parabola_minimum() {
        let (x, fx) = brent(|x| (x - 0.3).powi(2) + 1.0, -2.0, 5.0, 1e-10, 200);
        assert!((x - 0.3).abs() < 1e-8 && (fx - 1.0).abs() < 1e-12);
    }

    #[test]
    fn nelder_mead_finds_rosenbrock_minimum() {
        let rosen = |p: [f64; 2]| (1.0 - p[0]).powi(2) + 100.0 * (p[1] - p[0] * p[0]).powi(2);
        let (p, _, _, ok) = nelder_mead_2d(rosen, [-1.2, 1.0], [0.1, 0.1], [1e-8, 1e-8], 5000);
        assert!(ok);
        assert!(
            (p[0] - 1.0).abs() < 1e-5 && (p[1] - 1.0).abs() < 1e-5,
            "{p:?}"
        );
    }
}
