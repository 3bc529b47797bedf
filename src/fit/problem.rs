//! The profiled objective of the separable fit (variable projection,
//! model.md §6): for given nonlinear parameters (contact point c and, for
//! KVM, relaxation time λ) the weighted least-squares cost minimised over
//! the linear ones (moduli, viscosity, baseline offset and slope).
//!
//! Points are sorted by tip position once, so the points in contact
//! (x < c) are a prefix; the non-contact suffix only touches the baseline
//! columns and is read from suffix sums. One evaluation therefore costs a
//! pass over the contact points only (plus the points inside the
//! contact-point weighting window, when that is on).

use super::contact_sums;
use super::linear::{self, Constraints, Normal, Solution, MAXP};
use super::{FitOptions, KvmConstraints};
use crate::models::{elastic_shape, kvm, Geometry, ModelKind};

/// What a linear unknown is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Linear {
    /// Model column k (E for elastic models; E0, E1, η for KVM).
    Model(usize),
    /// Baseline offset at tip position 0 (N).
    Offset,
    /// Baseline slope (N/m).
    Slope,
}

/// A prepared fit problem: data plus what is free.
#[derive(Debug, Clone)]
pub struct Problem {
    /// Tip positions (m), sorted ascending.
    pub x: Vec<f64>,
    /// Forces (N) in the same order, fixed baseline parts removed.
    pub y: Vec<f64>,
    /// Raw forces (N) in the same order.
    pub y_raw: Vec<f64>,
    /// Σ over all points of [1, x, x², y, x·y, y²].
    totals: [f64; 6],
    /// suffix[i] = Σ_{j≥i} [1, x, x², y, x·y, y²]; built only for the
    /// general loop (weighting, bottom effect, exact Sneddon), empty
    /// otherwise.
    suffix: Vec<[f64; 6]>,
    /// The model.
    pub model: ModelKind,
    /// Geometry.
    pub geometry: Geometry,
    /// Approach velocity (m/s); NaN for elastic models.
    pub velocity: f64,
    /// Number of model columns (1 or 3).
    pub m_cols: usize,
    /// Fixed values of model columns (None = free).
    pub model_fixed: [Option<f64>; 3],
    /// Fixed baseline offset (N), if fixed.
    pub offset_fixed: Option<f64>,
    /// Fixed baseline slope (N/m), if fixed.
    pub slope_fixed: Option<f64>,
    /// Layout of the linear unknowns.
    pub layout: Vec<Linear>,
    /// Constraints on the linear unknowns.
    pub constraints: Constraints,
    /// Contact-point weighting width (m), 0 = off.
    pub weight_cp: f64,
}

impl Problem {
    /// Builds the problem from fit points `x` (m), `y` (N).
    pub fn new(
        x: &[f64],
        y: &[f64],
        model: ModelKind,
        geometry: Geometry,
        velocity: f64,
        opts: &FitOptions,
    ) -> Problem {
        let mut pairs: Vec<(f64, f64)> = x.iter().copied().zip(y.iter().copied()).collect();
        pairs.sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
        let mut p = Problem {
            x: pairs.iter().map(|q| q.0).collect(),
            y: Vec::new(),
            y_raw: pairs.iter().map(|q| q.1).collect(),
            totals: [0.0; 6],
            suffix: Vec::new(),
            model,
            geometry,
            velocity,
            m_cols: 1,
            model_fixed: [None; 3],
            offset_fixed: None,
            slope_fixed: None,
            layout: Vec::new(),
            constraints: Constraints::default(),
            weight_cp: 0.0,
        };
        p.configure(model, velocity, opts);
        p
    }

    /// The same data with another model, velocity or options (no re-sort).
    pub fn reconfigured(&self, model: ModelKind, velocity: f64, opts: &FitOptions) -> Problem {
        let mut p = self.clone();
        p.configure(model, velocity, opts);
        p
    }

