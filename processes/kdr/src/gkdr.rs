//! Gradient-based KDR (Fukumizu & Leng 2014): the closed-form start, its iterative variant,
//! and its cross-validated settings.

use crate::*;
use nalgebra::DMatrix;

/// gKDR's width per round as a fraction of the round's median distance (chosen here, see
/// research/src/bin/kdrgsweep.rs).
pub const GKDR_SIGMA_FACTOR: f64 = 1.0;

/// Rows the low-rank route's gKDR start uses at most (chosen here: at N = 1000 the start then
/// costs ~0.1 s instead of ~0.5 s, and the descent finds the same subspace).
pub const GKDR_START_SAMPLES: usize = 500;

/// gKDR's regularisation ε (chosen here: research/src/bin/kdrgsweep.rs, best of 1e-6..1e-3 on N = 200,
/// M = 10 synthetic problems).
pub const GKDR_EPS: f64 = 1e-4;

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
