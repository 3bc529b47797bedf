//! Contact-point (point of contact, POC) estimators: the six methods of
//! nanite's `poc` module, reimplemented so that they return the same index
//! as nanite 4.2.3 on the same force array.
//!
//! All methods work on the force array alone (index domain, force in N; the
//! tip position is not used). [`estimate_index`] mirrors nanite's
//! `compute_poc`:
//!
//! 1. the input must be finite, otherwise there is no estimate (`None`);
//! 2. the curve is clipped to `force[..argmax(force)]` (first maximum), which
//!    keeps the approach up to the point of maximum force; fewer than 3
//!    points left means no estimate (`None`);
//! 3. the method runs on the clipped array; where nanite's method gives NaN
//!    (nothing found, fit failed) the estimate is `len / 2` of the clipped
//!    array, as in nanite, so that a fit can proceed.
//!
//! Like nanite's preprocessing steps (`correct_force_offset`,
//! `correct_tip_offset`, `correct_split_approach_retract`), pass the whole
//! force array (approach followed by retract) to get nanite's numbers: the
//! force maximum often lies a few samples after the nominal approach/retract
//! split (piezo-reversal lag), and the clipped length sets the baseline
//! length and the gradient cut-off.
//!
//! The three piecewise fits use a Nelder-Mead simplex written here that
//! follows `scipy.optimize.minimize(method="Nelder-Mead")` step by step
//! (initial simplex 5 % of each nonzero start value, 0.00025 for zeros;
//! reflection 1, expansion 2, contraction ½, shrink ½; stop when every
//! vertex is within 1e-4 of the best in every internal coordinate and in
//! cost), with lmfit's `nelder` conventions around it: bounded parameters
//! are mapped to unbounded internal ones (`min − 1 + √(u² + 1)` for a lower
//! bound, `min + (sin u + 1)(max − min)/2` for two bounds), the cost is the
//! sum of squared residuals summed in numpy's pairwise order, and the fit
//! fails (→ `len / 2`) after more than 2000·(parameters + 1) evaluations.
//!
//! Numerics: with glibc's `pow`, every intermediate value (baseline mean,
//! filters, each cost evaluation, the fitted `x0`, the evaluation count) is
//! bit-identical to nanite 4.2.3 / lmfit 1.3.4 / scipy 1.17 on numpy
//! without SIMD dispatch (checked on 262 curves × 6 methods). numpy on
//! AVX2/AVX-512 breaks ties between equal simplex costs differently
//! (x86-simd-sort argsort; here ties keep their order, as numpy's scalar
//! argsort does) and on AVX-512 computes `δ³` with SVML; nanite's fitted
//! `x0` then moves by ~1e-9, which changes `⌊x0⌋` only for ill-conditioned
//! fits (1 of 747 in that check, where nanite itself gives 385 or 394
//! depending on the CPU).
//!
//! Deviations from nanite, all on degenerate input where nanite returns a
//! meaningless value or raises: non-finite input or a clipped curve shorter
//! than 3 points gives `None` (nanite: 0 or 1 for 1–2 points); a flat clipped curve (zero force range) gives
//! `len / 2` for the normalising methods (nanite: 0 for the Fréchet method,
//! an exception for the fits); a fit whose cost turns NaN gives `len / 2`
//! (nanite: exception); `fit_line_polynomial` with a Fréchet start at index
//! 0 gives `len / 2` (nanite: division by zero); an index outside the input
//! (a fit running off the ends, or the gradient method's filter shift past
//! the end; nanite returns it as is) is clamped to `0..force.len()`.

