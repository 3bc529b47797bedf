//! The hot loop of every separable fit: sums over the points in contact of
//! the model columns' products with each other, with 1, x and y (the
//! normal equations' model rows). Written for the vector units: four
//! points at a time in independent lanes, a branch-free exponential, the
//! tail padded with δ = 0 (where every column is 0), and compiled twice,
//! for the baseline x86-64 target and for AVX2 + FMA, chosen at run time.
//!
//! Hand-written rather than a crate because it is the one place where the
//! fit's speed is decided (each fit runs it 10-100 times) and the force
//! laws must be inlined into it; a generic SIMD crate would not remove the
//! need to write the exponential and the lane layout.
//!
//! Only the force laws without bottom-effect correction are here (Hertz,
//! Ding, KVM); the other cases go through the general loop of
//! [`super::problem`].

/// Lanes per step.
const L: usize = 4;

/// The force law of the columns, constants precomputed (SI: N per Pa, N
/// per Pa·s).
#[derive(Debug, Clone, Copy)]
pub struct Law {
    /// 4/(3(1−ν²))·√R (N/(Pa·m^1.5)).
    pub hertz: f64,
    /// Ding factor coefficient 0.15/R (1/m); 0 for plain Hertz.
    pub ding: f64,
    /// KVM: α1/(v·λ) (1/m).
    pub a: f64,
    /// KVM: α2·√R·v (N/(Pa·s·m^0.5)).
    pub visc: f64,
}

/// Sums over the contact points for `M` model columns (1: Hertz or Ding,
/// 3: KVM's E0, E1, η): `ff[a][b]` = Σ f_a f_b (upper triangle), `f1` =
/// Σ f_a, `fx` = Σ f_a·x, `fy` = Σ f_a·y.
#[derive(Debug, Clone, Copy)]
pub struct Sums<const M: usize> {
    /// Σ f_a·f_b (a ≤ b), N²/Pa² (and the η column's units).
    pub ff: [[f64; M]; M],
    /// Σ f_a, N/Pa.
    pub f1: [f64; M],
    /// Σ f_a·x, N·m/Pa.
    pub fx: [f64; M],
    /// Σ f_a·y, N²/Pa.
    pub fy: [f64; M],
}

/// The sums over points `x[..k]`, `y[..k]` (m, N) for contact point `c`
/// (m), every x below c.
pub fn contact_sums<const M: usize>(x: &[f64], y: &[f64], c: f64, law: &Law) -> Sums<M> {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            // SAFETY: the CPU has AVX2 and FMA (checked just above), the
            // only requirement of these target-feature functions.
            if M == 3 {
                return resized(unsafe { avx2::kvm_sums(x, y, c, law) });
            }
            if M == 1 {
                return resized(unsafe { avx2::elastic_sums(x, y, c, law) });
            }
        }
    }
    sums_body::<M>(x, y, c, law)
}

/// `s` as `Sums<B>` (A = B at the call sites; copies the common part).
fn resized<const A: usize, const B: usize>(s: Sums<A>) -> Sums<B> {
    let mut out = Sums::<B> {
        ff: [[0.0; B]; B],
        f1: [0.0; B],
        fx: [0.0; B],
        fy: [0.0; B],
    };
    for a in 0..A.min(B) {
        out.f1[a] = s.f1[a];
        out.fx[a] = s.fx[a];
        out.fy[a] = s.fy[a];
        for b in 0..A.min(B) {
            out.ff[a][b] = s.ff[a][b];
        }
    }
    out
}

/// a·b + c (the portable bodies; the AVX2 ones use FMA intrinsics).
#[inline(always)]
fn madd(a: f64, b: f64, c: f64) -> f64 {
    a * b + c
}

// Constants of both e^x bodies (scalar and four-lane).
const LOG2E: f64 = std::f64::consts::LOG2_E;
// ln 2 split (fdlibm): the high part has trailing zero bits, so k·LN2_HI
// is exact.
const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
// 1.5·2^52: adding it rounds to an integer held in the low bits.
const SHIFT: f64 = 6_755_399_441_055_744.0;
// Horner coefficients 1/n! of the degree-12 Taylor polynomial.
const EXP_TAYLOR: [f64; 13] = [
    1.0,
    1.0,
    1.0 / 2.0,
    1.0 / 6.0,
    1.0 / 24.0,
    1.0 / 120.0,
    1.0 / 720.0,
    1.0 / 5040.0,
    1.0 / 40_320.0,
    1.0 / 362_880.0,
    1.0 / 3_628_800.0,
    1.0 / 39_916_800.0,
    1.0 / 479_001_600.0,
];