    fn configure(&mut self, model: ModelKind, velocity: f64, opts: &FitOptions) {
        let f = &opts.fixed;
        self.model = model;
        self.velocity = velocity;
        self.model_fixed = if model == ModelKind::Kvm {
            [f.e0, f.e1, f.eta]
        } else {
            [f.e, None, None]
        };
        self.m_cols = if model == ModelKind::Kvm { 3 } else { 1 };
        self.offset_fixed = f.baseline;
        self.slope_fixed = f.tilt.or(if opts.fit_tilt { None } else { Some(0.0) });
        let (off, slope) = (
            self.offset_fixed.unwrap_or(0.0),
            self.slope_fixed.unwrap_or(0.0),
        );
        self.y = self
            .x
            .iter()
            .zip(&self.y_raw)
            .map(|(x, y)| y - off - slope * x)
            .collect();
        let mut layout = Vec::new();
        for (k, fixed) in self.model_fixed.iter().enumerate().take(self.m_cols) {
            if fixed.is_none() {
                layout.push(Linear::Model(k));
            }
        }
        if self.offset_fixed.is_none() {
            layout.push(Linear::Offset);
        }
        if self.slope_fixed.is_none() {
            layout.push(Linear::Slope);
        }
        let mut constraints = Constraints::default();
        let pos = |k: usize| layout.iter().position(|l| *l == Linear::Model(k));
        match (model, opts.kvm_constraints) {
            (ModelKind::Kvm, KvmConstraints::Nanite) => {
                // nanite-community: Eu ≥ 0 and Eu − Eapp ≥ 0 (E1 ≥ 0); E0 free.
                if let Some(j) = pos(1) {
                    constraints.nonnegative(j);
                }
                if let (Some(j0), Some(j1)) = (pos(0), pos(1)) {
                    let mut row = [0.0; MAXP];
                    row[j0] = 1.0;
                    row[j1] = 1.0;
                    constraints.push(row);
                }
                if let Some(j) = pos(2) {
                    constraints.nonnegative(j);
                }
            }
            _ => {
                for k in 0..self.m_cols {
                    if let Some(j) = pos(k) {
                        constraints.nonnegative(j);
                    }
                }
            }
        }
        self.layout = layout;
        self.constraints = constraints;
        self.weight_cp = opts.weight_cp.max(0.0);
        self.totals = range_sums(&self.x, &self.y);
        self.suffix = if self.needs_suffix() {
            suffix_sums(&self.x, &self.y)
        } else {
            Vec::new()
        };
    }

    /// Whether evaluations take the vectorised path ([`contact_sums`]):
    /// Hertz, Ding or KVM, no contact-point weighting, no bottom effect.
    pub(crate) fn fast_path(&self) -> bool {
        self.weight_cp <= 0.0
            && self.geometry.bottom_effect.is_none()
            && matches!(
                self.model,
                ModelKind::HertzPara | ModelKind::Ding | ModelKind::Kvm
            )
    }

    /// The force law of the fast path ([`contact_sums`]) at relaxation time
    /// `lambda` (s): Hertz has no Ding term, elastic models no Maxwell or
    /// viscous column.
    pub(crate) fn law(&self, lambda: f64) -> contact_sums::Law {
        let k = self.kernel(lambda);
        let kvm = self.model == ModelKind::Kvm;
        contact_sums::Law {
            hertz: k.hertz,
            ding: if self.model == ModelKind::HertzPara {
                0.0
            } else {
                k.ding
            },
            a: if kvm { k.a } else { 0.0 },
            visc: if kvm { k.visc } else { 0.0 },
        }
    }

    /// The general loop reads suffix sums; the fast path only totals.
    fn needs_suffix(&self) -> bool {
        !self.fast_path()
    }

    /// Σ over points with index ≥ i (sorted order) of
    /// [1, x, x², y, x·y, y²], y being the forces less fixed baseline parts.
    pub fn suffix_at(&self, i: usize) -> [f64; 6] {
        let i = i.min(self.x.len());
        match self.suffix.get(i) {
            Some(s) => *s,
            None => range_sums(&self.x[i..], &self.y[i..]),
        }
    }