use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// A contact-point estimation method (nanite `poc` identifiers).
///
/// Every method works on the approach force clipped at its maximum (see
/// [`estimate_index`]) and returns a sample index; the force may be in any
/// unit (N in afmfit), the methods are invariant to its scale and offset.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ContactPointMethod {
    /// nanite's default, "Deviation from baseline": the baseline is the
    /// first `⌊0.1·n⌋` points, with mean `μ` and largest absolute deviation
    /// from the mean `Δ` (N); the contact point is the first index where
    /// `F − μ > 2Δ`. O(n) and allocation-free; sensitive to spikes in the
    /// baseline and to a tilted baseline. See [`deviation_from_baseline`].
    DeviationFromBaseline,
    /// "Piecewise fit with constant and line": with `y = (F − min)/(max −
    /// min)` and `x` the sample index, a Nelder-Mead fit of
    /// `y = max(d, m·(x − x0) + d)` from `d = mean(y[..10])`, `x0` = the
    /// Fréchet estimate, `m = (1 − y[x0])/(n − x0)`; the contact point is
    /// `⌊x0⌋`. Robust but not very accurate (the indentation is not linear).
    FitConstantLine,
    /// "Piecewise fit with constant and polynomial": as
    /// [`FitConstantLine`](Self::FitConstantLine) with `y = d` for `δ = x −
    /// x0 ≤ 0` and `y = δ³/(aδ² + bδ + c) + d` for `δ > 0` (cubic onset,
    /// linear for large `δ`; Rusaczonek 2019), `a ∈ [1e-3, 100(n − x0)]`
    /// from `n − x0`, `b ≥ 1e-3` from `n`, `c ≥ 1e-3` from 0.5.
    FitConstantPolynomial,
    /// "Piecewise fit with line and polynomial", the paper's estimator
    /// (model.md §4 item 4): as
    /// [`FitConstantPolynomial`](Self::FitConstantPolynomial) with the
    /// tilted baseline `y = m·δ + d` everywhere (`m` from `y[x0]/x0`) and the
    /// polynomial added for `δ > 0`; suited to tilted baselines.
    FitLinePolynomial,
    /// "Fréchet distance to direct path": index and force normalised to
    /// `[0, 1]`, the contact point is the first index of the minimum of
    /// `x·sin(−π/4) + y·cos(−π/4)`, the point farthest below the straight
    /// path from the first sample to the maximum. Robust to tilt; moves
    /// towards the maximum for short baselines. Start value of the fits.
    FrechetDirectPath,
    /// "Gradient zero-crossing of indentation part": moving average over
    /// `w = max(5, ⌊0.01·n⌋)` samples, numpy gradient (N per sample) cut
    /// off 10 samples before the smoothed maximum and, if more than 50
    /// values remain, smoothed again; the contact point is the last index
    /// where the smoothed gradient is ≤ 1 % of its maximum, plus `w + 1`.
    GradientZeroCrossing,
}

impl ContactPointMethod {
    /// All methods, in nanite's registration order.
    pub const ALL: [Self; 6] = [
        Self::DeviationFromBaseline,
        Self::FitConstantLine,
        Self::FitConstantPolynomial,
        Self::FitLinePolynomial,
        Self::FrechetDirectPath,
        Self::GradientZeroCrossing,
    ];

    /// nanite's identifier of the method (also the serde name).
    pub fn key(self) -> &'static str {
        match self {
            Self::DeviationFromBaseline => "deviation_from_baseline",
            Self::FitConstantLine => "fit_constant_line",
            Self::FitConstantPolynomial => "fit_constant_polynomial",
            Self::FitLinePolynomial => "fit_line_polynomial",
            Self::FrechetDirectPath => "frechet_direct_path",
            Self::GradientZeroCrossing => "gradient_zero_crossing",
        }
    }

    /// nanite's human-readable name of the method.
    pub fn name(self) -> &'static str {
        match self {
            Self::DeviationFromBaseline => "Deviation from baseline",
            Self::FitConstantLine => "Piecewise fit with constant and line",
            Self::FitConstantPolynomial => "Piecewise fit with constant and polynomial",
            Self::FitLinePolynomial => "Piecewise fit with line and polynomial",
            Self::FrechetDirectPath => "Fréchet distance to direct path",
            Self::GradientZeroCrossing => "Gradient zero-crossing of indentation part",
        }
    }

    /// The method with nanite identifier `s` (exact match), if any.
    pub fn from_key(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|m| m.key() == s)
    }
}

impl fmt::Display for ContactPointMethod {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.key())
    }
}

