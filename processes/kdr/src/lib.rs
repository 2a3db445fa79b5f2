//! Kernel dimension reduction (Fukumizu, Bach & Jordan, JMLR 2004 / Ann. Stat. 2009), as used
//! by Morimoto et al. (ICRA 2008, Sec. III-A), with gradient-based KDR (Fukumizu & Leng, JASA
//! 2014), a seeded random-projection baseline and a cross-validated choice of the dimension.
//!
//! # The problem
//! Given samples x_i ∈ R^M (optionally with pass-through inputs u_i ∈ R^p that are kept as they
//! are, like the policy output u of the paper's eq. 1) and responses y_i ∈ R^q, find B ∈ R^{M×d},
//! BᵀB = I, such that y is explained by z = [Bᵀx, u] as well as by [x, u]. KDR minimises
//!
//! J(B) = Tr[ K_Y^c (K_Z^c + N·ε·I)^{-1} ]       (paper eq. 6)
//!
//! with centred Gram matrices K^c = H K H, H = I − 11ᵀ/N (eq. 7).
//!
//! # Kernel convention
//! Gaussian kernels k(a, b) = exp(−‖a − b‖² / (2 s²)) — the paper's eq. 8 — for Z and for Y. A
//! width `s` given by the user always means this `s`.
//!
//! # Defaults
//! * Inputs standardised (each column of X, U and Y to zero mean and unit variance) unless
//!   [`KdrOptions::standardize`] is false. B is then a basis in the standardised coordinates;
//!   [`Standardizer`] maps raw data there.
//! * Widths by the median heuristic: s_x = 0.5 × the median pairwise distance of the
//!   standardised X × √(d/M) (√(d/M): the typical distance after projecting to d of M
//!   dimensions; 0.5: [`SIGMA_X_FACTOR`]), s_y = median pairwise distance of Y.
//! * ε = 1e-3 (chosen here; N·ε = 0.2 at N = 200).
//!
//! # Optimisation
//! Steepest descent on the Stiefel manifold: the Euclidean gradient (analytic, [`gradient`]) is
//! projected to the tangent space at B, a backtracking (Armijo) line search picks the step, and
//! the QR retraction returns to the manifold. The kernel width is annealed from
//! [`KdrOptions::anneal_start`]·s_x down to s_x; the objective never increases across accepted
//! steps at a fixed width. Several restarts (random orthonormal, and gKDR) keep the best.

#![deny(missing_docs)]

use nalgebra::{DMatrix, DVector};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

pub mod dense;
pub mod dimension;
#[cfg(feature = "fixture")]
pub mod fixture;
pub mod lowrank;

/// Errors: bad input never produces a B.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum KdrError {
    /// A value is NaN or infinite.
    #[error("{what} has a non-finite value at row {row}, column {col}")]
    NonFinite {
        /// Which matrix.
        what: &'static str,
        /// Row (0-based).
        row: usize,
        /// Column (0-based).
        col: usize,
    },
    /// Too few samples for the dimension.
    #[error("{n} samples are too few for d = {d} (need at least 2·d and 4)")]
    TooFewSamples {
        /// Samples.
        n: usize,
        /// Dimension.
        d: usize,
    },
    /// X and Y (or U) have different numbers of rows.
    #[error("row counts differ: X has {x}, {other_name} has {other}")]
    RowMismatch {
        /// X rows.
        x: usize,
        /// The other matrix.
        other_name: &'static str,
        /// Its rows.
        other: usize,
    },
    /// A column does not vary (standardising would divide by zero).
    #[error("{what} column {col} is constant")]
    ConstantColumn {
        /// Which matrix.
        what: &'static str,
        /// Column.
        col: usize,
    },
    /// d is zero or larger than the input dimension.
    #[error("d = {d} must be between 1 and the input dimension M = {m}")]
    BadDimension {
        /// Requested d.
        d: usize,
        /// Input dimension.
        m: usize,
    },
    /// The data set is empty.
    #[error("{0} is empty")]
    Empty(&'static str),
    /// An option is out of range.
    #[error("invalid option: {0}")]
    BadOption(String),
}

/// Which estimator to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// The iterative KDR of eq. 6 on the Stiefel manifold.
    Kdr,
    /// Gradient-based KDR (closed form, eigenvectors).
    Gkdr,
}

