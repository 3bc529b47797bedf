//! What both nonlinear searches share: the end point they return
//! ([`Optimum`]), the contact point's search range and the decimation of
//! the coarse scans.

use super::linear;
use super::problem::Problem;

/// Where the nonlinear search ended.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Optimum {
    pub c: f64,
    pub lambda: f64,
    pub theta: [f64; linear::MAXP],
    pub active: u32,
    pub evals: usize,
    pub converged: bool,
    pub c_edge: bool,
}

impl Optimum {
    /// The optimum at (c, λ) with the linear solution there; `c_free`
    /// says whether c was searched (and may sit on the edge of `range`).
    pub(super) fn at(
        p: &Problem,
        c: f64,
        lambda: f64,
        evals: f64,
        converged: bool,
        c_free: bool,
        range: (f64, f64),
    ) -> Self {
        let s = p.eval(c, lambda);
        let (lo, hi) = range;
        let span = hi - lo;
        Optimum {
            c,
            lambda,
            theta: s.theta,
            active: s.active,
            evals: evals.round() as usize + 1,
            converged,
            c_edge: c_free && (c - lo < 1e-6 * span || hi - c < 1e-6 * span),
        }
    }
}

/// Search range of the contact point over sorted tip positions: at least
/// five points in contact, at most all of them.
pub(super) fn c_range(x: &[f64]) -> (f64, f64) {
    let n = x.len();
    (x[4.min(n - 1)], x[n - 1])
}

/// Decimation step for coarse scans: about 64 points. None with
/// contact-point weighting, whose profile decimated data does not follow
/// (the optimum moved by 100 nm on a real curve).
pub(super) fn coarse_step(p: &Problem) -> usize {
    if p.weight_cp > 0.0 {
        1
    } else {
        (p.len() / 40).max(1)
    }
}
