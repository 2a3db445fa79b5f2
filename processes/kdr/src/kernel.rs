//! Gaussian Gram matrices of eq. 8 and their widths by the median heuristic
//! ([`median_distance`], [`SIGMA_X_FACTOR`]).

use nalgebra::DMatrix;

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

/// Gaussian Gram matrix exp(−D/(2s²)) of squared distances `d2`.
pub(crate) fn gram(d2: &DMatrix<f64>, s: f64) -> DMatrix<f64> {
    let c = -0.5 / (s * s);
    d2.map(|v| (c * v).exp())
}