/// Options of a fit. Defaults: see the crate docs.
#[derive(Debug, Clone, PartialEq)]
pub struct KdrOptions {
    /// Feature dimension d.
    pub dim: usize,
    /// Estimator.
    pub method: Method,
    /// Kernel width on Z (eq. 8's s); `None`: median heuristic.
    pub sigma_x: Option<f64>,
    /// Kernel width on Y; `None`: median heuristic.
    pub sigma_y: Option<f64>,
    /// Regularisation ε (eq. 6).
    pub eps: f64,
    /// Random restarts (besides the gKDR start).
    pub restarts: usize,
    /// How many starts, the best by J after the first (widest) annealing stage, go on through
    /// the later stages; the best of them by the final J is the answer (1: only the best;
    /// at least 1). The wide stage's ranking can differ from the final one.
    pub finalists: usize,
    /// Seed of the random starts.
    pub seed: u64,
    /// Standardise inputs.
    pub standardize: bool,
    /// Iterations per annealing stage, at most.
    pub max_iter: usize,
    /// Annealing: the first stage's width is this many times the final one (1: no annealing).
    pub anneal_start: f64,
    /// Number of annealing stages.
    pub anneal_stages: usize,
    /// Convergence: stop a stage when the relative decrease of J is below this.
    pub tol: f64,
    /// Use the low-rank (incomplete Cholesky) route for N at or above this (0: never).
    pub lowrank_from: usize,
    /// The low-rank route's largest number of landmarks; `None`: [`lowrank::default_rank`]
    /// (⌈√(10 N)⌉).
    pub lowrank_max_rank: Option<usize>,
}

impl Default for KdrOptions {
    fn default() -> Self {
        Self {
            dim: 1,
            method: Method::Kdr,
            sigma_x: None,
            sigma_y: None,
            eps: 1e-3,
            restarts: 2,
            finalists: 1,
            seed: 0,
            standardize: true,
            max_iter: 60,
            anneal_start: 3.0,
            anneal_stages: 3,
            tol: 1e-6,
            lowrank_from: 1000,
            lowrank_max_rank: None,
        }
    }
}

/// Column means and scales; maps raw data to the standardised coordinates B lives in.
#[derive(Debug, Clone, PartialEq)]
pub struct Standardizer {
    /// Column means.
    pub mean: Vec<f64>,
    /// Column standard deviations (1 where standardising is off).
    pub scale: Vec<f64>,
}

