//! The inner problem of the separable fit: a small linear least-squares
//! problem with linear inequality constraints, given as normal equations.
//!
//! minimise  yy − 2·bᵀθ + θᵀ·M·θ   subject to  C·θ ≥ 0
//!
//! with at most [`MAXP`] unknowns and [`MAXC`] constraints. Hand-written
//! (not nalgebra) because it runs once per trial of the outer search, a few
//! hundred times per curve: fixed-size arrays, no heap, Jacobi scaling and
//! a Cholesky factorisation; when the unconstrained optimum violates a
//! constraint, every active set is tried (≤ 2^MAXC small KKT solves) and
//! the best feasible one kept, which is exact for this convex problem.

/// Most unknowns: E0, E1, η, baseline offset, baseline slope.
pub const MAXP: usize = 5;
/// Most inequality constraints.
pub const MAXC: usize = 4;

/// Normal equations of a weighted linear least-squares problem.
#[derive(Debug, Clone, Copy, Default)]
pub struct Normal {
    /// Number of unknowns in use.
    pub p: usize,
    /// Upper triangle (and diagonal) of AᵀWA, row-major.
    pub m: [[f64; MAXP]; MAXP],
    /// AᵀWy.
    pub b: [f64; MAXP],
    /// yᵀWy.
    pub yy: f64,
}

/// Linear inequality constraints `rows[i] · θ ≥ 0`.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Constraints {
    /// Number of constraints in use.
    pub n: usize,
    /// Constraint rows over the unknowns.
    pub rows: [[f64; MAXP]; MAXC],
    /// For a bound added by [`Constraints::nonnegative`], its unknown
    /// (the solve then takes the Cholesky path).
    bound: [Option<usize>; MAXC],
}

impl Constraints {
    /// Adds `θ[j] ≥ 0`.
    pub fn nonnegative(&mut self, j: usize) {
        let mut row = [0.0; MAXP];
        row[j] = 1.0;
        if self.n < MAXC {
            self.bound[self.n] = Some(j);
        }
        self.push_row(row);
    }

    /// Adds `row · θ ≥ 0`.
    pub fn push(&mut self, row: [f64; MAXP]) {
        if self.n < MAXC {
            self.bound[self.n] = None;
        }
        self.push_row(row);
    }

    fn push_row(&mut self, row: [f64; MAXP]) {
        if self.n < MAXC {
            self.rows[self.n] = row;
            self.n += 1;
        }
    }

    /// Whether every constraint in use is a bound θ_j ≥ 0.
    fn bounds_only(&self) -> bool {
        self.bound[..self.n].iter().all(Option::is_some)
    }
}

/// Solution of the inner problem.
#[derive(Debug, Clone, Copy)]
pub struct Solution {
    /// The unknowns.
    pub theta: [f64; MAXP],
    /// The minimised cost (weighted sum of squared residuals).
    pub cost: f64,
    /// Bit i set: constraint i is active (holds with equality).
    pub active: u32,
}