/// e^x for x ≤ 0 (clamped at −700, where e^x ≈ 1e-304 is 0 for the fit),
/// branch-free so that it vectorises: x = k·ln2 + r, |r| ≤ ln2/2, a
/// degree-12 Taylor polynomial for e^r (relative error < 2e-16) and 2^k
/// built in the exponent bits.
#[inline(always)]
pub fn exp_nonpositive(x: f64) -> f64 {
    let x = x.clamp(-700.0, 0.0);
    let t = madd(x, LOG2E, SHIFT);
    let k = t - SHIFT;
    let r = madd(-k, LN2_LO, madd(-k, LN2_HI, x));
    let mut p = EXP_TAYLOR[12];
    for j in (0..12).rev() {
        p = madd(p, r, EXP_TAYLOR[j]);
    }
    // k is an integer in [−1010, 0]; its two's complement sits in the low
    // bits of t.
    let kb = t.to_bits().wrapping_sub(SHIFT.to_bits());
    let scale = f64::from_bits(kb.wrapping_add(1023) << 52);
    p * scale
}

/// Lane accumulators of [`Sums`].
struct Acc<const M: usize> {
    ff: [[[f64; L]; M]; M],
    f1: [[f64; L]; M],
    fx: [[f64; L]; M],
    fy: [[f64; L]; M],
}

impl<const M: usize> Acc<M> {
    /// Adds four points (x m, y N) for contact point `c` (m).
    #[inline(always)]
    fn add(&mut self, xs: &[f64; L], ys: &[f64; L], c: f64, law: &Law) {
        let mut cols = [[0.0f64; L]; M];
        for l in 0..L {
            let d = (c - xs[l]).max(0.0);
            let s = d.sqrt();
            let fd = law.hertz * d * s * madd(-law.ding, d, 1.0);
            cols[0][l] = fd;
            if M == 3 {
                cols[1][l] = fd * exp_nonpositive(-law.a * d);
                cols[2][l] = law.visc * s;
            }
        }
        for a in 0..M {
            for l in 0..L {
                let fa = cols[a][l];
                self.f1[a][l] += fa;
                self.fx[a][l] = madd(fa, xs[l], self.fx[a][l]);
                self.fy[a][l] = madd(fa, ys[l], self.fy[a][l]);
                for b in a..M {
                    self.ff[a][b][l] = madd(fa, cols[b][l], self.ff[a][b][l]);
                }
            }
        }
    }
}

#[inline(always)]
fn sums_body<const M: usize>(x: &[f64], y: &[f64], c: f64, law: &Law) -> Sums<M> {
    let n = x.len().min(y.len());
    let mut acc = Acc::<M> {
        ff: [[[0.0; L]; M]; M],
        f1: [[0.0; L]; M],
        fx: [[0.0; L]; M],
        fy: [[0.0; L]; M],
    };
    let (xc, yc) = (x[..n].chunks_exact(L), y[..n].chunks_exact(L));
    let (xr, yr) = (xc.remainder(), yc.remainder());
    for (xs, ys) in xc.zip(yc) {
        let xs: &[f64; L] = xs.try_into().unwrap_or(&[0.0; L]);
        let ys: &[f64; L] = ys.try_into().unwrap_or(&[0.0; L]);
        acc.add(xs, ys, c, law);
    }
    if !xr.is_empty() {
        // Padding at x = c: δ = 0, every column 0, no contribution.
        let mut xs = [c; L];
        let mut ys = [0.0; L];
        xs[..xr.len()].copy_from_slice(xr);
        ys[..yr.len()].copy_from_slice(yr);
        acc.add(&xs, &ys, c, law);
    }
    let sum = |v: [f64; L]| (v[0] + v[1]) + (v[2] + v[3]);
    let mut out = Sums {
        ff: [[0.0; M]; M],
        f1: [0.0; M],
        fx: [0.0; M],
        fy: [0.0; M],
    };
    for a in 0..M {
        out.f1[a] = sum(acc.f1[a]);
        out.fx[a] = sum(acc.fx[a]);
        out.fy[a] = sum(acc.fy[a]);
        for b in a..M {
            out.ff[a][b] = sum(acc.ff[a][b]);
        }
    }
    out
}