impl Standardizer {
    /// Fits to the columns of `m` (`what` names it in errors). `standardize = false` gives the
    /// identity map.
    pub fn fit(m: &DMatrix<f64>, what: &'static str, standardize: bool) -> Result<Self, KdrError> {
        let n = m.nrows() as f64;
        let mut mean = vec![0.0; m.ncols()];
        let mut scale = vec![1.0; m.ncols()];
        for c in 0..m.ncols() {
            let col = m.column(c);
            let mu = col.sum() / n;
            let var = col.iter().map(|v| (v - mu).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
            if var.sqrt() <= 1e-12 * (1.0 + mu.abs()) {
                return Err(KdrError::ConstantColumn { what, col: c });
            }
            if standardize {
                mean[c] = mu;
                scale[c] = var.sqrt();
            }
        }
        Ok(Self { mean, scale })
    }

    /// Applies the map to `m`.
    pub fn apply(&self, m: &DMatrix<f64>) -> DMatrix<f64> {
        let mut out = m.clone();
        for c in 0..m.ncols() {
            for r in 0..m.nrows() {
                out[(r, c)] = (m[(r, c)] - self.mean[c]) / self.scale[c];
            }
        }
        out
    }

    /// Applies the map to one row.
    pub fn apply_row(&self, x: &[f64]) -> Vec<f64> {
        x.iter()
            .enumerate()
            .map(|(c, v)| (v - self.mean[c]) / self.scale[c])
            .collect()
    }
}

/// The result of a fit.
#[derive(Debug, Clone)]
pub struct KdrFit {
    /// The projection, M×d, BᵀB = I, in standardised coordinates.
    pub b: DMatrix<f64>,
    /// J(B) at the final width.
    pub objective: f64,
    /// Kernel width on Z used at the end.
    pub sigma_x: f64,
    /// Kernel width on Y.
    pub sigma_y: f64,
    /// The input map (apply it to raw x before projecting).
    pub x_map: Standardizer,
    /// Objective after every accepted step of the best run, at the final width's stage only.
    pub trace: Vec<f64>,
    /// Iterations run in total (all stages and restarts).
    pub iterations: usize,
}

impl KdrFit {
    /// Features z = Bᵀ·standardise(x) of raw rows `x` (N×M).
    pub fn transform(&self, x: &DMatrix<f64>) -> DMatrix<f64> {
        self.x_map.apply(x) * &self.b
    }
}

fn check_finite(m: &DMatrix<f64>, what: &'static str) -> Result<(), KdrError> {
    for c in 0..m.ncols() {
        for r in 0..m.nrows() {
            if !m[(r, c)].is_finite() {
                return Err(KdrError::NonFinite {
                    what,
                    row: r,
                    col: c,
                });
            }
        }
    }
    Ok(())
}

/// Validates a data set for a d-dimensional fit.
pub fn validate(
    x: &DMatrix<f64>,
    y: &DMatrix<f64>,
    u: Option<&DMatrix<f64>>,
    d: usize,
) -> Result<(), KdrError> {
    if x.nrows() == 0 || x.ncols() == 0 {
        return Err(KdrError::Empty("X"));
    }
    if y.nrows() == 0 || y.ncols() == 0 {
        return Err(KdrError::Empty("Y"));
    }
    if y.nrows() != x.nrows() {
        return Err(KdrError::RowMismatch {
            x: x.nrows(),
            other_name: "Y",
            other: y.nrows(),
        });
    }
    if let Some(u) = u {
        if u.nrows() != x.nrows() {
            return Err(KdrError::RowMismatch {
                x: x.nrows(),
                other_name: "U",
                other: u.nrows(),
            });
        }
        check_finite(u, "U")?;
    }
    check_finite(x, "X")?;
    check_finite(y, "Y")?;
    if d == 0 || d > x.ncols() {
        return Err(KdrError::BadDimension { d, m: x.ncols() });
    }
    if x.nrows() < (2 * d).max(4) {
        return Err(KdrError::TooFewSamples { n: x.nrows(), d });
    }
    Ok(())
}

/// Squared pairwise distances of the rows of `z`.
pub(crate) fn sq_dists(z: &DMatrix<f64>) -> DMatrix<f64> {
    let n = z.nrows();
    let mut d = DMatrix::zeros(n, n);
    for i in 0..n {
        for j in (i + 1)..n {
            let mut s = 0.0;
            for c in 0..z.ncols() {
                let t = z[(i, c)] - z[(j, c)];
                s += t * t;
            }
            d[(i, j)] = s;
            d[(j, i)] = s;
        }
    }
    d
}

/// Median of the pairwise distances of the rows of `z` (the median heuristic).
pub fn median_distance(z: &DMatrix<f64>) -> f64 {
    let d = sq_dists(z);
    let n = z.nrows();
    let mut v: Vec<f64> = Vec::with_capacity(n * (n - 1) / 2);
    for i in 0..n {
        for j in (i + 1)..n {
            v.push(d[(i, j)].sqrt());
        }
    }
    if v.is_empty() {
        return 1.0;
    }
    // The element a full sort would put at len/2, found by selection (O(N²), not O(N² log N)).
    let mid = v.len() / 2;
    let m = *v.select_nth_unstable_by(mid, |a, b| a.total_cmp(b)).1;
    if m > 0.0 {
        m
    } else {
        1.0
    }
}

/// The median-heuristic width on Z is this fraction of the projected median distance: on
/// synthetic central-subspace problems (N = 200, M = 10, d = 2) 0.5 halves the subspace error
/// of 1.0 (research/src/bin/kdrsweep.rs; chosen here).
pub const SIGMA_X_FACTOR: f64 = 0.5;

/// gKDR's width per round as a fraction of the round's median distance (chosen here, see
/// research/src/bin/kdrgsweep.rs).
pub const GKDR_SIGMA_FACTOR: f64 = 1.0;

/// Rows the low-rank route's gKDR start uses at most (chosen here: at N = 1000 the start then
/// costs ~0.1 s instead of ~0.5 s, and the descent finds the same subspace).
pub const GKDR_START_SAMPLES: usize = 500;

/// gKDR's regularisation ε (chosen here: research/src/bin/kdrgsweep.rs, best of 1e-6..1e-3 on N = 200,
/// M = 10 synthetic problems).
pub const GKDR_EPS: f64 = 1e-4;

/// Gaussian Gram matrix exp(−D/(2s²)) of squared distances `d2`.
pub(crate) fn gram(d2: &DMatrix<f64>, s: f64) -> DMatrix<f64> {
    let c = -0.5 / (s * s);
    d2.map(|v| (c * v).exp())
}

/// The fixed parts of an objective: the data, the centred K_Y and the width on Z.
///
/// K_Y^c enters only through a factor F (N×r, K_Y^c = F Fᵀ to a relative 1e-8, from the
/// incomplete Cholesky of K_Y with centred columns), so every solve has r right-hand sides
/// instead of N: J = Tr[Fᵀ R F] and R K_Y^c R = (RF)(RF)ᵀ.
pub struct Objective {
    x: DMatrix<f64>,
    u_d2: Option<DMatrix<f64>>,
    f: DMatrix<f64>,
    sigma_x: f64,
    eps: f64,
    /// Scratch reused by every evaluation (an evaluation allocates nothing N×N).
    work: std::cell::RefCell<Workspace>,
}

/// The buffers of one evaluation of the exact objective.
struct Workspace {
    /// Z = X·B, row-major N×d.
    z: Vec<f64>,
    /// The lower triangle of K_Z (column-major N×N; only i ≥ j is kept up to date).
    k: DMatrix<f64>,
    /// The lower triangle of K_Z^c + NεI, factorised in place ([`dense`]).
    a: DMatrix<f64>,
    /// R·F (N×r), solved in place.
    rf: DMatrix<f64>,
    /// Q = H·R·F, row-major N×r (its rows' dot products are H R K_Y^c R H).
    q: Vec<f64>,
    /// Row sums of K_Z.
    sums: Vec<f64>,
    /// L·X·B, row-major N×d.
    lz: Vec<f64>,
}

/// An objective on the Stiefel manifold: J(B) and its Euclidean gradient.
pub trait ObjectiveFn {
    /// J(B).
    fn value(&self, b: &DMatrix<f64>) -> f64;
    /// J(B) and ∂J/∂B.
    fn value_and_gradient(&self, b: &DMatrix<f64>) -> (f64, DMatrix<f64>);
}

impl ObjectiveFn for Objective {
    fn value(&self, b: &DMatrix<f64>) -> f64 {
        Objective::value(self, b)
    }
    fn value_and_gradient(&self, b: &DMatrix<f64>) -> (f64, DMatrix<f64>) {
        Objective::value_and_gradient(self, b)
    }
}

impl Objective {
    /// Objective for standardised `x` (N×M), pass-through `u`, response `y`, widths, ε.
    pub fn new(
        x: DMatrix<f64>,
        u: Option<&DMatrix<f64>>,
        y: &DMatrix<f64>,
        sigma_x: f64,
        sigma_y: f64,
        eps: f64,
    ) -> Self {
        let f = lowrank::center_columns(&lowrank::incomplete_cholesky_tol(
            y,
            None,
            sigma_y,
            1e-8,
            y.nrows(),
        ));
        let n = x.nrows();
        let r = f.ncols();
        let work = Workspace {
            z: Vec::new(),
            k: DMatrix::zeros(n, n),
            a: DMatrix::zeros(n, n),
            rf: DMatrix::zeros(n, r),
            q: vec![0.0; n * r],
            sums: vec![0.0; n],
            lz: Vec::new(),
        };
        Self {
            x,
            u_d2: u.map(sq_dists),
            f,
            sigma_x,
            eps,
            work: std::cell::RefCell::new(work),
        }
    }

