//! The low-rank route for large N: a Nyström approximation of K_Z on fixed landmarks, an
//! incomplete-Cholesky factor of K_Y, and the Woodbury identity replace the O(N³) solve of
//! eq. 6 by O(N·r²) work.
//!
//! K_Z ≈ C (W + δI)⁻¹ Cᵀ on r landmark rows ([`LowRankObjective`]) and K_Y ≈ F Fᵀ (pivoted
//! incomplete Cholesky to a relative residual of [`ICHOL_TOL`] or [`MAX_RANK`] columns). With
//! C̃ = HC, F̃ = HF and λ = Nε, (K_Zc + λI)⁻¹ = (I − C̃(λ(W + δI) + C̃ᵀC̃)⁻¹C̃ᵀ)/λ, so
//! J = Tr[F̃ᵀ R F̃] costs O(N r²). The gradient uses the same R and the same approximation of
//! K_Z, never forming an N×N matrix: O(N r_y r d).

use crate::{dense, sq_dists, ObjectiveFn};

use nalgebra::DMatrix;
use std::cell::RefCell;

/// Relative trace residual at which the incomplete Cholesky stops (chosen here).
pub const ICHOL_TOL: f64 = 1e-5;
/// Largest rank of a factor (chosen here), and the landmark cap of [`LowRankObjective::new`].
pub const MAX_RANK: usize = 200;

/// The fit's default number of landmarks for N samples: ⌈√(10 N)⌉ (100 at N = 1000, 142 at
/// N = 2000). Nyström kernel ridge regression keeps its statistical accuracy with O(√N)
/// landmarks (Rudi, Camoriano & Rosasco, "Less is more: Nyström computational
/// regularization", NeurIPS 2015); the factor 10 is chosen here from the converged fits of
/// `research/src/bin/kdrranksweep.rs` (docs/KDR.md).
pub fn default_rank(n: usize) -> usize {
    ((10.0 * n as f64).sqrt().ceil() as usize).max(1)
}

/// The Gaussian kernel (eq. 8) between rows of `z`, from a row-major copy, with optional
/// squared distances added inside the exponent (the pass-through inputs).
struct RowKernel<'a> {
    rows: Vec<f64>,
    dim: usize,
    c: f64,
    extra: Option<&'a DMatrix<f64>>,
}

impl<'a> RowKernel<'a> {
    fn new(z: &DMatrix<f64>, extra: Option<&'a DMatrix<f64>>, sigma: f64) -> Self {
        let dim = z.ncols();
        Self {
            rows: (0..z.nrows() * dim)
                .map(|k| z[(k / dim, k % dim)])
                .collect(),
            dim,
            c: -0.5 / (sigma * sigma),
            extra,
        }
    }

    /// k(z_i, z_j).
    fn at(&self, i: usize, j: usize) -> f64 {
        let d = self.dim;
        let (a, b) = (
            &self.rows[i * d..(i + 1) * d],
            &self.rows[j * d..(j + 1) * d],
        );
        let mut s: f64 = a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum();
        if let Some(e) = self.extra {
            s += e[(i, j)];
        }
        (self.c * s).exp()
    }
}

/// Pivots chosen per block of the landmark selection's incomplete Cholesky (chosen here: the columns of a
/// block are computed with one matrix product instead of one pass over the factor each, which
/// made the factorisation memory-bound; 16 keeps the subspace gap of `cb bench kdr` at N = 1000
/// and 2000 where the one-pivot-at-a-time factor had it).
pub const ICHOL_BLOCK: usize = 16;

/// Pivoted incomplete Cholesky of the Gaussian Gram matrix of the rows of `z` (plus squared
/// distances `extra_d2(i, j)` added inside the exponent): G with K ≈ G Gᵀ, to [`ICHOL_TOL`] or
/// [`MAX_RANK`] columns, block-greedy ([`incomplete_cholesky_blocked`], [`ICHOL_BLOCK`]).
pub fn incomplete_cholesky(
    z: &DMatrix<f64>,
    extra: Option<&DMatrix<f64>>,
    sigma: f64,
) -> DMatrix<f64> {
    incomplete_cholesky_blocked(z, extra, sigma, ICHOL_TOL, MAX_RANK, ICHOL_BLOCK)
}