impl FromStr for ContactPointMethod {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::from_key(s).ok_or_else(|| {
            let keys: Vec<&str> = Self::ALL.iter().map(|m| m.key()).collect();
            format!(
                "unknown contact point method '{s}'; valid methods: {}",
                keys.join(", ")
            )
        })
    }
}

/// nanite's `compute_poc`: index into `force` (force in N, the whole curve
/// or its approach segment) of the contact point, found on
/// `force[..argmax(force)]`.
///
/// Where the method finds nothing (or its fit fails) the index is half the
/// clipped length, as in nanite. Returns `None` only when no estimate is
/// possible: a non-finite value in `force`, or fewer than 3 points before
/// the force maximum. See the module documentation for the degenerate cases
/// where this differs from nanite.
pub fn estimate_index(force: &[f64], method: ContactPointMethod) -> Option<usize> {
    let clipped = clip_approach(force)?;
    let n = clipped.len();
    let raw = match method {
        ContactPointMethod::DeviationFromBaseline => baseline_stats(clipped).and_then(|s| s.index),
        ContactPointMethod::FitConstantLine => fit_index(clipped, Piecewise::ConstantLine),
        ContactPointMethod::FitConstantPolynomial => {
            fit_index(clipped, Piecewise::ConstantPolynomial)
        }
        ContactPointMethod::FitLinePolynomial => fit_index(clipped, Piecewise::LinePolynomial),
        ContactPointMethod::FrechetDirectPath => frechet_direct_path(clipped),
        ContactPointMethod::GradientZeroCrossing => gradient_zero_crossing(clipped),
    };
    Some(clamp_index(raw.unwrap_or(n as i64 / 2), force.len()))
}

/// Details of the deviation-from-baseline method on `force[..argmax(force)]`:
/// `(index, baseline mean N, threshold N)`.
///
/// Algorithm: the baseline is the first 10 % (`⌊0.1·n⌋` points) of the
/// clipped curve; its mean `μ` (numpy's pairwise summation) and its largest
/// absolute deviation from the mean `Δ` give the noise band; the contact
/// point is the first index where `F − μ > 2Δ`. The returned threshold is
/// the force level `μ + 2Δ` (N), as nanite plots it. The index is the one
/// [`estimate_index`] returns: half the clipped length when no point
/// crosses the threshold, and also when the baseline is empty (clipped
/// curve shorter than 10 points), in which case mean and threshold are NaN.
/// `None` as for [`estimate_index`]. O(n), no allocation.
pub fn deviation_from_baseline(force: &[f64]) -> Option<(usize, f64, f64)> {
    let clipped = clip_approach(force)?;
    let fallback = clipped.len() as i64 / 2;
    Some(match baseline_stats(clipped) {
        Some(s) => (
            clamp_index(s.index.unwrap_or(fallback), force.len()),
            s.mean,
            s.threshold,
        ),
        None => (clamp_index(fallback, force.len()), f64::NAN, f64::NAN),
    })
}

/// nanite's `poc_deviation_from_baseline` called directly on the whole
/// joined curve, as its `correct_split_approach_retract` does: no clipping
/// at the maximum and no fallback. `None` when no sample exceeds the
/// baseline band, when the curve has non-finite values, or when the index
/// is 0 (nanite's `if idp` then skips the split).
pub fn deviation_from_baseline_unclipped(force: &[f64]) -> Option<usize> {
    if force.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let index = baseline_stats(force)?.index?;
    usize::try_from(index).ok().filter(|&i| i > 0)
}

// ---------------------------------------------------------------------------
// common helpers

/// `force[..argmax(force)]` for finite input with at least 3 points before
/// the (first) maximum.
fn clip_approach(force: &[f64]) -> Option<&[f64]> {
    if force.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let idmax = argmax(force)?;
    let clipped = &force[..idmax];
    (clipped.len() >= 3).then_some(clipped)
}

/// Index of the first maximum (numpy `argmax`) of finite data.
fn argmax(v: &[f64]) -> Option<usize> {
    let mut best = 0;
    let first = *v.first()?;
    let mut max = first;
    for (i, &x) in v.iter().enumerate().skip(1) {
        if x > max {
            max = x;
            best = i;
        }
    }
    Some(best)
}