    /// Fills Z = XB, the lower triangle of K_Z and its row sums; returns the factorised
    /// K_Z^c + NεI in `w.a`, with R·F solved into `w.rf`; false when it is not positive
    /// definite.
    fn factor(&self, b: &DMatrix<f64>, w: &mut Workspace) -> bool {
        let n = self.x.nrows();
        let d = b.ncols();
        let zc = &self.x * b;
        w.z.clear();
        w.z.extend((0..n * d).map(|k| zc[(k / d, k % d)]));
        let c = -0.5 / (self.sigma_x * self.sigma_x);
        w.sums.iter_mut().for_each(|v| *v = 0.0);
        // The lower triangle, column by column (contiguous in column-major storage): one exp
        // per pair.
        for j in 0..n {
            let zj = &w.z[j * d..(j + 1) * d];
            let col = &mut w.k.as_mut_slice()[j * n..(j + 1) * n];
            col[j] = 1.0;
            let mut sj = 1.0;
            for i in (j + 1)..n {
                let zi = &w.z[i * d..(i + 1) * d];
                let mut s2 = 0.0;
                for (a, b) in zi.iter().zip(zj) {
                    let t = a - b;
                    s2 += t * t;
                }
                if let Some(u) = &self.u_d2 {
                    s2 += u[(i, j)];
                }
                let v = (c * s2).exp();
                col[i] = v;
                sj += v;
                w.sums[i] += v;
            }
            w.sums[j] += sj;
        }
        // H K H + NεI on the lower triangle (K symmetric: row means = column means).
        let nf = n as f64;
        let all = w.sums.iter().sum::<f64>() / (nf * nf);
        let ridge = nf * self.eps;
        let a = &mut w.a;
        for j in 0..n {
            let mj = w.sums[j] / nf;
            let kc = &w.k.as_slice()[j * n..(j + 1) * n];
            let ac = &mut a.as_mut_slice()[j * n..(j + 1) * n];
            for i in j..n {
                ac[i] = kc[i] - w.sums[i] / nf - mj + all;
            }
            ac[j] += ridge;
        }
        if !dense::cholesky_in_place(a.as_mut_slice(), n) {
            return false;
        }
        w.rf.copy_from(&self.f);
        let r = w.rf.ncols();
        dense::cholesky_solve_in_place(a.as_slice(), n, w.rf.as_mut_slice(), r);
        true
    }

    /// J(B) (eq. 6).
    pub fn value(&self, b: &DMatrix<f64>) -> f64 {
        let mut w = self.work.borrow_mut();
        let w = &mut *w;
        if self.factor(b, w) {
            self.f.dot(&w.rf)
        } else {
            f64::INFINITY
        }
    }