/// Block-greedy pivoted incomplete Cholesky: each round takes the `block` rows with the largest
/// residual diagonal as candidates, computes their columns against the factor so far with one
/// `dgemm` (N × rank × block), then factorises the candidates among themselves with greedy
/// pivoting, dropping any whose residual fell to rounding. Stops at a relative trace residual
/// of `tol` or `max_rank` columns, like [`incomplete_cholesky_tol`] (which it is for `block` =
/// 1, up to tie-breaking among equal diagonals).
pub fn incomplete_cholesky_blocked(
    z: &DMatrix<f64>,
    extra: Option<&DMatrix<f64>>,
    sigma: f64,
    tol: f64,
    max_rank: usize,
    block: usize,
) -> DMatrix<f64> {
    let n = z.nrows();
    let mut work = IcholWork::default();
    let rank = work.factor(&RowKernel::new(z, extra, sigma), n, tol, max_rank, block);
    if rank == 0 {
        return DMatrix::zeros(n, 1);
    }
    DMatrix::from_column_slice(n, rank, &work.g[..n * rank])
}

/// The buffers of a block-greedy incomplete Cholesky, kept between factorisations so that a
/// descent's evaluations allocate (and page-fault) nothing of size N × rank.
#[derive(Default)]
struct IcholWork {
    /// Residual diagonal, N.
    diag: Vec<f64>,
    /// The factor, column-major N × cap (the first `rank` columns are valid).
    g: Vec<f64>,
    /// Candidate columns, N × block.
    cand: Vec<f64>,
    /// The factor's rows at the candidates, cap × block.
    gp: Vec<f64>,
    /// Row order for the candidate selection.
    order: Vec<usize>,
    /// The pivot rows, in the order they were taken (`rank` of them).
    pivots: Vec<usize>,
}

impl IcholWork {
    /// Factorises the kernel's N×N Gram matrix into `self.g`; returns the rank.
    fn factor(
        &mut self,
        kernel: &RowKernel<'_>,
        n: usize,
        tol: f64,
        max_rank: usize,
        block: usize,
    ) -> usize {
        let cap = max_rank.min(n);
        let block = block.max(1);
        self.diag.clear();
        self.diag.resize(n, 1.0);
        self.g.resize(n * cap, 0.0);
        self.cand.resize(n * block, 0.0);
        self.gp.resize(cap * block, 0.0);
        self.order.clear();
        self.order.extend(0..n);
        self.pivots.clear();
        let Self {
            diag,
            g,
            cand,
            gp,
            order,
            pivots,
        } = self;
        let mut rank = 0;
        let total = n as f64;
        let mut used = [false; 64];
        let block = block.min(used.len());
        'rounds: while rank < cap {
            let b = block.min(cap - rank);
            let by_diag = |a: &usize, q: &usize| diag[*q].total_cmp(&diag[*a]).then(a.cmp(q));
            if b < n {
                order.select_nth_unstable_by(b - 1, by_diag);
            }
            order[..b].sort_unstable_by(by_diag);
            let piv = &order[..b];
            // Candidate columns K(:, piv) − G Gᵀ(:, piv).
            for (t, &p) in piv.iter().enumerate() {
                for (i, v) in cand[t * n..(t + 1) * n].iter_mut().enumerate() {
                    *v = kernel.at(i, p);
                }
            }
            if rank > 0 {
                for (t, &p) in piv.iter().enumerate() {
                    for a in 0..rank {
                        gp[t * rank + a] = g[a * n + p];
                    }
                }
                // SAFETY: G is n×rank (column-major, ld n), gp rank×b (ld rank), cand n×b
                // (ld n), all inside their buffers; cand does not overlap either.
                unsafe {
                    matrixmultiply::dgemm(
                        n,
                        rank,
                        b,
                        -1.0,
                        g.as_ptr(),
                        1,
                        n as isize,
                        gp.as_ptr(),
                        1,
                        rank as isize,
                        1.0,
                        cand.as_mut_ptr(),
                        1,
                        n as isize,
                    );
                }
            }
            used[..b].fill(false);
            for _ in 0..b {
                let resid: f64 = diag.iter().sum();
                if resid <= tol * total || rank >= cap {
                    break 'rounds;
                }
                let Some((q, dq)) = (0..b)
                    .filter(|&t| !used[t])
                    .map(|t| (t, diag[piv[t]]))
                    .max_by(|a, b| a.1.total_cmp(&b.1).then(b.0.cmp(&a.0)))
                else {
                    break;
                };
                if dq <= 1e-14 {
                    if used[..b].iter().all(|u| !u) {
                        break 'rounds; // nothing left anywhere
                    }
                    break;
                }
                used[q] = true;
                pivots.push(piv[q]);
                let inv = 1.0 / dq.sqrt();
                let col = &mut g[rank * n..(rank + 1) * n];
                for (gi, ci) in col.iter_mut().zip(&cand[q * n..(q + 1) * n]) {
                    *gi = ci * inv;
                }
                for (d, gi) in diag.iter_mut().zip(col.iter()) {
                    *d = (*d - gi * gi).max(0.0);
                }
                for t in 0..b {
                    if !used[t] {
                        let f = col[piv[t]];
                        for (ci, gi) in cand[t * n..(t + 1) * n].iter_mut().zip(col.iter()) {
                            *ci -= gi * f;
                        }
                    }
                }
                rank += 1;
            }
        }
        rank
    }
}