/// Clamps a (possibly negative) index into `0..len` (`len > 0`).
fn clamp_index(i: i64, len: usize) -> usize {
    let last = len.saturating_sub(1);
    if i <= 0 {
        0
    } else {
        usize::try_from(i).map_or(last, |u| u.min(last))
    }
}

/// numpy's pairwise summation (`np.add.reduce` on a contiguous float64
/// array): blocks of at most 128 values summed with 8 interleaved
/// accumulators, longer runs split in halves (at multiples of 8).
fn pairwise_sum(v: &[f64]) -> f64 {
    let n = v.len();
    if n < 8 {
        let mut res = 0.0;
        for &x in v {
            res += x;
        }
        res
    } else if n <= 128 {
        let (head, tail) = v.split_at(n - n % 8);
        let mut r = [0.0; 8];
        for (k, c) in head.chunks_exact(8).enumerate() {
            if k == 0 {
                r.copy_from_slice(c);
            } else {
                for (rj, &cj) in r.iter_mut().zip(c) {
                    *rj += cj;
                }
            }
        }
        let mut res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for &x in tail {
            res += x;
        }
        res
    } else {
        let mut n2 = n / 2;
        n2 -= n2 % 8;
        pairwise_sum(&v[..n2]) + pairwise_sum(&v[n2..])
    }
}

/// numpy `mean` of a slice (pairwise sum / n); `v` non-empty.
fn mean(v: &[f64]) -> f64 {
    pairwise_sum(v) / v.len() as f64
}

/// `(min, max − min)` of non-empty finite data, `None` if the range is zero
/// or overflows (no normalisation possible).
fn min_ptp(v: &[f64]) -> Option<(f64, f64)> {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for &x in v {
        lo = lo.min(x);
        hi = hi.max(x);
    }
    let ptp = hi - lo;
    (ptp > 0.0 && ptp.is_finite()).then_some((lo, ptp))
}

// ---------------------------------------------------------------------------
// deviation from baseline

struct BaselineStats {
    /// First index above the threshold, if any.
    index: Option<i64>,
    mean: f64,
    threshold: f64,
}

/// Deviation from baseline on the clipped curve; `None` if the baseline
/// (first `⌊0.1·n⌋` points) is empty.
fn baseline_stats(f: &[f64]) -> Option<BaselineStats> {
    let nb = (f.len() as f64 * 0.1) as usize;
    if nb == 0 {
        return None;
    }
    let base = &f[..nb];
    let avg = mean(base);
    let maxdev = base.iter().fold(0.0_f64, |m, &x| m.max((x - avg).abs()));
    let band = maxdev * 2.0;
    let index = f.iter().position(|&x| (x - avg) > band).map(|i| i as i64);
    Some(BaselineStats {
        index,
        mean: avg,
        threshold: avg + band,
    })
}

// ---------------------------------------------------------------------------
// Fréchet distance to the direct path

/// `sin(−π/4)` as numpy evaluates it: −0.7071067811865475, one ulp above
/// `−1/√2`.
const SIN_M45: f64 = f64::from_bits(0xbfe6_a09e_667f_3bcc);
/// `cos(−π/4)` as numpy evaluates it: 0.7071067811865476 (= `1/√2`).
const COS_M45: f64 = std::f64::consts::FRAC_1_SQRT_2;

/// Fréchet distance to the direct path. Algorithm: normalise the index to
/// `x ∈ [0, 1]` (numpy `linspace`) and the force to `y = (F − min)/(max −
/// min) ∈ [0, 1]`, rotate by −45° (`y_r = x·sin(−π/4) + y·cos(−π/4)`, the
/// signed distance from the diagonal from (0, 0) to (1, 1)), and take the
/// first index of the minimum of `y_r`: the point farthest below the direct
/// path, the knee between baseline and indentation. Robust to a tilted
/// baseline; a shorter baseline moves the estimate towards the maximum.
/// `None` for a flat curve.
fn frechet_direct_path(f: &[f64]) -> Option<i64> {
    let n = f.len();
    let (fmin, fptp) = min_ptp(f)?;
    let step = 1.0 / (n - 1) as f64;
    let mut best = 0;
    let mut best_val = f64::INFINITY;
    for (i, &fi) in f.iter().enumerate() {
        let x = if i + 1 == n { 1.0 } else { i as f64 * step };
        let y = (fi - fmin) / fptp;
        let yr = x * SIN_M45 + y * COS_M45;
        if yr < best_val {
            best_val = yr;
            best = i;
        }
    }
    Some(best as i64)
}