/// The Gauss-Newton sums of the KVM profile in (c, ρ) over the contact
/// points (see `Problem::kvm_gauss_newton`): rows A = [g, g·e, h] of the
/// model columns, D = [∂f/∂c, ∂f/∂ρ] at the linear solution, residual r.
#[derive(Debug, Clone, Copy, Default)]
pub struct GnSums {
    /// Σ A_a·A_b (a ≤ b).
    pub aa: [[f64; 3]; 3],
    /// Σ A_a and Σ A_a·x.
    pub a1: [f64; 3],
    /// Σ A_a·x.
    pub ax: [f64; 3],
    /// Σ A_a·D_j.
    pub ad: [[f64; 2]; 3],
    /// Σ D_j and Σ x·D_j (the baseline rows).
    pub d1: [f64; 2],
    /// Σ x·D_j.
    pub dx: [f64; 2],
    /// Σ D_i·D_j.
    pub dd: [[f64; 2]; 2],
    /// Σ D_j·r.
    pub dr: [f64; 2],
    /// Σ r² (N²).
    pub rr: f64,
    /// Number of contact points, Σ x (m) and Σ x² (m²).
    pub n1x: [f64; 3],
}

/// The point at which [`gauss_newton_sums`] linearises: linear parameters
/// (E0, E1 Pa; η Pa·s; offset N; slope N/m), ∂ln λ/∂c (1/m) and the
/// floor of δ (m) for the viscous term's derivative.
#[derive(Debug, Clone, Copy)]
pub struct GnPoint {
    /// E0, E1, η.
    pub model: [f64; 3],
    /// Baseline offset (N) and slope (N/m).
    pub off: f64,
    /// Baseline slope (N/m).
    pub slope: f64,
    /// ∂ln λ/∂c at fixed ρ (1/m).
    pub dlnl_dc: f64,
    /// δ floor for ∂√δ/∂δ (m).
    pub delta_floor: f64,
}

/// [`GnSums`] over points `x`, `y` (m, N; raw forces) below contact point
/// `c` (m) for the KVM law `law`.
pub fn gauss_newton_sums(x: &[f64], y: &[f64], c: f64, law: &Law, at: &GnPoint) -> GnSums {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            // SAFETY: the CPU has AVX2 and FMA (checked just above).
            return unsafe { avx2::gauss_newton_sums(x, y, c, law, at) };
        }
    }
    gn_body(x, y, c, law, at)
}

/// [`GnSums`] for one elastic column (Hertz, Ding: `law.a` and
/// `law.visc` unused) at modulus `at.model[0]`; only the entries of the
/// first row, `d1`, `dx`, `dd[0][0]`, `rr` and `n1x` are used (the
/// derivative is ∂f/∂c).
pub fn elastic_jacobian_sums(x: &[f64], y: &[f64], c: f64, law: &Law, at: &GnPoint) -> GnSums {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            // SAFETY: the CPU has AVX2 and FMA (checked just above).
            return unsafe { avx2::elastic_jacobian_sums(x, y, c, law, at) };
        }
    }
    let elastic = Law {
        a: 0.0,
        visc: 0.0,
        ..*law
    };
    let at = GnPoint {
        model: [at.model[0], 0.0, 0.0],
        ..*at
    };
    gn_body(x, y, c, &elastic, &at)
}

#[derive(Default)]
struct GnAcc {
    aa: [[[f64; L]; 3]; 3],
    a1: [[f64; L]; 3],
    ax: [[f64; L]; 3],
    ad: [[[f64; L]; 2]; 3],
    d1: [[f64; L]; 2],
    dx: [[f64; L]; 2],
    dd: [[[f64; L]; 2]; 2],
    dr: [[f64; L]; 2],
    rr: [f64; L],
    n1x: [[f64; L]; 3],
}