/// The one-pivot-at-a-time greedy incomplete Cholesky, with an explicit relative tolerance and
/// rank cap (the factors of K_Y, which are small; [`incomplete_cholesky_blocked`] for K_Z).
pub fn incomplete_cholesky_tol(
    z: &DMatrix<f64>,
    extra: Option<&DMatrix<f64>>,
    sigma: f64,
    tol: f64,
    max_rank: usize,
) -> DMatrix<f64> {
    let n = z.nrows();
    let kernel = RowKernel::new(z, extra, sigma);
    let mut diag = vec![1.0f64; n];
    let mut cols: Vec<Vec<f64>> = Vec::new();
    let total = n as f64;
    while cols.len() < max_rank.min(n) {
        let (p, &dp) = diag
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .unwrap_or((0, &0.0));
        let resid: f64 = diag.iter().sum();
        if resid <= tol * total || dp <= 1e-14 {
            break;
        }
        let sq = dp.sqrt();
        let mut col: Vec<f64> = (0..n).map(|i| kernel.at(i, p)).collect();
        // Column by column (contiguous, vectorised), not row by row across the columns.
        for g in &cols {
            let gp = g[p];
            for (c, gi) in col.iter_mut().zip(g) {
                *c -= gi * gp;
            }
        }
        for c in &mut col {
            *c /= sq;
        }
        for i in 0..n {
            diag[i] = (diag[i] - col[i] * col[i]).max(0.0);
        }
        cols.push(col);
    }
    DMatrix::from_fn(n, cols.len().max(1), |i, k| {
        cols.get(k).map_or(0.0, |c| c[i])
    })
}

/// Subtracts each column's mean (H G).
pub fn center_columns(g: &DMatrix<f64>) -> DMatrix<f64> {
    let mut out = g.clone();
    let n = g.nrows() as f64;
    for c in 0..g.ncols() {
        let m = g.column(c).sum() / n;
        for r in 0..g.nrows() {
            out[(r, c)] -= m;
        }
    }
    out
}

/// Jitter added to the landmarks' Gram matrix W (relative to its unit diagonal; chosen here):
/// the approximation is K_Z ≈ C (W + δI)⁻¹ Cᵀ, positive semi-definite and well conditioned
/// even where two landmarks come close as B moves. Where two landmarks pass each other, J has
/// a sharp but continuous bump (the pair briefly spans a derivative direction of the kernel);
/// δ = 1e-2 smooths it away but biases J by more than 1e-3 where the landmarks are complete,
/// 1e-6 keeps the converged fits within 0.006 of the exact route (docs/KDR.md).
pub const NYSTROM_JITTER: f64 = 1e-6;

/// J(B) of eq. 6 through low-rank factors: a Nyström approximation of K_Z on landmark rows that
/// stay fixed for the objective's life, and an incomplete-Cholesky factor of K_Y.
///
/// The landmarks are the pivots of a pivoted incomplete Cholesky of K_Z at the first B the
/// objective is evaluated at (the descent's start; [`ICHOL_TOL`], at most
/// [`LowRankObjective::with_max_rank`] of them). Keeping them fixed makes J one smooth function
/// of B across the descent (pivots chosen afresh at every B would change with B and make the
/// line search compare values of different approximations), and it saves the factorisation:
/// an evaluation computes C = K(Z, Z_L) (N × r kernel values), reads W = K(Z_L, Z_L) off C's
/// landmark rows, and needs only the r×r matrix M = λ(W + δI) + C̃ᵀC̃ (C̃ = HC) and its
/// Cholesky factor: (K_Zc + λI)⁻¹ = (I − C̃ M⁻¹ C̃ᵀ)/λ by Woodbury.
pub struct LowRankObjective {
    x: DMatrix<f64>,
    u_d2: Option<DMatrix<f64>>,
    /// The centred factor F̃ of K_Y, N × r_y.
    f: DMatrix<f64>,
    sigma_x: f64,
    eps: f64,
    max_rank: usize,
    landmarks: RefCell<Option<Vec<usize>>>,
    work: RefCell<LowRankWork>,
}