// ---------------------------------------------------------------------------
// gradient zero crossing

/// `scipy.ndimage.uniform_filter1d(input, size)` with the default `reflect`
/// boundary (`d c b a | a b c d | d c b a`) and origin 0: the window of
/// output `i` is `i − size/2 ..= i − size/2 + size − 1`, evaluated as
/// scipy 1.17 does with a running sum (first window summed, then per step
/// the difference of the value coming in and the one going out added),
/// each output being the sum divided by `size`.
fn uniform_filter_reflect(input: &[f64], size: usize, out: &mut Vec<f64>) {
    out.clear();
    let n = input.len();
    if n == 0 || size == 0 {
        return;
    }
    let period = 2 * n as i64;
    let at = |j: i64| -> f64 {
        let k = j.rem_euclid(period) as usize;
        if k < n {
            input[k]
        } else {
            input[2 * n - 1 - k]
        }
    };
    let half = (size / 2) as i64;
    let size_i = size as i64;
    let div = size as f64;
    let mut sum = 0.0;
    for k in 0..size_i {
        sum += at(k - half);
    }
    out.push(sum / div);
    for i in 1..n as i64 {
        sum += at(i - half + size_i - 1) - at(i - half - 1);
        out.push(sum / div);
    }
}

/// Gradient zero-crossing of the indentation part. Algorithm: smooth the
/// force with a moving average of `w = max(5, ⌊0.01·n⌋)` points, take its
/// gradient (numpy `gradient`: central differences, one-sided at the ends,
/// N per sample), drop the last `n − argmax(smoothed) + 10` gradient values
/// (everything from 10 points before the smoothed maximum on); if more than
/// 50 remain, smooth them with the same moving average and return the last
/// index where the smoothed gradient is ≤ 1 % of its maximum, shifted by
/// `w + 1` (the two filters' lag): the start of the steadily rising part.
/// `None` when too short or when no gradient value is small enough.
fn gradient_zero_crossing(f: &[f64]) -> Option<i64> {
    let n = f.len();
    let size = 5.max((n as f64 * 0.01) as usize);
    let mut y = Vec::with_capacity(n);
    uniform_filter_reflect(f, size, &mut y);
    if n < 2 {
        return None;
    }
    let cutoff = n - argmax(&y)? + 10;
    let len = n.checked_sub(cutoff)?;
    if len <= 50 {
        return None;
    }
    // numpy gradient, truncated to the first `len` values (len < n − 1)
    let grad: Vec<f64> = (0..len)
        .map(|i| {
            if i == 0 {
                (y[1] - y[0]) / 1.0
            } else {
                (y[i + 1] - y[i - 1]) / 2.0
            }
        })
        .collect();
    let mut gradn = y; // reuse the buffer
    uniform_filter_reflect(&grad, size, &mut gradn);
    let gmax = gradn.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let thresh = 0.01 * gmax;
    let last = gradn.iter().rposition(|&g| g <= thresh)?;
    Some((last + 1 + size) as i64)
}

// ---------------------------------------------------------------------------
// piecewise fits

/// The three piecewise models, in normalised units: `y = (F − min)/(max −
/// min)` against the sample index `x`, contact point `x0`, `δ = x − x0`.
#[derive(Clone, Copy)]
enum Piecewise {
    /// `max(d, m·δ + d)`.
    ConstantLine,
    /// `d` for `δ ≤ 0`, `δ³/(aδ² + bδ + c) + d` for `δ > 0`.
    ConstantPolynomial,
    /// `m·δ + d`, plus `δ³/(aδ² + bδ + c)` for `δ > 0`.
    LinePolynomial,
}