    /// J(B) and its Euclidean gradient ∂J/∂B (M×d).
    pub fn value_and_gradient(&self, b: &DMatrix<f64>) -> (f64, DMatrix<f64>) {
        let mut w = self.work.borrow_mut();
        let w = &mut *w;
        if !self.factor(b, w) {
            return (f64::INFINITY, DMatrix::zeros(b.nrows(), b.ncols()));
        }
        // J = Tr[Fᵀ R F].
        let j = self.f.dot(&w.rf);
        // dJ = −Tr[H G H dK] with G = R K_Y^c R = (RF)(RF)ᵀ, so H G H = Q Qᵀ, Q = H R F;
        // dK_ij = −K_ij/σ² · d_ij d_ijᵀ B dB ⇒ ∂J/∂B = (2/σ²) Xᵀ L X B, L the Laplacian of
        // W = (Q Qᵀ) ∘ K, and (L X B)_i = Σ_j W_ij (z_i − z_j): W's diagonal drops out.
        let n = self.x.nrows();
        let r = w.rf.ncols();
        let d = b.ncols();
        for c in 0..r {
            let col = w.rf.column(c);
            let m = col.sum() / n as f64;
            for (i, v) in col.iter().enumerate() {
                w.q[i * r + c] = v - m;
            }
        }
        w.lz.clear();
        w.lz.resize(n * d, 0.0);
        for jx in 0..n {
            let qj = &w.q[jx * r..(jx + 1) * r];
            let kc = &w.k.as_slice()[jx * n..(jx + 1) * n];
            for ix in (jx + 1)..n {
                let qi = &w.q[ix * r..(ix + 1) * r];
                let g: f64 = qi.iter().zip(qj).map(|(a, b)| a * b).sum();
                let wij = g * kc[ix];
                for c in 0..d {
                    let t = wij * (w.z[ix * d + c] - w.z[jx * d + c]);
                    w.lz[ix * d + c] += t;
                    w.lz[jx * d + c] -= t;
                }
            }
        }
        let lz = DMatrix::from_row_slice(n, d, &w.lz);
        (
            j,
            (self.x.transpose() * lz) * (2.0 / (self.sigma_x * self.sigma_x)),
        )
    }
}

/// The Euclidean gradient of J at `b` (exposed for the finite-difference test).
pub fn gradient(obj: &Objective, b: &DMatrix<f64>) -> DMatrix<f64> {
    obj.value_and_gradient(b).1
}

/// QR retraction: the Q factor of `a` with a positive-diagonal R (so it is unique).
pub fn orthonormalize(a: &DMatrix<f64>) -> DMatrix<f64> {
    let qr = a.clone().qr();
    let mut q = qr.q();
    let r = qr.r();
    for c in 0..q.ncols() {
        if r[(c, c)] < 0.0 {
            let mut col = q.column_mut(c);
            col *= -1.0;
        }
    }
    q
}

/// A random M×d matrix with orthonormal columns (Gaussian, then QR), seeded.
pub fn random_projection(m: usize, d: usize, seed: u64) -> DMatrix<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let a = DMatrix::from_fn(m, d, |_, _| StandardNormal.sample(&mut rng));
    orthonormalize(&a)
}

/// Tangent-space projection of a Euclidean gradient at `b` on the Stiefel manifold.
fn tangent(b: &DMatrix<f64>, g: &DMatrix<f64>) -> DMatrix<f64> {
    let btg = b.transpose() * g;
    let sym = (&btg + btg.transpose()) * 0.5;
    g - b * sym
}

/// Minimises `obj` from `b0` on the Stiefel manifold (projected gradient, Armijo
/// backtracking, QR retraction); returns (B, J, accepted-step trace, iterations). J never
/// increases across accepted steps.
pub fn descend(
    obj: &impl ObjectiveFn,
    b0: DMatrix<f64>,
    max_iter: usize,
    tol: f64,
) -> (DMatrix<f64>, f64, Vec<f64>, usize) {
    let mut b = b0;
    let (mut j, mut g) = obj.value_and_gradient(&b);
    let mut trace = vec![j];
    let mut step = 0.5;
    let mut iters = 0;
    let mut small = 0;
    // The previous iterate and its tangent gradient, for the Barzilai–Borwein step.
    let mut prev: Option<(DMatrix<f64>, DMatrix<f64>)> = None;
    for _ in 0..max_iter {
        iters += 1;
        let xi = tangent(&b, &g);
        let gn2 = xi.norm_squared();
        if gn2.sqrt() < 1e-10 {
            break;
        }
        // Backtracking: the step is relative to the gradient's size. The first trial is the
        // Barzilai–Borwein step α = ⟨s, s⟩/⟨s, y⟩ (s = B − B_prev, y = ξ − ξ_prev: a
        // curvature estimate, so the first trial is usually accepted and the descent is far
        // faster than with a remembered step; Wen & Yin 2013 use it on the Stiefel manifold),
        // at most one unit of relative step.
        let scale = 1.0 / gn2.sqrt();
        let bb = prev.as_ref().and_then(|(bp, xp)| {
            let s = &b - bp;
            let yv = &xi - xp;
            let sy = s.dot(&yv);
            (sy > 0.0).then(|| s.norm_squared() / sy)
        });
        let mut t = match bb {
            Some(alpha) => (alpha / scale).min(1.0),
            None => step * 2.0,
        };
        let mut accepted = None;
        for trial in 0..20 {
            let cand = orthonormalize(&(&b - &xi * (t * scale)));
            // The first trial (usually accepted) computes the gradient with the value: one
            // factorisation instead of two per iteration.
            let (jc, gc) = if trial == 0 {
                let (v, gr) = obj.value_and_gradient(&cand);
                (v, Some(gr))
            } else {
                (obj.value(&cand), None)
            };
            if jc <= j - 1e-4 * t * scale * gn2 {
                accepted = Some((cand, jc, gc));
                break;
            }
            t *= 0.5;
        }
        let Some((bn, jn, gn)) = accepted else {
            break;
        };
        step = t;
        let rel = (j - jn) / j.abs().max(1e-300);
        prev = Some((b, xi));
        b = bn;
        let (jv, gv) = match gn {
            Some(gr) => (jn, gr),
            None => obj.value_and_gradient(&b),
        };
        j = jv;
        g = gv;
        trace.push(j);
        if rel < tol {
            small += 1;
            if small >= 2 {
                break;
            }
        } else {
            small = 0;
        }
    }
    (b, j, trace, iters)
}

