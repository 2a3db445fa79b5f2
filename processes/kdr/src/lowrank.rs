//! The low-rank route for large N: pivoted incomplete Cholesky factors of the Gram matrices
//! and the Woodbury identity replace the O(N³) solve of eq. 6 by O(N·r²) work.
//!
//! K_Z ≈ G Gᵀ and K_Y ≈ F Fᵀ (rank r, stopping at a relative residual of
//! [`ICHOL_TOL`] or [`MAX_RANK`] columns). With G̃ = HG, F̃ = HF and λ = Nε,
//! (G̃G̃ᵀ + λI)⁻¹ = (I − G̃(λI + G̃ᵀG̃)⁻¹G̃ᵀ)/λ, so J = Tr[F̃ᵀ R F̃] costs O(N r²). The gradient
//! uses the same R on the exact Gram matrix's elementwise product, O(N²(d + r)).

use crate::{sq_dists, ObjectiveFn};
use nalgebra::DMatrix;

/// Relative trace residual at which the incomplete Cholesky stops (chosen here).
pub const ICHOL_TOL: f64 = 1e-4;
/// Largest rank of a factor (chosen here).
pub const MAX_RANK: usize = 120;

/// Pivoted incomplete Cholesky of the Gaussian Gram matrix of the rows of `z` (plus squared
/// distances `extra_d2(i, j)` added inside the exponent): G with K ≈ G Gᵀ.
pub fn incomplete_cholesky(
    z: &DMatrix<f64>,
    extra: Option<&DMatrix<f64>>,
    sigma: f64,
) -> DMatrix<f64> {
    incomplete_cholesky_tol(z, extra, sigma, ICHOL_TOL, MAX_RANK)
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
    let c = -0.5 / (sigma * sigma);
    let kernel = |i: usize, j: usize| -> f64 {
        let mut s = 0.0;
        for k in 0..z.ncols() {
            let t = z[(i, k)] - z[(j, k)];
            s += t * t;
        }
        if let Some(e) = extra {
            s += e[(i, j)];
        }
        (c * s).exp()
    };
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
        let mut col = vec![0.0; n];
        for i in 0..n {
            let mut v = kernel(i, p);
            for g in &cols {
                v -= g[i] * g[p];
            }
            col[i] = v / sq;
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
        let f = center_columns(&incomplete_cholesky(y, None, sigma_y));
        Self {
            x,
            u_d2: u.map(sq_dists),
            f,
            sigma_x,
            eps,
        }
    }

    /// R F̃ with R = (K_Zc + λI)⁻¹ by Woodbury, and the centred factor G̃.
    fn r_f(&self, b: &DMatrix<f64>) -> Option<(DMatrix<f64>, DMatrix<f64>)> {
        let n = self.x.nrows();
        let lambda = n as f64 * self.eps;
        let z = &self.x * b;
        let g = center_columns(&incomplete_cholesky(&z, self.u_d2.as_ref(), self.sigma_x));
        let r = g.ncols();
        let mut s = g.transpose() * &g;
        for i in 0..r {
            s[(i, i)] += lambda;
        }
        let ch = s.cholesky()?;
        let gtf = g.transpose() * &self.f;
        let rf = (&self.f - &g * ch.solve(&gtf)) / lambda;
        Some((rf, g))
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
        let Some((rf, _)) = self.r_f(b) else {
            return (f64::INFINITY, DMatrix::zeros(b.nrows(), b.ncols()));
        };
        let j = (self.f.transpose() * &rf).trace();
        // G = R K_Yc R = (R F̃)(R F̃)ᵀ; W = (H G H) ∘ K; ∂J/∂B = (2/σ²) Xᵀ L X B.
        let gm = &rf * rf.transpose();
        let z = &self.x * b;
        let mut d2 = sq_dists(&z);
        if let Some(u) = &self.u_d2 {
            d2 += u;
        }
        let k = crate::gram(&d2, self.sigma_x);
        (j, crate::kernel_gradient(&self.x, &gm, &k, b, self.sigma_x))
    }
}