impl GnAcc {
    #[inline(always)]
    fn add(&mut self, xs: &[f64; L], ys: &[f64; L], c: f64, law: &Law, at: &GnPoint) {
        let mut rows = [[0.0f64; L]; 3];
        let mut ds = [[0.0f64; L]; 2];
        let mut rs = [0.0f64; L];
        let [m0, m1, m2] = at.model;
        for l in 0..L {
            let d = (c - xs[l]).max(0.0);
            let s = d.sqrt();
            let g = law.hertz * d * s * madd(-law.ding, d, 1.0);
            let gp = law.hertz * s * madd(-2.5 * law.ding, d, 1.5);
            let e = exp_nonpositive(-law.a * d);
            let de_dc = -e * law.a * madd(-d, at.dlnl_dc, 1.0);
            let de_drho = law.a * d * e;
            let h = law.visc * s;
            // ∂√δ/∂δ is infinite where a point enters contact: taken at
            // δ ≥ the floor so steps can cross those kinks. Padding lanes
            // (δ = 0) must add nothing: their derivative is masked.
            let hp = if d > 0.0 {
                0.5 * law.visc / d.max(at.delta_floor).sqrt()
            } else {
                0.0
            };
            let gpe = if d > 0.0 { gp } else { 0.0 };
            let dc = m0 * gpe + m1 * madd(gpe, e, g * de_dc) + m2 * hp;
            let drho = m1 * g * de_drho;
            let ge = g * e;
            let f = madd(
                m0,
                g,
                madd(m1, ge, madd(m2, h, madd(at.slope, xs[l], at.off))),
            );
            rs[l] = if d > 0.0 { ys[l] - f } else { 0.0 };
            rows[0][l] = g;
            rows[1][l] = ge;
            rows[2][l] = h;
            ds[0][l] = dc;
            ds[1][l] = drho;
        }
        for l in 0..L {
            self.rr[l] = madd(rs[l], rs[l], self.rr[l]);
            let inside = if c - xs[l] > 0.0 { 1.0 } else { 0.0 };
            self.n1x[0][l] += inside;
            self.n1x[1][l] = madd(inside, xs[l], self.n1x[1][l]);
            self.n1x[2][l] = madd(inside * xs[l], xs[l], self.n1x[2][l]);
            for a in 0..3 {
                let ra = rows[a][l];
                self.a1[a][l] += ra;
                self.ax[a][l] = madd(ra, xs[l], self.ax[a][l]);
                for b in a..3 {
                    self.aa[a][b][l] = madd(ra, rows[b][l], self.aa[a][b][l]);
                }
                for j in 0..2 {
                    self.ad[a][j][l] = madd(ra, ds[j][l], self.ad[a][j][l]);
                }
            }
            for j in 0..2 {
                let dj = ds[j][l];
                self.d1[j][l] += dj;
                self.dx[j][l] = madd(dj, xs[l], self.dx[j][l]);
                self.dr[j][l] = madd(dj, rs[l], self.dr[j][l]);
                for i in j..2 {
                    self.dd[j][i][l] = madd(dj, ds[i][l], self.dd[j][i][l]);
                }
            }
        }
    }
}

#[inline(always)]
fn gn_body(x: &[f64], y: &[f64], c: f64, law: &Law, at: &GnPoint) -> GnSums {
    let n = x.len().min(y.len());
    let mut acc = GnAcc::default();
    let (xc, yc) = (x[..n].chunks_exact(L), y[..n].chunks_exact(L));
    let (xr, yr) = (xc.remainder(), yc.remainder());
    for (xs, ys) in xc.zip(yc) {
        let xs: &[f64; L] = xs.try_into().unwrap_or(&[0.0; L]);
        let ys: &[f64; L] = ys.try_into().unwrap_or(&[0.0; L]);
        acc.add(xs, ys, c, law, at);
    }
    if !xr.is_empty() {
        let mut xs = [c; L];
        let mut ys = [0.0; L];
        xs[..xr.len()].copy_from_slice(xr);
        ys[..yr.len()].copy_from_slice(yr);
        acc.add(&xs, &ys, c, law, at);
    }
    let sum = |v: [f64; L]| (v[0] + v[1]) + (v[2] + v[3]);
    let mut out = GnSums {
        rr: sum(acc.rr),
        n1x: [sum(acc.n1x[0]), sum(acc.n1x[1]), sum(acc.n1x[2])],
        ..GnSums::default()
    };
    for a in 0..3 {
        out.a1[a] = sum(acc.a1[a]);
        out.ax[a] = sum(acc.ax[a]);
        for b in a..3 {
            out.aa[a][b] = sum(acc.aa[a][b]);
        }
        for j in 0..2 {
            out.ad[a][j] = sum(acc.ad[a][j]);
        }
    }
    for j in 0..2 {
        out.d1[j] = sum(acc.d1[j]);
        out.dx[j] = sum(acc.dx[j]);
        out.dr[j] = sum(acc.dr[j]);
        for i in j..2 {
            out.dd[j][i] = sum(acc.dd[j][i]);
        }
    }
    out
}