/// The buffers of one evaluation, kept between evaluations (no N × r allocation per call).
#[derive(Default)]
struct LowRankWork {
    /// The landmark selection's factorisation.
    ichol: IcholWork,
    /// C = K(Z, Z_L), column-major N × r.
    c: Vec<f64>,
    /// M = λ(W + δI) + C̃ᵀC̃, then its Cholesky factor (r × r, column-major, lower triangle).
    m: Vec<f64>,
    /// W + δI, then its Cholesky factor (gradient only).
    w: Vec<f64>,
    /// C̃ᵀ F̃ = Cᵀ F̃, then M⁻¹ Cᵀ F̃ (r × r_y).
    cf: Vec<f64>,
    /// The gradient's stacked products q_a ∘ v_c (N × r_y(d+1)).
    qs: Vec<f64>,
    /// (W + δI)⁻¹ Cᵀ (q_a ∘ v_c) (r × r_y(d+1)).
    t: Vec<f64>,
    /// K (q_a ∘ v_c) ≈ C (W + δI)⁻¹ Cᵀ (q_a ∘ v_c) (N × r_y(d+1)).
    ppqs: Vec<f64>,
}

/// `C = alpha·A·B + beta·C` on column-major raw parts; `(ptr, row stride, column stride)`.
///
/// # Safety
/// The regions must be valid for the shapes and strides, and `c` must not overlap `a` or `b`.
#[allow(clippy::too_many_arguments)]
unsafe fn gemm(
    m: usize,
    k: usize,
    n: usize,
    alpha: f64,
    a: (*const f64, usize, usize),
    b: (*const f64, usize, usize),
    beta: f64,
    c: (*mut f64, usize, usize),
) {
    // SAFETY: forwarded from the caller.
    unsafe {
        matrixmultiply::dgemm(
            m,
            k,
            n,
            alpha,
            a.0,
            a.1 as isize,
            a.2 as isize,
            b.0,
            b.1 as isize,
            b.2 as isize,
            beta,
            c.0,
            c.1 as isize,
            c.2 as isize,
        );
    }
}

impl LowRankObjective {
    /// The objective for standardised `x`, pass-through `u`, response `y`; at most
    /// [`MAX_RANK`] landmarks.
    pub fn new(
        x: DMatrix<f64>,
        u: Option<&DMatrix<f64>>,
        y: &DMatrix<f64>,
        sigma_x: f64,
        sigma_y: f64,
        eps: f64,
    ) -> Self {
        let f = center_columns(&incomplete_cholesky_tol(
            y, None, sigma_y, ICHOL_TOL, MAX_RANK,
        ));
        Self {
            x,
            u_d2: u.map(sq_dists),
            f,
            sigma_x,
            eps,
            max_rank: MAX_RANK,
            landmarks: RefCell::new(None),
            work: RefCell::new(LowRankWork::default()),
        }
    }

    /// The same objective with at most `max_rank` (≥ 1) landmarks.
    pub fn with_max_rank(mut self, max_rank: usize) -> Self {
        self.max_rank = max_rank.max(1);
        self
    }

    /// The landmark rows, once the objective has been evaluated (chosen at the first B).
    pub fn landmarks(&self) -> Option<Vec<usize>> {
        self.landmarks.borrow().clone()
    }