/// Solves the constrained problem. Columns that are entirely zero (e.g. no
/// point in contact) get θ = 0.
pub fn solve(n: &Normal, cons: &Constraints) -> Solution {
    let p = n.p;
    // Jacobi scaling to a unit diagonal, by multiplication with 1/√M_jj
    // (0 for an all-zero column, which then gets θ = 0).
    let mut inv = [0.0; MAXP];
    for j in 0..p {
        let v = n.m[j][j];
        if v > 0.0 && v.is_finite() {
            inv[j] = 1.0 / v.sqrt();
        }
    }
    let mut ms = [[0.0; MAXP]; MAXP];
    let mut bs = [0.0; MAXP];
    for i in 0..p {
        for j in i..p {
            let v = if i == j {
                if inv[i] > 0.0 {
                    n.m[i][i] * inv[i] * inv[i]
                } else {
                    1.0
                }
            } else {
                n.m[i][j] * inv[i] * inv[j]
            };
            ms[i][j] = v;
            ms[j][i] = v;
        }
        bs[i] = n.b[i] * inv[i];
        ms[i][i] += 1e-13;
    }
    let mut cs = [[0.0; MAXP]; MAXC];
    for k in 0..cons.n {
        for j in 0..p {
            cs[k][j] = cons.rows[k][j] * inv[j];
        }
    }
    let unscale = |ts: &[f64; MAXP]| {
        let mut t = [0.0; MAXP];
        for j in 0..p {
            t[j] = ts[j] * inv[j];
        }
        t
    };
    let cost_of = |ts: &[f64; MAXP]| {
        let mut c = n.yy;
        for i in 0..p {
            let mut mt = 0.0;
            for j in 0..p {
                mt += ms[i][j] * ts[j];
            }
            c += ts[i] * mt - 2.0 * bs[i] * ts[i];
        }
        c
    };
    let feasible = |ts: &[f64; MAXP], skip: u32| {
        let scale = ts.iter().take(p).fold(0.0f64, |a, v| a.max(v.abs())) + 1e-300;
        (0..cons.n).all(|k| {
            if skip & (1 << k) != 0 {
                return true;
            }
            let v: f64 = (0..p).map(|j| cs[k][j] * ts[j]).sum();
            v >= -1e-10 * scale
        })
    };

    if let Some(ts) = cholesky_solve(&ms, &bs, p) {
        if feasible(&ts, 0) {
            // At the unconstrained optimum M·θ = b, so the cost is yy − bᵀθ.
            let cost = n.yy - (0..p).map(|i| bs[i] * ts[i]).sum::<f64>();
            return Solution {
                theta: unscale(&ts),
                cost,
                active: 0,
            };
        }
    }
    // Bounds θ_j ≥ 0 only (the physical constraint set): an active set
    // fixes those unknowns at 0 and the rest solve a smaller
    // positive-definite system (Cholesky), instead of the general KKT
    // system by elimination.
    let bounds_only = cons.bounds_only();
    let mut best: Option<Solution> = None;
    for mask in 1u32..(1u32 << cons.n) {
        let solved = if bounds_only {
            bounded_solve(&ms, &bs, p, &cons.bound[..cons.n], mask)
        } else {
            kkt_solve(&ms, &bs, &cs, p, cons.n, mask)
        };
        let Some(ts) = solved else {
            continue;
        };
        if !feasible(&ts, mask) {
            continue;
        }
        let cost = cost_of(&ts);
        if best.is_none_or(|b| cost < b.cost) {
            best = Some(Solution {
                theta: unscale(&ts),
                cost,
                active: mask,
            });
        }
    }
    best.unwrap_or(Solution {
        theta: [0.0; MAXP],
        cost: n.yy,
        active: (1u32 << cons.n) - 1,
    })
}

/// The optimum with θ_j = 0 for the unknowns `bound[k]` of the
/// constraints in `mask` and the others free: Cholesky on the free block.
fn bounded_solve(
    ms: &[[f64; MAXP]; MAXP],
    bs: &[f64; MAXP],
    p: usize,
    bound: &[Option<usize>],
    mask: u32,
) -> Option<[f64; MAXP]> {
    let mut fixed = [false; MAXP];
    for (k, j) in bound.iter().enumerate() {
        if let (true, Some(j)) = (mask & (1 << k) != 0, j) {
            fixed[*j] = true;
        }
    }
    let mut free = [0usize; MAXP];
    let mut nf = 0;
    for j in 0..p {
        if !fixed[j] {
            free[nf] = j;
            nf += 1;
        }
    }
    let mut a = [[0.0; MAXP]; MAXP];
    let mut b = [0.0; MAXP];
    for u in 0..nf {
        b[u] = bs[free[u]];
        for v in 0..nf {
            a[u][v] = ms[free[u]][free[v]];
        }
    }
    let z = if nf > 0 {
        cholesky_solve(&a, &b, nf)?
    } else {
        [0.0; MAXP]
    };
    let mut x = [0.0; MAXP];
    for u in 0..nf {
        x[free[u]] = z[u];
    }
    Some(x)
}

/// Solves a symmetric positive definite system of size `p` (full matrix).
pub(crate) fn cholesky_solve(
    a: &[[f64; MAXP]; MAXP],
    b: &[f64; MAXP],
    p: usize,
) -> Option<[f64; MAXP]> {
    let mut l = [[0.0; MAXP]; MAXP];
    let mut inv_diag = [0.0; MAXP];
    for i in 0..p {
        for j in 0..=i {
            let mut s = a[i][j];
            for k in 0..j {
                s -= l[i][k] * l[j][k];
            }
            if i == j {
                if s <= 0.0 || !s.is_finite() {
                    return None;
                }
                let r = s.sqrt();
                l[i][i] = r;
                inv_diag[i] = 1.0 / r;
            } else {
                l[i][j] = s * inv_diag[j];
            }
        }
    }
    let mut z = [0.0; MAXP];
    for i in 0..p {
        let mut s = b[i];
        for k in 0..i {
            s -= l[i][k] * z[k];
        }
        z[i] = s * inv_diag[i];
    }
    let mut x = [0.0; MAXP];
    for i in (0..p).rev() {
        let mut s = z[i];
        for k in i + 1..p {
            s -= l[k][i] * x[k];
        }
        x[i] = s * inv_diag[i];
    }
    Some(x)
}