/// lmfit's parameter bounds.
#[derive(Clone, Copy)]
enum Bound {
    Free,
    Lower(f64),
    Both(f64, f64),
}

impl Bound {
    /// lmfit `setup_bounds`: external start value → internal value.
    fn to_internal(self, v: f64) -> f64 {
        let u = match self {
            Bound::Free => v,
            Bound::Lower(lo) => {
                let s = v - lo + 1.0;
                (s * s - 1.0).sqrt()
            }
            Bound::Both(lo, hi) => (2.0 * (v - lo) / (hi - lo) - 1.0).asin(),
        };
        if u.abs() < 1e-15 {
            0.0
        } else {
            u
        }
    }

    /// lmfit `from_internal` followed by the value setter's clamping.
    fn to_external(self, u: f64) -> f64 {
        match self {
            Bound::Free => u,
            Bound::Lower(lo) => {
                let v = lo - 1.0 + (u * u + 1.0).sqrt();
                if v < lo {
                    lo
                } else {
                    v
                }
            }
            Bound::Both(lo, hi) => {
                let v = lo + (u.sin() + 1.0) * (hi - lo) / 2.0;
                if v > hi {
                    hi
                } else if v < lo {
                    lo
                } else {
                    v
                }
            }
        }
    }
}

/// Squared residuals and their sum for one parameter set: `x` holds the
/// sample indices as f64, `buf` the per-point values (allocated once per
/// fit).
struct Residuals<'a> {
    y: &'a [f64],
    x: Vec<f64>,
    buf: Vec<f64>,
}

impl<'a> Residuals<'a> {
    fn new(y: &'a [f64]) -> Self {
        let x = (0..y.len()).map(|i| i as f64).collect();
        Self {
            y,
            x,
            buf: vec![0.0; y.len()],
        }
    }

    /// Number of indices `i` with `i − x0 ≤ 0` (all `i ≤ ⌊x0⌋`): the
    /// baseline side of the piecewise models.
    fn split(&self, x0: f64) -> usize {
        let n = self.y.len();
        if x0.is_nan() || x0 < 0.0 {
            0
        } else if x0 >= n as f64 {
            n
        } else {
            x0.floor() as usize + 1
        }
    }

    /// Sum of `(y − model)²` in numpy's pairwise order, the model being
    /// `base(δ)` on the baseline side (`δ = i − x0 ≤ 0`) and `base(δ) +
    /// poly(δ)` beyond it (`poly = None`: `base` everywhere).
    fn sse(&mut self, x0: f64, base: impl Fn(f64) -> f64, poly: Option<[f64; 3]>) -> f64 {
        for ((r, &yi), &xi) in self.buf.iter_mut().zip(self.y).zip(&self.x) {
            let e = yi - base(xi - x0);
            *r = e * e;
        }
        if let Some([a, b, c]) = poly {
            let k = self.split(x0);
            let poly_side = self.buf.iter_mut().zip(self.y).zip(&self.x).skip(k);
            for ((r, &yi), &xi) in poly_side {
                let x1 = xi - x0;
                let e = yi - (base(x1) + rational(x1, a, b, c));
                *r = e * e;
            }
        }
        pairwise_sum(&self.buf)
    }
}

/// `δ³ / (aδ² + bδ + c)`, with `δ³` from `powf` (libm `pow`, as numpy's
/// `δ**3` without SIMD dispatch).
#[inline]
fn rational(x1: f64, a: f64, b: f64, c: f64) -> f64 {
    x1.powf(3.0) / (a * (x1 * x1) + b * x1 + c)
}

/// Contact point of a piecewise fit: `x0` truncated towards zero (Python
/// `int`); out-of-range values are clamped by the caller.
fn fit_index(f: &[f64], kind: Piecewise) -> Option<i64> {
    let x0 = fit_piecewise(f, kind)?;
    x0.is_finite().then(|| x0.trunc().clamp(-1e15, 1e15) as i64)
}