    /// R F̃ with R = (K_Zc + λI)⁻¹ by Woodbury, leaving C, the landmarks' W and their count in
    /// the workspace. With m = the column means of C: C̃ᵀC̃ = CᵀC − N m mᵀ, C̃ᵀF̃ = CᵀF̃ (F̃ is
    /// centred), C̃ v = C v − 1 (mᵀv).
    fn r_f(&self, b: &DMatrix<f64>, w: &mut LowRankWork) -> Option<(DMatrix<f64>, usize)> {
        let n = self.x.nrows();
        let lambda = n as f64 * self.eps;
        let z = &self.x * b;
        let kernel = RowKernel::new(&z, self.u_d2.as_ref(), self.sigma_x);
        let mut marks = self.landmarks.borrow_mut();
        let marks = marks.get_or_insert_with(|| {
            let rank = w
                .ichol
                .factor(&kernel, n, ICHOL_TOL, self.max_rank, ICHOL_BLOCK);
            w.ichol.pivots[..rank].to_vec()
        });
        let r = marks.len();
        let ry = self.f.ncols();
        if r == 0 {
            return Some((&self.f / lambda, 0));
        }
        w.c.resize(n * r, 0.0);
        for (a, &l) in marks.iter().enumerate() {
            for (i, v) in w.c[a * n..(a + 1) * n].iter_mut().enumerate() {
                *v = kernel.at(i, l);
            }
        }
        let c = &w.c[..n * r];
        w.w.resize(r * r, 0.0);
        for a in 0..r {
            for (bb, &l) in marks.iter().enumerate() {
                w.w[a * r + bb] = c[a * n + l];
            }
            w.w[a * r + a] += NYSTROM_JITTER;
        }
        let means: Vec<f64> = (0..r)
            .map(|a| c[a * n..(a + 1) * n].iter().sum::<f64>() / n as f64)
            .collect();
        w.m.resize(r * r, 0.0);
        dense::gram_lower(c, n, r, &mut w.m);
        for j in 0..r {
            for i in j..r {
                w.m[j * r + i] += lambda * w.w[j * r + i] - n as f64 * means[i] * means[j];
            }
        }
        if !dense::cholesky_in_place(&mut w.m, r) {
            return None;
        }
        w.cf.resize(r * ry, 0.0);
        // SAFETY: Cᵀ is r×n (element (a, i) at c[a·n + i]), F̃ n×r_y column-major, cf r×r_y.
        unsafe {
            gemm(
                r,
                n,
                ry,
                1.0,
                (c.as_ptr(), n, 1),
                (self.f.as_ptr(), 1, n),
                0.0,
                (w.cf.as_mut_ptr(), 1, r),
            );
        }
        dense::cholesky_solve_in_place(&w.m, r, &mut w.cf, ry);
        let mut rf = self.f.clone();
        // SAFETY: C n×r, cf r×r_y, rf n×r_y, all column-major and disjoint.
        unsafe {
            gemm(
                n,
                r,
                ry,
                -1.0,
                (c.as_ptr(), 1, n),
                (w.cf.as_ptr(), 1, r),
                1.0,
                (rf.as_mut_ptr(), 1, n),
            );
        }
        for k in 0..ry {
            let mc: f64 = (0..r).map(|a| means[a] * w.cf[k * r + a]).sum();
            for v in rf.column_mut(k).iter_mut() {
                *v = (*v + mc) / lambda;
            }
        }
        if rf.iter().all(|v| v.is_finite()) {
            Some((rf, r))
        } else {
            None
        }
    }

    /// Tr[F̃ᵀ R F̃].
    fn trace(&self, rf: &DMatrix<f64>) -> f64 {
        self.f.iter().zip(rf.iter()).map(|(a, b)| a * b).sum()
    }
}

impl ObjectiveFn for LowRankObjective {
    fn value(&self, b: &DMatrix<f64>) -> f64 {
        let mut w = self.work.borrow_mut();
        match self.r_f(b, &mut w) {
            Some((rf, _)) => self.trace(&rf),
            None => f64::INFINITY,
        }
    }