/// Solves the KKT system of the equality-constrained problem with the
/// constraints in `mask` active, by Gaussian elimination with partial
/// pivoting.
fn kkt_solve(
    ms: &[[f64; MAXP]; MAXP],
    bs: &[f64; MAXP],
    cs: &[[f64; MAXP]; MAXC],
    p: usize,
    nc: usize,
    mask: u32,
) -> Option<[f64; MAXP]> {
    const N: usize = MAXP + MAXC;
    let mut a = [[0.0; N + 1]; N];
    let mut rows = 0;
    for i in 0..p {
        a[i][..p].copy_from_slice(&ms[i][..p]);
        a[i][N] = bs[i];
    }
    let mut q = p;
    for (k, crow) in cs.iter().enumerate().take(nc) {
        if mask & (1 << k) == 0 {
            continue;
        }
        for j in 0..p {
            a[q][j] = crow[j];
            a[j][q] = crow[j];
        }
        q += 1;
        rows += 1;
    }
    let size = p + rows;
    for col in 0..size {
        let piv = (col..size).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        if a[piv][col].abs() < 1e-14 {
            return None;
        }
        a.swap(col, piv);
        for r in 0..size {
            if r != col {
                let f = a[r][col] / a[col][col];
                if f != 0.0 {
                    for c in col..size {
                        a[r][c] -= f * a[col][c];
                    }
                    a[r][N] -= f * a[col][N];
                }
            }
        }
    }
    let mut x = [0.0; MAXP];
    for i in 0..p {
        x[i] = a[i][N] / a[i][i];
    }
    Some(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn normal_from(a: &[[f64; 3]], y: &[f64]) -> Normal {
        let mut n = Normal {
            p: 3,
            ..Normal::default()
        };
        for (row, &yi) in a.iter().zip(y) {
            for i in 0..3 {
                for j in 0..3 {
                    n.m[i][j] += row[i] * row[j];
                }
                n.b[i] += row[i] * yi;
            }
            n.yy += yi * yi;
        }
        n
    }

    #[test]
    fn unconstrained_matches_exact_solution() {
        let a = [
            [1.0, 0.0, 1.0],
            [1.0, 1.0, 0.0],
            [1.0, 2.0, 1.0],
            [1.0, 3.0, 5.0],
        ];
        let truth = [0.5, -2.0, 3.0];
        let y: Vec<f64> = a
            .iter()
            .map(|r| r.iter().zip(&truth).map(|(x, t)| x * t).sum())
            .collect();
        let s = solve(&normal_from(&a, &y), &Constraints::default());
        for j in 0..3 {
            assert!((s.theta[j] - truth[j]).abs() < 1e-9, "{:?}", s.theta);
        }
        assert!(s.cost.abs() < 1e-9);
    }

    #[test]
    fn bound_constraints_match_the_general_kkt_path() {
        // Random-ish problems with three bounded unknowns and two free:
        // the Cholesky path for bounds and the KKT elimination agree.
        let mut seed = 7u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        };
        for _ in 0..200 {
            let rows: Vec<[f64; 5]> = (0..12).map(|_| [rnd(), rnd(), rnd(), 1.0, rnd()]).collect();
            let y: Vec<f64> = (0..12).map(|_| rnd()).collect();
            let mut n = Normal {
                p: 5,
                ..Normal::default()
            };
            for (r, &yi) in rows.iter().zip(&y) {
                for i in 0..5 {
                    for j in 0..5 {
                        n.m[i][j] += r[i] * r[j];
                    }
                    n.b[i] += r[i] * yi;
                }
                n.yy += yi * yi;
            }
            let mut bounds = Constraints::default();
            for j in 0..3 {
                bounds.nonnegative(j);
            }
            // The same constraints as general rows (scaled, added with
            // push): the KKT path.
            let mut general = Constraints::default();
            for j in 0..3 {
                let mut row = [0.0; MAXP];
                row[j] = 2.0;
                general.push(row);
            }
            let a = solve(&n, &bounds);
            let b = solve(&n, &general);
            assert!(
                (a.cost - b.cost).abs() <= 1e-9 * b.cost.abs().max(1e-12),
                "{} {}",
                a.cost,
                b.cost
            );
            assert_eq!(a.active, b.active);
            for j in 0..5 {
                assert!((a.theta[j] - b.theta[j]).abs() <= 1e-7 * (1.0 + b.theta[j].abs()));
            }
        }
    }

    #[test]
    fn active_constraint_gives_best_feasible_point() {
        // y = −x: with θ1 ≥ 0 the best is θ1 = 0, θ0 = mean(y).
        let a = [[1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [1.0, 2.0, 0.0]];
        let y = [0.0, -1.0, -2.0];
        let mut c = Constraints::default();
        c.nonnegative(1);
        let s = solve(&normal_from(&a, &y), &c);
        assert!(s.theta[1].abs() < 1e-12);
        assert!((s.theta[0] + 1.0).abs() < 1e-9);
        assert_eq!(s.active & 1, 1);
        assert!((s.cost - 2.0).abs() < 1e-9);
    }
}