    /// Σ over all points of [1, x, x², y, x·y, y²] (m, N; y less the
    /// fixed baseline parts): the line's residual sum of squares for the
    /// contact evidence comes from these.
    pub fn totals(&self) -> [f64; 6] {
        self.totals
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// Model columns at indentation `delta` (m) for relaxation time `lambda` (s).
    #[inline]
    pub fn columns(&self, delta: f64, lambda: f64) -> [f64; 3] {
        self.kernel(lambda).columns(delta)
    }

    /// The force law with its constants precomputed for relaxation time
    /// `lambda` (s): no division per point on the fast paths.
    pub fn kernel(&self, lambda: f64) -> Kernel {
        let g = self.geometry;
        Kernel {
            model: self.model,
            geometry: g,
            hertz: 4.0 / 3.0 / (1.0 - g.poisson * g.poisson) * g.radius.sqrt(),
            ding: 0.15 / g.radius,
            visc: kvm::ALPHA2 * g.radius.sqrt() * self.velocity,
            a: kvm::ALPHA1 / (self.velocity * lambda),
            velocity: self.velocity,
            lambda,
            fast: g.bottom_effect.is_none(),
        }
    }

    /// Contact-point weight of a point at `x` for contact point `c`
    /// (nanite's `weight_cp`: min(1, |x − c|/w)).
    #[inline]
    pub fn weight(&self, x: f64, c: f64) -> f64 {
        if self.weight_cp > 0.0 {
            ((x - c).abs() / self.weight_cp).min(1.0)
        } else {
            1.0
        }
    }

    /// The profiled cost at contact point `c` (m) and relaxation time
    /// `lambda` (s; ignored by elastic models).
    pub fn eval(&self, c: f64, lambda: f64) -> Solution {
        // Dispatch once per evaluation to a loop specialised for the force
        // law and the number of unknowns (the hot loop of every fit).
        macro_rules! with_p {
            ($m:literal, $cols:expr) => {
                match self.layout.len() {
                    1 => self.eval_with::<$m, 1>(c, $cols),
                    2 => self.eval_with::<$m, 2>(c, $cols),
                    3 => self.eval_with::<$m, 3>(c, $cols),
                    4 => self.eval_with::<$m, 4>(c, $cols),
                    _ => self.eval_with::<$m, 5>(c, $cols),
                }
            };
        }
        let g = &self.geometry;
        if g.bottom_effect.is_some() || self.model == ModelKind::SneddonSpher {
            if self.m_cols == 1 {
                return with_p!(1, |d: f64| [elastic_shape(self.model, d, g)]);
            }
            return with_p!(3, |d: f64| kvm::columns(d, self.velocity, lambda, g));
        }
        if self.fast_path() {
            let kvm = self.model == ModelKind::Kvm;
            let law = self.law(lambda);
            macro_rules! fast {
                ($m:literal) => {
                    match self.layout.len() {
                        1 => self.eval_fast::<$m, 1>(c, &law),
                        2 => self.eval_fast::<$m, 2>(c, &law),
                        3 => self.eval_fast::<$m, 3>(c, &law),
                        4 => self.eval_fast::<$m, 4>(c, &law),
                        _ => self.eval_fast::<$m, 5>(c, &law),
                    }
                };
            }
            return if kvm { fast!(3) } else { fast!(1) };
        }
        let Kernel {
            hertz,
            ding,
            a,
            visc: cv,
            ..
        } = self.kernel(lambda);
        match self.model {
            ModelKind::HertzPara => with_p!(1, |d: f64| [hertz * d * d.sqrt()]),
            ModelKind::Ding => with_p!(1, |d: f64| [hertz * d * d.sqrt() * (1.0 - ding * d)]),
            ModelKind::Kvm => {
                // exp(−a·δ) along the contact points (δ decreasing): a
                // recurrence e ← e·exp(a·Δδ) with a degree-6 Taylor factor
                // for small steps (relative error < 2e-13 per step), reset
                // with an exact exp every 16 points. The exp was 30 % of a
                // KVM fit.
                let mut prev = f64::NAN;
                let mut e = 0.0f64;
                let mut since = 0u32;
                with_p!(3, |d: f64| {
                    let z = a * (prev - d);
                    if since >= 16 || !(0.0..0.05).contains(&z) {
                        e = (-a * d).exp();
                        since = 0;
                    } else {
                        e *= 1.0
                            + z * (1.0
                                + z / 2.0
                                    * (1.0
                                        + z / 3.0
                                            * (1.0 + z / 4.0 * (1.0 + z / 5.0 * (1.0 + z / 6.0)))));
                        since += 1;
                    }
                    prev = d;
                    let s = d.sqrt();
                    let fd = hertz * d * s * (1.0 - ding * d);
                    [fd, fd * e, cv * s]
                })
            }
            m => with_p!(1, |d: f64| [elastic_shape(m, d, g)]),
        }
    }

    /// Accumulates the normal equations of *all* columns (M model columns,
    /// offset, slope) with compile-time indices, then removes fixed
    /// unknowns algebraically (y' = y − v·a_j ⇒ b' = b − v·M[:, j],
    /// yy' = yy − 2v·b_j + v²·M_jj) and solves for the free ones.
    fn eval_with<const M: usize, const P: usize>(
        &self,
        c: f64,
        mut cols_of: impl FnMut(f64) -> [f64; M],
    ) -> Solution {
        const N: usize = 5;
        let mut m = [[0.0; N]; N];
        let mut b = [0.0; N];
        let mut yy = 0.0;
        let k = self.x.partition_point(|&x| x < c);
        let weighted = self.weight_cp > 0.0;
        let k_far = if weighted {
            self.x.partition_point(|&x| x < c + self.weight_cp)
        } else {
            k
        };
        for i in 0..k {
            let xi = self.x[i];
            let yi = self.y[i];
            let cols = cols_of(c - xi);
            let mut row = [0.0; N];
            row[..M].copy_from_slice(&cols);
            row[M] = 1.0;
            row[M + 1] = xi;
            let w2 = if weighted {
                let w = self.weight(xi, c);
                w * w
            } else {
                1.0
            };
            for a in 0..M + 2 {
                let ra = row[a] * w2;
                for bb in a..M + 2 {
                    m[a][bb] += ra * row[bb];
                }
                b[a] += ra * yi;
            }
            yy += w2 * yi * yi;
        }
        for i in k..k_far {
            let xi = self.x[i];
            let yi = self.y[i];
            let w = self.weight(xi, c);
            let w2 = w * w;
            m[M][M] += w2;
            m[M][M + 1] += w2 * xi;
            m[M + 1][M + 1] += w2 * xi * xi;
            b[M] += w2 * yi;
            b[M + 1] += w2 * xi * yi;
            yy += w2 * yi * yi;
        }
        let s = self.suffix[k_far];
        m[M][M] += s[0];
        m[M][M + 1] += s[1];
        m[M + 1][M + 1] += s[2];
        b[M] += s[3];
        b[M + 1] += s[4];
        yy += s[5];
        self.solve_normal::<M, P>(m, b, yy)
    }

    /// The vectorised path ([`contact_sums`]) for Hertz, Ding and KVM
    /// without weighting or bottom effect: only the model rows are summed
    /// over the contact points; the baseline block is the data's totals.
    fn eval_fast<const M: usize, const P: usize>(
        &self,
        c: f64,
        law: &contact_sums::Law,
    ) -> Solution {
        let k = self.x.partition_point(|&x| x < c);
        let s = contact_sums::contact_sums::<M>(&self.x[..k], &self.y[..k], c, law);
        let t = self.totals;
        let mut m = [[0.0; 5]; 5];
        let mut b = [0.0; 5];
        for a in 0..M {
            m[a][a..M].copy_from_slice(&s.ff[a][a..M]);
            m[a][M] = s.f1[a];
            m[a][M + 1] = s.fx[a];
            b[a] = s.fy[a];
        }
        m[M][M] = t[0];
        m[M][M + 1] = t[1];
        m[M + 1][M + 1] = t[2];
        b[M] = t[3];
        b[M + 1] = t[4];
        self.solve_normal::<M, P>(m, b, t[5])
    }

    /// Solves the normal equations of all columns (upper triangle of `m`
    /// filled) for the free unknowns: fixed model columns are removed
    /// algebraically (y' = y − v·a_j ⇒ b' = b − v·M[:, j],
    /// yy' = yy − 2v·b_j + v²·M_jj).
    #[inline(always)]
    fn solve_normal<const M: usize, const P: usize>(
        &self,
        mut m: [[f64; 5]; 5],
        mut b: [f64; 5],
        mut yy: f64,
    ) -> Solution {
        let nn = M + 2;
        for a in 0..nn {
            for bb in 0..a {
                m[a][bb] = m[bb][a];
            }
        }
        // Fixed model columns (offset and slope are already out of y).
        for j in 0..M {
            if let Some(v) = self.model_fixed[j] {
                yy += -2.0 * v * b[j] + v * v * m[j][j];
                for a in 0..nn {
                    b[a] -= v * m[a][j];
                }
            }
        }
        let mut n = Normal {
            p: P,
            yy,
            ..Normal::default()
        };
        for (q, lq) in self.layout.iter().enumerate().take(P) {
            let iq = self.full_index(*lq);
            n.b[q] = b[iq];
            for (r, lr) in self.layout.iter().enumerate().take(P) {
                n.m[q][r] = m[iq][self.full_index(*lr)];
            }
        }
        linear::solve(&n, &self.constraints)
    }

    #[inline]
    fn full_index(&self, l: Linear) -> usize {
        match l {
            Linear::Model(j) => j,
            Linear::Offset => self.m_cols,
            Linear::Slope => self.m_cols + 1,
        }
    }

    /// Gauss-Newton terms of the profiled KVM cost in (c, ρ) with
    /// λ = t_ind(c)·e^ρ, by variable projection with Kaufman's Jacobian
    /// J̃ = P⊥·D (D = ∂f/∂(c, ρ) at the solved linear parameters):
    /// returns (J̃ᵀJ̃, Dᵀr). `dlnl_dc` is ∂ln λ/∂c at fixed ρ
    /// (1/(c − x_min) when t_ind is derived, else 0). Unweighted, no
    /// bottom effect (callers use Nelder-Mead otherwise). Parameters at an
    /// active bound (`active` of the solution) are held fixed.
    /// `delta_floor` (m) smooths the viscous term's derivative (see below).
    pub fn kvm_gauss_newton(
        &self,
        c: f64,
        lambda: f64,
        dlnl_dc: f64,
        sol: &Solution,
        delta_floor: f64,
    ) -> Option<([[f64; 2]; 2], [f64; 2])> {
        if self.model != ModelKind::Kvm
            || self.weight_cp > 0.0
            || self.geometry.bottom_effect.is_some()
        {
            return None;
        }
        let (model, off, slope) = self.unpack(&sol.theta);
        // Free, non-active linear unknowns (positions in the full layout
        // [E0, E1, η, offset, slope]).
        let mut free = [0usize; 5];
        let mut nf = 0;
        for (q, l) in self.layout.iter().enumerate() {
            let active = (0..self.constraints.n)
                .any(|k| sol.active & (1 << k) != 0 && self.constraints.rows[k][q] != 0.0);
            if !active {
                free[nf] = self.full_index(*l);
                nf += 1;
            }
        }
        let k = self.x.partition_point(|&x| x < c);
        let law = self.law(lambda);
        let at = contact_sums::GnPoint {
            model,
            off,
            slope,
            dlnl_dc,
            delta_floor,
        };
        let gs = contact_sums::gauss_newton_sums(&self.x[..k], &self.y_raw[..k], c, &law, &at);
        // Rows [g, g·e, h, 1, x]: the baseline block from the totals.
        let t = self.totals;
        let mut ata = [[0.0; 5]; 5];
        let mut atd = [[0.0; 2]; 5];
        for u in 0..3 {
            ata[u][u..3].copy_from_slice(&gs.aa[u][u..3]);
            ata[u][3] = gs.a1[u];
            ata[u][4] = gs.ax[u];
            atd[u] = gs.ad[u];
        }
        ata[3][3] = t[0];
        ata[3][4] = t[1];
        ata[4][4] = t[2];
        atd[3] = gs.d1;
        atd[4] = gs.dx;
        let dtd = [[gs.dd[0][0], gs.dd[0][1]], [gs.dd[0][1], gs.dd[1][1]]];
        let dtr = gs.dr;
        // M⁻¹·(AᵀD) over the free unknowns, with Jacobi scaling.
        let mut m = [[0.0; MAXP]; MAXP];
        let mut scale = [1.0; MAXP];
        for u in 0..nf {
            let d = ata[free[u]][free[u]];
            scale[u] = if d > 0.0 { 1.0 / d.sqrt() } else { 0.0 };
        }
        for u in 0..nf {
            for v in 0..nf {
                let (a0, b0) = (free[u].min(free[v]), free[u].max(free[v]));
                m[u][v] = ata[a0][b0] * scale[u] * scale[v];
            }
            m[u][u] += 1e-13;
        }
        let mut jj = dtd;
        for col in 0..2 {
            let mut rhs = [0.0; MAXP];
            for u in 0..nf {
                rhs[u] = atd[free[u]][col] * scale[u];
            }
            let z = linear::cholesky_solve(&m, &rhs, nf)?;
            for other in 0..2 {
                let mut dot = 0.0;
                for u in 0..nf {
                    dot += atd[free[u]][other] * scale[u] * z[u];
                }
                jj[other][col] -= dot;
            }
        }
        jj[1][0] = jj[0][1];
        Some((jj, dtr))
    }

    /// A copy of the scalar settings with empty data (for building
    /// variants without copying the data vectors).
    fn small_fields(&self) -> Problem {
        Problem {
            x: Vec::new(),
            y: Vec::new(),
            y_raw: Vec::new(),
            totals: [0.0; 6],
            suffix: Vec::new(),
            model: self.model,
            geometry: self.geometry,
            velocity: self.velocity,
            m_cols: self.m_cols,
            model_fixed: self.model_fixed,
            offset_fixed: self.offset_fixed,
            slope_fixed: self.slope_fixed,
            layout: Vec::new(),
            constraints: self.constraints,
            weight_cp: self.weight_cp,
        }
    }

    /// Every `step`-th point (sorted order): a coarse copy for cheap global
    /// scans. Costs scale by about 1/step.
    pub fn decimated(&self, step: usize) -> Problem {
        let step = step.max(1);
        let x: Vec<f64> = self.x.iter().step_by(step).copied().collect();
        let y: Vec<f64> = self.y.iter().step_by(step).copied().collect();
        let totals = range_sums(&x, &y);
        let suffix = if self.needs_suffix() {
            suffix_sums(&x, &y)
        } else {
            Vec::new()
        };
        Problem {
            x,
            y,
            y_raw: self.y_raw.iter().step_by(step).copied().collect(),
            totals,
            suffix,
            layout: self.layout.clone(),
            ..self.small_fields()
        }
    }

    /// The full parameter values implied by a solution: model column values
    /// (3), baseline offset (N) and slope (N/m).
    pub fn unpack(&self, theta: &[f64; MAXP]) -> ([f64; 3], f64, f64) {
        let mut model = [0.0; 3];
        for (j, m) in model.iter_mut().enumerate().take(self.m_cols) {
            if let Some(v) = self.model_fixed[j] {
                *m = v;
            }
        }
        let mut off = self.offset_fixed.unwrap_or(0.0);
        let mut slope = self.slope_fixed.unwrap_or(0.0);
        for (q, l) in self.layout.iter().enumerate() {
            match l {
                Linear::Model(j) => model[*j] = theta[q],
                Linear::Offset => off = theta[q],
                Linear::Slope => slope = theta[q],
            }
        }
        (model, off, slope)
    }

    /// Model force (N, raw units incl. baseline) at tip position `x`.
    pub fn model_force(
        &self,
        x: f64,
        c: f64,
        lambda: f64,
        model: &[f64; 3],
        off: f64,
        slope: f64,
    ) -> f64 {
        let mut f = off + slope * x;
        if x < c {
            let cols = self.columns(c - x, lambda);
            for j in 0..self.m_cols {
                f += model[j] * cols[j];
            }
        }
        f
    }
}

/// Σ [1, x, x², y, x·y, y²] over the points.
pub(crate) fn range_sums(x: &[f64], y: &[f64]) -> [f64; 6] {
    let mut s = [0.0; 6];
    for (&a, &b) in x.iter().zip(y) {
        s[0] += 1.0;
        s[1] += a;
        s[2] += a * a;
        s[3] += b;
        s[4] += a * b;
        s[5] += b * b;
    }
    s
}

/// suffix[i] = Σ_{j≥i} [1, x, x², y, x·y, y²].
fn suffix_sums(x: &[f64], y: &[f64]) -> Vec<[f64; 6]> {
    let mut suffix = vec![[0.0; 6]; x.len() + 1];
    for i in (0..x.len()).rev() {
        let (a, b) = (x[i], y[i]);
        let s = suffix[i + 1];
        suffix[i] = [
            s[0] + 1.0,
            s[1] + a,
            s[2] + a * a,
            s[3] + b,
            s[4] + a * b,
            s[5] + b * b,
        ];
    }
    suffix
}

/// A force law at fixed λ with its constants precomputed (see
/// [`Problem::kernel`]).
#[derive(Debug, Clone, Copy)]
pub struct Kernel {
    model: ModelKind,
    geometry: Geometry,
    hertz: f64,
    ding: f64,
    visc: f64,
    a: f64,
    velocity: f64,
    lambda: f64,
    fast: bool,
}

impl Kernel {
    /// Model columns at indentation `delta` (m, > 0).
    #[inline]
    pub fn columns(&self, delta: f64) -> [f64; 3] {
        if self.fast {
            let s = delta.sqrt();
            match self.model {
                ModelKind::HertzPara => return [self.hertz * delta * s, 0.0, 0.0],
                ModelKind::Ding => {
                    return [self.hertz * delta * s * (1.0 - self.ding * delta), 0.0, 0.0]
                }
                ModelKind::Kvm => {
                    let fd = self.hertz * delta * s * (1.0 - self.ding * delta);
                    return [fd, fd * (-self.a * delta).exp(), self.visc * s];
                }
                _ => {}
            }
        }
        match self.model {
            ModelKind::Kvm => kvm::columns(delta, self.velocity, self.lambda, &self.geometry),
            m => [elastic_shape(m, delta, &self.geometry), 0.0, 0.0],
        }
    }