    fn value_and_gradient(&self, b: &DMatrix<f64>) -> (f64, DMatrix<f64>) {
        let mut guard = self.work.borrow_mut();
        let w = &mut *guard;
        let Some((rf, r)) = self.r_f(b, w) else {
            return (f64::INFINITY, DMatrix::zeros(b.nrows(), b.ncols()));
        };
        let j = self.trace(&rf);
        // G = R K_Yc R = (R F̃)(R F̃)ᵀ, so H G H = Q Qᵀ with Q = H R F̃; and K ≈ P Pᵀ
        // (P = C L_W⁻ᵀ, applied as C (W + δI)⁻¹ Cᵀ). Then
        // W = (H G H) ∘ K = Σ_ab (q_a ∘ p_b)(q_a ∘ p_b)ᵀ and W u = Σ_a q_a ∘ (P (Pᵀ (q_a ∘ u))):
        // the Laplacian L = diag(W 1) − W is applied to X B without any N×N matrix,
        // O(N r_y r_z d) instead of O(N² (r_y + d)). ∂J/∂B = (2/σ²) Xᵀ L X B.
        let q = center_columns(&rf);
        let v = &self.x * b;
        let n = v.nrows();
        let mut cols = DMatrix::<f64>::zeros(n, v.ncols() + 1);
        cols.column_mut(0).fill(1.0);
        cols.columns_mut(1, v.ncols()).copy_from(&v);
        // All r_y products at once: S = [q_1 ∘ V, …, q_ry ∘ V] (N × r_y(d+1)), then
        // P (Pᵀ S) as two large products instead of 2·r_y small ones.
        let (ry, nc) = (q.ncols(), cols.ncols());
        let width = ry * nc;
        w.qs.resize(n * width, 0.0);
        for a in 0..ry {
            for c in 0..nc {
                let dst = &mut w.qs[(a * nc + c) * n..(a * nc + c + 1) * n];
                let (qa, vc) = (q.column(a), cols.column(c));
                for ((d, qi), vi) in dst.iter_mut().zip(qa.iter()).zip(vc.iter()) {
                    *d = qi * vi;
                }
            }
        }
        w.ppqs.resize(n * width, 0.0);
        if r == 0 {
            w.ppqs.fill(0.0);
        } else {
            if !dense::cholesky_in_place(&mut w.w[..r * r], r) {
                return (f64::INFINITY, DMatrix::zeros(b.nrows(), b.ncols()));
            }
            w.t.resize(r * width, 0.0);
            let c = &w.c[..n * r];
            // SAFETY: Cᵀ r×n, qs n×width, t r×width: column-major, in bounds, disjoint.
            unsafe {
                gemm(
                    r,
                    n,
                    width,
                    1.0,
                    (c.as_ptr(), n, 1),
                    (w.qs.as_ptr(), 1, n),
                    0.0,
                    (w.t.as_mut_ptr(), 1, r),
                );
            }
            dense::cholesky_solve_in_place(&w.w[..r * r], r, &mut w.t[..r * width], width);
            // SAFETY: C n×r, t r×width, ppqs n×width: column-major, in bounds, disjoint.
            unsafe {
                gemm(
                    n,
                    r,
                    width,
                    1.0,
                    (c.as_ptr(), 1, n),
                    (w.t.as_ptr(), 1, r),
                    0.0,
                    (w.ppqs.as_mut_ptr(), 1, n),
                );
            }
        }
        let mut wu = DMatrix::<f64>::zeros(n, nc);
        for a in 0..ry {
            for c in 0..nc {
                let src = &w.ppqs[(a * nc + c) * n..(a * nc + c + 1) * n];
                let qa = q.column(a);
                let mut dst = wu.column_mut(c);
                for ((d, qi), si) in dst.iter_mut().zip(qa.iter()).zip(src) {
                    *d += qi * si;
                }
            }
        }
        // L V = diag(W 1) V − W V.
        let mut lv = DMatrix::<f64>::zeros(n, v.ncols());
        for c in 0..v.ncols() {
            for i in 0..n {
                lv[(i, c)] = wu[(i, 0)] * v[(i, c)] - wu[(i, c + 1)];
            }
        }
        let grad = (self.x.transpose() * lv) * (2.0 / (self.sigma_x * self.sigma_x));
        (j, grad)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gram;

    fn points(n: usize) -> DMatrix<f64> {
        DMatrix::from_fn(n, 3, |i, c| {
            ((i * (7 + 3 * c) + c) % 97) as f64 / 30.0 - 1.6
        })
    }

    #[test]
    fn the_blocked_factor_has_the_greedy_rank_at_block_1_and_its_accuracy_at_block_16() {
        let z = points(300);
        let greedy = incomplete_cholesky_tol(&z, None, 0.5, 1e-5, 200);
        let one = incomplete_cholesky_blocked(&z, None, 0.5, 1e-5, 200, 1);
        // Block 1 is the greedy factor up to tie-breaking among equal diagonals: same rank.
        assert_eq!(greedy.ncols(), one.ncols());
        let k = gram(&crate::sq_dists(&z), 0.5);
        let trace_resid = |g: &DMatrix<f64>| (&k - g * g.transpose()).trace() / 300.0;
        let blocked = incomplete_cholesky_blocked(&z, None, 0.5, 1e-5, 200, ICHOL_BLOCK);
        assert!(trace_resid(&greedy) <= 1e-5 + 1e-12);
        assert!(trace_resid(&one) <= 1e-5 + 1e-12);
        assert!(
            trace_resid(&blocked) <= 1e-5 + 1e-12,
            "{}",
            trace_resid(&blocked)
        );
        // At most one block of extra columns for the same residual.
        assert!(blocked.ncols() <= greedy.ncols() + ICHOL_BLOCK);
    }
}
