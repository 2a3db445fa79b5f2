//! The objective of eq. 6 and its analytic gradient, over a workspace kept between evaluations ([`Objective`]).

use crate::*;
use nalgebra::DMatrix;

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
pub(crate) struct Workspace {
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