    /// ∂(columns)/∂δ at `delta` (m, > 0): analytic for Hertz, Ding and KVM
    /// without bottom effect, central differences otherwise.
    #[inline]
    pub fn derivatives(&self, delta: f64) -> [f64; 3] {
        if self.fast && delta > 0.0 {
            let s = delta.sqrt();
            match self.model {
                ModelKind::HertzPara => return [1.5 * self.hertz * s, 0.0, 0.0],
                ModelKind::Ding => {
                    return [self.hertz * s * (1.5 - 2.5 * self.ding * delta), 0.0, 0.0]
                }
                ModelKind::Kvm => {
                    let fd = self.hertz * delta * s * (1.0 - self.ding * delta);
                    let fdp = self.hertz * s * (1.5 - 2.5 * self.ding * delta);
                    let e = (-self.a * delta).exp();
                    return [fdp, (fdp - self.a * fd) * e, 0.5 * self.visc / s];
                }
                _ => {}
            }
        }
        let h = (1e-6 * delta).max(1e-15);
        let lo = (delta - h).max(0.0);
        let (u, v) = (self.columns(delta + h), self.columns(lo));
        let w = delta + h - lo;
        [(u[0] - v[0]) / w, (u[1] - v[1]) / w, (u[2] - v[2]) / w]
    }