/// The KVM sums written with AVX2/FMA intrinsics: the auto-vectorised
/// body spilled its 15 accumulators and split lanes (6 ns per point
/// against about 1.5 here).
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::{GnPoint, GnSums, Law, Sums, EXP_TAYLOR, LN2_HI, LN2_LO, LOG2E, SHIFT};
    use std::arch::x86_64::*;

    /// e^x for x ≤ 0, four lanes ([`super::exp_nonpositive`]).
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn exp4(x: __m256d) -> __m256d {
        let x = _mm256_min_pd(
            _mm256_max_pd(x, _mm256_set1_pd(-700.0)),
            _mm256_setzero_pd(),
        );
        let shift = _mm256_set1_pd(SHIFT);
        let t = _mm256_fmadd_pd(x, _mm256_set1_pd(LOG2E), shift);
        let k = _mm256_sub_pd(t, shift);
        let r = _mm256_fnmadd_pd(k, _mm256_set1_pd(LN2_HI), x);
        let r = _mm256_fnmadd_pd(k, _mm256_set1_pd(LN2_LO), r);
        const C: [f64; 13] = EXP_TAYLOR;
        let mut p = _mm256_set1_pd(C[12]);
        for j in (0..12).rev() {
            p = _mm256_fmadd_pd(p, r, _mm256_set1_pd(C[j]));
        }
        let kb = _mm256_sub_epi64(
            _mm256_castpd_si256(t),
            _mm256_set1_epi64x(6_755_399_441_055_744.0f64.to_bits() as i64),
        );
        let scale = _mm256_slli_epi64::<52>(_mm256_add_epi64(kb, _mm256_set1_epi64x(1023)));
        _mm256_mul_pd(p, _mm256_castsi256_pd(scale))
    }

    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn hsum(v: __m256d) -> f64 {
        let mut a = [0.0f64; 4];
        // SAFETY: `a` holds four f64.
        unsafe { _mm256_storeu_pd(a.as_mut_ptr(), v) };
        (a[0] + a[1]) + (a[2] + a[3])
    }

    /// Four lanes of x and y from index `i` (padded at x = c, y = 0).
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn load(x: &[f64], y: &[f64], i: usize, n: usize, c: f64) -> (__m256d, __m256d) {
        if i + 4 <= n {
            // SAFETY: i + 4 ≤ n ≤ len of both slices.
            unsafe {
                (
                    _mm256_loadu_pd(x.as_ptr().add(i)),
                    _mm256_loadu_pd(y.as_ptr().add(i)),
                )
            }
        } else {
            // Padding at x = c: δ = 0, every column 0.
            let mut xa = [c; 4];
            let mut ya = [0.0; 4];
            xa[..n - i].copy_from_slice(&x[i..n]);
            ya[..n - i].copy_from_slice(&y[i..n]);
            // SAFETY: arrays of four f64.
            unsafe { (_mm256_loadu_pd(xa.as_ptr()), _mm256_loadu_pd(ya.as_ptr())) }
        }
    }

    /// [`super::contact_sums`] for one elastic column: [Σf², Σf, Σf·x, Σf·y].
    #[target_feature(enable = "avx2,fma")]
    pub(super) fn elastic_sums(x: &[f64], y: &[f64], c: f64, law: &Law) -> Sums<1> {
        let n = x.len().min(y.len());
        let z = _mm256_setzero_pd();
        let (mut ff, mut f1, mut fx, mut fy) = (z, z, z, z);
        let cv = _mm256_set1_pd(c);
        let hertz = _mm256_set1_pd(law.hertz);
        let nding = _mm256_set1_pd(-law.ding);
        let mut i = 0;
        while i < n {
            let (xs, ys) = load(x, y, i, n, c);
            i += 4;
            let (_, _, f) = ding_hertz(cv, hertz, nding, xs);
            ff = _mm256_fmadd_pd(f, f, ff);
            f1 = _mm256_add_pd(f1, f);
            fx = _mm256_fmadd_pd(f, xs, fx);
            fy = _mm256_fmadd_pd(f, ys, fy);
        }
        Sums {
            ff: [[hsum(ff)]],
            f1: [hsum(f1)],
            fx: [hsum(fx)],
            fy: [hsum(fy)],
        }
    }

    /// [`exp4`] on an array (tests).
    #[cfg(test)]
    #[target_feature(enable = "avx2,fma")]
    pub(super) fn exp4_lanes(x: [f64; 4]) -> [f64; 4] {
        let mut out = [0.0; 4];
        // SAFETY: both arrays hold four f64.
        unsafe { _mm256_storeu_pd(out.as_mut_ptr(), exp4(_mm256_loadu_pd(x.as_ptr()))) };
        out
    }

    /// The Ding-corrected Hertz column and its δ-derivative in four lanes
    /// at tip positions `xs` for contact point `cv` (all lanes): δ (0 out
    /// of contact), the in-contact mask, √δ, g = H·δ^1.5·(1 − dδ) and
    /// g' (masked to 0 out of contact).
    struct Shape {
        d: __m256d,
        inside: __m256d,
        s: __m256d,
        g: __m256d,
        gp: __m256d,
    }

    /// Indentation d = max(c − x, 0), √d and the Ding force
    /// hertz·d·√d·(1 − ding·d) (`nding` = −ding), four lanes: the force
    /// sums' common first step (the Jacobian's [`shape`] multiplies in
    /// another order, so it keeps its own).
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn ding_hertz(
        cv: __m256d,
        hertz: __m256d,
        nding: __m256d,
        xs: __m256d,
    ) -> (__m256d, __m256d, __m256d) {
        let d = _mm256_max_pd(_mm256_sub_pd(cv, xs), _mm256_setzero_pd());
        let s = _mm256_sqrt_pd(d);
        let f = _mm256_mul_pd(
            _mm256_mul_pd(_mm256_mul_pd(hertz, d), s),
            _mm256_fmadd_pd(nding, d, _mm256_set1_pd(1.0)),
        );
        (d, s, f)
    }

    #[inline]
    #[target_feature(enable = "avx2,fma")]
    fn shape(cv: __m256d, hertz: __m256d, ding: __m256d, xs: __m256d) -> Shape {
        let z = _mm256_setzero_pd();
        let d = _mm256_max_pd(_mm256_sub_pd(cv, xs), z);
        let inside = _mm256_cmp_pd::<_CMP_GT_OQ>(d, z);
        let s = _mm256_sqrt_pd(d);
        let hs = _mm256_mul_pd(hertz, s);
        let g = _mm256_mul_pd(
            _mm256_mul_pd(hs, d),
            _mm256_fnmadd_pd(ding, d, _mm256_set1_pd(1.0)),
        );
        let dg = _mm256_fnmadd_pd(
            _mm256_mul_pd(_mm256_set1_pd(2.5), ding),
            d,
            _mm256_set1_pd(1.5),
        );
        let gp = _mm256_and_pd(_mm256_mul_pd(hs, dg), inside);
        Shape {
            d,
            inside,
            s,
            g,
            gp,
        }
    }

    /// [`super::elastic_jacobian_sums`] in four lanes.
    #[target_feature(enable = "avx2,fma")]
    pub(super) fn elastic_jacobian_sums(
        x: &[f64],
        y: &[f64],
        c: f64,
        law: &Law,
        at: &GnPoint,
    ) -> GnSums {
        let n = x.len().min(y.len());
        let z = _mm256_setzero_pd();
        let set = _mm256_set1_pd;
        let (cv, hertz, ding) = (set(c), set(law.hertz), set(law.ding));
        let (m0, off, slope) = (set(at.model[0]), set(at.off), set(at.slope));
        let one = set(1.0);
        let (mut gg, mut g1, mut gx, mut gd) = (z, z, z, z);
        let (mut d1, mut dx, mut dd, mut rr) = (z, z, z, z);
        let (mut n0, mut n1, mut n2) = (z, z, z);
        let mut i = 0;
        while i < n {
            let (xs, ys) = load(x, y, i, n, c);
            i += 4;
            let Shape { inside, g, gp, .. } = shape(cv, hertz, ding, xs);
            let dc = _mm256_mul_pd(m0, gp);
            let f = _mm256_fmadd_pd(m0, g, _mm256_fmadd_pd(slope, xs, off));
            let r = _mm256_and_pd(_mm256_sub_pd(ys, f), inside);
            let ins = _mm256_and_pd(one, inside);
            gg = _mm256_fmadd_pd(g, g, gg);
            g1 = _mm256_add_pd(g1, g);
            gx = _mm256_fmadd_pd(g, xs, gx);
            gd = _mm256_fmadd_pd(g, dc, gd);
            d1 = _mm256_add_pd(d1, dc);
            dx = _mm256_fmadd_pd(dc, xs, dx);
            dd = _mm256_fmadd_pd(dc, dc, dd);
            rr = _mm256_fmadd_pd(r, r, rr);
            n0 = _mm256_add_pd(n0, ins);
            n1 = _mm256_fmadd_pd(ins, xs, n1);
            n2 = _mm256_fmadd_pd(_mm256_mul_pd(ins, xs), xs, n2);
        }
        let mut out = GnSums {
            rr: hsum(rr),
            n1x: [hsum(n0), hsum(n1), hsum(n2)],
            ..GnSums::default()
        };
        out.aa[0][0] = hsum(gg);
        out.a1[0] = hsum(g1);
        out.ax[0] = hsum(gx);
        out.ad[0][0] = hsum(gd);
        out.d1[0] = hsum(d1);
        out.dx[0] = hsum(dx);
        out.dd[0][0] = hsum(dd);
        out
    }

    /// [`super::gauss_newton_sums`] in four lanes.
    #[target_feature(enable = "avx2,fma")]
    pub(super) fn gauss_newton_sums(
        x: &[f64],
        y: &[f64],
        c: f64,
        law: &Law,
        at: &GnPoint,
    ) -> GnSums {
        let n = x.len().min(y.len());
        let z = _mm256_setzero_pd();
        let set = _mm256_set1_pd;
        let (cv, hertz, ding, a, visc) = (
            set(c),
            set(law.hertz),
            set(law.ding),
            set(law.a),
            set(law.visc),
        );
        let (m0, m1, m2) = (set(at.model[0]), set(at.model[1]), set(at.model[2]));
        let (off, slope, dlnl, floor) = (
            set(at.off),
            set(at.slope),
            set(at.dlnl_dc),
            set(at.delta_floor),
        );
        let one = set(1.0);
        let mut aa = [z; 6];
        let mut a1 = [z; 3];
        let mut ax = [z; 3];
        let mut ad = [z; 6];
        let mut d1 = [z; 2];
        let mut dx = [z; 2];
        let mut dd = [z; 3];
        let mut dr = [z; 2];
        let mut rr = z;
        let mut n1x = [z; 3];
        let mut i = 0;
        while i < n {
            let (xs, ys) = load(x, y, i, n, c);
            i += 4;
            let Shape {
                d,
                inside,
                s,
                g,
                gp,
            } = shape(cv, hertz, ding, xs);
            let e = exp4(_mm256_mul_pd(_mm256_sub_pd(z, a), d));
            let ae = _mm256_mul_pd(a, e);
            let de_dc = _mm256_sub_pd(z, _mm256_mul_pd(ae, _mm256_fnmadd_pd(d, dlnl, one)));
            let de_drho = _mm256_mul_pd(ae, d);
            let h = _mm256_mul_pd(visc, s);
            let hp = _mm256_and_pd(
                _mm256_div_pd(
                    _mm256_mul_pd(set(0.5), visc),
                    _mm256_sqrt_pd(_mm256_max_pd(d, floor)),
                ),
                inside,
            );
            let ge = _mm256_mul_pd(g, e);
            let dc = _mm256_fmadd_pd(
                m2,
                hp,
                _mm256_fmadd_pd(
                    m1,
                    _mm256_fmadd_pd(gp, e, _mm256_mul_pd(g, de_dc)),
                    _mm256_mul_pd(m0, gp),
                ),
            );
            let drho = _mm256_mul_pd(_mm256_mul_pd(m1, g), de_drho);
            let f = _mm256_fmadd_pd(
                m0,
                g,
                _mm256_fmadd_pd(
                    m1,
                    ge,
                    _mm256_fmadd_pd(m2, h, _mm256_fmadd_pd(slope, xs, off)),
                ),
            );
            let r = _mm256_and_pd(_mm256_sub_pd(ys, f), inside);
            rr = _mm256_fmadd_pd(r, r, rr);
            let ins = _mm256_and_pd(one, inside);
            n1x[0] = _mm256_add_pd(n1x[0], ins);
            n1x[1] = _mm256_fmadd_pd(ins, xs, n1x[1]);
            n1x[2] = _mm256_fmadd_pd(_mm256_mul_pd(ins, xs), xs, n1x[2]);
            let rows = [g, ge, h];
            let ds = [dc, drho];
            let mut k = 0;
            for u in 0..3 {
                a1[u] = _mm256_add_pd(a1[u], rows[u]);
                ax[u] = _mm256_fmadd_pd(rows[u], xs, ax[u]);
                for v in u..3 {
                    aa[k] = _mm256_fmadd_pd(rows[u], rows[v], aa[k]);
                    k += 1;
                }
                ad[2 * u] = _mm256_fmadd_pd(rows[u], dc, ad[2 * u]);
                ad[2 * u + 1] = _mm256_fmadd_pd(rows[u], drho, ad[2 * u + 1]);
            }
            for j in 0..2 {
                d1[j] = _mm256_add_pd(d1[j], ds[j]);
                dx[j] = _mm256_fmadd_pd(ds[j], xs, dx[j]);
                dr[j] = _mm256_fmadd_pd(ds[j], r, dr[j]);
            }
            dd[0] = _mm256_fmadd_pd(dc, dc, dd[0]);
            dd[1] = _mm256_fmadd_pd(dc, drho, dd[1]);
            dd[2] = _mm256_fmadd_pd(drho, drho, dd[2]);
        }
        let mut out = GnSums {
            rr: hsum(rr),
            n1x: [hsum(n1x[0]), hsum(n1x[1]), hsum(n1x[2])],
            ..GnSums::default()
        };
        let mut k = 0;
        for u in 0..3 {
            out.a1[u] = hsum(a1[u]);
            out.ax[u] = hsum(ax[u]);
            for v in u..3 {
                out.aa[u][v] = hsum(aa[k]);
                k += 1;
            }
            out.ad[u] = [hsum(ad[2 * u]), hsum(ad[2 * u + 1])];
        }
        for j in 0..2 {
            out.d1[j] = hsum(d1[j]);
            out.dx[j] = hsum(dx[j]);
            out.dr[j] = hsum(dr[j]);
        }
        out.dd = [[hsum(dd[0]), hsum(dd[1])], [0.0, hsum(dd[2])]];
        out
    }

    /// [`super::contact_sums`] for the three KVM columns.
    #[target_feature(enable = "avx2,fma")]
    pub(super) fn kvm_sums(x: &[f64], y: &[f64], c: f64, law: &Law) -> Sums<3> {
        let n = x.len().min(y.len());
        let z = _mm256_setzero_pd();
        let (mut s0, mut s1, mut s2) = (z, z, z);
        let (mut x0, mut x1, mut x2) = (z, z, z);
        let (mut y0, mut y1, mut y2) = (z, z, z);
        let (mut f00, mut f01, mut f02, mut f11, mut f12, mut f22) = (z, z, z, z, z, z);
        let cv = _mm256_set1_pd(c);
        let hertz = _mm256_set1_pd(law.hertz);
        let nding = _mm256_set1_pd(-law.ding);
        let na = _mm256_set1_pd(-law.a);
        let visc = _mm256_set1_pd(law.visc);
        let mut i = 0;
        while i < n {
            let (xs, ys) = load(x, y, i, n, c);
            i += 4;
            let (d, s, fd) = ding_hertz(cv, hertz, nding, xs);
            let g1 = _mm256_mul_pd(fd, exp4(_mm256_mul_pd(na, d)));
            let g2 = _mm256_mul_pd(visc, s);
            s0 = _mm256_add_pd(s0, fd);
            s1 = _mm256_add_pd(s1, g1);
            s2 = _mm256_add_pd(s2, g2);
            x0 = _mm256_fmadd_pd(fd, xs, x0);
            x1 = _mm256_fmadd_pd(g1, xs, x1);
            x2 = _mm256_fmadd_pd(g2, xs, x2);
            y0 = _mm256_fmadd_pd(fd, ys, y0);
            y1 = _mm256_fmadd_pd(g1, ys, y1);
            y2 = _mm256_fmadd_pd(g2, ys, y2);
            f00 = _mm256_fmadd_pd(fd, fd, f00);
            f01 = _mm256_fmadd_pd(fd, g1, f01);
            f02 = _mm256_fmadd_pd(fd, g2, f02);
            f11 = _mm256_fmadd_pd(g1, g1, f11);
            f12 = _mm256_fmadd_pd(g1, g2, f12);
            f22 = _mm256_fmadd_pd(g2, g2, f22);
        }
        Sums {
            ff: [
                [hsum(f00), hsum(f01), hsum(f02)],
                [0.0, hsum(f11), hsum(f12)],
                [0.0, 0.0, hsum(f22)],
            ],
            f1: [hsum(s0), hsum(s1), hsum(s2)],
            fx: [hsum(x0), hsum(x1), hsum(x2)],
            fy: [hsum(y0), hsum(y1), hsum(y2)],
        }
    }
}

#[cfg(test)]
mod tests;