/// Piecewise fit by Nelder-Mead, as nanite's `poc_fit_*` methods: normalise
/// the force to `y ∈ [0, 1]`, start the contact point `x0` at the Fréchet
/// estimate, the baseline offset `d` at `mean(y[..10])` and the other
/// parameters as nanite does, and fit; returns the fitted `x0` (sample
/// index units). `None` if the curve is too short for the number of
/// parameters, flat, or the fit fails.
fn fit_piecewise(f: &[f64], kind: Piecewise) -> Option<f64> {
    let n = f.len();
    let min_len = match kind {
        Piecewise::ConstantLine => 5,
        Piecewise::ConstantPolynomial => 7,
        Piecewise::LinePolynomial => 8,
    };
    if n < min_len {
        return None;
    }
    let (fmin, fptp) = min_ptp(f)?;
    let y: Vec<f64> = f.iter().map(|&v| (v - fmin) / fptp).collect();
    let x0 = frechet_direct_path(f)?;
    let x0u = usize::try_from(x0).ok()?;
    let d0 = mean(&y[..n.min(10)]);
    let x0f = x0 as f64;
    let nf = n as f64;
    let rest = (n - x0u) as f64;
    // polynomial parameters a, b, c: start values and bounds (nanite)
    let poly = [
        (rest, Bound::Both(1e-3, (100 * (n - x0u)) as f64)),
        (nf, Bound::Lower(1e-3)),
        (0.5, Bound::Lower(1e-3)),
    ];
    let mut res = Residuals::new(&y);
    let x0_fit = match kind {
        Piecewise::ConstantLine => {
            let m0 = (1.0 - y[x0u]) / rest;
            let start = [(d0, Bound::Free), (x0f, Bound::Free), (m0, Bound::Free)];
            let p = run_fit(start, |p: &[f64; 3]| {
                let (d, x0, m) = (p[0], p[1], p[2]);
                // numpy maximum(d, m·δ + d), NaN-propagating for a NaN line
                res.sse(
                    x0,
                    |x1| {
                        let line = m * x1 + d;
                        if d >= line {
                            d
                        } else {
                            line
                        }
                    },
                    None,
                )
            })?;
            p[1]
        }
        Piecewise::ConstantPolynomial => {
            let start = [
                (d0, Bound::Free),
                (x0f, Bound::Free),
                poly[0],
                poly[1],
                poly[2],
            ];
            let p = run_fit(start, |p: &[f64; 5]| {
                let (d, x0) = (p[0], p[1]);
                res.sse(x0, |_| d, Some([p[2], p[3], p[4]]))
            })?;
            p[1]
        }
        Piecewise::LinePolynomial => {
            if x0u == 0 {
                return None;
            }
            let m0 = y[x0u] / x0f;
            let start = [
                (d0, Bound::Free),
                (x0f, Bound::Free),
                (m0, Bound::Free),
                poly[0],
                poly[1],
                poly[2],
            ];
            let p = run_fit(start, |p: &[f64; 6]| {
                let (d, x0, m) = (p[0], p[1], p[2]);
                res.sse(x0, |x1| m * x1 + d, Some([p[3], p[4], p[5]]))
            })?;
            p[1]
        }
    };
    Some(x0_fit)
}

/// lmfit `minimize(method="nelder")` on external start values with bounds:
/// returns the fitted external values, `None` if the fit failed.
fn run_fit<const N: usize>(
    start: [(f64, Bound); N],
    mut cost: impl FnMut(&[f64; N]) -> f64,
) -> Option<[f64; N]> {
    let bounds = start.map(|(_, b)| b);
    let to_external = |u: &[f64; N]| -> [f64; N] {
        let mut p = [0.0; N];
        for k in 0..N {
            p[k] = bounds[k].to_external(u[k]);
        }
        p
    };
    let u0 = start.map(|(v, b)| b.to_internal(v));
    let max_nfev = 2000 * (N + 1);
    let u = nelder_mead(u0, max_nfev, |u| cost(&to_external(u)))?;
    Some(to_external(&u))
}