    /// Columns and their δ-derivatives together (one square root, one
    /// exponential), for `delta` > 0.
    #[inline]
    pub fn columns_and_derivatives(&self, delta: f64) -> ([f64; 3], [f64; 3]) {
        if self.fast && delta > 0.0 {
            let s = delta.sqrt();
            match self.model {
                ModelKind::HertzPara => {
                    return (
                        [self.hertz * delta * s, 0.0, 0.0],
                        [1.5 * self.hertz * s, 0.0, 0.0],
                    );
                }
                ModelKind::Ding => {
                    let hs = self.hertz * s;
                    return (
                        [hs * delta * (1.0 - self.ding * delta), 0.0, 0.0],
                        [hs * (1.5 - 2.5 * self.ding * delta), 0.0, 0.0],
                    );
                }
                ModelKind::Kvm => {
                    let hs = self.hertz * s;
                    let fd = hs * delta * (1.0 - self.ding * delta);
                    let fdp = hs * (1.5 - 2.5 * self.ding * delta);
                    let e = (-self.a * delta).exp();
                    return (
                        [fd, fd * e, self.visc * s],
                        [fdp, (fdp - self.a * fd) * e, 0.5 * self.visc / s],
                    );
                }
                _ => {}
            }
        }
        (self.columns(delta), self.derivatives(delta))
    }

    /// ∂(columns)/∂λ at `delta` given the columns there: only the Maxwell
    /// column depends on λ, ∂(F_D·e^{−α1δ/(vλ)})/∂λ = col₁·α1·δ/(v·λ²).
    #[inline]
    pub fn lambda_derivative(&self, delta: f64, cols: &[f64; 3]) -> [f64; 3] {
        [0.0, cols[1] * self.a * delta / self.lambda, 0.0]
    }
}