/// gKDR-i (Fukumizu & Leng 2014, Sec. 3.3): gKDR repeated while the dimension shrinks
/// geometrically from M to d, each round re-estimating the gradients on the data projected to
/// the previous round's subspace (the kernel regression is far better conditioned in fewer
/// dimensions). `sigma_mult` scales the median-heuristic width of each round.
pub fn gkdr_iterative(
    x: &DMatrix<f64>,
    y: &DMatrix<f64>,
    d: usize,
    sigma_mult: f64,
    sigma_y: f64,
    eps: f64,
) -> DMatrix<f64> {
    let m = x.ncols();
    let mut basis = DMatrix::<f64>::identity(m, m);
    let mut cur = m;
    while cur > d {
        let next = ((cur as f64 * 0.6).floor() as usize).max(d);
        let xp = x * &basis;
        let s = median_distance(&xp) * sigma_mult;
        let b = gkdr_standardized(&xp, y, next, s, sigma_y, eps);
        basis = orthonormalize(&(&basis * b));
        cur = next;
    }
    basis
}

/// Gradient-based KDR on standardised data: top-d eigenvectors of
/// M = (1/N) Σ_i ∇k(x_i)ᵀ (G_X + NεI)⁻¹ G_Y (G_X + NεI)⁻¹ ∇k(x_i) (Fukumizu & Leng 2014),
/// with a Gaussian kernel of width `sigma_x` on the full X.
pub fn gkdr_standardized(
    x: &DMatrix<f64>,
    y: &DMatrix<f64>,
    d: usize,
    sigma_x: f64,
    sigma_y: f64,
    eps: f64,
) -> DMatrix<f64> {
    let n = x.nrows();
    let m = x.ncols();
    let gx = gram(&sq_dists(x), sigma_x);
    let mut a = gx.clone();
    for i in 0..n {
        a[(i, i)] += n as f64 * eps;
    }
    // (G_X + NεI)⁻¹ G_Y (G_X + NεI)⁻¹ = C Cᵀ with C = (G_X + NεI)⁻¹ L_Y and G_Y ≈ L_Y L_Yᵀ
    // (pivoted incomplete Cholesky to a relative 1e-10: exact to rounding, rank r ≪ N for a
    // low-dimensional Y), so Σ_i Ξ_i F Ξ_iᵀ = Σ_i (Ξ_i C)(Ξ_i C)ᵀ costs O(N² M r), not O(N³ M).
    let ly = lowrank::incomplete_cholesky_tol(y, None, sigma_y, 1e-10, n);
    if !dense::cholesky_in_place(a.as_mut_slice(), n) {
        return random_projection(m, d, 0);
    }
    let mut c = ly;
    let r = c.ncols();
    dense::cholesky_solve_in_place(a.as_slice(), n, c.as_mut_slice(), r);
    // ∇_x k(x_j, x)|x_i = k(x_j, x_i)(x_j − x_i)/σ²: Ξ_i = (Xᵀ − x_i 1ᵀ) diag(k_i)/σ², so
    // Ξ_i C = (Xᵀ diag(k_i) C − x_i (k_iᵀ C))/σ². The first terms of all i come from one
    // product: with W (N × M·r), W[j, a·M + m] = x_jm c_ja, column i of Wᵀ G_X is
    // Xᵀ diag(k_i) C laid out column-major M×r (one dgemm instead of N small ones).
    let s2 = sigma_x * sigma_x;
    let kc = &gx * &c;
    let w = DMatrix::from_fn(n, m * r, |j, col| x[(j, col % m)] * c[(j, col / m)]);
    let t = w.transpose() * &gx;
    let mut acc = DMatrix::<f64>::zeros(m, m);
    let mut xic = DMatrix::<f64>::zeros(m, r);
    for i in 0..n {
        xic.copy_from_slice(t.column(i).as_slice());
        for k in 0..r {
            let wk = kc[(i, k)];
            for cc in 0..m {
                xic[(cc, k)] = (xic[(cc, k)] - x[(i, cc)] * wk) / s2;
            }
        }
        acc.gemm(1.0, &xic, &xic.transpose(), 1.0);
    }
    acc /= n as f64;
    let sym = (&acc + acc.transpose()) * 0.5;
    let eig = nalgebra::SymmetricEigen::new(sym);
    let mut idx: Vec<usize> = (0..m).collect();
    idx.sort_by(|&p, &q| eig.eigenvalues[q].total_cmp(&eig.eigenvalues[p]));
    let b = DMatrix::from_fn(m, d, |r, c| eig.eigenvectors[(r, idx[c])]);
    orthonormalize(&b)
}

