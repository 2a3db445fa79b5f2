//! The low-rank route for large N: pivoted incomplete Cholesky factors of the Gram matrices
//! and the Woodbury identity replace the O(N³) solve of eq. 6 by O(N·r²) work.
//!
//! K_Z ≈ G Gᵀ and K_Y ≈ F Fᵀ (rank r, stopping at a relative residual of
//! [`ICHOL_TOL`] or [`MAX_RANK`] columns). With G̃ = HG, F̃ = HF and λ = Nε,
//! (G̃G̃ᵀ + λI)⁻¹ = (I − G̃(λI + G̃ᵀG̃)⁻¹G̃ᵀ)/λ, so J = Tr[F̃ᵀ R F̃] costs O(N r²). The gradient
//! uses the same R and the same factor of K_Z, never forming an N×N matrix: O(N r_y r_z d).

use crate::{sq_dists, ObjectiveFn};

use nalgebra::DMatrix;

/// Relative trace residual at which the incomplete Cholesky stops (chosen here).
pub const ICHOL_TOL: f64 = 1e-5;
/// Largest rank of a factor (chosen here).
pub const MAX_RANK: usize = 200;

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

/// Pivots chosen per block of the objective's incomplete Cholesky (chosen here: the columns of a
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
    let cap = max_rank.min(n);
    let block = block.max(1);
    let kernel = RowKernel::new(z, extra, sigma);
    let mut diag = vec![1.0f64; n];
    let mut g = vec![0.0f64; n * cap];
    let mut rank = 0;
    let total = n as f64;
    let mut cand = vec![0.0f64; n * block];
    let mut gp = vec![0.0f64; cap * block];
    let mut order: Vec<usize> = (0..n).collect();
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
            // SAFETY: G is n×rank (column-major, ld n), gp rank×b (ld rank), cand n×b (ld n),
            // all inside their buffers; cand does not overlap either.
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
        let mut used = vec![false; b];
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
                if used.iter().all(|u| !u) {
                    break 'rounds; // nothing left anywhere
                }
                break;
            }
            used[q] = true;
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
    if rank == 0 {
        return DMatrix::zeros(n, 1);
    }
    DMatrix::from_column_slice(n, rank, &g[..n * rank])
}

/// [`incomplete_cholesky`] with an explicit relative tolerance and rank cap.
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

/// J(B) of eq. 6 through low-rank factors.
pub struct LowRankObjective {
    x: DMatrix<f64>,
    u_d2: Option<DMatrix<f64>>,
    f: DMatrix<f64>,
    sigma_x: f64,
    eps: f64,
}

impl LowRankObjective {
    /// The objective for standardised `x`, pass-through `u`, response `y`.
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
        }
    }

    /// R F̃ with R = (K_Zc + λI)⁻¹ by Woodbury, and the uncentred factor P (K_Z ≈ P Pᵀ).
    fn r_f(&self, b: &DMatrix<f64>) -> Option<(DMatrix<f64>, DMatrix<f64>)> {
        let n = self.x.nrows();
        let lambda = n as f64 * self.eps;
        let z = &self.x * b;
        let p = incomplete_cholesky(&z, self.u_d2.as_ref(), self.sigma_x);
        let g = center_columns(&p);
        let r = g.ncols();
        let mut s = g.transpose() * &g;
        for i in 0..r {
            s[(i, i)] += lambda;
        }
        let ch = s.cholesky()?;
        let gtf = g.transpose() * &self.f;
        let rf = (&self.f - &g * ch.solve(&gtf)) / lambda;
        Some((rf, p))
    }
}

impl ObjectiveFn for LowRankObjective {
    fn value(&self, b: &DMatrix<f64>) -> f64 {
        match self.r_f(b) {
            Some((rf, _)) => (self.f.transpose() * rf).trace(),
            None => f64::INFINITY,
        }
    }

    fn value_and_gradient(&self, b: &DMatrix<f64>) -> (f64, DMatrix<f64>) {
        let Some((rf, p)) = self.r_f(b) else {
            return (f64::INFINITY, DMatrix::zeros(b.nrows(), b.ncols()));
        };
        let j = (self.f.transpose() * &rf).trace();
        // G = R K_Yc R = (R F̃)(R F̃)ᵀ, so H G H = Q Qᵀ with Q = H R F̃; and K ≈ P Pᵀ. Then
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
        let mut qs = DMatrix::<f64>::zeros(n, ry * nc);
        for a in 0..ry {
            for c in 0..nc {
                let dst = &mut qs.as_mut_slice()[(a * nc + c) * n..(a * nc + c + 1) * n];
                let (qa, vc) = (q.column(a), cols.column(c));
                for ((d, qi), vi) in dst.iter_mut().zip(qa.iter()).zip(vc.iter()) {
                    *d = qi * vi;
                }
            }
        }
        let ppqs = &p * (p.transpose() * &qs);
        let mut wu = DMatrix::<f64>::zeros(n, nc);
        for a in 0..ry {
            for c in 0..nc {
                let src = &ppqs.as_slice()[(a * nc + c) * n..(a * nc + c + 1) * n];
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