/// scipy's Nelder-Mead (non-adaptive) on internal coordinates, under lmfit's
/// evaluation limit: the fit fails (`None`) on the `max_nfev + 1`-th cost
/// evaluation, on a NaN cost, or after `2·max_nfev` iterations.
fn nelder_mead<const N: usize>(
    x0: [f64; N],
    max_nfev: usize,
    mut cost: impl FnMut(&[f64; N]) -> f64,
) -> Option<[f64; N]> {
    const XATOL: f64 = 1e-4;
    const FATOL: f64 = 1e-4;
    let maxiter = 2 * max_nfev;
    let mut nfev = 0usize;
    let mut eval = |x: &[f64; N]| -> Option<f64> {
        nfev += 1;
        if nfev > max_nfev {
            return None;
        }
        let v = cost(x);
        (!v.is_nan()).then_some(v)
    };

    let mut sim: Vec<[f64; N]> = Vec::with_capacity(N + 1);
    sim.push(x0);
    for k in 0..N {
        let mut v = x0;
        v[k] = if v[k] != 0.0 {
            (1.0 + 0.05) * v[k]
        } else {
            0.00025
        };
        sim.push(v);
    }
    let mut fsim = Vec::with_capacity(N + 1);
    for v in &sim {
        fsim.push(eval(v)?);
    }
    sort_simplex(&mut sim, &mut fsim);

    let mut iterations = 1usize;
    while iterations < maxiter {
        let x_close = sim[1..]
            .iter()
            .all(|v| v.iter().zip(&sim[0]).all(|(a, b)| (a - b).abs() <= XATOL));
        let f_close = fsim[1..].iter().all(|&fv| (fsim[0] - fv).abs() <= FATOL);
        if x_close && f_close {
            break;
        }
        let mut xbar = [0.0; N];
        for (k, xb) in xbar.iter_mut().enumerate() {
            let mut s = 0.0;
            for v in &sim[..N] {
                s += v[k];
            }
            *xb = s / N as f64;
        }
        let worst = sim[N];
        let combine = |wb: f64, ww: f64| -> [f64; N] {
            let mut p = [0.0; N];
            for k in 0..N {
                p[k] = wb * xbar[k] - ww * worst[k];
            }
            p
        };
        let xr = combine(2.0, 1.0);
        let fxr = eval(&xr)?;
        if fxr < fsim[0] {
            let xe = combine(3.0, 2.0);
            let fxe = eval(&xe)?;
            if fxe < fxr {
                sim[N] = xe;
                fsim[N] = fxe;
            } else {
                sim[N] = xr;
                fsim[N] = fxr;
            }
        } else if fxr < fsim[N - 1] {
            sim[N] = xr;
            fsim[N] = fxr;
        } else {
            let shrink = if fxr < fsim[N] {
                // outside contraction
                let xc = combine(1.5, 0.5);
                let fxc = eval(&xc)?;
                if fxc <= fxr {
                    sim[N] = xc;
                    fsim[N] = fxc;
                    false
                } else {
                    true
                }
            } else {
                // inside contraction
                let mut xcc = [0.0; N];
                for k in 0..N {
                    xcc[k] = 0.5 * xbar[k] + 0.5 * worst[k];
                }
                let fxcc = eval(&xcc)?;
                if fxcc < fsim[N] {
                    sim[N] = xcc;
                    fsim[N] = fxcc;
                    false
                } else {
                    true
                }
            };
            if shrink {
                let best = sim[0];
                for j in 1..=N {
                    for k in 0..N {
                        sim[j][k] = best[k] + 0.5 * (sim[j][k] - best[k]);
                    }
                    fsim[j] = eval(&sim[j])?;
                }
            }
        }
        iterations += 1;
        sort_simplex(&mut sim, &mut fsim);
    }
    (iterations < maxiter).then_some(sim[0])
}

/// Stable sort of the simplex vertices by cost (insertion sort, as numpy's
/// argsort does on so few values).
fn sort_simplex<const N: usize>(sim: &mut [[f64; N]], fsim: &mut [f64]) {
    for i in 1..fsim.len() {
        let mut j = i;
        while j > 0 && fsim[j] < fsim[j - 1] {
            fsim.swap(j, j - 1);
            sim.swap(j, j - 1);
            j -= 1;
        }
    }
}

#[cfg(test)]
mod tests;