/// Width multipliers of gKDR-i tried by [`gkdr_cross_validated`] (chosen here).
pub const GKDR_CV_SIGMAS: [f64; 5] = [0.5, 0.7, 1.0, 1.4, 2.0];
/// Regularisations tried by [`gkdr_cross_validated`] (chosen here).
pub const GKDR_CV_EPS: [f64; 3] = [1e-5, 1e-4, 1e-3];

/// gKDR-i with its width multiplier and ε chosen per data set, as Fukumizu & Leng advise, by
/// cross-validation: each candidate of [`GKDR_CV_SIGMAS`] × [`GKDR_CV_EPS`] gives a B, scored by
/// the K-fold kernel-ridge R² of `y` from Bᵀx ([`dimension::cv_r2`]); the best B wins (ties:
/// the first). `x`, `y` standardised.
pub fn gkdr_cross_validated(
    x: &DMatrix<f64>,
    y: &DMatrix<f64>,
    d: usize,
    sigma_y: f64,
) -> DMatrix<f64> {
    let mut best: Option<(f64, DMatrix<f64>)> = None;
    for &sm in &GKDR_CV_SIGMAS {
        for &eps in &GKDR_CV_EPS {
            let b = gkdr_iterative(x, y, d, sm, sigma_y, eps);
            let z = x * &b;
            let score = dimension::cv_r2(y, |tr, te| -> Result<_, KdrError> {
                Ok((z.select_rows(tr), z.select_rows(te)))
            })
            .unwrap_or(f64::NEG_INFINITY);
            if best.as_ref().is_none_or(|(s, _)| score > *s) {
                best = Some((score, b));
            }
        }
    }
    best.map_or_else(
        || gkdr_iterative(x, y, d, GKDR_SIGMA_FACTOR, sigma_y, GKDR_EPS),
        |(_, b)| b,
    )
}

/// Fits B to raw `x` (N×M), optional pass-through `u` (N×p) and response `y` (N×q).
pub fn fit(
    x: &DMatrix<f64>,
    y: &DMatrix<f64>,
    u: Option<&DMatrix<f64>>,
    opts: &KdrOptions,
) -> Result<KdrFit, KdrError> {
    validate(x, y, u, opts.dim)?;
    if !(opts.eps.is_finite() && opts.eps > 0.0) {
        return Err(KdrError::BadOption(format!(
            "eps = {} must be positive",
            opts.eps
        )));
    }
    for (name, s) in [("sigma_x", opts.sigma_x), ("sigma_y", opts.sigma_y)] {
        if let Some(s) = s {
            if !(s.is_finite() && s > 0.0) {
                return Err(KdrError::BadOption(format!(
                    "{name} = {s} must be positive"
                )));
            }
        }
    }
    let d = opts.dim;
    let m = x.ncols();
    let x_map = Standardizer::fit(x, "X", opts.standardize)?;
    let y_map = Standardizer::fit(y, "Y", opts.standardize)?;
    let xs = x_map.apply(x);
    let ys = y_map.apply(y);
    let us = match u {
        Some(u) => Some(Standardizer::fit(u, "U", opts.standardize)?.apply(u)),
        None => None,
    };
    let med_x = median_distance(&xs);
    let sigma_x = opts
        .sigma_x
        .unwrap_or(SIGMA_X_FACTOR * med_x * (d as f64 / m as f64).sqrt());
    let sigma_y = opts.sigma_y.unwrap_or_else(|| median_distance(&ys));
    let eps = opts.eps;
    let lowrank = opts.lowrank_from > 0 && x.nrows() >= opts.lowrank_from;
    // The low-rank route starts from gKDR on an evenly spaced subset of at most
    // GKDR_START_SAMPLES rows: gKDR is O(N² M r) and only has to find the basin.
    let (gx, gy) = if lowrank && xs.nrows() > GKDR_START_SAMPLES && opts.method == Method::Kdr {
        let step = xs.nrows() as f64 / GKDR_START_SAMPLES as f64;
        let rows: Vec<usize> = (0..GKDR_START_SAMPLES)
            .map(|i| (i as f64 * step) as usize)
            .collect();
        (xs.select_rows(&rows), ys.select_rows(&rows))
    } else {
        (xs.clone(), ys.clone())
    };
    let g0 = match opts.sigma_x {
        Some(s) => gkdr_standardized(&gx, &gy, d, s, sigma_y, eps),
        // gKDR as the answer: its width and ε by cross-validation; as KDR's start: the
        // defaults (the descent refines it anyway, and CV costs ~15 gKDR runs).
        None if opts.method == Method::Gkdr => gkdr_cross_validated(&gx, &gy, d, sigma_y),
        None => gkdr_iterative(&gx, &gy, d, GKDR_SIGMA_FACTOR, sigma_y, GKDR_EPS),
    };
    if opts.method == Method::Gkdr || d == m {
        let obj = Objective::new(xs, us.as_ref(), &ys, sigma_x, sigma_y, eps);
        let j = obj.value(&g0);
        return Ok(KdrFit {
            b: g0,
            objective: j,
            sigma_x,
            sigma_y,
            x_map,
            trace: vec![j],
            iterations: 0,
        });
    }
    let mut starts = vec![g0];
    for r in 0..opts.restarts {
        starts.push(random_projection(
            m,
            d,
            opts.seed.wrapping_mul(7919).wrapping_add(r as u64),
        ));
    }
    let stages = opts.anneal_stages.max(1);
    let width = |st: usize| {
        let frac = if stages == 1 {
            1.0
        } else {
            st as f64 / (stages - 1) as f64
        };
        sigma_x * opts.anneal_start.max(1.0).powf(1.0 - frac)
    };
    // Early (wide) stages only find the basin: a third of the iterations each. Every start
    // runs the first stage; only the `finalists` best of them go on through the narrower ones
    // (the later stages cost the most; the wide objective usually ranks the starts as the
    // final one does, but not always: docs/KDR.md).
    let early_iter = (opts.max_iter / 3).max(1);
    let run = |b: DMatrix<f64>, st: usize| {
        let s = width(st);
        let it = if st + 1 == stages {
            opts.max_iter
        } else {
            early_iter
        };
        if lowrank {
            let obj = lowrank::LowRankObjective::new(xs.clone(), us.as_ref(), &ys, s, sigma_y, eps)
                .with_max_rank(
                    opts.lowrank_max_rank
                        .unwrap_or_else(|| lowrank::default_rank(xs.nrows())),
                );
            descend(&obj, b, it, opts.tol)
        } else {
            let obj = Objective::new(xs.clone(), us.as_ref(), &ys, s, sigma_y, eps);
            descend(&obj, b, it, opts.tol)
        }
    };
    let mut total_iters = 0;
    let mut first: Vec<(DMatrix<f64>, f64, Vec<f64>)> = Vec::with_capacity(starts.len());
    for b0 in starts {
        let (bn, j, trace, it) = run(b0, 0);
        total_iters += it;
        first.push((bn, j, trace));
    }
    first.sort_by(|a, b| a.1.total_cmp(&b.1));
    first.truncate(opts.finalists.max(1));
    let mut best: Option<(DMatrix<f64>, f64, Vec<f64>)> = None;
    for mut cand in first {
        for st in 1..stages {
            let (bn, j, trace, it) = run(cand.0, st);
            total_iters += it;
            cand = (bn, j, trace);
        }
        if best.as_ref().is_none_or(|(_, bj, _)| cand.1 < *bj) {
            best = Some(cand);
        }
    }
    let (b, objective, trace) = best.ok_or_else(|| KdrError::BadOption("no start".into()))?;
    Ok(KdrFit {
        b,
        objective,
        sigma_x,
        sigma_y,
        x_map,
        trace,
        iterations: total_iters,
    })
}

/// ‖P_A − P_B‖_F / √(2d): 0 for the same subspace, 1 for orthogonal ones.
pub fn subspace_distance(a: &DMatrix<f64>, b: &DMatrix<f64>) -> f64 {
    let qa = orthonormalize(a);
    let qb = orthonormalize(b);
    let pa = &qa * qa.transpose();
    let pb = &qb * qb.transpose();
    (pa - pb).norm() / (2.0 * a.ncols() as f64).sqrt()
}

/// Pearson correlation of two equally long vectors.
pub fn correlation(a: &DVector<f64>, b: &DVector<f64>) -> f64 {
    let n = a.len() as f64;
    let (ma, mb) = (a.sum() / n, b.sum() / n);
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for i in 0..a.len() {
        let (da, db) = (a[i] - ma, b[i] - mb);
        sab += da * db;
        saa += da * da;
        sbb += db * db;
    }
    sab / (saa * sbb).sqrt().max(1e-300)
}
